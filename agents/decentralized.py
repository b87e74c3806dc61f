"""Where the shipped decentralized models find their policy class.

The SB3 zips of the shipped decentralized models (``agents/pretrained/*/decentralized.zip``)
name their policy class by its import path at training time,
``agents.decentralized.FactorizedActorCritic``; the class now lives in
:mod:`agents.learned.decentralized`. This module keeps that path loading (it is not an
API: import from :mod:`agents.learned.decentralized`).
"""

from __future__ import annotations

from .learned.decentralized import FactorizedActorCritic, agent_columns

__all__ = ["FactorizedActorCritic", "agent_columns"]
