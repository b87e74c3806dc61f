"""A trained SB3 model as a scheduling policy (:class:`ModelPolicy`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..base import Policy
from .pipeline import ActionPipeline, network_logits

__all__ = ["ModelPolicy"]


class ModelPolicy(Policy):
    """A trained SB3 model as a :class:`agents.base.Policy` (deterministic actions).

    The decision goes through :class:`agents.learned.pipeline.ActionPipeline`: the advice
    features (when the model was trained with them), the network, the masked-argmax
    decoding, then the surfacing-event adapter or the budget shield, as in training.
    Load one with :func:`agents.learned.artifacts.load_policy`.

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
                 advice_candidates: bool = False) -> None:
        super().__init__(env)
        self.model = model
        self.pipeline = ActionPipeline(self.spec, shield=shield, events=events, advice=advice,
                                       advice_kwargs=advice_kwargs,
                                       advice_candidates=advice_candidates)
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

    @property
    def shield(self) -> bool:
        return self.pipeline.shield

    @property
    def events(self) -> Any:
        return self.pipeline.events

    @property
    def advisor(self) -> Any:
        return self.pipeline.advisor

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        if not np.isfinite(obs).all():
            raise ValueError("observations must be finite (a learned policy cannot decide "
                             "from NaN or infinite features)")
        p = self.pipeline
        # one intra-op thread: for networks this small, more threads only add overhead
        a = p.decode(network_logits(self.model, p.augment(obs), threads=1), obs)
        return p.apply(obs, a)

    def reset(self, seed: int | None = None) -> None:
        self.pipeline.reset(seed)
