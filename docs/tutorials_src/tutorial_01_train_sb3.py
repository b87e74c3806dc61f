"""
Train a surfacing policy with SB3
=================================

A central scheduler for ``coopnav/Paper-v1`` (4 AUVs, 5 s slots), trained with
Stable-Baselines3 PPO on coopnav's batched vector env, then evaluated against the greedy
heuristic on held-out seeds. This is the recipe of ``coopnav train --task
coopnav/Paper-v1 --method ppo`` shrunk to a few seconds: 8 copies, short episodes, a few
thousand slots. At this size the policy stays close to its warm start; the full run and
its results are on :doc:`/results/learned`.
"""

# %%
# The training configuration
# --------------------------
# :class:`agents.training.TrainConfig` holds every setting of a run (``coopnav train``
# writes the same object from its flags and the task's TOML file). Here: a behaviour-cloning
# warm start from greedy, a difference reward against greedy on the same seeds, and PPO
# on 8 copies of 40-slot episodes.
import tempfile
import time

from agents.evaluation import evaluate_policy, make_policy, paired_change
from agents.training import TrainConfig, load_policy, train

out = tempfile.mkdtemp(prefix="coopnav_tutorial_")
cfg = TrainConfig(
    timesteps=8 * 40 * 2, out=out, task="coopnav/Paper-v1", n_envs=8, n_steps=40,
    n_epochs=2, reference="greedy", warm_start="greedy", warm_start_episodes=1,
    surfacing_budget="task", env_kwargs={"mission_time": 200.0}, seed=0,
)
t0 = time.perf_counter()
result = train(cfg, progress=False)
print(f"trained {cfg.timesteps} slots in {time.perf_counter() - t0:.1f} s -> {out}")

# %%
# Evaluate it beside greedy
# -------------------------
# Evaluation seeds start at 10^9 (training seeds are below), and every policy plays the
# same seeds, so the change against greedy is paired.
env = {"task": "coopnav/Paper-v1", "mission_time": 200.0}
learned = load_policy(f"{out}/model.zip")
greedy = make_policy("greedy", env)
res = {name: evaluate_policy(p, episodes=16, n_envs=16, env_kwargs=env, name=name)
       for name, p in (("learned", learned), ("greedy", greedy))}
for name, r in res.items():
    print(f"{name:8s} CAUV error {r.mean('cauv_error_m'):.3f} m, "
          f"surfacing {r.mean('surfacing_seconds'):.0f} veh-s")
d, h = paired_change(res["learned"], res["greedy"])
print(f"learned vs greedy: {d:+.1f} +- {h:.1f} % (16 paired episodes)")
