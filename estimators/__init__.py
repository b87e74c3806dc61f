"""Cooperative-localization estimators for AUV teams (batched over runs).

Create one by name::

    from estimators import make_estimator
    est = make_estimator("alg2", n_vehicles=4, dt=0.1, q=(0.02, 0.02, 1e-4), range_var=0.5)

Every architecture lives in a module of its own and registers its class in a
module-level ``ESTIMATORS = {name: class}`` dict; the named variants of
:mod:`estimators.variants` (``alg2_fej_smw_sor``: an architecture with first-estimates
Jacobians, a second-moment window and a second-order range update) register there, under
their grammar names and their old ones. Any combination is built by its grammar name or
by arguments: ``make_estimator("alg2", fej=True, window="second_moment",
ranges="second_order")``. :func:`available` lists the registered names.
Estimators see odometry, ranges, messages and GPS fixes, never the truth.
"""

from __future__ import annotations

from .base import Estimator, drive_block
from .registry import Registry
from .variants import ALIASES, Variant, parse_name

__all__ = ["Estimator", "drive_block", "make_estimator", "available", "estimator_class",
           "register_estimator", "family", "canonical_name", "REGISTRY"]


def _check(name: str, obj: object) -> None:
    if isinstance(obj, Variant):
        return
    if not (isinstance(obj, type) and issubclass(obj, Estimator)):
        raise ValueError(f"estimator class must subclass estimators.Estimator, got {obj!r}")


#: every estimator: the ``ESTIMATORS`` dicts of this package's modules, then registered ones
#: (classes, and the :class:`~estimators.variants.Variant` presets)
REGISTRY = Registry("estimator", __name__, lambda m: getattr(m, "ESTIMATORS", {}), _check)
_HINT = " (or a combination of an estimator class and _fej, _smw, _sor, in that order)"


def register_estimator(name: str, cls: type[Estimator], replace: bool = False) -> None:
    """Add an estimator class defined outside this package under ``name`` (the modules
    of this package register theirs with a module-level ``ESTIMATORS`` dict)."""
    REGISTRY.register(name, cls, replace)


def available(aliases: bool = True) -> list[str]:
    """Names accepted by :func:`make_estimator` that are registered (the package's files
    first); ``aliases=False`` leaves out the variants' old names. Every combination's
    grammar name is accepted too (:mod:`estimators.variants`)."""
    names = REGISTRY.names()
    return names if aliases else [n for n in names if n not in ALIASES]


def _is_class(name: str) -> bool:
    return name in REGISTRY and isinstance(REGISTRY.get(name), type)


def _variant(name: str) -> Variant | None:
    """The combination ``name`` names (a registered preset or a grammar name), or None
    for a registered class; a ``ValueError`` listing the names for anything else."""
    if name in REGISTRY:
        obj = REGISTRY.get(name)
        return obj if isinstance(obj, Variant) else None
    found = parse_name(name, _is_class)
    if found is None:
        REGISTRY.get(name, _HINT)  # raises, naming the registered ones
    return found


def estimator_class(name: str) -> type[Estimator]:
    """The class (architecture) that builds estimator ``name``."""
    found = _variant(name)
    return REGISTRY.get(name if found is None else found.base)


def canonical_name(name: str) -> str:
    """The grammar's name of estimator ``name`` (``alg2_fej_smw_sor`` for ``alg2_fej_so``;
    a registered class's own name)."""
    found = _variant(name)
    return name if found is None else found.name


def family(name: str) -> str:
    """The most basic registered estimator class ``name``'s class derives from (``alg2``
    for ``alg2_fej_smw_sor`` and for a registered subclass of Alg2), or ``name`` itself. A
    class that declares ``variant_of = "<name>"`` belongs to that estimator's family
    without deriving from it."""
    found = _variant(name)
    if found is not None:
        return family(found.base)
    declared = getattr(estimator_class(name), "variant_of", None)
    if declared and declared != name and declared in REGISTRY:
        return family(declared)
    mro = estimator_class(name).__mro__
    return max((n for n in available() if _is_class(n) and estimator_class(n) in mro),
               key=lambda n: mro.index(estimator_class(n)))


def make_estimator(name: str, **kwargs) -> Estimator:
    """Instantiate estimator ``name`` (a registered name or a combination's grammar name;
    see :class:`Estimator` for kwargs, which override a preset's choices)."""
    found = _variant(name)
    if found is None:
        return REGISTRY.get(name)(**kwargs)
    return REGISTRY.get(found.base)(**{**found.options(), **kwargs})
