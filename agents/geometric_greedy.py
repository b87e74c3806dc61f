"""Where :class:`~agents.greedy.GeometricGreedy` used to live (kept for scripts written
against this path; import from :mod:`agents.greedy`)."""

from __future__ import annotations

from .greedy import GeometricGreedy

__all__ = ["GeometricGreedy"]
