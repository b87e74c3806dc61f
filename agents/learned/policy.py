"""A trained SB3 model as a scheduling policy (:class:`ModelPolicy`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from coopnav_env.env import one_of
from coopnav_env.rng import KeyedDraws
from estimators.validation import integer

from ..base import Policy
from .pipeline import ACTIONS, ActionPipeline, decode, delegate, network_logits, sample

__all__ = ["ModelPolicy"]


class ModelPolicy(Policy):
    """A trained SB3 model as a :class:`agents.base.Policy`.

    The decision goes through :class:`agents.learned.pipeline.ActionPipeline`: the advice
    features (when the model was trained with them), the network, the masked decoding,
    then the surfacing-event adapter or the budget shield, as in training.
    Load one with :func:`agents.learned.artifacts.load_policy`.

    ``actions="mode"`` takes each component's most likely value; ``"sample"`` draws it
    from the network's distribution, as PPO acts in training (a surfacing command of
    probability 0.2 then happens one slot in five; under the mode, never). Given a
    :class:`~coopnav_env.views.BeliefView`, the draws of episode slot t come from the
    generator keyed by (``seed``, the episode's key, t): the same in any batch, at any
    place of an evaluation. Given bare observations (no episode key), they come from one
    generator seeded with ``seed``, in call order. ``reset(seed)`` replaces the seed.

    Raises
    ------
    ValueError
        When the model's action space or input size does not fit the env.
    """

    name = "ppo"
    stateful = True

    def __init__(self, model: Any, env: Any, shield: bool = True, events: bool = False,
                 meta: dict[str, Any] | None = None, advice: bool = False,
                 advice_kwargs: dict[str, Any] | None = None,
                 advice_candidates: bool = False, actions: str = "mode",
                 seed: int | None = 0, surface_stride: int = 0) -> None:
        super().__init__(env)
        self.actions = one_of("actions", actions, ACTIONS)
        self.seed = integer("seed", 0 if seed is None else seed, 0)
        self._draws = KeyedDraws()
        self._keys: np.ndarray | None = None
        self._slots: np.ndarray | None = None
        self.rng = np.random.default_rng(self.seed)
        self.model = model
        self.pipeline = ActionPipeline(self.spec, shield=shield, events=events, advice=advice,
                                       advice_kwargs=advice_kwargs,
                                       advice_candidates=advice_candidates,
                                       surface_stride=surface_stride)
        self.meta = meta or {}
        n = self.spec.n_fauvs
        want = [n + 1] + [2] * n
        got = list(getattr(model.action_space, "nvec", []))
        if got != want:
            raise ValueError(f"the model's action space {got} does not fit the env "
                             f"(MultiDiscrete({want}) for n_fauvs={n})")
        d_in = self.spec.obs_dim + self.pipeline.extra
        shape = tuple(getattr(model.observation_space, "shape", ()) or ())
        if shape != (d_in,):
            raise ValueError(f"the model reads {shape[0] if shape else '?'} input features; "
                             f"this env gives {d_in} (observation {self.layout.version} for "
                             f"n_fauvs={n}{' plus the advice' if self.pipeline.extra else ''})"
                             f": the model belongs to another env")

    shield = delegate("pipeline.shield")
    events = delegate("pipeline.events")
    advisor = delegate("pipeline.advisor")

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        if not np.isfinite(obs).all():
            raise ValueError("observations must be finite (a learned policy cannot decide "
                             "from NaN or infinite features)")
        p = self.pipeline
        # one intra-op thread: for networks this small, more threads only add overhead
        logits = network_logits(self.model, p.augment(obs), threads=1)
        if self.actions == "mode":
            a = decode(logits, obs, self.spec)
        else:
            a = sample(logits, obs, self.spec, self._uniforms(obs.shape[0]))
        return p.apply(obs, a)

    def act_view(self, view: Any) -> np.ndarray:
        if self.actions == "mode":
            return super().act_view(view)
        self._keys, self._slots = view.episode_key, view.slot
        try:
            return super().act_view(view)
        finally:
            self._keys = self._slots = None

    def _uniforms(self, B: int) -> np.ndarray:
        """(B, 1 + n) uniforms of this decision (class docstring)."""
        width = 1 + self.spec.n_fauvs
        if self._keys is None:  # observations only: one generator, in call order
            return self.rng.random((B, width))
        u = np.empty((B, width))
        for b, (k, t) in enumerate(zip(self._keys, self._slots)):
            key = KeyedDraws.episode_key(self.seed, k)
            u[b] = self._draws.at(key, (0, int(t), 0, 0)).random(width)
        return u

    def reset(self, seed: int | None = None) -> None:
        """Clear the per-copy state; ``seed`` (if given) becomes the sampling seed."""
        if seed is not None:
            self.seed = integer("seed", seed, 0)
        self.rng = np.random.default_rng(self.seed)
        self.pipeline.reset(seed)
