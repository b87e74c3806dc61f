# BenchMARL task coopnav/LongCycle-v1: 20 s TDMA slots over a 30 min mission (4 AUVs, the paper's layout)
# task: the coopnav task id; env_kwargs: extra parallel_env arguments (estimator=..., scenario fields)
defaults:
  - _self_

task: coopnav/LongCycle-v1
env_kwargs: {}
