"""
Write your own policy and evaluate it
=====================================

A scheduling policy maps observations (the vehicles' beliefs, never the truth) to the
team's actions: the CAUV's range target and each FAUV's surfacing command. Here a policy
that ranges the FAUV whose reported position is most uncertain, weighted by the chance the
range is delivered, is written in a dozen lines, registered, and placed on the ladder of
the reference policies (fixed schedules < greedy) on paired seeds of ``coopnav/Spread-v1``.
"""

# %%
# The policy
# ----------
# Subclass :class:`agents.base.Policy` and implement ``act_batch``: (B, D) observations
# in, (B, 1 + n) integer actions out. Features are read by name through ``self.layout``
# (the task's :class:`~coopnav_env.observation.ObservationSpec`), decoded to physical
# units; no code indexes an observation by position.
import numpy as np

from agents.base import Policy
from agents.evaluation import evaluate_policy, make_policy, paired_change, register_policy


class MostUncertainDelivered(Policy):
    """Range the FAUV with the largest reported std x delivery probability; never surface."""

    name = "most_uncertain"

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        std = self.layout.table(obs, "position_std")      # (B, n) metres
        p = self.layout.table(obs, "p_deliver")           # (B, n) probability
        busy = self.layout.in_transit(obs)                # (B, n) cannot be ranged
        score = np.where(busy, -np.inf, std * p)
        actions = np.zeros((obs.shape[0], 1 + self.spec.n_fauvs), np.int64)
        actions[:, 0] = 1 + np.argmax(score, axis=1)      # FAUV 1..n
        return actions


register_policy("most_uncertain", MostUncertainDelivered)

# %%
# Evaluate it on paired seeds
# ---------------------------
# ``evaluate_policy`` plays the same held-out seeds (from 10^9) for every policy, in
# batches of the vector env, so the differences are paired. The episodes are shortened to
# 600 s here to keep the docs build quick; ``coopnav evaluate --task coopnav/Spread-v1
# --policy NAME --episodes 100`` is the full-size command (after registering the policy in
# the same process).
env = {"task": "coopnav/Spread-v1", "mission_time": 600.0}
names = ("round_robin", "most_uncertain", "greedy")
res = {n: evaluate_policy(make_policy(n, env), episodes=12, n_envs=12, env_kwargs=env,
                          name=n) for n in names}
for n in names:
    r = res[n]
    line = f"{n:15s} CAUV error {r.mean('cauv_error_m'):.3f} +- {r.ci('cauv_error_m'):.3f} m"
    if n != "round_robin":
        d, h = paired_change(r, res["round_robin"])
        line += f"   vs round_robin {d:+.1f} +- {h:.1f} %"
    print(line)

# %%
# The per-episode results are in ``res[name].per_episode`` (one value per seed), to pair
# with any other policy evaluated on the same seeds.
print({k: np.round(v[:4], 3).tolist() for k, v in res["most_uncertain"].per_episode.items()
       if k == "cauv_error_m"})
