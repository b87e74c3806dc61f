"""coopnav: cooperative localization of AUV teams (simulator core and environments).

Quick tour::

    from coopnav_env import World, preset, estimator_from_config
    from estimators import drive_block
    cfg = preset("paper_table1")
    world = World(cfg, seeds=0, batch=8)              # 8 independent runs
    est = estimator_from_config("prediction", cfg)
    est.reset(*world.reset())
    while not world.done:
        block = world.step_slot()                      # one 5 s acoustic slot
        drive_block(est, block.odometry(), block.events)

Environments (see :mod:`coopnav_env.env`)::

    from coopnav_env import parallel_env
    env = parallel_env(n_fauvs=3, estimator="alg2")    # PettingZoo ParallelEnv
    import gymnasium as gym
    env = gym.make("coopnav/Scheduling-v0")            # single-agent central scheduler
"""

from __future__ import annotations

from .config import PRESETS, ScenarioConfig, load_toml, preset
from .env import CoopNavParallelEnv, parallel_env
from .runner import estimator_from_config, run_monte_carlo
from .tasks import available_tasks, register_ids
from .world import Block, World

__version__ = "0.1.0"

__all__ = ["ScenarioConfig", "PRESETS", "preset", "load_toml", "World", "Block",
           "estimator_from_config", "run_monte_carlo", "parallel_env", "CoopNavParallelEnv",
           "__version__"]

register_ids("coopnav/Scheduling-v0", "coopnav/coopnav_v0")
available_tasks()  # registers the suite's ids
