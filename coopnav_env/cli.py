"""The ``coopnav`` command line.

Sub-commands are the modules of :mod:`coopnav_env.commands` and the modules other
packages declare under the ``coopnav.commands`` entry points (``agents`` declares
``evaluate`` and ``train``: the CLI finds them without importing an upper layer). Each
defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int`` and
imports its heavy dependencies inside ``run``; ``OUT_KIND`` (``"file"``, ``"dir"``
or ``"dir-add"``) says what ``--out`` is, and it is checked before ``run`` starts.
A ``ValueError`` raised by a command (bad input) is printed as
``coopnav: error: ...`` with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from estimators.registry import Registry

from . import __version__

#: command name -> module (this package's ``commands``, then the entry points)
COMMANDS = Registry("command", f"{__package__}.commands",
                    lambda m: {m.NAME: m} if hasattr(m, "NAME") and hasattr(m, "run") else {})


def declared_commands() -> dict[str, str]:
    """Command name -> module of the ``coopnav.commands`` entry points
    (:func:`declared_entry_points`)."""
    return declared_entry_points("coopnav.commands")


def declared_entry_points(group: str) -> dict[str, str]:
    """Name -> module of the entry points of ``group`` (``coopnav.commands``, or
    ``coopnav.bench``: the sections ``coopnav bench`` finds in upper layers): the
    installed metadata's and, run from a checkout, its ``pyproject.toml``'s (an editable
    install's metadata is as old as the install)."""
    from importlib.metadata import entry_points

    mods = {ep.name: ep.value for ep in entry_points(group=group)}
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    if pyproject.is_file():
        from .config import read_toml

        project = read_toml(pyproject, "pyproject").get("project", {})
        if project.get("name") == "coopnav":
            mods.update(project.get("entry-points", {}).get(group, {}))
    return mods


def _command_modules():
    for name, module in declared_commands().items():
        if name not in COMMANDS:
            COMMANDS.register(name, importlib.import_module(module))
    return [COMMANDS.get(n) for n in sorted(COMMANDS.names())]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="coopnav",
        description="Cooperative localization of AUV teams: simulate, reproduce the paper, "
                    "replay recorded data, train and evaluate scheduling policies.")
    parser.add_argument("--version", action="version", version=f"coopnav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in _command_modules():
        # argparse %-formats help strings (not descriptions): escape literal percents
        p = sub.add_parser(mod.NAME, help=mod.HELP.replace("%", "%%"),
                           description=getattr(mod, "DESCRIPTION", mod.HELP))
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run, _out_kind=getattr(mod, "OUT_KIND", None),
                       _kernels=getattr(mod, "USES_KERNELS", True))
    return parser


def _check_out(args: argparse.Namespace) -> None:
    """Check ``--out`` before any work, as the command declares it (``OUT_KIND``).

    ``"file"``: one file written atomically; ``"dir"``: a folder published whole
    (:class:`~coopnav_env.io.OutputDir`); ``"dir-add"``: a folder files are
    added to (resumable sweeps, training runs).
    """
    from .io import check_output_dir, check_output_file

    kind, out = args._out_kind, getattr(args, "out", None)
    if kind is None or out is None:
        return
    if kind == "file":
        check_output_file(out)
    else:
        check_output_dir(out, replace=kind == "dir")


def _compile_notice() -> None:
    """One line on stderr when numba's cache is cold (the first run after installing)."""
    from coopnav_kernels import kernels_cached

    if not kernels_cached():
        print("coopnav: compiling the numba kernels once (about 15 s on 2 cores; later runs "
              "load them from the cache in under a second)", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 0
    try:
        _check_out(args)
        if args._kernels:
            _compile_notice()
        return int(args._run(args) or 0)
    except ValueError as e:
        print(f"coopnav: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head & co.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("coopnav: interrupted (nothing half-written)", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
