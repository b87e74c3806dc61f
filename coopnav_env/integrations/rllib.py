"""The coopnav PettingZoo env as an RLlib ``MultiAgentEnv`` (new API stack).

:class:`CoopNavRLlibEnv` takes the arguments of :func:`coopnav_env.env.parallel_env`
as its ``env_config`` and gives RLlib what its modules expect:

* every observation is ``Dict({"observations": Box, "action_mask": Box(0, 1, (k,),
  float32)})``, the keys RLlib's ``ActionMaskingTorchRLModule`` reads (the PettingZoo
  env's own Dict says ``"observation"``); masked actions are the env's no-ops;
* agents ``cauv`` and ``fauv_1..n``: map them to two modules with
  :func:`policy_mapping_fn` (``"cauv"`` and ``"fauv"``, the FAUVs sharing one);
* the team reward is **split** over the ``N`` agents by default (``team_reward="split"``:
  each gets ``r / N``), so that RLlib's ``episode_return_mean``, the sum over agents, is
  the team return once, not ``N`` times; ``team_reward="copy"`` gives every agent ``r``
  as the PettingZoo env does;
* no truth in the infos (the v1 tasks' default; ``truth_metrics()`` for evaluation).

The example ``examples/marl/rllib_ppo.py`` trains PPO with it, on one machine or a Ray
cluster (``--address auto``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from ..env import CoopNavParallelEnv, one_of

__all__ = ["CoopNavRLlibEnv", "policy_mapping_fn", "TEAM_REWARD_MODES"]

TEAM_REWARD_MODES = ("split", "copy")


def policy_mapping_fn(agent_id: str, episode: Any = None, **kwargs: Any) -> str:
    """``"cauv"`` for the CAUV, ``"fauv"`` for every FAUV (one shared module)."""
    return "cauv" if agent_id == "cauv" else "fauv"


class CoopNavRLlibEnv(MultiAgentEnv):
    """RLlib multi-agent view of :class:`coopnav_env.env.CoopNavParallelEnv`.

    Parameters
    ----------
    config : dict, optional
        RLlib's ``env_config``: the arguments of :func:`coopnav_env.env.parallel_env`
        (``task=``, ...; not ``action_masks``) and ``team_reward`` (``"split"`` or
        ``"copy"``).
    """

    def __init__(self, config: dict | None = None) -> None:
        super().__init__()
        kw = dict(config or {})
        mode = one_of("team_reward", kw.pop("team_reward", "split"), TEAM_REWARD_MODES)
        if "action_masks" in kw:
            raise ValueError("action_masks is not an argument of CoopNavRLlibEnv: the masks "
                             "are always in the observation, under 'action_mask'")
        self.env = CoopNavParallelEnv(**kw)
        self.team_reward = mode
        self.possible_agents = self.env.possible_agents[:]
        self.agents = self.possible_agents[:]
        self._share = 1.0 / len(self.possible_agents) if mode == "split" else 1.0
        self.observation_spaces = {
            a: spaces.Dict({"observations": self.env.observation_space(a),
                            "action_mask": spaces.Box(0.0, 1.0, (self.env.action_space(a).n,),
                                                      np.float32)})
            for a in self.possible_agents}
        self.action_spaces = {a: self.env.action_space(a) for a in self.possible_agents}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = self.possible_agents[:]
        return self._convert(obs, infos)

    def step(self, action_dict: dict[str, Any]):
        acts = {a: int(v) if isinstance(v, (np.integer, np.ndarray)) else v
                for a, v in action_dict.items()}
        obs, rew, term, trunc, infos = self.env.step(acts)
        obs, infos = self._convert(obs, infos)
        rewards = {a: r * self._share for a, r in rew.items()}
        terminateds = dict(term, __all__=all(term.values()))
        truncateds = dict(trunc, __all__=all(trunc.values()))
        if truncateds["__all__"]:
            self.agents = []
        return obs, rewards, terminateds, truncateds, infos

    @staticmethod
    def _convert(obs: dict, infos: dict) -> tuple[dict, dict]:
        out_obs, out_infos = {}, {}
        for a, o in obs.items():
            info = dict(infos[a])
            mask = info.pop("action_mask")
            out_obs[a] = {"observations": o, "action_mask": mask.astype(np.float32)}
            out_infos[a] = info
        return out_obs, out_infos

    def truth_metrics(self) -> dict[str, Any]:
        """The wrapped env's truth-based metrics (evaluation only)."""
        return self.env.truth_metrics()
