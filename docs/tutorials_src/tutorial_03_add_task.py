"""
Add a task
==========

A task fixes a scheduling benchmark in one object: the scenario, the observation spec,
the reward, the surfacing budget and the episode length, under a versioned id. In the
package it is one file of ``coopnav_env/tasks/`` defining ``TASK = Task(...)``; from your
own code, :func:`coopnav_env.tasks.register_task` does the same. Here: the paper's layout
with a lossy channel, 10 s slots and a tight budget.
"""

# %%
# Define and register it
# ----------------------
# The scenario is a validated, frozen :class:`~coopnav_env.config.ScenarioConfig`; a bad
# field raises ``ValueError`` naming it. ``acoustic.schedule = "external"`` hands the
# schedule to the agents.
import gymnasium as gym

import coopnav_env
from agents.evaluation import evaluate_policy, make_policy, paired_change
from coopnav_env.config import preset
from coopnav_env.tasks import Task, register_task

scenario = preset("default").with_(
    name="tutorial_lossy", observation_time=10.0, duration=600.0,
    acoustic__packet_loss=0.3, acoustic__schedule="external", acoustic__guard_time=2.0)
task = register_task(Task(
    name="TutorialLossy", version=1,
    description="the paper's layout, 30 % packet loss, 10 s slots, 200 veh-s of surfacing",
    scenario=scenario, surfacing_budget=200.0, time_scale=300.0,
    sources=("made up for this tutorial",)))
print(task.id, task.pettingzoo_id)

# %%
# Every driver takes it
# ---------------------
# The Gymnasium id (central scheduler for SB3), the PettingZoo env and the vector env.
env = gym.make(task.id)
obs, info = env.reset(seed=0)
print("central scheduler:", env.action_space, obs.shape)
penv = coopnav_env.parallel_env(task=task.id)
print("PettingZoo agents:", penv.possible_agents)

# %%
# Its observation table, for any team size, comes from the spec (the task pages of these
# docs are generated the same way).
print(penv.config.obs_spec.describe())

# %%
# Place the reference policies on it
# ----------------------------------
kw = {"task": task.id}
res = {n: evaluate_policy(make_policy(n, kw), episodes=12, n_envs=12, env_kwargs=kw, name=n)
       for n in ("round_robin", "periodic", "greedy")}
for n, r in res.items():
    d, h = paired_change(r, res["round_robin"])
    print(f"{n:12s} {r.mean('cauv_error_m'):.3f} m, surfacing "
          f"{r.mean('surfacing_seconds'):.0f} veh-s, vs round_robin {d:+.1f} +- {h:.1f} %")
