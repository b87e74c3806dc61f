"""Single-agent Gymnasium view of the team: one central scheduler (for SB3 and friends).

:class:`SchedulingEnv` drives the same engine as the PettingZoo env
(:mod:`coopnav_env.env`, whose docstring documents observations, rewards and
episodes) with one agent that decides for the whole team:

* action ``MultiDiscrete([n + 1] + [2] * n)``: ``action[0]`` is the CAUV's
  range target (0 = silence), ``action[i]`` FAUV i's surfacing command,
* observation: the agents' observations concatenated in the order
  ``cauv, fauv_1, .., fauv_n`` (``Box(float32)``, shape ``(D,)``, ``D`` the
  observation spec's ``dim``: 8 + 11 n in v0,
  equal to the parallel env's ``state()``),
* reward: the team reward (a Python float, metres per step), truncation at
  the mission end, no termination.

Masks: ``info["action_mask"]`` (int8) and :meth:`SchedulingEnv.action_masks`
(bool, the sb3-contrib ``MaskablePPO`` convention) concatenate the per-dimension
masks (``n + 1`` CAUV entries, then 2 per FAUV). Masked choices are no-ops as in
the parallel env (``info["invalid_action"]``).

Registered as ``coopnav/Scheduling-v0`` (importing :mod:`coopnav_env` registers
it)::

    import gymnasium as gym
    import coopnav_env  # noqa: F401
    env = gym.make("coopnav/Scheduling-v0", estimator="alg2", n_fauvs=3)
    vec = gym.make_vec("coopnav/Scheduling-v0", num_envs=64,
                       vectorization_mode="vector_entry_point")

Info keys: ``action_mask``, ``invalid_action``, ``range_delivered``,
``surface_seconds`` (team vehicle-seconds away from depth in the slot),
``cauv_std_m`` (belief) and the truth-based evaluation keys
``cauv_error_m`` and ``team_error_m`` (true errors over the slot, m).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .core import Core
from .env_config import check_seed, episode_seed, make_env_config, render_modes
from .render import EnvRenderer

__all__ = ["SchedulingEnv", "flat_action_mask", "check_flat_actions"]


def flat_action_mask(core: Core) -> np.ndarray:
    """(B, n + 1 + 2 n) int8: CAUV mask then each FAUV's 2-entry mask."""
    return np.concatenate([core.cauv_mask, core.fauv_mask.reshape(core.B, -1)], axis=1)


def check_flat_actions(actions: Any, B: int, n: int, batched: bool) -> np.ndarray:
    """Validate central-scheduler actions; return an int64 array (B, n + 1).

    ``batched``: ``actions`` has shape (B, n + 1) (vector env), else (n + 1,).
    Raises ValueError naming the copy / agent and the allowed values.
    """
    shape = (B, n + 1) if batched else (n + 1,)
    what = f"actions must be an integer array of shape {shape}"
    try:
        a = np.asarray(actions)
    except Exception:  # noqa: BLE001 - ragged lists and the like
        raise ValueError(f"{what}, got {actions!r}") from None
    if a.shape != shape:
        raise ValueError(f"{what} (cauv: 0..{n}, then one 0/1 per FAUV), got shape {a.shape}")
    if a.dtype == bool or not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"{what}, got dtype {a.dtype}")
    a2 = a.reshape(-1, n + 1).astype(np.int64)
    hi = np.array([n] + [1] * n)
    bad = (a2 < 0) | (a2 > hi)
    if bad.any():
        b, j = (int(x[0]) for x in np.nonzero(bad))
        agent = "cauv" if j == 0 else f"fauv_{j}"
        allowed = f"0..{n} (0 = silence, i = range fauv_i)" if j == 0 else \
            "0 or 1 (0 = stay at depth, 1 = surface)"
        where = f"actions[{b}, {j}]" if batched else f"action[{j}]"
        raise ValueError(f"{where} ({agent}) must be in {allowed}, got {int(a2[b, j])}")
    return a2


class SchedulingEnv(gym.Env):
    """One central scheduler for the whole team (see the module docstring).

    Parameters
    ----------
    render_mode : None, "rgb_array" or "human"
    **config
        The arguments of :func:`coopnav_env.env.parallel_env` (except
        ``action_masks``: masks are in ``info`` and :meth:`action_masks`).
    """

    metadata = {"render_modes": render_modes(), "render_fps": 4}

    def __init__(self, render_mode: str | None = None, **config: Any) -> None:
        if "action_masks" in config:
            raise ValueError("action_masks is not an argument of SchedulingEnv: masks are in "
                             "info['action_mask'] and action_masks()")
        self.config = make_env_config(render_mode=render_mode, **config)
        self.render_mode = self.config.render_mode
        self.n_fauvs = n = self.config.n_fauvs
        self._core = Core(self.config, 1, record=(0,) if self.render_mode else ())
        self.action_space = spaces.MultiDiscrete([n + 1] + [2] * n)
        self.observation_space = spaces.Box(self._core.flat_low(), self._core.flat_high(),
                                            dtype=np.float32)
        self._renderer = EnvRenderer(self.render_mode, self.metadata["render_fps"])

    @property
    def scenario(self):
        return self.config.scenario

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode (``options`` is accepted and ignored)."""
        seed = check_seed(seed)
        super().reset(seed=seed)
        self._core.reset([episode_seed(self.np_random, seed)])
        if self.render_mode == "human":
            self.render()
        return self._core.obs[0], self._info()

    def step(self, action):
        a = check_flat_actions(action, 1, self.n_fauvs, batched=False)
        core = self._core
        core.step(a[:, 0], a[:, 1:] == 1)
        if self.render_mode == "human":
            self.render()
        return core.obs[0], float(core.reward[0]), False, core.truncated, self._info()

    def _info(self) -> dict[str, Any]:
        core = self._core
        err = core.err[0]
        return {"action_mask": flat_action_mask(core)[0],
                "invalid_action": bool(core.invalid_cauv[0] or core.invalid_fauv[0].any()),
                "range_delivered": bool(core.delivered[0]),
                "surface_seconds": float(core.surface_seconds[0].sum()),
                "cauv_std_m": float(core.pos_std[0, 0]),
                "cauv_error_m": float(err[0]), "team_error_m": float(err.mean())}

    def action_masks(self) -> np.ndarray:
        """Flat boolean mask over the MultiDiscrete choices (sb3-contrib MaskablePPO)."""
        return flat_action_mask(self._core)[0].astype(bool)

    def render(self):
        return self._renderer.render(self._core)

    def close(self) -> None:
        self._renderer.close()
