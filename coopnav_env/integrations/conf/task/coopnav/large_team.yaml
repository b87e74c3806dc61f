# BenchMARL task coopnav/LargeTeam-v1: 8 AUVs: the CAUV on a transect past 7 FAUV stations 300 m apart
# task: the coopnav task id; env_kwargs: extra parallel_env arguments (estimator=..., scenario fields)
defaults:
  - _self_

task: coopnav/LargeTeam-v1
env_kwargs: {}
