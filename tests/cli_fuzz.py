"""Run one ``coopnav`` command-line case in-process and check that it was refused cleanly.

Shared by the property tests over bad command lines (``evaluate`` flags; ``train`` flags
and config files): a refused case exits with status 2, prints exactly one line
``coopnav: error: ...`` on stderr (no traceback, no usage block) and leaves the working
folder exactly as it was (no output file or folder, no temporary or probe file).

>>> with refusal_checker(tmp_path) as check:          # doctest: +SKIP
...     check(["evaluate", "--policy", "nope"])
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CliCase", "run_cli", "snapshot", "assert_refused", "refusal_checker"]


@dataclass
class CliCase:
    """What one command line did: exit status and the captured streams."""

    argv: list[str]
    status: int
    out: str
    err: str


def run_cli(argv: Sequence[str], parser_factory: Callable | None = None) -> CliCase:
    """``coopnav_env.cli.main(argv)`` with stdout and stderr captured; an argparse exit
    (``SystemExit``) becomes its status. ``parser_factory`` replaces ``build_parser``
    (a cached parser makes hundreds of cases cheap)."""
    from coopnav_env import cli

    out, err = io.StringIO(), io.StringIO()
    saved = cli.build_parser
    if parser_factory is not None:
        cli.build_parser = parser_factory
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = cli.main(list(argv))
            except SystemExit as e:
                status = e.code if isinstance(e.code, int) else 1
    finally:
        cli.build_parser = saved
    return CliCase(list(argv), int(status), out.getvalue(), err.getvalue())


def snapshot(root: Path) -> dict[str, tuple[bool, int, int]]:
    """Every entry under ``root`` (hidden ones too): relative path -> (is a folder, size,
    modification time in ns)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = p.lstat()
            out[str(p.relative_to(root))] = (p.is_dir(), st.st_size, st.st_mtime_ns)
    return out


def assert_refused(case: CliCase, before: dict, after: dict) -> str:
    """The case exited 2 with one ``coopnav: error:`` line and changed nothing; returns
    the line."""
    lines = [ln for ln in case.err.splitlines() if ln.strip()]
    assert case.status == 2, (case.argv, case.status, case.err[-2000:])
    assert len(lines) == 1, (case.argv, case.err[-2000:])
    assert lines[0].startswith("coopnav: error: "), (case.argv, lines[0])
    assert "Traceback" not in case.err, (case.argv, case.err[-2000:])
    added = sorted(set(after) - set(before))
    removed = sorted(set(before) - set(after))
    changed = sorted(k for k in set(before) & set(after) if before[k] != after[k])
    assert not (added or removed or changed), (case.argv, lines[0], added, removed, changed)
    return lines[0]


@contextlib.contextmanager
def refusal_checker(workdir: Path) -> Iterator[Callable[[Sequence[str]], str]]:
    """Inside, ``check(argv)`` runs ``argv`` from ``workdir`` (relative paths land there)
    with one cached parser and asserts :func:`assert_refused`; returns the error line."""
    from coopnav_env import cli

    parser = cli.build_parser()
    cwd = os.getcwd()
    os.chdir(workdir)

    def check(argv: Sequence[str]) -> str:
        before = snapshot(workdir)
        case = run_cli(argv, parser_factory=lambda: parser)
        return assert_refused(case, before, snapshot(workdir))

    try:
        yield check
    finally:
        os.chdir(cwd)
