"""numba's on-disk cache lives outside the package directories.

An installed package whose kernels cached into ``site-packages/estimators/__pycache__``
left those files behind when ``pip install -e .`` uninstalled it, and the leftover
``site-packages/estimators`` folder then shadowed the checkout as an empty namespace
package (``ImportError: cannot import name 'available' from 'estimators'``). The caches
go to a per-user folder instead (:func:`coopnav_kernels.cache_dir`).
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from numba.core.registry import CPUDispatcher

import coopnav_kernels

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("coopnav_kernels", "estimators", "coopnav_env")


def _dispatchers() -> list:
    """Every numba dispatcher (kernels and their parallel twins) of the packages."""
    found = []
    for top in PACKAGES:
        pkg = importlib.import_module(top)
        mods = [pkg]
        for m in pkgutil.walk_packages(pkg.__path__, f"{top}."):
            if m.name.endswith("__main__"):
                continue
            try:
                mods.append(importlib.import_module(m.name))
            except ModuleNotFoundError as e:  # an optional library's adapter (RLlib, ...)
                if e.name.split(".")[0] in PACKAGES:
                    raise
        for mod in mods:
            for obj in vars(mod).values():
                if isinstance(obj, coopnav_kernels.BatchKernel):
                    found += [obj.kernel, obj.twin]
                elif isinstance(obj, CPUDispatcher):
                    found.append(obj)
    return found


def test_every_kernel_caches_outside_the_package_directories():
    kernels = _dispatchers()
    assert len(kernels) > 40
    cache = Path(coopnav_kernels.cache_dir()).resolve()
    for k in kernels:
        path = Path(k.stats.cache_path).resolve()
        assert cache in path.parents, (k.py_func.__qualname__, path)
        for top in PACKAGES:  # never beside the sources
            assert (ROOT / top) not in path.parents and path != ROOT / top


def test_a_fresh_process_caches_in_the_per_user_folder(tmp_path):
    """No NUMBA_CACHE_DIR: a kernel compiled by a new process lands under
    ``$XDG_CACHE_HOME/coopnav/numba``, and no cache file appears beside the sources."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(XDG_CACHE_HOME=str(tmp_path), PYTHONPATH=str(ROOT))
    start = time.time() - 1.0
    code = ("from estimators.models import wrap1; import coopnav_kernels; "
            "print(wrap1(4.0)); print(coopnav_kernels.cache_dir())")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, cwd=tmp_path, check=True).stdout.split()
    assert float(out[0]) == 4.0 - 2 * 3.141592653589793
    assert out[1] == str(tmp_path / "coopnav" / "numba")
    index = list((tmp_path / "coopnav" / "numba").glob("estimators_*/motion.wrap1-*.nbi"))
    assert len(index) == 1 and index[0].stat().st_mtime >= start
    for top in PACKAGES:
        fresh = [p for p in (ROOT / top).rglob("*.nb[ic]") if p.stat().st_mtime >= start]
        assert not fresh, fresh


def test_numba_cache_dir_wins(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "mine"), PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", "import coopnav_kernels as k; "
                          "print(k.cache_dir())"], env=env, capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == str(tmp_path / "mine")


