"""Compatibility re-export of :mod:`agents.learned` (the old home of training and loading).

Kept for scripts written against it; new code imports from the modules of
:mod:`agents.learned` (``config``, ``env``, ``ppo``, ``distill``, ``artifacts``, ...).
"""

from __future__ import annotations

from .learned import *  # noqa: F403
from .learned import __all__ as _learned_all
from .learned.distill import distill
from .learned.plan import TrainResult

__all__ = [*_learned_all, "distill", "TrainResult"]
