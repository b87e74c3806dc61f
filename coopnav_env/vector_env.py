"""Batched environments: B copies of the central scheduler in one World (fast RL).

:class:`CoopNavVectorEnv` is a :class:`gymnasium.vector.VectorEnv` of ``B``
copies of :class:`~coopnav_env.wrappers.SchedulingEnv` simulated by **one**
batched :class:`~coopnav_env.world.World` (B runs) and **one** batched
estimator: every step is one vectorized ``world.step_slot`` and one
``drive_block``, with no Python loop over the copies.

* Spaces: ``single_action_space = MultiDiscrete([n + 1] + [2] * n)``,
  ``action_space`` its batch (shape (B, n + 1)); ``single_observation_space``
  the flat ``Box`` of SchedulingEnv, ``observation_space``
  shape (B, D) (D: the observation spec's ``dim``; 8 + 11 n in v0).
* Rewards (B,) float64, terminations (B,) all False, truncations (B,).
* Infos: a dict of arrays (the Gymnasium vector convention, each key with its
  ``_key`` mask): ``action_mask`` (B, n + 1 + 2 n) int8, ``invalid_action``,
  ``range_delivered``, ``surface_seconds``, ``cauv_std_m`` and the truth-based
  ``cauv_error_m``, ``team_error_m``.

**Autoreset: SAME_STEP** (``metadata["autoreset_mode"]``). Every copy has the
same episode length, so all copies are truncated together; on that step the
env resets every copy at once and returns the *new* episode's first
observations and infos, with the last observations in ``infos["final_obs"]``
(an object array, one row per copy), the last step's infos in
``infos["final_info"]`` and masks ``_final_obs``, ``_final_info``. The reward
and ``truncated`` returned on that step belong to the finished episode.

**Seeding.** ``reset(seed=s)`` seeds copy b with ``s + b`` (Gymnasium's
convention), ``reset(seed=[s_0, .., s_{B-1}])`` with ``s_b`` (None entries:
drawn from that copy's generator). Copy b then equals a single
``SchedulingEnv`` reset with ``seed=s_b``, for this episode and the
automatically reset ones after it (each copy draws its next episode seed from
its own generator, exactly as the single env does): observations and rewards
agree to 1e-12 (bit-identical in our tests).

:class:`SB3VecEnv` adapts it to Stable-Baselines3's ``VecEnv`` API
(``step_async``/``step_wait``, ``infos[i]["terminal_observation"]``,
``"TimeLimit.truncated"``, ``seed()``); it is created lazily so that importing
this module does not import torch::

    from coopnav_env.vector_env import SB3VecEnv
    venv = SB3VecEnv(num_envs=256, estimator="alg2")
    model = PPO("MlpPolicy", venv, seed=0)   # seeds through venv.seed()
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from estimators.validation import integer

from .core import Core
from .env_config import check_seed, episode_seed, make_env_config
from .memory import check_scenario_memory
from .render import EnvRenderer
from .views import BeliefView, PrivilegedView
from .wrappers import check_flat_actions, flat_action_mask

__all__ = ["CoopNavVectorEnv", "SB3VecEnv"]  # noqa: F822 (SB3VecEnv: module __getattr__)

_INFO_KEYS = ("action_mask", "invalid_action", "range_delivered", "surface_seconds",
              "cauv_std_m", "cauv_error_m", "team_error_m")


class CoopNavVectorEnv(VectorEnv):
    """B copies of the central-scheduler env in one batched world (see the module docstring).

    Parameters
    ----------
    num_envs : int
        Number of copies B (checked against the machine's available memory before
        anything is allocated: :func:`coopnav_env.memory.check_memory`).
    render_mode : None or "rgb_array"
        ``render()`` returns a tuple with the frame of copy 0 (rendering every
        copy of a large batch would dominate the run time).
    **config
        The arguments of :func:`coopnav_env.env.parallel_env` (except
        ``action_masks`` and ``render_mode="human"``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4,
                "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None,
                 **config: Any) -> None:
        integer("num_envs", num_envs, 1)
        if "action_masks" in config:
            raise ValueError("action_masks is not an argument of CoopNavVectorEnv: masks are "
                             "in infos['action_mask'] and action_masks()")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array' for the vector env, "
                             f"got {render_mode!r}")
        self.config = make_env_config(render_mode=render_mode, **config)
        check_scenario_memory(self.config.scenario, int(num_envs), "num_envs", "mission_time")
        self.render_mode = render_mode
        self.num_envs = int(num_envs)
        self.n_fauvs = n = self.config.n_fauvs
        self._core = Core(self.config, self.num_envs, record=(0,) if render_mode else ())
        self.single_action_space = spaces.MultiDiscrete([n + 1] + [2] * n)
        self.single_observation_space = spaces.Box(self._core.flat_low(), self._core.flat_high(),
                                                   dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._renderer = EnvRenderer(render_mode, self.metadata["render_fps"])

    @property
    def scenario(self):
        return self.config.scenario

    @property
    def core(self) -> Core:
        """The batched env :class:`Core` behind the copies (truth included: for drivers and
        metrics; policies decide from :meth:`belief_view`)."""
        return self._core

    def belief_view(self) -> BeliefView:
        """What every policy decides from: the copies' observations, beliefs, contact
        tables, schedule state, slots, episode keys and filter state, as values, no truth
        (:class:`~coopnav_env.views.BeliefView`)."""
        if self._core.world is None:
            raise RuntimeError("call reset() before belief_view()")
        return self._core.belief_view()

    def privileged_view(self) -> PrivilegedView:
        """:meth:`belief_view` plus the true state now (poses, gyro biases, current): for
        the privileged reference only (:class:`~coopnav_env.views.PrivilegedView`)."""
        if self._core.world is None:
            raise RuntimeError("call reset() before privileged_view()")
        return self._core.privileged_view()

    # ------------------------------------------------------------------
    def _seeds(self, seed) -> list[np.random.SeedSequence]:
        B = self.num_envs
        if seed is None or isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            s = check_seed(seed)
            seeds = [None] * B if s is None else [s + b for b in range(B)]
        elif isinstance(seed, Sequence) and not isinstance(seed, str) and len(seed) == B:
            seeds = [check_seed(x, f"seed[{b}]") for b, x in enumerate(seed)]
        else:
            raise ValueError(f"seed must be None, a non-negative integer or a list of "
                             f"{B} seeds (None or non-negative integers), got {seed!r}")
        out = []
        for b, s in enumerate(seeds):
            if s is not None:
                self._rngs[b], _ = seeding.np_random(s)
            elif self._rngs[b] is None:
                self._rngs[b], _ = seeding.np_random()
            out.append(episode_seed(self._rngs[b], s))
        return out

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict | None = None):
        """Reset every copy (see the module docstring for seeding); ``options`` is ignored."""
        seeds = self._seeds(seed)  # validates before anything changes
        if isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
        self._core.reset(seeds)
        return self._core.obs, self._infos()

    def step(self, actions):
        a = check_flat_actions(actions, self.num_envs, self.n_fauvs, batched=True)
        core = self._core
        core.step(a[:, 0], a[:, 1:] == 1)
        obs = core.obs
        rewards = core.reward.copy()
        terminations = np.zeros(self.num_envs, bool)
        trunc = core.truncated
        truncations = np.full(self.num_envs, trunc)
        infos = self._infos()
        if trunc:
            B = self.num_envs
            final_obs = np.empty(B, dtype=object)
            for b in range(B):
                final_obs[b] = obs[b]
            final_info = infos
            core.reset(self._seeds(None))
            obs = core.obs
            infos = self._infos()
            infos["final_obs"] = final_obs
            infos["_final_obs"] = np.ones(B, bool)
            infos["final_info"] = final_info
            infos["_final_info"] = np.ones(B, bool)
        return obs, rewards, terminations, truncations, infos

    def _infos(self) -> dict[str, Any]:
        core = self._core
        err = core.err
        values = {"action_mask": flat_action_mask(core),
                  "invalid_action": core.invalid_cauv | core.invalid_fauv.any(axis=1),
                  "range_delivered": core.delivered.copy(),
                  "surface_seconds": core.surface_seconds.sum(axis=1),
                  "cauv_std_m": core.pos_std[:, 0].copy(),
                  "cauv_error_m": err[:, 0].copy(), "team_error_m": err.mean(axis=1)}
        infos: dict[str, Any] = {}
        for k in _INFO_KEYS:
            infos[k] = values[k]
            infos["_" + k] = np.ones(self.num_envs, bool)
        return infos

    def action_masks(self) -> np.ndarray:
        """(B, n + 1 + 2 n) bool masks over the MultiDiscrete choices of every copy."""
        return flat_action_mask(self._core).astype(bool)

    def render(self):
        """A tuple with the frame of copy 0 (rgb_array), or None without a render mode."""
        if self.render_mode is None:
            from gymnasium import logger

            logger.warn("render() called without render_mode='rgb_array'")
            return None
        return (self._renderer.render(self._core),)

    def close_extras(self, **kwargs: Any) -> None:
        self._renderer.close()


