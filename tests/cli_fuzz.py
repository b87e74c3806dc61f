"""Helpers of the command-line bad-input tests: run ``coopnav``, check the one-line error.

A user's mistake gets one line on stderr (``coopnav: error: ...``) naming the field, file
or flag and what is allowed, exit status 2, no traceback, and nothing left behind.
:func:`refusal_checker` runs many cases cheaply (one parser) and checks all of that,
the working folder included, for the property tests over random bad command lines.

>>> with refusal_checker(tmp_path) as check:          # doctest: +SKIP
...     check(["evaluate", "--policy", "nope"])
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from coopnav_env import cli
from coopnav_env.cli import main

#: stderr lines that are not about the input (the numba cache's first-run notice)
NOTICES = ("coopnav: compiling the numba kernels",)


def run_cli(argv: Sequence, parser_factory: Callable | None = None) -> tuple[int, str, str]:
    """``coopnav argv`` in-process: (exit status, stdout, stderr). ``parser_factory``
    replaces ``build_parser`` (one cached parser makes hundreds of cases cheap)."""
    out, err = io.StringIO(), io.StringIO()
    saved = cli.build_parser
    if parser_factory is not None:
        cli.build_parser = parser_factory
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in argv])
            except SystemExit as e:  # argparse's own errors
                code = e.code if isinstance(e.code, int) else 2
    finally:
        cli.build_parser = saved
    return code, out.getvalue(), err.getvalue()


def error_line(code: int, err: str) -> str:
    """The one error line of a refused command (asserting the exit status and the shape)."""
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(NOTICES)]
    assert code == 2, (code, err)
    assert len(lines) == 1, err
    assert lines[0].startswith("coopnav: error: "), err
    return lines[0]


def tree(path: Path) -> list[str]:
    """Every path under ``path`` (relative, sorted): what a command left behind."""
    return sorted(str(p.relative_to(path)) for p in path.rglob("*")) if path.exists() else []


def snapshot(root: Path) -> dict[str, tuple[bool, int, int]]:
    """Every entry under ``root`` (hidden ones too): relative path -> (is a folder, size,
    modification time in ns), to compare before and after a case."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = p.lstat()
            out[str(p.relative_to(root))] = (p.is_dir(), st.st_size, st.st_mtime_ns)
    return out


@contextlib.contextmanager
def refusal_checker(workdir: Path) -> Iterator[Callable[[Sequence[str]], str]]:
    """Inside, ``check(argv)`` runs ``argv`` from ``workdir`` (relative paths land there)
    with one cached parser, asserts :func:`error_line` and that ``workdir`` is unchanged
    (nothing added, removed or modified), and returns the error line."""
    parser = cli.build_parser()
    cwd = os.getcwd()
    os.chdir(workdir)

    def check(argv: Sequence[str]) -> str:
        before = snapshot(workdir)
        code, _, err = run_cli(argv, parser_factory=lambda: parser)
        try:
            line = error_line(code, err)
        except AssertionError as e:
            raise AssertionError((list(argv), *e.args)) from None
        after = snapshot(workdir)
        added = sorted(set(after) - set(before))
        removed = sorted(set(before) - set(after))
        changed = sorted(k for k in set(before) & set(after) if before[k] != after[k])
        assert not (added or removed or changed), (list(argv), line, added, removed, changed)
        return line

    try:
        yield check
    finally:
        os.chdir(cwd)
