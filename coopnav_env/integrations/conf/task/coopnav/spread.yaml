# BenchMARL task coopnav/Spread-v1: 4 AUVs in survey lanes 400 m apart, delivery falling with range (50 % at 800 m)
# task: the coopnav task id; env_kwargs: extra parallel_env arguments (estimator=..., scenario fields)
defaults:
  - _self_

task: coopnav/Spread-v1
env_kwargs: {}
