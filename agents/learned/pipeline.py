"""What stands between a learned network and the env, the same in training and at execution.

:class:`ActionPipeline` holds the four steps a learned scheduler's decision goes through:

1. **augment** the observations with the greedy heuristic's advice
   (:func:`agents.learned.features.advice_features`), when the model was trained with it;
2. the network's forward pass (:func:`network_logits`);
3. **decode** the logits into the action: each component's most likely value (``mode``)
   or a draw from its distribution (``sample``, :func:`sample`), the CAUV's among the
   range targets its action mask allows (a FAUV in transit cannot be ranged; silence
   always can);
4. **apply** the surfacing-event adapter (:class:`coopnav_env.schedules.SurfacingEvents`:
   a command to surface starts a whole event) or the budget shield
   (:func:`coopnav_env.schedules.shield_surfacing`).

:class:`agents.learned.policy.ModelPolicy` runs all four; the training env
(:mod:`agents.learned.env`) runs 1 and 4 around the learner's own sampling, and the
distillation runs 2 and 3 for the student's actions: one implementation of each.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from typing import Any

import numpy as np

from coopnav_env.schedules import SurfacingEvents, shield_surfacing

from ..base import PolicySpec

__all__ = ["ActionPipeline", "network_logits", "decode", "sample", "delegate", "ACTIONS"]

#: how a learned scheduler turns its distribution into an action: each component's mode,
#: or a draw from it (the way PPO acts in training)
ACTIONS = ("mode", "sample")


def delegate(path: str, doc: str | None = None) -> property:
    """A read-only property returning ``self.<path>`` (a dotted attribute path): what a
    wrapper passes on from what it wraps."""
    get = operator.attrgetter(path)
    return property(lambda self: get(self), doc=doc)


def network_logits(model: Any, x: np.ndarray, threads: int | None = None) -> list[np.ndarray]:
    """The logits of every action component of an SB3 ``model`` for inputs ``x`` (B, D).

    ``threads``: torch intra-op threads for the call (None: as set; 1 is fastest for
    networks this small, about 8x faster per call than 2 threads on 2 busy cores).
    """
    import torch

    before = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        with torch.no_grad():
            dist = model.policy.get_distribution(torch.as_tensor(x, dtype=torch.float32))
            return [d.logits.numpy() for d in dist.distribution]
    finally:
        if threads is not None:
            torch.set_num_threads(before)


def decode(logits: Sequence[np.ndarray], obs: np.ndarray, spec: PolicySpec) -> np.ndarray:
    """(B, 1 + n) int64 deterministic actions from the logits of each component: each
    component's mode, the CAUV's among the targets its mask allows in ``obs`` (B, D)."""
    cauv = _masked_cauv(logits, obs, spec)
    return np.stack([cauv.argmax(axis=1)] + [lg.argmax(axis=1) for lg in logits[1:]],
                    axis=1).astype(np.int64)


def _masked_cauv(logits: Sequence[np.ndarray], obs: np.ndarray, spec: PolicySpec
                 ) -> np.ndarray:
    cauv = np.array(logits[0], np.float64)
    cauv[:, 1:][spec.layout.in_transit(obs)] = -np.inf
    return cauv


def sample(logits: Sequence[np.ndarray], obs: np.ndarray, spec: PolicySpec,
           u: np.ndarray) -> np.ndarray:
    """(B, 1 + n) int64 actions drawn from the distribution of each component, given one
    uniform number in [0, 1) per copy and component, ``u`` (B, 1 + n): the inverse CDF of
    each component's softmax, the CAUV's renormalized over the targets its mask allows in
    ``obs`` (as :func:`decode`). The same ``u`` gives the same actions in any batch."""
    comps = [_masked_cauv(logits, obs, spec)] + [np.asarray(lg, np.float64)
                                                 for lg in logits[1:]]
    u = np.asarray(u, np.float64)
    if u.shape != (comps[0].shape[0], len(comps)):
        raise ValueError(f"u must be (B, {len(comps)}) uniforms, got {u.shape}")
    out = []
    for j, lg in enumerate(comps):
        p = np.exp(lg - lg.max(axis=1, keepdims=True))
        c = np.cumsum(p, axis=1)
        c /= c[:, -1:]
        k = (c <= u[:, j:j + 1]).sum(axis=1)  # the first category whose CDF exceeds u
        # round-off at the top of the CDF: never a masked (zero-probability) category
        k = np.minimum(k, p.shape[1] - 1)
        k = np.where(p[np.arange(len(k)), k] > 0, k, lg.argmax(axis=1))
        out.append(k)
    return np.stack(out, axis=1).astype(np.int64)


class ActionPipeline:
    """Advice, decoding, surfacing events and the shield of one learned scheduler.

    Parameters
    ----------
    spec : PolicySpec
        The env the scheduler acts in.
    shield : bool
        Apply the budget shield to the actions.
    events : bool
        Surfacing commands start whole events (the adapter applies the shield itself).
    advice : bool
        Append the greedy heuristic's proposal to the network's input.
    advice_kwargs : dict, optional
        The heuristic's parameters.
    advice_candidates : bool
        With ``advice``: the planner's candidates too (4 n + 1 features instead of 2 n + 1).
    surface_stride : int
        With ``events``: an event starts only in the slots ``k`` of an episode with
        ``k % surface_stride == 0``, where the look-ahead planner weighs starting one (0 or
        1: any slot); a wish in another slot is dropped (a running event holds anyway).
    """

    def __init__(self, spec: PolicySpec, *, shield: bool = True, events: bool = False,
                 advice: bool = False, advice_kwargs: dict[str, Any] | None = None,
                 advice_candidates: bool = False, surface_stride: int = 0) -> None:
        from ..registry import make_policy
        from .features import advice_size

        if advice_candidates and not advice:
            raise ValueError("advice_candidates needs advice=True (the candidates follow the "
                             "greedy's proposal in the policy's input)")
        self.spec = spec
        self.advice_candidates = bool(advice_candidates)
        self.advisor = make_policy("greedy", spec, **(advice_kwargs or {})) if advice else None
        self.extra = advice_size(spec.n_fauvs, self.advice_candidates) if advice else 0
        self.shield = bool(shield)
        self.events = SurfacingEvents(spec) if events else None
        self.surface_stride = int(surface_stride)
        if self.surface_stride > 1 and not events:
            raise ValueError("surface_stride needs events=True (a dropped wish must not end "
                             "a FAUV's time at the surface)")

    def augment(self, obs: np.ndarray) -> np.ndarray:
        """(B, D + extra) the network's input for observations ``obs`` (B, D)."""
        if self.advisor is None:
            return obs
        from .features import advice_features

        return np.concatenate([obs, advice_features(self.advisor, obs, self.advice_candidates)],
                              axis=1)

    def apply(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """The actions the env receives for the scheduler's ``actions`` in ``obs``."""
        if self.events is not None:
            if self.surface_stride > 1:
                actions = np.array(actions, copy=True)
                actions[self.spec.layout.slot_index(obs) % self.surface_stride != 0, 1:] = 0
            return self.events(obs, actions)
        return shield_surfacing(obs, actions, self.spec) if self.shield else actions

    def reset(self, seed: int | None = None) -> None:
        """Clear the per-copy state (the running events, the advisor's counters)."""
        if self.events is not None:
            self.events.reset()
        if self.advisor is not None:
            self.advisor.reset(seed)
