"""The ``coopnav`` command line.

Sub-commands are the modules of :mod:`coopnav_env.commands` and the modules other
packages declare under the ``coopnav.commands`` entry points (``agents`` declares
``evaluate`` and ``train``: the CLI finds them without importing an upper layer). Each
defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int`` and
imports its heavy dependencies inside ``run``. Optional attributes:

``check(args) -> None``
    The command's **check phase**: validate every argument (ranges, names, files read,
    memory needed) and raise ``ValueError`` naming the flag and what is allowed. It
    runs after parsing and before anything is created or computed: no output folder,
    no file, no compiled kernel exists yet when it fails. ``run`` may assume it passed.
``OUT_KIND``
    What ``--out`` is: ``"file"`` (written atomically; an existing file is replaced),
    ``"dir"`` (a folder published whole) or ``"dir-add"`` (a folder files are added
    to); checked right after ``check``.
``OUTPUT_ARGS``
    The arguments that name outputs (default ``("out",)``): a folder one of them
    creates is removed again if the command fails and leaves it empty.
``USES_KERNELS``
    False for commands that never run a numba kernel (no compile notice).

Any failure of a user's input gets one line ``coopnav: error: ...`` on stderr and
exit status 2, with no traceback: an argparse error (a flag's type or choice), a
``ValueError`` raised by ``check`` or ``run``, and a ``MemoryError`` (sizes beyond
what the machine has, where no check estimated them).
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


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors: ``coopnav: error: <command>: <message>``, exit 2
    (the usage is one ``--help`` away)."""

    def error(self, message: str):
        cmd = self.prog.partition(" ")[2]
        self.exit(2, f"coopnav: error: {cmd + ': ' if cmd else ''}{message} "
                     f"(see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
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
        p.set_defaults(_run=mod.run, _check=getattr(mod, "check", None),
                       _out_kind=getattr(mod, "OUT_KIND", None),
                       _outputs=tuple(getattr(mod, "OUTPUT_ARGS", ("out",))),
                       _kernels=getattr(mod, "USES_KERNELS", True))
    return parser


def _new_folders(args: argparse.Namespace) -> list[Path]:
    """The top-most folder each output argument would create (the first missing one on
    its path), to remove again if the command fails and leaves it empty."""
    out = []
    for name in args._outputs:
        value = getattr(args, name, None)
        if not isinstance(value, (str, Path)) or not str(value):
            continue
        p = Path(value).absolute()
        while not p.parent.exists() and p.parent != p:
            p = p.parent
        if not p.exists():
            out.append(p)
    return out


def _remove_if_empty(folders: list[Path]) -> None:
    """Remove each folder that exists and holds no file (only empty sub-folders)."""
    import shutil

    for d in folders:
        if d.is_dir() and not d.is_symlink() and all(p.is_dir() and not p.is_symlink()
                                                     for p in d.rglob("*")):
            shutil.rmtree(d, ignore_errors=True)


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


def _compile_notice(command: str):
    """One line on stderr when numba's cache is cold (the first run after installing), and
    for a run whose kernels are recorded, a second process compiling them with this one
    (:mod:`coopnav_env.warm`): returned, to be stopped when the command ends."""
    from coopnav_kernels import cache_dir, kernels_cached

    if kernels_cached():
        return None
    print(f"coopnav: compiling the numba kernels once into {cache_dir()} (20-30 s of CPU "
          f"time; later runs load them from there)", file=sys.stderr, flush=True)
    from .warm import start

    return start(command)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 0
    created = _new_folders(args)
    ok = False
    warming = None
    try:
        if args._check is not None:
            args._check(args)
        _check_out(args)
        if args._kernels:
            warming = _compile_notice(args.command)
        status = int(args._run(args) or 0)
        ok = status == 0
        return status
    except ValueError as e:
        print(f"coopnav: error: {e}", file=sys.stderr)
        return 2
    except MemoryError as e:
        print(f"coopnav: error: not enough memory ({e or 'an allocation failed'}); use "
              f"smaller sizes (episodes, runs, batch, copies)", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into head & co.
        import os

        ok = True
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("coopnav: interrupted (nothing half-written)", file=sys.stderr)
        return 130
    finally:
        if warming is not None:
            from .warm import stop

            stop(warming)
        if not ok:
            _remove_if_empty(created)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
