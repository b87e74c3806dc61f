"""Every agent the same spaces: the PettingZoo env for parameter-sharing libraries.

Libraries that run one policy for every agent (Tianshou's ``PettingZooEnv``,
SuperSuit's vector envs, shared-parameter PPO) need one observation space and one
action space for all agents. :class:`HomogeneousParallelEnv` wraps
:class:`coopnav_env.env.CoopNavParallelEnv` (the same episodes, observations and
rewards) and gives every agent:

* **observation** ``Dict({"observation": Box(1 + Dc), "action_mask": Box(0, 1, (n + 1,),
  int8)})``: an agent-type flag (1 = the CAUV, 0 = a FAUV) followed by the agent's own
  observation zero-padded to the CAUV's size ``Dc`` (a FAUV's own block is laid out as
  the start of the CAUV's, so feature j means the same thing for every agent);
* **action** ``Discrete(n + 1)``: the CAUV's as in the env; for a FAUV, 0 = stay at
  depth, 1 = surface, and the padded values 2..n are **masked** in its
  ``action_mask`` (together with the env's own masks).

A FAUV action in 2..n is not the env's: by default (``extra_actions="raise"``) it is
rejected with ``ValueError`` naming the agent, before anything changes; with
``extra_actions="noop"`` it is played as 0 (stay at depth) and the agent's
``infos[agent]["invalid_action"]`` is True. (SuperSuit's ``pad_action_space_v0``
instead turns such actions into 0 silently, before the env can see them.)

``action_masks``: ``"observation_only"`` (default: the masks in the Dict, none in the
infos, so per-agent infos can be stacked or padded), ``"observation"`` (both) or
``"info"`` (a plain ``Box`` observation, the padded masks in the infos).

    from pettingzoo.utils.conversions import parallel_to_aec
    from tianshou.env import PettingZooEnv
    from coopnav_env.homogeneous import homogeneous_env
    env = PettingZooEnv(parallel_to_aec(homogeneous_env(task="coopnav/Spread-v1")))
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .env import CoopNavParallelEnv
from .env_config import one_of

__all__ = ["HomogeneousParallelEnv", "homogeneous_env", "EXTRA_ACTIONS", "MASK_MODES"]

EXTRA_ACTIONS = ("raise", "noop")
MASK_MODES = ("observation_only", "observation", "info")


class HomogeneousParallelEnv(ParallelEnv):
    """The coopnav PettingZoo env with one padded observation and action space for every agent.

    Parameters
    ----------
    extra_actions : "raise" or "noop"
        What a FAUV action in 2..n does (see the module docstring).
    action_masks : "observation_only", "observation" or "info"
    **config
        The arguments of :func:`coopnav_env.env.parallel_env` (``task=``, ...; not
        ``action_masks``).
    """

    def __init__(self, extra_actions: str = "raise", action_masks: str = "observation_only",
                 **config: Any) -> None:
        one_of("extra_actions", extra_actions, EXTRA_ACTIONS)
        one_of("action_masks", action_masks, MASK_MODES)
        self.env = CoopNavParallelEnv(action_masks="info", **config)
        self.extra_actions = extra_actions
        self.action_masks = action_masks
        self.metadata = dict(self.env.metadata, name=self.env.metadata["name"] + "_homogeneous")
        self.render_mode = self.env.render_mode
        self.possible_agents = self.env.possible_agents[:]
        self.agents: list[str] = []
        self.n_fauvs = n = self.env.n_fauvs
        self._fauvs = frozenset(self.possible_agents[1:])
        core_spec = self.env.config.obs_spec
        cl, ch = core_spec.agent_bounds("cauv")
        fl, fh = core_spec.agent_bounds("fauv_1")
        self.dim = d = 1 + cl.shape[0]
        self._fdim = fl.shape[0]
        low = np.zeros(d, np.float32)
        high = np.zeros(d, np.float32)
        high[0] = 1.0
        low[1:], high[1:] = np.minimum(cl, 0), np.maximum(ch, 0)
        low[1:1 + self._fdim] = np.minimum(low[1:1 + self._fdim], fl)
        high[1:1 + self._fdim] = np.maximum(high[1:1 + self._fdim], fh)
        self._low, self._high = low, high
        self._masks_in_obs = action_masks != "info"
        self._masks_in_infos = action_masks != "observation_only"
        # every agent gets its own (equal) space objects
        self._obs_spaces = {a: self._make_obs_space() for a in self.possible_agents}
        self._act_spaces = {a: spaces.Discrete(n + 1) for a in self.possible_agents}
        self.state_space = self.env.state_space

    def _make_obs_space(self) -> spaces.Space:
        box = spaces.Box(self._low.copy(), self._high.copy(), dtype=np.float32)
        if not self._masks_in_obs:
            return box
        k = self.n_fauvs + 1
        return spaces.Dict({"observation": box, "action_mask": spaces.Box(0, 1, (k,), np.int8)})

    def observation_space(self, agent: str) -> spaces.Space:
        self.env.observation_space(agent)  # the env's error for an unknown agent
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        self.env.action_space(agent)
        return self._act_spaces[agent]

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = self.env.agents[:]
        return self._convert(obs, infos, set())

    def step(self, actions: dict[str, Any]):
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict {{agent: action}}, got "
                             f"{type(actions).__name__}")
        inner, extra = {}, set()
        n = self.n_fauvs
        for a, v in actions.items():
            if a in self._fauvs:
                k = self._int(v, a)
                if k >= 2:
                    if self.extra_actions == "raise":
                        raise ValueError(f"action for {a!r} must be 0 (stay at depth) or 1 "
                                         f"(surface); {k} is a padded action of "
                                         f"Discrete({n + 1}), masked for every FAUV")
                    extra.add(a)
                    k = 0
                inner[a] = k
            else:
                inner[a] = v
        obs, rew, term, trunc, infos = self.env.step(inner)
        self.agents = self.env.agents[:]
        obs, infos = self._convert(obs, infos, extra)
        return obs, rew, term, trunc, infos

    @staticmethod
    def _int(v: Any, agent: str) -> int:
        if isinstance(v, np.ndarray) and v.shape == ():
            v = v.item()
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"action for {agent!r} must be an integer, got {v!r}")
        return int(v)

    def _convert(self, obs: dict, infos: dict, extra: set[str]) -> tuple[dict, dict]:
        n = self.n_fauvs
        out_obs, out_infos = {}, {}
        for a, o in obs.items():
            x = np.zeros(self.dim, np.float32)
            x[0] = 1.0 if a == "cauv" else 0.0
            x[1:1 + o.shape[0]] = o
            info = dict(infos[a])
            m = info.pop("action_mask")
            mask = np.zeros(n + 1, np.int8)
            mask[:m.shape[0]] = m
            if a in extra:
                info["invalid_action"] = True
            if self._masks_in_infos:
                info["action_mask"] = mask
            out_obs[a] = {"observation": x, "action_mask": mask.copy()} if self._masks_in_obs \
                else x
            out_infos[a] = info
        return out_obs, out_infos

    def truth_metrics(self) -> dict[str, Any]:
        """The wrapped env's truth-based metrics (evaluation only)."""
        return self.env.truth_metrics()

    def state(self) -> np.ndarray:
        return self.env.state()

    def render(self):
        return self.env.render()

    def close(self) -> None:
        self.env.close()

    def __str__(self) -> str:
        return self.metadata["name"]


def homogeneous_env(**config: Any) -> HomogeneousParallelEnv:
    """The parameter-sharing view of :func:`coopnav_env.env.parallel_env` (see the module
    docstring for the arguments)."""
    return HomogeneousParallelEnv(**config)
