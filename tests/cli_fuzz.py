"""Helpers of the command-line bad-input tests: run ``coopnav``, check the one-line error.

A user's mistake gets one line on stderr (``coopnav: error: ...``) naming the field, file
or flag and what is allowed, exit status 2, no traceback, and nothing left behind.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

from coopnav_env.cli import main

#: stderr lines that are not about the input (the numba cache's first-run notice)
NOTICES = ("coopnav: compiling the numba kernels",)


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """``coopnav argv`` in-process: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as e:  # argparse's own errors
            code = e.code if isinstance(e.code, int) else 2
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
