# BenchMARL task coopnav/Paper-v1: today's Scheduling-v0 setting (4 AUVs, 5 s slots, 600 s), v1 observations
# task: the coopnav task id; env_kwargs: extra parallel_env arguments (estimator=..., scenario fields)
defaults:
  - _self_

task: coopnav/Paper-v1
env_kwargs: {}
