"""The policy registry: every scheduling policy by name, and trained models by file.

:func:`make_policy` builds a registered policy (:func:`policy_names`: the fixed schedules
of :mod:`agents.schedules`, ``greedy`` (:mod:`agents.greedy`), ``planner`` and
``privileged`` (:mod:`agents.planner`), then what :func:`register_policy` and
:mod:`agents.learned` add) or loads a trained model from a path
(:data:`MODEL_LOADERS`: ``.zip`` and the shipped models' names, registered by
:mod:`agents.learned`, which this module does not import). The built-in factories import
their policy's module when called, so that importing the registry stays cheap.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from estimators.registry import Registry

from .base import Policy, spec_of

__all__ = ["make_policy", "register_policy", "policy_names", "POLICY_FACTORIES",
           "MODEL_LOADERS"]


def _periodic(env: Any, seed: int | None, **kwargs: Any) -> Policy:
    from .schedules import PeriodicSurfacing

    if "every" in kwargs:
        return PeriodicSurfacing(env, **kwargs)
    rate = kwargs.pop("surfacing_seconds_per_hour", 750.0)
    if isinstance(rate, str):  # a budget spread evenly over the mission
        from .budget import MARKERS, Budget

        budget = Budget.parse(rate, "surfacing_seconds_per_hour", tuple(MARKERS)).resolve(env)
        if not math.isfinite(budget):
            raise ValueError(f"periodic at {rate!r} needs a finite surfacing budget")
        s = spec_of(env)
        rate = budget * 3600.0 / (s.max_steps * s.observation_time)
    return PeriodicSurfacing.from_budget(env, rate, **kwargs)


def _lazy(module: str, name: str, seeded: bool = False) -> Callable[..., Policy]:
    """The factory of ``name`` from ``agents.<module>``, imported when called (``seeded``: it
    takes the policy seed; a planner's None is 0)."""
    def make(env: Any, seed: int | None, **kwargs: Any) -> Policy:
        from . import greedy, planner, schedules

        build = getattr({"greedy": greedy, "planner": planner, "schedules": schedules}[module],
                        name)
        if module == "planner" and seed is None:
            seed = 0
        return build(env, seed=seed, **kwargs) if seeded else build(env, **kwargs)
    return make


def _check(name: str, factory: Any) -> None:
    if name.endswith(".zip"):
        raise ValueError(f"policy name must be a non-empty string not ending in .zip, got "
                         f"{name!r}")


#: policy name -> factory(env, seed, **kwargs) (``register_policy`` adds to it)
POLICY_FACTORIES = Registry("policy", check=_check)
for _name, _factory in {
        "round_robin": _lazy("schedules", "RoundRobin"), "fig7": _lazy("schedules", "Fig7Schedule"),
        "fig8": _lazy("schedules", "Fig8Schedule", seeded=True), "periodic": _periodic,
        "greedy": _lazy("greedy", "greedy_policy"),
        "planner": _lazy("planner", "LookaheadPlanner", seeded=True),
        "privileged": _lazy("planner", "PrivilegedReference", seeded=True)}.items():
    POLICY_FACTORIES.register(_name, _factory)
#: file suffix -> loader(path, env=...) of trained models (:mod:`agents.learned` registers
#: ``.zip`` and the shipped models' names ``pretrained``, ``pretrained-decentralized``)
MODEL_LOADERS: dict[str, Callable[..., Policy]] = {}


def register_policy(name: str, factory: Callable[..., Policy], replace: bool = False) -> None:
    """Make ``factory(env, seed, **kwargs) -> Policy`` available as ``make_policy(name, ..)``
    and ``coopnav evaluate --policy name`` (a policy class taking ``(env, **kwargs)``
    works too: the seed is then not passed)."""
    if isinstance(factory, type):
        cls = factory
        factory = lambda env, seed, **kw: cls(env, **kw)  # noqa: E731
    POLICY_FACTORIES.register(name, factory, replace)


def policy_names() -> tuple[str, ...]:
    """Every registered policy name (built-in ones first)."""
    return tuple(POLICY_FACTORIES.names())


def make_policy(name: str, env: Any, seed: int | None = 0, **kwargs: Any) -> Policy:
    """A registered policy by name (:func:`policy_names`), or a trained model from a
    ``.zip`` path.

    ``env``: the env, its EnvConfig or a dict of env arguments. ``seed``: the policy's
    own seed (Fig. 8's picks, the planner's imagined futures; default 0), never an
    episode seed: with the episodes' keys it decides the policy's draws. ``kwargs`` go
    to the policy's constructor (e.g. ``threshold_m`` for ``greedy``; ``actions``,
    ``"mode"`` or ``"sample"``, for a trained model).
    """
    for suffix, load in MODEL_LOADERS.items():
        if isinstance(name, str) and name.endswith(suffix):
            return load(name, env=env, seed=seed, **kwargs)
    return POLICY_FACTORIES.get(name, " or a path to a model .zip")(env, seed, **kwargs)
