"""The team surfacing budget as users write it: a number of vehicle-seconds or a marker.

A surfacing budget is the team's vehicle-seconds away from depth per episode (the
env's ``surfacing_budget``). Users write it as a positive number (``1020``), ``inf``
(no limit) or a marker that the env resolves:

==========  ==========================================================================
``fig8``    as much as the paper's Fig. 8 schedule in this env
            (:func:`agents.schedules.fig8_budget`: its events times the worst-case cost
            of one event); on a task, the Fig. 8 bound in the task's env
``task``    the task's own budget (needs a task)
``budget``  the env's configured budget (where an env exists already, e.g. the rate of
            periodic surfacing at "the budget")
==========  ==========================================================================

:class:`Budget` is the one parser of these: ``coopnav train --surfacing-budget``, the
training config's ``surfacing_budget`` (TOML and library), ``coopnav evaluate
--surfacing-budget``, a model's recorded env arguments and the evaluation's periodic
rate all go through :meth:`Budget.parse` and :meth:`Budget.resolve`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from numbers import Real
from typing import Any

__all__ = ["Budget", "MARKERS"]

#: budget markers and what they resolve to
MARKERS = {"fig8": "the Fig. 8 schedule's bound in this env",
           "task": "the task's own budget",
           "budget": "the env's configured budget"}
#: the markers a user may write for a budget to train or evaluate at
USER_MARKERS = ("fig8", "task")


@dataclass(frozen=True)
class Budget:
    """A surfacing budget: ``seconds`` (a float > 0, possibly ``inf``) or a ``marker``.

    Build one with :meth:`parse`; :meth:`resolve` turns it into vehicle-seconds for an
    env, :meth:`to_json` into the value a config file or ``train_config.json`` records.
    """

    seconds: float | None = None
    marker: str | None = None

    @classmethod
    def parse(cls, value: Any, name: str = "surfacing_budget",
              markers: tuple[str, ...] = USER_MARKERS) -> Budget:
        """A :class:`Budget` from a number, a numeric string, ``"inf"`` or a marker.

        Parameters
        ----------
        value : Budget, real number or str
        name : str
            What to call the value in the message (a field, a flag).
        markers : tuple of str
            The markers allowed here (of :data:`MARKERS`).

        Raises
        ------
        ValueError
            One line naming ``name`` and the allowed values.
        """
        if isinstance(value, Budget):
            if value.marker is not None and value.marker not in markers:
                raise ValueError(cls._message(name, markers, value.marker))
            return value
        v: Any = value
        if isinstance(value, str):
            text = value.strip().lower()
            if text in markers:
                return cls(marker=text)
            try:
                v = float(text)
            except ValueError:
                raise ValueError(cls._message(name, markers, value)) from None
        if isinstance(v, bool) or not isinstance(v, Real) or math.isnan(v) or not v > 0:
            raise ValueError(cls._message(name, markers, value))
        return cls(seconds=float(v))

    @staticmethod
    def _message(name: str, markers: tuple[str, ...], value: Any) -> str:
        names = ", ".join(repr(m) for m in markers)
        return (f"{name} must be a positive number of vehicle-seconds, 'inf'"
                f"{', ' + names if names else ''}, got {value!r}")

    def resolve(self, env: Any) -> float:
        """The budget in vehicle-seconds for ``env`` (a dict of env arguments, an env, its
        EnvConfig or a PolicySpec).

        Raises
        ------
        ValueError
            ``task`` without a task, or a marker that comes to no time in this env (a
            mission too short for one Fig. 8 event).
        """
        if self.marker is None:
            return float(self.seconds)
        seconds = self._seconds(env)
        if not seconds > 0:
            raise ValueError(f"surfacing_budget {self.marker!r} is {seconds:g} vehicle-seconds "
                             f"in this env (no surfacing event fits): give a number or 'inf'")
        return seconds

    def _seconds(self, env: Any) -> float:
        from .base import spec_of, task_of

        if self.marker == "budget":
            return float(spec_of(env).surfacing_budget)
        if isinstance(env, Mapping):  # the marker is what sets the budget here
            env = {k: v for k, v in env.items() if k != "surfacing_budget"}
        if self.marker == "fig8":
            from .schedules import fig8_budget

            return float(fig8_budget(env))
        task = task_of(env)
        if task is None:
            raise ValueError("surfacing_budget 'task' needs a task (the task's own budget)")
        return float(task.surfacing_budget)

    def to_json(self) -> float | str:
        """The value a config records: the marker, ``"inf"`` or the number of seconds."""
        if self.marker is not None:
            return self.marker
        return "inf" if math.isinf(self.seconds) else float(self.seconds)

    def __str__(self) -> str:
        v = self.to_json()
        return v if isinstance(v, str) else f"{v:g}"
