"""Cooperative-localization estimators for AUV teams (batched over runs).

Create one by name::

    from estimators import make_estimator
    est = make_estimator("alg2", n_vehicles=4, dt=0.1, q=(0.02, 0.02, 1e-4), range_var=0.5)

Every algorithm lives in a module of its own and registers itself in a
module-level ``ESTIMATORS = {name: class}`` dict; :func:`available` lists them.
Estimators see odometry, ranges, messages and GPS fixes, never the truth.
"""

from __future__ import annotations

from .base import Estimator, drive_block
from .registry import Registry

__all__ = ["Estimator", "drive_block", "make_estimator", "available", "estimator_class",
           "register_estimator", "family", "REGISTRY"]


def _check(name: str, cls: object) -> None:
    if not (isinstance(cls, type) and issubclass(cls, Estimator)):
        raise ValueError(f"estimator class must subclass estimators.Estimator, got {cls!r}")


#: every estimator: the ``ESTIMATORS`` dicts of this package's modules, then registered ones
REGISTRY = Registry("estimator", __name__, lambda m: getattr(m, "ESTIMATORS", {}), _check)


def register_estimator(name: str, cls: type[Estimator], replace: bool = False) -> None:
    """Add an estimator class defined outside this package under ``name`` (the modules
    of this package register theirs with a module-level ``ESTIMATORS`` dict)."""
    REGISTRY.register(name, cls, replace)


def available() -> list[str]:
    """Names accepted by :func:`make_estimator`."""
    return REGISTRY.names()


def estimator_class(name: str) -> type[Estimator]:
    return REGISTRY.get(name)


def family(name: str) -> str:
    """The most basic registered estimator whose class ``name``'s class derives from
    (``alg2`` for ``alg2_fej_so``), or ``name`` itself. A class that declares
    ``variant_of = "<name>"`` belongs to that estimator's family without deriving from it."""
    declared = getattr(estimator_class(name), "variant_of", None)
    if declared and declared != name and declared in REGISTRY:
        return family(declared)
    mro = estimator_class(name).__mro__
    return max((n for n in available() if estimator_class(n) in mro),
               key=lambda n: mro.index(estimator_class(n)))


def make_estimator(name: str, **kwargs) -> Estimator:
    """Instantiate the estimator registered as ``name`` (see :class:`Estimator` for kwargs)."""
    return estimator_class(name)(**kwargs)
