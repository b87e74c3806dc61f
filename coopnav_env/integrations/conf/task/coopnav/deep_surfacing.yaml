# BenchMARL task coopnav/DeepSurfacing-v1: 100 m depth: 200 s up, 200 s down, 30 s to a fix; 1,000 veh-s per hour
# task: the coopnav task id; env_kwargs: extra parallel_env arguments (estimator=..., scenario fields)
defaults:
  - _self_

task: coopnav/DeepSurfacing-v1
env_kwargs: {}
