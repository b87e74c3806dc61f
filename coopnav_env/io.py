"""Atomic output: nothing half-written, and a folder never mixes two runs.

:class:`OutputDir` stages every file in a hidden temporary folder next to the
target and, only when the ``with`` block completes, renames the staging folder
over the target as a whole (the previous folder is moved aside first and
deleted afterwards): the target holds exactly one run's files, old or new. On an
exception or Ctrl-C the staging folder is removed and the target keeps its
previous content. A published folder carries a marker file
(:data:`MARKER`); an existing, non-empty folder without it is never replaced
(it may hold someone's own files).

:func:`check_output_dir` and :func:`check_output_file` say, before any work
starts, whether an output can be written (an existing file where a folder is
expected or the reverse, a parent that is a file, a read-only or virtual file
system such as ``/proc``), with a one-line ``ValueError`` naming the argument.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["atomic_write", "atomic_write_text", "atomic_write_json", "file_mode", "OutputDir",
           "to_jsonable", "check_output_dir", "check_output_file", "MARKER", "check_markers",
           "write_between"]

#: the file that marks a folder as published by :class:`OutputDir` (replaceable)
MARKER = ".coopnav-output"


def to_jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def atomic_write(path: str | Path, write: Callable[[Path], Any], suffix: str = ".tmp") -> None:
    """Write a file atomically: ``write(tmp)`` fills a temporary file beside ``path`` (named
    ``.NAME.*SUFFIX``: give the suffix a writer that infers the format needs, ``.png``),
    which is then renamed over ``path``; on any exception it is removed.

    An existing file is replaced (readers see the old or the new content, never a
    mix) and keeps its permission bits; a new file gets ``0o666`` less the umask, as
    ``open(path, "w")`` would (:func:`file_mode`; the temporary file's own mode is 0600).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = file_mode(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_write`), synced to disk."""
    def write(tmp: Path) -> None:
        with open(tmp, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    atomic_write(path, write)


def file_mode(path: str | Path) -> int:
    """The permission bits a file written (atomically) at ``path`` should get: those of
    the file it replaces, else ``0o666`` less the umask (what ``open(path, "w")`` gives).
    Apply them to a ``mkstemp`` file (created 0600) before renaming it over ``path``."""
    try:
        p = Path(path)
        if p.is_file():
            return p.stat().st_mode & 0o7777
    except OSError:
        pass
    return 0o666 & ~_umask()


def atomic_write_json(path: str | Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(to_jsonable(data), indent=2, sort_keys=False) + "\n")


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _probe_writable(path: Path, arg: str) -> None:
    """Raise ValueError unless a file can be created where ``path`` would go.

    The check creates and removes a temporary folder in the nearest existing
    ancestor (as root, permission bits do not stop writes; a read-only or
    virtual file system still does), so it answers what the write itself would.
    """
    base = _nearest_existing(path)
    if base == path.absolute() and base.is_file():  # an existing output file: replaced
        base = base.parent
    if not base.is_dir():
        raise ValueError(f"{arg} {path}: {base} is a file, not a folder; choose a path in "
                         f"a folder")
    try:
        probe = Path(tempfile.mkdtemp(dir=base, prefix=".coopnav-probe-"))
        probe.rmdir()
    except OSError as e:
        raise ValueError(f"{arg} {path}: cannot write in {base} ({e.strerror or e}); "
                         f"choose a writable folder") from None


def check_output_dir(path: str | Path, arg: str = "--out", replace: bool = True) -> Path:
    """Check, before any work, that ``path`` can receive a run's output folder.

    Parameters
    ----------
    path : str or Path
        The folder to be written.
    arg : str
        How to name it in the message (a command-line option).
    replace : bool
        The folder is published whole by :class:`OutputDir`: an existing,
        non-empty folder must be a previous coopnav output (it is replaced).
        False: files are added to it (a resumable sweep).

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        One line naming ``arg``, the path and what is wrong.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{arg} {path}: is an existing file, expected a folder (a new or "
                         f"existing folder)")
    if replace and path.is_dir() and any(path.iterdir()) and not (
            (path / MARKER).exists() or (path / "run.json").exists()):  # run.json: older runs
        raise ValueError(f"{arg} {path}: the folder exists and was not written by coopnav "
                         f"(no {MARKER}); its content would be replaced: choose a new or "
                         f"empty folder")
    _probe_writable(path, arg)
    return path


def check_output_file(path: str | Path, arg: str = "--out") -> Path:
    """Check, before any work, that a file can be written (atomically) at ``path``;
    an existing file there is fine (the write replaces it).

    Raises
    ------
    ValueError
        ``path`` is an existing folder, its parent is a file, or the parent
        cannot be written.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{arg} {path}: is an existing folder, expected a file name")
    _probe_writable(path, arg)
    return path


class OutputDir:
    """Stage files, then publish the folder as a whole.

    >>> with OutputDir("results/table1") as out:          # doctest: +SKIP
    ...     out.write_json("table1.json", {...})
    ...     fig.savefig(out.path("table1.png"))

    On success the staging folder is renamed to ``target`` (a previous
    ``target`` is moved aside, then deleted); on any exception nothing changes.
    """

    def __init__(self, target: str | Path):
        self.target = Path(target)
        self._stage: Path | None = None

    def __enter__(self) -> OutputDir:
        check_output_dir(self.target, "output folder")
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self._stage = Path(tempfile.mkdtemp(dir=self.target.parent,
                                            prefix=f".{self.target.name}.staging-"))
        return self

    def path(self, name: str) -> Path:
        """Where to write ``name`` while staging."""
        assert self._stage is not None, "use OutputDir in a with block"
        p = self._stage / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def write_text(self, name: str, text: str) -> None:
        self.path(name).write_text(text)

    def write_json(self, name: str, data: Any) -> None:
        self.write_text(name, json.dumps(to_jsonable(data), indent=2) + "\n")

    def __exit__(self, exc_type, exc, tb) -> None:
        stage = self._stage
        old: Path | None = None
        try:
            if exc_type is None:
                (stage / MARKER).write_text("published by coopnav: this folder is replaced "
                                            "as a whole by the next run writing here\n")
                os.chmod(stage, 0o777 & ~_umask())  # mkdtemp's 0700 -> a normal folder
                if self.target.exists():
                    check_output_dir(self.target, "output folder")  # still ours to replace
                    old = Path(tempfile.mkdtemp(dir=self.target.parent,
                                                prefix=f".{self.target.name}.old-"))
                    os.replace(self.target, old / "previous")
                try:
                    os.replace(stage, self.target)
                except BaseException:
                    if old is not None:  # put the previous run back
                        os.replace(old / "previous", self.target)
                    raise
        finally:
            shutil.rmtree(stage, ignore_errors=True)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)


def _umask() -> int:
    """The process's umask (read from ``/proc`` where it can be, without changing it)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_markers(path: str | Path, markers: tuple[str, str], arg: str) -> None:
    """ValueError (naming ``arg``) unless ``path`` is a file holding both ``markers``."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{arg} {p}: no such file (it must hold {markers[0]} ... "
                         f"{markers[1]} markers)")
    text = p.read_text()
    if markers[0] not in text or markers[1] not in text:
        raise ValueError(f"{arg} {p}: has no {markers[0]} ... {markers[1]} markers")


def write_between(path: str | Path, markers: tuple[str, str], body: str) -> None:
    """Replace the text between ``markers`` in ``path`` with ``body`` (atomically)."""
    start, end = markers
    check_markers(path, markers, "file")
    text = Path(path).read_text()
    block = f"{start}\n{body.strip()}\n{end}"
    atomic_write_text(path, re.sub(re.escape(start) + ".*?" + re.escape(end),
                                   lambda m: block, text, count=1, flags=re.S))
