# BenchMARL task coopnav/Heterogeneous-v1: FAUV 1 with DVL-grade dead reckoning, the others compass and speed log
# task: the coopnav task id; env_kwargs: extra parallel_env arguments (estimator=..., scenario fields)
defaults:
  - _self_

task: coopnav/Heterogeneous-v1
env_kwargs: {}
