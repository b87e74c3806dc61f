r"""Estimator variants: an architecture and three independent choices, and their names.

Every estimator is an architecture (a registered class: ``prediction``, ``alg1``,
``alg2``, ``cekf``, ``ci``, ``cona``, ...) built with

============  ======================================  ==========  =========================
argument      values (default first)                  name token  architectures
============  ======================================  ==========  =========================
``fej``       False, True                             ``fej``     ``alg2``, ``cekf``
``window``    ``"first_order"``, ``"second_moment"``  ``smw``     every one
``ranges``    ``"linear"``, ``"second_order"``        ``sor``     ``alg1``, ``alg2``, ``cekf``
============  ======================================  ==========  =========================

(:mod:`estimators.components`: the window predictor and the range updater are objects
given to the architecture; FEJ is a flag of the architectures that evaluate the
Jacobians it changes). A variant's name is the architecture's, then the tokens of its
non-default choices in that order: ``alg2_fej_smw_sor`` is Alg2 with FEJ, the
second-moment window and the second-order range update, and every such name is
understood by :func:`estimators.make_estimator` (the *name grammar*), as is
``make_estimator("alg2", fej=True, window="second_moment", ranges="second_order")``.

:data:`PRESETS` lists the named variants: they are registered estimators (rows of
Table I and of ``coopnav consistency``), and the names they had before the grammar
(``*_som`` for the second-moment window, ``*_so`` for window and range) stay as aliases,
so saved configurations, models and command lines resolve exactly as before.
"""

from __future__ import annotations

from dataclasses import dataclass

from .components import FirstOrderWindow, LinearRange, RangeUpdater, WindowPredictor
from .range_second_order import SecondOrderRange
from .second_order import SecondMomentWindow
from .validation import one_of

__all__ = ["WINDOWS", "RANGES", "Variant", "PRESETS", "ALIASES", "window_predictor",
           "range_updater", "variant_name", "parse_name"]

#: ``window`` argument -> window predictor
WINDOWS: dict[str, WindowPredictor] = {w.name: w for w in (FirstOrderWindow(),
                                                            SecondMomentWindow())}
#: ``ranges`` argument -> range updater
RANGES: dict[str, RangeUpdater] = {r.name: r for r in (LinearRange(), SecondOrderRange())}


def _pick(kind: str, table: dict, spec):
    if isinstance(spec, str) and spec in table:
        return table[spec]
    if any(spec is v for v in table.values()):
        return spec
    return one_of(kind, spec, tuple(table))


def window_predictor(spec: str | WindowPredictor) -> WindowPredictor:
    """The window predictor named ``spec`` (one of :data:`WINDOWS`), or ``spec`` itself."""
    return _pick("window", WINDOWS, spec)


def range_updater(spec: str | RangeUpdater) -> RangeUpdater:
    """The range updater named ``spec`` (one of :data:`RANGES`), or ``spec`` itself."""
    return _pick("ranges", RANGES, spec)


def variant_name(base: str, fej: bool = False, window: str = "first_order",
                 ranges: str = "linear") -> str:
    """The grammar's name of a combination: ``base[_fej][_smw][_sor]``."""
    tokens = [base, "fej" if fej else "", WINDOWS[window].token, RANGES[ranges].token]
    return "_".join(t for t in tokens if t)


@dataclass(frozen=True)
class Variant:
    """One combination: the architecture ``base`` (a registered estimator class) and its
    three choices. :func:`estimators.make_estimator` builds it as
    ``estimator_class(base)(fej=..., window=..., ranges=..., **kwargs)``."""

    base: str
    fej: bool = False
    window: str = "first_order"
    ranges: str = "linear"

    @property
    def name(self) -> str:
        return variant_name(self.base, self.fej, self.window, self.ranges)

    def options(self) -> dict[str, object]:
        """The keyword arguments that select the variant."""
        return {"fej": self.fej, "window": self.window, "ranges": self.ranges}


#: The named variants (registered estimators, each after its architecture in Table I),
#: with the name each had before the grammar (an alias) where it differs.
PRESETS: tuple[tuple[Variant, str | None], ...] = (
    (Variant("prediction", window="second_moment"), "prediction_som"),
    (Variant("alg2", fej=True), None),
    (Variant("alg2", fej=True, window="second_moment"), "alg2_fej_som"),
    (Variant("alg2", fej=True, window="second_moment", ranges="second_order"), "alg2_fej_so"),
    (Variant("cekf", fej=True), None),
    (Variant("cekf", fej=True, window="second_moment"), "cekf_fej_som"),
    (Variant("cekf", fej=True, window="second_moment", ranges="second_order"), "cekf_fej_so"),
)
#: old name -> the grammar's name
ALIASES: dict[str, str] = {old: v.name for v, old in PRESETS if old is not None}

#: the presets under their names, then under their aliases (the package's registry reads it)
ESTIMATORS: dict[str, Variant] = {**{v.name: v for v, _ in PRESETS},
                                  **{old: v for v, old in PRESETS if old is not None}}


def parse_name(name: str, is_base) -> Variant | None:
    """The combination a grammar name spells (``alg2_fej_smw_sor``), or None.

    ``is_base(prefix)``: whether ``prefix`` names a registered estimator class. The
    tokens are read from the end, in the grammar's order (``sor``, then ``smw``, then
    ``fej``); what remains must be an architecture.
    """
    if not isinstance(name, str):
        return None
    parts = name.split("_")
    choices: dict[str, object] = {}
    for key, value in (("ranges", "second_order"), ("window", "second_moment"),
                       ("fej", True)):
        token = "fej" if key == "fej" else (RANGES if key == "ranges" else WINDOWS)[value].token
        if len(parts) > 1 and parts[-1] == token:
            parts.pop()
            choices[key] = value
    base = "_".join(parts)
    if not choices or not is_base(base):
        return None
    return Variant(base, **choices)
