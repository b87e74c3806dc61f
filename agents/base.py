"""The policy interface shared by every scheduler (fixed schedules, heuristic, learned).

A policy decides, for the whole team, the CAUV's range target and every FAUV's
surfacing command of the next acoustic slot from the **observations only**
(estimator beliefs and schedule state, see :mod:`coopnav_env.env`). It never
sees the truth: the truth-based ``infos`` keys ``cauv_error_m``,
``position_error_m`` and ``team_error_m`` are evaluation outputs, never inputs,
and :meth:`Policy.act` does not even receive the infos.

One call, four input formats (:meth:`Policy.act`):

=====================================  =======================================
input                                  actions
=====================================  =======================================
a ``BeliefView`` (below)               ``(B, 1 + n)`` int64
PettingZoo dict ``{agent: obs}``       ``{agent: int}`` (``cauv``, ``fauv_i``)
(ParallelEnv; the dicts of             for every agent in the dict
``action_masks`` are unwrapped)
flat ``(D,)`` (``SchedulingEnv``)      ``(1 + n,)`` int64 MultiDiscrete action
batched ``(B, D)`` (vector env)        ``(B, 1 + n)`` int64
=====================================  =======================================

with ``D`` features laid out as the flat observation of
:class:`coopnav_env.wrappers.SchedulingEnv` (CAUV block, CAUV table, then each
FAUV's block). Policies read them **by name** through the env's
:class:`coopnav_env.observation.ObservationSpec` (``self.layout``), never by
position, so one policy runs on every observation version. Subclasses
implement :meth:`Policy.act_batch` only.

**Belief views.** The :class:`~coopnav_env.views.BeliefView` is what every policy
decides from: the observations plus the beliefs, the contact table, the schedule state,
each copy's slot and opaque episode key and a value-type snapshot of the filters, and no
path to the truth. :meth:`Policy.act_view` decides from it; by default it reads the
observations only (:meth:`Policy.act_batch`), so a policy written for observations works
on views unchanged. A policy that needs more than the observations (the look-ahead
planner: it branches the filters) sets ``needs_view = True``: an observation-only call
then raises one clear ``ValueError``. The privileged reference alone sets
``privileged = True`` and is given a :class:`~coopnav_env.views.PrivilegedView` (the true
state now) by :func:`agents.evaluation.evaluate_policy`.

**Seeds.** A policy's random draws depend on its own seed and the episode (its key), never
on the batch it runs in, the other copies or where an evaluation starts: Fig. 8's picks
and the planner's imagined futures are keyed by (policy seed, episode key, slot or event).

**Slot index.** Every observation carries the mission time remaining
(feature 6, ``1 - k / max_steps``), so a policy recovers the slot index ``k``
(0 at the first decision of an episode) with :meth:`ObservationSpec.slot_index`;
fixed schedules use it instead of counting calls, which keeps them correct
across the vector env's automatic resets and for batches whose copies are at
different steps. Stateful policies (Fig. 8's random draws, the heuristic's
dwell counters) clear a copy's state when its slot index is 0 and
:meth:`Policy.reset` reseeds them.

**Masks.** The CAUV's target ``i`` is masked while FAUV ``i`` is in transit
(its block's feature 5), and surfacing once the team budget is spent
(feature 7 = 0). Policies choose unmasked actions from these features; a
masked action would anyway be a documented no-op of the env.

**Surfacing budget shield.** :func:`~coopnav_env.schedules.shield_surfacing` (re-exported
here, with :class:`~coopnav_env.schedules.SurfacingEvents`) drops surfacing commands
that could make the team exceed its ``surfacing_budget`` (vehicle-seconds away
from depth per episode) *including the dives back*: the env's own budget mask
only stops new ascents once the budget is used up, so a vehicle at the surface
then still spends ``dive_time`` seconds getting down. The heuristic and the
learned policies use the shield; the fixed schedules do not (they are the
baselines whose budget the others must respect).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from functools import cached_property
from types import MappingProxyType
from typing import Any

import numpy as np

from coopnav_env.observation import ObservationSpec, make_spec
from coopnav_env.schedules import SurfacingEvents, event_cost, event_hold, shield_surfacing
from coopnav_env.views import BeliefView

from .seeds import training_seed_range

__all__ = ["Policy", "PolicySpec", "shield_surfacing", "spec_of", "task_of", "SurfacingEvents"]


@dataclass(frozen=True)
class PolicySpec:
    """What a policy may know about the env: its public configuration, no truth.

    Built from an :class:`coopnav_env.env.EnvConfig` (or an env) by :func:`spec_of`.
    """

    n_fauvs: int
    max_steps: int
    observation_time: float
    surface_time: float
    dive_time: float
    gps_period: float
    surfacing_budget: float
    estimator: str
    #: odometry noise Q = (var_vx, var_vy, var_turn) and the time step (the model
    #: the filters also use; needed by the heuristic's variance growth model)
    q: tuple[float, float, float] = (0.02, 0.02, 0.0)
    dt: float = 0.1
    range_var: float = 0.5
    #: the observation spec (:class:`coopnav_env.observation.ObservationSpec`); None: v0
    obs_spec: Any = None
    #: seconds at the surface before the first GPS fix (time to first fix)
    acquisition_time: float = 0.0

    @cached_property
    def layout(self) -> ObservationSpec:
        """The observation spec: policies read features by name through it."""
        if self.obs_spec is not None:
            return self.obs_spec
        return make_spec("v0", self.n_fauvs, self.max_steps,
                         self.max_steps * self.observation_time, self.surfacing_budget)

    @property
    def obs_dim(self) -> int:
        return self.layout.dim

    def event_hold(self, dwell: int = 1) -> int:
        """Slots an event holds its command (:func:`coopnav_env.schedules.event_hold`)."""
        return event_hold(self.observation_time, self.surface_time, self.acquisition_time, dwell)

    def event_cost(self, dwell: int = 1) -> float:
        """Vehicle-seconds of one event, at most (:func:`coopnav_env.schedules.event_cost`)."""
        return event_cost(self.observation_time, self.surface_time, self.acquisition_time,
                          self.dive_time, dwell)

    def to_dict(self) -> dict[str, Any]:
        """The settings a model file records (all but the observation spec and the time to
        first fix)."""
        return {f.name: list(self.q) if f.name == "q" else getattr(self, f.name)
                for f in fields(self) if f.name not in ("obs_spec", "acquisition_time")}


def spec_of(source: Any) -> PolicySpec:
    """A :class:`PolicySpec` from a PolicySpec, an EnvConfig, an env with ``.config``,
    or a dict of env keyword arguments (``make_env_config(**kw)``)."""
    if isinstance(source, PolicySpec):
        return source
    cfg = _config_of(source)
    if cfg is None:
        raise ValueError(f"a policy needs a PolicySpec, an EnvConfig, an env or a dict of env "
                         f"arguments, got {type(source).__name__}")
    sc = cfg.scenario
    g = sc.gps
    return PolicySpec(n_fauvs=cfg.n_fauvs, max_steps=cfg.max_steps,
                      observation_time=sc.observation_time, surface_time=g.ascent_time,
                      dive_time=g.descent_time, gps_period=g.period,
                      acquisition_time=g.acquisition_time,
                      surfacing_budget=cfg.surfacing_budget, estimator=cfg.estimator,
                      q=tuple(float(v) for v in sc.odometry.q), dt=sc.dt,
                      range_var=sc.acoustic.range_var, obs_spec=cfg.obs_spec)


def _config_of(source: Any) -> Any:
    """The EnvConfig of an EnvConfig, an env (or a wrapper of one) or a dict of env
    arguments; None for anything else."""
    from coopnav_env.env import EnvConfig, make_env_config

    if isinstance(source, Mapping):
        source = make_env_config(**source)
    cfg = getattr(source, "config", source)
    if not isinstance(cfg, EnvConfig):
        cfg = getattr(getattr(source, "unwrapped", None), "config", None)
    return cfg if isinstance(cfg, EnvConfig) else None


def task_of(env: Any) -> Any:
    """The task of ``env`` (an env, EnvConfig or dict of env arguments); None for v0."""
    return getattr(_config_of(env), "task", None)


class Policy:
    """Base class: observations -> actions for one env or a batch (see the module docstring).

    Parameters
    ----------
    env : PolicySpec, EnvConfig, env or dict of env arguments
        The env the policy acts in (its public configuration: team size,
        episode length, timing, budget).
    """

    #: registry name (``coopnav evaluate --policy NAME``)
    name = "policy"
    #: True if :meth:`act_batch` keeps state between calls (cleared per copy at slot 0)
    stateful = False
    #: True if the policy decides from a :class:`~coopnav_env.views.BeliefView` only
    #: (observation-only calls of :meth:`act` are refused)
    needs_view = False
    #: True for the privileged reference only: it is given a
    #: :class:`~coopnav_env.views.PrivilegedView` (the true state now)
    privileged = False
    #: what the policy records about itself (a trained model: its ``model.json``)
    meta: Mapping[str, Any] = MappingProxyType({})

    def __init__(self, env: Any) -> None:
        self.spec = spec_of(env)
        self.layout = self.spec.layout
        self._agents = ["cauv"] + [f"fauv_{i}" for i in range(1, self.spec.n_fauvs + 1)]

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None) -> None:
        """Start over (clears state; reseeds random schedules). Default: nothing to do."""

    def training_seeds(self) -> tuple[int, int] | None:
        """[lo, hi) of the episode seeds the policy was trained on, from :attr:`meta`
        (:func:`agents.seeds.training_seed_range`; None: none recorded). Evaluation on
        them is refused (:func:`agents.seeds.check_disjoint`)."""
        return training_seed_range(self.meta)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """(B, D) float observations -> (B, 1 + n) int64 actions. Implemented by subclasses."""
        raise NotImplementedError

    def act_view(self, view: BeliefView) -> np.ndarray:
        """(B, 1 + n) int64 actions for the copies of ``view``. Default: from the view's
        observations (:meth:`act_batch`; a writable copy, the view stays a value);
        policies that read more override it."""
        return self._checked(np.array(view.obs))

    def act(self, observations: Any) -> Any:
        """Actions for a :class:`~coopnav_env.views.BeliefView`, a PettingZoo dict, a flat
        (D,) or a batched (B, D) observation (module docstring)."""
        if isinstance(observations, BeliefView):
            if self.privileged and not observations.privileged:
                raise ValueError(f"{type(self).__name__} is the privileged reference: it "
                                 f"decides from a PrivilegedView (venv.privileged_view()), "
                                 f"got a BeliefView")
            a = np.asarray(self.act_view(observations), dtype=np.int64)
            assert a.shape == (observations.batch, 1 + self.spec.n_fauvs), a.shape
            return a
        if self.needs_view:
            raise ValueError(f"{type(self).__name__} decides from the env's beliefs, not from "
                             f"observations alone: pass a view, policy.act(venv."
                             f"{'privileged' if self.privileged else 'belief'}_view()) "
                             f"(agents.evaluation.evaluate_policy does)")
        if isinstance(observations, Mapping):
            flat = self._flatten(observations)
            a = self._checked(flat[None])[0]
            return {ag: int(a[i]) for i, ag in enumerate(self._agents) if ag in observations}
        obs = np.asarray(observations)
        if obs.ndim == 1:
            return self._checked(obs[None])[0]
        if obs.ndim == 2:
            return self._checked(obs)
        raise ValueError(f"observations must be a dict {{agent: obs}}, a flat array of shape "
                         f"({self.spec.obs_dim},) or a batch (B, {self.spec.obs_dim}), got "
                         f"shape {obs.shape}")

    # ------------------------------------------------------------------ helpers
    def _checked(self, obs: np.ndarray) -> np.ndarray:
        D = self.spec.obs_dim
        if obs.shape[-1] != D:
            raise ValueError(f"observations must have {D} features (observation "
                             f"{self.layout.version} for n_fauvs={self.spec.n_fauvs}), got "
                             f"shape {obs.shape}")
        x = np.asarray(obs, np.float32)
        if not np.isfinite(x).all():
            bad = np.count_nonzero(~np.isfinite(x))
            raise ValueError(f"observations must be finite; got {bad} NaN or infinite "
                             f"entries (an env's observations never are)")
        a = np.asarray(self.act_batch(x), dtype=np.int64)
        assert a.shape == (obs.shape[0], 1 + self.spec.n_fauvs), a.shape
        return a

    def _flatten(self, observations: Mapping[str, Any]) -> np.ndarray:
        missing = [a for a in self._agents if a not in observations]
        if missing:
            raise ValueError(f"a team policy needs every agent's observation; missing "
                             f"{', '.join(missing)} (agents: {', '.join(self._agents)})")
        parts = []
        for a in self._agents:
            o = observations[a]
            if isinstance(o, Mapping):  # action_masks="observation"
                o = o["observation"]
            parts.append(np.asarray(o, np.float32).ravel())
        return np.concatenate(parts)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_fauvs={self.spec.n_fauvs})"
