"""``coopnav suite``: every reference policy on every task, in resumable chunks, on local
processes or Ray, with normalized scores (:mod:`agents.suite`).

Writes ``OUT/<Name>-v<version>.json`` per task, ``OUT/suite.md`` (the tables) and
``OUT/chunks/`` (one file per finished chunk: run the same command again and only
the missing chunks are computed). On request: the task reference files
(``--write-references``), the docs page's tables (``--docs FILE``, between its
``<!-- suite-tables -->`` markers), the README's headline table (``--readme FILE``,
``<!-- suite-headline -->``) and one picture per task (``--figures DIR``).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from coopnav_env.commands.common import nonneg_int, positive_int, show_progress

NAME = "suite"
OUT_KIND = "dir-add"
#: a folder one of these creates is removed again when the command fails leaving it empty
OUTPUT_ARGS = ("out", "figures", "write_references")
HELP = ("run the task suite (every reference policy on every task) in chunks on local "
        "processes or Ray, with normalized scores; resumable")
DESCRIPTION = (HELP + ". Finished chunks are kept in OUT/chunks and not recomputed when the "
               "same command runs again.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..seeds import EVAL_SEED
    from ..suite import REFERENCE_POLICIES

    p.add_argument("--tasks", nargs="+", default=None, metavar="ID",
                   help="task ids (default: the suite, coopnav tasks)")
    p.add_argument("--policies", nargs="+", default=list(REFERENCE_POLICIES), metavar="NAME",
                   help="registered policies or model .zip paths (default: "
                        f"{' '.join(REFERENCE_POLICIES)})")
    p.add_argument("--extra-policies", nargs="+", default=[], metavar="NAME",
                   help="more policies after --policies: your registered policy (see "
                        "--import), a model .zip, pretrained, pretrained-decentralized")
    p.add_argument("--import", dest="imports", nargs="+", default=[], metavar="MODULE",
                   help="modules to import first in every worker (where your "
                        "register_policy calls are)")
    p.add_argument("--episodes", type=positive_int, default=100,
                   help="episodes per task and policy (default 100)")
    p.add_argument("--seed", type=nonneg_int, default=EVAL_SEED,
                   help="first episode seed (default 10**9, disjoint from training seeds)")
    p.add_argument("--policy-seed", type=nonneg_int, default=0,
                   help="every policy's own seed (default 0)")
    p.add_argument("--chunk-episodes", type=positive_int, default=25,
                   help="episodes per chunk: the unit of work and of resume (default 25)")
    p.add_argument("--n-envs", type=positive_int, default=100,
                   help="copies simulated at once within a chunk (default 100, at most "
                        "--chunk-episodes)")
    p.add_argument("--mission-time", type=float, default=None, metavar="SECONDS",
                   help="shorten every task's episodes (a smoke test; no scores then)")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes / Ray CPUs (default: all cores)")
    p.add_argument("--out", default="results/task_suite", metavar="DIR",
                   help="output folder (default results/task_suite)")
    p.add_argument("--redo", action="store_true",
                   help="recompute this command's chunks even where OUT/chunks has them")
    p.add_argument("--write-references", nargs="?", const="", default=None, metavar="DIR",
                   help="write each task's reference file (default DIR: the package's "
                        "coopnav_env/tasks/references); needs round_robin, fig8, periodic "
                        "and privileged")
    p.add_argument("--docs", default=None, metavar="FILE",
                   help="write the full tables into FILE between its <!-- suite-tables --> "
                        "markers (docs/results/suite.md)")
    p.add_argument("--readme", default=None, metavar="FILE",
                   help="write the headline table into FILE between its "
                        "<!-- suite-headline --> markers")
    p.add_argument("--figures", default=None, metavar="DIR",
                   help="draw task_<name>.png per task here (linked from --docs)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _spec(args: argparse.Namespace):
    from coopnav_env.tasks import get_task, suite_tasks

    from ..suite import REFERENCE_INPUTS, SuiteSpec

    tasks = [get_task(t).id for t in args.tasks] if args.tasks else \
        [t.id for t in suite_tasks()]
    policies = [os.path.abspath(p) if p.endswith(".zip") else p
                for p in [*args.policies, *args.extra_policies]]
    if args.mission_time is not None and not (args.mission_time > 0 and
                                              math.isfinite(args.mission_time)):
        raise ValueError(f"--mission-time must be a positive number of seconds, got "
                         f"{args.mission_time:g}")
    if args.write_references is not None:
        missing = [n for n in REFERENCE_INPUTS if n not in policies]
        if missing:
            raise ValueError(f"--write-references needs the policies {', '.join(missing)} "
                             f"too (the best fixed schedule and the privileged reference)")
        if args.mission_time is not None:
            raise ValueError("--write-references with --mission-time: the references hold "
                             "for the tasks' own missions only")
    return SuiteSpec(tasks=tuple(tasks), policies=tuple(policies), episodes=args.episodes,
                     seed=args.seed, policy_seed=args.policy_seed,
                     chunk_episodes=args.chunk_episodes,
                     n_envs=min(args.n_envs, args.chunk_episodes),
                     mission_time=args.mission_time, imports=tuple(args.imports))


def _check_outputs(args: argparse.Namespace) -> None:
    from coopnav_env.io import check_output_dir

    from ..suite_tables import DOCS_MARKERS, README_MARKERS, check_markers

    if args.docs:
        check_markers(args.docs, DOCS_MARKERS, "--docs")
    if args.readme:
        check_markers(args.readme, README_MARKERS, "--readme")
    if args.figures:
        check_output_dir(args.figures, "--figures", replace=False)
    if args.write_references:
        check_output_dir(args.write_references, "--write-references", replace=False)


def check(args: argparse.Namespace) -> None:
    """The CLI's check phase: tasks, policies, sizes, every output (``--docs``,
    ``--readme``, ``--figures``, ``--write-references``) and the backend, before any output
    exists; the spec is kept on ``args`` for :func:`run`."""
    from coopnav_env.sweep import check_backend

    from ..suite import validate_spec

    args.spec = _spec(args)
    _check_outputs(args)
    check_backend(args.backend)
    validate_spec(args.spec)


def run(args: argparse.Namespace) -> int:
    from coopnav_env.io import atomic_write_text

    from .. import suite as S
    from .. import suite_tables as T

    if getattr(args, "spec", None) is None:  # called without the CLI's check phase
        check(args)
    spec = args.spec
    t0 = time.perf_counter()
    results = S.run_suite(spec, args.out, backend=args.backend, workers=args.workers,
                          progress=show_progress(args), redo=args.redo)
    refs = {tid: S.suite_references(tid, res, spec) for tid, res in results.items()}
    fig_dir = Path(args.figures) if args.figures else None
    if fig_dir is not None:
        fig_dir.mkdir(parents=True, exist_ok=True)
        from coopnav_env.tasks import get_task

        for tid in results:
            T.picture(tid, fig_dir / f"task_{get_task(tid).name.lower()}.png", spec.seed,
                      spec.policy_seed)
    body = T.suite_markdown(results, refs, fig_dir, None)
    atomic_write_text(Path(args.out) / "suite.md", body + "\n")
    if args.docs:
        T.write_between(args.docs, T.DOCS_MARKERS,
                        T.suite_markdown(results, refs, fig_dir, Path(args.docs).parent))
    if args.readme:
        T.write_between(args.readme, T.README_MARKERS, S.headline_markdown(results, refs, spec))
    written = []
    if args.write_references is not None:
        written = S.write_references(spec, results, args.write_references or None)
    print(body)
    print(f"\n{len(results)} tasks x {len(spec.policies)} policies x {spec.episodes} episodes "
          f"in {time.perf_counter() - t0:.0f} s ({args.backend}); tables in "
          f"{Path(args.out) / 'suite.md'}")
    for p in written:
        print(f"wrote {p}")
    for tid, r in refs.items():
        if args.write_references is not None and r is not None and not r.e_fixed > r.e_priv:
            print(f"coopnav: warning: {tid}: the privileged reference ({r.e_priv:.3f} m) does "
                  f"not beat {r.best_fixed} ({r.e_fixed:.3f} m) on these {r.episodes} episodes: "
                  f"its scores are undefined (more episodes?)", file=sys.stderr)
    return 0