# --------------------------------------------------------------------------
# Stable-Baselines3 adapter (built on first access: SB3 imports torch)
# --------------------------------------------------------------------------
_SB3_CLASS = None


def _make_sb3_class():
    from stable_baselines3.common.vec_env import VecEnv

    class SB3VecEnv(VecEnv):
        """Stable-Baselines3 ``VecEnv`` over :class:`CoopNavVectorEnv` (one batched world).

        Parameters
        ----------
        num_envs : int
        vector_env : CoopNavVectorEnv, optional
            Wrap an existing vector env instead of building one from ``config``.
        **config
            Arguments of :class:`CoopNavVectorEnv`.

        ``seed(s)`` takes effect at the next ``reset()`` (SB3 convention):
        copy i is then seeded with ``s + i``. Episodes end together; the
        finished episode's last observation is ``infos[i]["terminal_observation"]``
        and ``infos[i]["TimeLimit.truncated"]`` is True (a time limit, not a
        failure: bootstrap from it).
        """

        def __init__(self, num_envs: int = 1, vector_env: CoopNavVectorEnv | None = None,
                     **config: Any) -> None:
            self.venv = vector_env if vector_env is not None else \
                CoopNavVectorEnv(num_envs=num_envs, **config)
            self._actions: np.ndarray | None = None
            super().__init__(self.venv.num_envs, self.venv.single_observation_space,
                             self.venv.single_action_space)

        def reset(self):
            seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
            obs, infos = self.venv.reset(seed=seeds)
            self.reset_infos = self._split(infos)
            self._reset_seeds()
            self._reset_options()
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = np.asarray(actions)

        def step_wait(self):
            if self._actions is None:
                raise RuntimeError("step_wait() called without step_async()")
            obs, rew, term, trunc, infos = self.venv.step(self._actions)
            self._actions = None
            dones = term | trunc
            B = self.num_envs
            out = self._split(infos)
            for b in range(B):
                out[b]["TimeLimit.truncated"] = bool(trunc[b] and not term[b])
            if dones.any():
                fin = infos["final_obs"]
                for b in np.nonzero(dones)[0]:
                    out[b]["terminal_observation"] = fin[b]
                self.reset_infos = self._split(infos)
            return obs, rew.astype(np.float32), dones, out

        def _split(self, infos: dict[str, Any]) -> list[dict[str, Any]]:
            keys = [k for k in _INFO_KEYS if k in infos]
            cols = {k: infos[k] for k in keys}
            return [{k: cols[k][b] for k in keys} for b in range(self.num_envs)]

        def close(self) -> None:
            self.venv.close()

        def get_attr(self, attr_name: str, indices=None) -> list[Any]:
            idx = list(self._get_indices(indices))
            if attr_name == "render_mode":
                return [self.venv.render_mode] * len(idx)
            value = getattr(self.venv, attr_name)
            return [value] * len(idx)

        def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
            raise AttributeError(f"SB3VecEnv copies share one batched world; cannot set "
                                 f"{attr_name!r} per copy")

        def env_method(self, method_name: str, *method_args, indices=None,
                       **method_kwargs) -> list[Any]:
            idx = list(self._get_indices(indices))
            if method_name == "action_masks":
                masks = self.venv.action_masks()
                return [masks[i] for i in idx]
            result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
            return [result] * len(idx)

        def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
            return [False] * len(list(self._get_indices(indices)))

        def action_masks(self) -> np.ndarray:
            return self.venv.action_masks()

        def get_images(self):
            """The frame of copy 0 only (see :class:`CoopNavVectorEnv`)."""
            if self.venv.render_mode != "rgb_array":
                return [None] * self.num_envs
            return list(self.venv.render())

    SB3VecEnv.__module__ = __name__
    return SB3VecEnv


def __getattr__(name: str):
    global _SB3_CLASS
    if name == "SB3VecEnv":
        if _SB3_CLASS is None:
            _SB3_CLASS = _make_sb3_class()
        return _SB3_CLASS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