def test_install_run_uninstall_leaves_no_package_folder(tmp_path):
    """The README's first command, then the uninstall that ``pip install -e`` does: a
    non-editable install into a fresh venv (sharing this interpreter's packages), a kernel
    compiled from it, ``pip uninstall``. No cache file lands in ``site-packages``, and no
    ``site-packages/estimators`` is left to shadow a checkout."""
    import shutil

    src = tmp_path / "src"  # a copy of the tree: the build writes beside its sources
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for top in (*PACKAGES, "agents"):
        shutil.copytree(ROOT / top, src / top,
                        ignore=shutil.ignore_patterns("__pycache__", "*.nb[ic]"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", "--system-site-packages",
                    str(venv)], check=True)
    py = str(venv / ("Scripts" if sys.platform == "win32" else "bin") / "python")
    pip = [sys.executable, "-m", "pip", "--python", py, "-q", "--disable-pip-version-check"]
    # without PYTHONPATH: a checkout on it (with the egg-info of an editable install) would
    # be the "coopnav" that pip finds and uninstalls
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
    subprocess.run(pip + ["install", "--no-deps", "--no-build-isolation", str(src)],
                   check=True, capture_output=True, env=env, cwd=tmp_path)
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    site = Path(subprocess.run([py, "-c", "import estimators, os; print(os.path.dirname("
                                "os.path.dirname(estimators.__file__)))"], cwd=tmp_path,
                               env=env, check=True, capture_output=True, text=True
                               ).stdout.strip())
    assert site != ROOT and (site / "estimators" / "models.py").is_file()
    assert (site / "coopnav_env" / "warm_kernels.json").is_file()  # the warming's plan
    subprocess.run([py, "-c", "from estimators.models import wrap1; wrap1(1.0)"], env=env,
                   cwd=tmp_path, check=True)
    assert list((tmp_path / "cache" / "coopnav" / "numba").rglob("motion.wrap1-*.nbi"))
    assert not [p for top in PACKAGES for p in (site / top).rglob("*.nb[ic]")]
    subprocess.run(pip + ["uninstall", "-y", "coopnav"], check=True, capture_output=True,
                   env=env, cwd=tmp_path)
    assert not [top for top in (*PACKAGES, "agents") if (site / top).exists()]


class _FakeProcess:
    started: list = []

    def __init__(self, cmd, **kw):
        self.cmd, self.kw, self.stopped = cmd, kw, False
        _FakeProcess.started.append(self)

    def poll(self):
        return None

    def terminate(self):
        self.stopped = True

    def wait(self, timeout=None):
        return 0


