"""Argument helpers shared by sub-commands."""

from __future__ import annotations

import argparse
import sys

from ..config import PRESETS, ScenarioConfig, load_toml, preset


def add_scenario_args(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument("--preset", default=default, choices=sorted(PRESETS),
                   help=f"named scenario (default: {default})")
    p.add_argument("--config", metavar="TOML", help="scenario TOML file (overrides --preset)")
    p.add_argument("--seed", type=int, default=0, help="experiment seed (default: 0)")


def scenario_from_args(args: argparse.Namespace) -> ScenarioConfig:
    return load_toml(args.config) if args.config else preset(args.preset)


def int_at_least(lo: int, what: str):
    """An argparse ``type``: an integer >= ``lo``, else "must be ``what``, got ..."."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = lo - 1
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return v
    return parse


positive_int = int_at_least(1, "a positive integer")
nonneg_int = int_at_least(0, "a non-negative integer")


def require_extra(extra: str, *modules: str, what: str) -> None:
    """ValueError naming the extra to install when one of ``modules`` is missing.

    Parameters
    ----------
    extra : str
        The optional-dependency group of ``pyproject.toml`` (``rl``, ``observability``).
    *modules : str
        Top-level modules that group provides.
    what : str
        What needs them, for the message (``coopnav train``).
    """
    import importlib.util

    for mod in modules:
        try:
            found = importlib.util.find_spec(mod) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            raise ValueError(f"{what} needs the '{extra}' extra ({mod} is not installed): "
                             f"pip install \"coopnav[{extra}]\" (from a checkout: "
                             f"pip install -e \".[{extra}]\")")


def show_progress(args: argparse.Namespace) -> bool:
    return not getattr(args, "quiet", False) and sys.stderr.isatty()
