"""Where :class:`~agents.greedy.InformationGreedy` used to live (kept for scripts
written against this path; import from :mod:`agents.greedy`)."""

from __future__ import annotations

from .greedy import InformationGreedy, range_gain

__all__ = ["InformationGreedy", "range_gain"]