def test_a_cold_first_run_of_reproduce_compiles_in_a_second_process(monkeypatch, tmp_path):
    """The warming process starts beside Table I's default run on a cold cache and is
    stopped (and reaped) when the command ends; never on a warm cache, for a run whose
    kernels are not recorded (other rows, other commands), on one CPU or with
    COOPNAV_WARM=0; on a busy machine too, in a session of its own (its own CPU share)."""
    from coopnav_env import warm
    from coopnav_env.cli import main

    monkeypatch.setattr(warm.subprocess, "Popen", _FakeProcess)
    met = []
    monkeypatch.setattr(warm, "meet", lambda process, key: met.append((process, key)))
    monkeypatch.setattr(coopnav_kernels, "kernels_cached", lambda: False)
    monkeypatch.setattr(warm.os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.delenv("COOPNAV_WARM", raising=False)
    _FakeProcess.started.clear()
    args = ["reproduce", "table1", "--runs", "2", "--quiet", "--out"]
    assert main(args + [str(tmp_path / "a")]) == 0
    (p,) = _FakeProcess.started
    assert p.cmd[1:] == ["-m", "coopnav_env.warm", "reproduce table1", p.claims] and p.stopped
    assert met == [(p, "reproduce table1")] and not Path(p.claims).exists()  # removed
    assert main([*args[:4], "--estimators", "alg1", "--out", str(tmp_path / "c")]) == 0
    monkeypatch.setattr(coopnav_kernels, "kernels_cached", lambda: True)
    assert main(args + [str(tmp_path / "b")]) == 0
    assert len(_FakeProcess.started) == 1  # other rows; a warm cache: nothing to compile
    assert warm.start("evaluate") is None and warm.start("consistency") is None

    def table1():
        warm.plan("reproduce", "reproduce table1")
        return warm.start("reproduce")

    monkeypatch.setenv("COOPNAV_WARM", "0")
    assert table1() is None
    monkeypatch.delenv("COOPNAV_WARM")
    monkeypatch.setattr(warm.os, "sched_getaffinity", lambda pid: {0})
    assert table1() is None and len(_FakeProcess.started) == 1  # one CPU
    monkeypatch.setattr(warm.os, "sched_getaffinity", lambda pid: {0, 1})
    q = table1()
    assert q is not None and len(_FakeProcess.started) == 2 and q.kw["start_new_session"]


def test_an_interrupt_while_compiling_stops_the_warming_process(monkeypatch):
    """Ctrl-C while the command compiles beside the warming process (in a session of its
    own, so the terminal's SIGINT does not reach it) stops it and removes its claims."""
    from coopnav_env import warm

    monkeypatch.setattr(warm.subprocess, "Popen", _FakeProcess)
    monkeypatch.setattr(warm.os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.delenv("COOPNAV_WARM", raising=False)

    def interrupted(process, key):
        raise KeyboardInterrupt

    monkeypatch.setattr(warm, "meet", interrupted)
    _FakeProcess.started.clear()
    warm.plan("reproduce", "reproduce table1")
    with pytest.raises(KeyboardInterrupt):
        warm.start("reproduce")
    (p,) = _FakeProcess.started
    assert p.stopped and not Path(p.claims).exists()


_COMPILES = """
import sys
from numba.core import event
from coopnav_env.cli import main
seen = []
class L(event.Listener):
    def on_start(self, ev):
        seen.append(ev.data["dispatcher"].py_func.__qualname__)
    def on_end(self, ev):
        pass
event.register("numba:compile", L())
assert main(sys.argv[1:]) == 0
print(",".join(seen))
"""


def test_the_warming_process_caches_the_kernels_the_command_loads(tmp_path, monkeypatch):
    """Started (as by the CLI) from a folder that holds another copy of the packages (a
    clone's root, beside an installed package), it imports the command's copy and
    compiles the recorded kernels into the cache folder the command reads: after it, Table
    I's default run compiles nothing. (A kernel change that alters what the command
    compiles fails here: re-record with ``benchmarks/first_run_profile.py --plan``.)"""
    from coopnav_env import warm
    from estimators.models import wrap1

    clone = tmp_path / "clone"
    for pkg in ("coopnav_env", "estimators"):
        (clone / pkg).mkdir(parents=True)
        (clone / pkg / "__init__.py").write_text("raise SystemExit(3)\n")
    monkeypatch.chdir(clone)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("COOPNAV_WARM", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    monkeypatch.setattr(warm.os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.setattr(warm, "meet", lambda process, key: None)  # all in the second process
    warm.plan("reproduce", "reproduce table1")
    p = warm.start("reproduce")
    assert p.args[3:] == ["reproduce table1", p.claims] and p.wait(timeout=900) == 0
    assert sorted(map(int, os.listdir(p.claims))) == list(range(len(warm.kernels(p.args[3]))))
    warm.stop(p)
    cache = tmp_path / "coopnav" / "numba"
    assert (cache / Path(wrap1.stats.cache_path).name).is_dir()  # the command's folder
    assert list(cache.glob("estimators_*/ekf._joseph_kernel-*.nbi"))
    assert list(cache.glob("coopnav_env_*/world.*.nbi"))  # the world's kernels too
    run = subprocess.run([sys.executable, "-c", _COMPILES, "reproduce", "table1", "--runs",
                          "2", "--quiet", "--out", str(tmp_path / "t1")], cwd=ROOT,
                         capture_output=True, text=True, timeout=900,
                         env={**os.environ, "COOPNAV_WARM": "0"})
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines()[-1] == ""  # no kernel compiled


def test_the_two_processes_compile_each_kernel_once(tmp_path, monkeypatch):
    """Each side claims a kernel before it compiles it and skips those the other has
    claimed; an entry the code no longer has is skipped."""
    from numba.core import types

    from coopnav_env import warm
    from estimators.motion import wrap1

    plans = tmp_path / "plans.json"
    plans.write_text('{"run": [["estimators.motion.wrap1", "(float64,)"], '
                     '["estimators.motion.wrap1", "(int32,)"], '
                     '["estimators.motion.gone", "(float64,)"]]}')
    monkeypatch.setattr(warm, "PLANS", plans)
    claims = tmp_path / "claims"
    claims.mkdir()
    (claims / "1").touch()  # the other process has the second one
    warm._compile("run", str(claims))
    assert sorted(os.listdir(claims)) == ["0", "1", "2"]
    assert (types.float64,) in wrap1.overloads and (types.int32,) not in wrap1.overloads
    for f in claims.iterdir():
        f.unlink()
    (claims / "0").touch()
    assert warm.main(["run", str(claims)]) == 0
    assert sorted(os.listdir(claims)) == ["0", "1", "2"] and (types.int32,) in wrap1.overloads
    assert warm.kernels("no such run") == []
