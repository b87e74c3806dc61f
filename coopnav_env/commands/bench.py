"""``coopnav bench``: measured speed figures (see :mod:`coopnav_env.bench`)."""

from __future__ import annotations

import argparse
import json
import time

NAME = "bench"
OUT_KIND = "file"
HELP = "measure Table I, env, vector-env and PPO speed beside reference points"
DESCRIPTION = """Measure, in one run: Table I at paper size (400 runs x 300 s, every
estimator) against a per-run filterpy loop (prediction and Alg1, timed on a few
runs and extrapolated to 400); the PettingZoo env (one copy, random actions,
Alg2, 4 AUVs, 50 sub-steps a step) beside PettingZoo MPE simple_spread (N = 3)
when mpe2 is installed (and alternated with it); the vector env at B = 1, 64, 1024;
the native TorchRL env beside the vector env at B = 1024; and the share of SB3
PPO training time spent in the env. Takes about two minutes. With --planner it
measures instead the look-ahead planner's and the privileged reference's decision
time on every task (a few minutes; the section comes from the agents package)."""


#: where ``--docs`` writes the printout (the speed page holds them)
DOCS_MARKERS = ("<!-- bench-output -->", "<!-- /bench-output -->")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--quick", action="store_true", help="small sizes (seconds; for tests)")
    p.add_argument("--out", metavar="FILE", help="also write the JSON to FILE (atomically)")
    p.add_argument("--docs", metavar="FILE",
                   help="also write the printed figures into FILE, between its "
                        f"{DOCS_MARKERS[0]} and {DOCS_MARKERS[1]} markers "
                        "(docs/results/speed.md)")
    p.add_argument("--planner", action="store_true",
                   help="measure the planner's and the privileged reference's decision time "
                        "(ms) on every task instead of the default figures")


def check(args: argparse.Namespace) -> None:
    """``--docs``: a file with the markers, and only for the default figures."""
    from ..io import check_markers

    if args.docs is not None:
        if args.planner or args.json:
            raise ValueError("--docs writes the printed default figures: drop --docs, or "
                             "--planner and --json")
        check_markers(args.docs, DOCS_MARKERS, "--docs")


def run_section(name: str, args: argparse.Namespace) -> int:
    """A ``coopnav.bench`` entry-point section (``--planner``): its ``run(quick, progress)``
    result, printed by its ``lines(result)`` or as JSON."""
    import importlib

    from ..cli import declared_entry_points
    from ..io import atomic_write_json, to_jsonable

    module = declared_entry_points("coopnav.bench").get(name)
    if module is None:
        raise ValueError(f"--{name}: no 'coopnav.bench' entry point {name!r} is installed "
                         f"(it comes with the agents package)")
    section = importlib.import_module(module)
    r = section.run(quick=args.quick, progress=not args.json)
    if args.out:
        atomic_write_json(args.out, r)
    if args.json:
        print(json.dumps(to_jsonable(r)))
    else:
        print("\n".join(section.lines(r)))
    return 0


def run(args: argparse.Namespace) -> int:
    from ..bench import V1_TASK, run_all
    from ..io import atomic_write_json, to_jsonable

    if args.planner:
        return run_section("planner", args)
    r = run_all(quick=args.quick, progress=not args.json)
    if args.out:
        atomic_write_json(args.out, r)
    keys = ("table1_s", "filterpy_table1_s_extrapolated", "env_steps_per_s", "mpe_steps_per_s",
            "vector_env_steps_per_s", "ppo_env_time_fraction")
    if args.json:
        print(json.dumps(to_jsonable({k: r[k] for k in keys} | {"details": r})))
        return 0
    printed: list[str] = []

    def say(line: str) -> None:  # printed, and kept for --docs
        printed.append(line)
        print(line)

    m = r["machine"]
    full = not args.quick  # the targets are for the full sizes
    load = m.get("load_average_1min")
    say(f"machine: {m.get('cpu', '?')}, {m['cpus']} CPUs, Python {m['python']}, "
          f"numpy {m['numpy']}, {m.get('threads', 1)} coopnav threads"
          + ("" if load is None else f", load average {load:.2f}"))
    say(f"Table I ({r['table1_runs']} runs x 300 s, {r['table1_estimators']} estimators): "
        f"{r['table1_s']:.2f} s"
          + _target(r["table1_s"], 3.0, " s", higher=False, show=full))
    say(f"  filterpy per-run loop, prediction + Alg1 only, EXTRAPOLATED from "
          f"{r['filterpy']['runs_timed']} runs: {r['filterpy_table1_s_extrapolated']:.1f} s "
          f"-> {r['table1_speedup_vs_filterpy']:.0f}x"
          + _target(r["table1_speedup_vs_filterpy"], 150, "x", show=full))
    e = r["env"]
    say(f"PettingZoo env (1 copy, random actions, {e['estimator']}, {e['n_auvs']} AUVs, "
          f"{e['substeps_per_step']} sub-steps): {r['env_steps_per_s']:.0f} steps/s "
          f"({e['sim_seconds_per_wall_second']:.0f} simulated s per wall s)"
          + _target(r["env_steps_per_s"], 4000, " steps/s", show=full))
    mpe = r["mpe_steps_per_s"]
    say("  MPE simple_spread (N = 3): " + (f"{mpe:.0f} steps/s (reference, same run)"
                                             if mpe is not None
                                             else r.get("mpe_note", "skipped")))
    for key, name in (("env_vs_mpe", "env"), ("env_vs_mpe_v1", V1_TASK)):
        em = r.get(key)
        if em is not None:
            say(f"  alternated in one run: {name} / MPE = "
                + ", ".join(f"{x:.2f}x" for x in em["ratios"])
                + _target(em["median_ratio"], 1.2, "x (median)", show=full))
    vec = r["vector_env_steps_per_s"]
    say("vector env: " + ", ".join(f"B = {b}: {v:.0f} env steps/s" for b, v in vec.items())
          + (_target(vec["1024"], 50000, " env steps/s at B = 1024", show=full)
             if "1024" in vec else ""))
    t = r.get("torchrl_env")
    say("TorchRL env (native, batched): " + (
        f"{t['torchrl_env_steps_per_s']:.0f} env steps/s at B = {t['B']} against the vector "
        f"env's {t['vector_env_steps_per_s']:.0f} alternated in one run: {100 * t['ratio']:.0f} %"
        + _target(100 * t["ratio"], 50, " % of the vector env", show=full)
        if t is not None else "skipped (torchrl is not installed: pip install 'coopnav[marl]')"))
    f = r["ppo_env_time_fraction"]
    say("SB3 PPO: env share of training time " + (
        f"{100 * f:.1f} % ({r['ppo']['timesteps']} timesteps, {r['ppo']['n_envs']} envs, "
        f"{r['ppo']['wall_s']:.1f} s)" + _target(100 * f, 10, " %", higher=False, show=full)
        if f is not None else r.get("ppo_note", "skipped")))
    fl = r.get("noise_floor")
    if fl is not None:
        p = r["ppo"]
        say(f"  per env step and copy: {p['env_us_per_step']:.1f} us in the env, "
              f"{p['non_env_us_per_step']:.1f} us in PPO itself, so 10 % would leave the env "
              f"{p['env_budget_us_per_step_at_10pct']:.1f} us; before any estimator runs, its "
              f"odometry noise ({fl['draws_per_copy_step']} normals, {fl['ns_per_draw']:.1f} ns "
              f"each) takes {fl['draws_us_per_copy_step']:.1f} us and the measured-control "
              f"chain {fl['chain_us_per_copy_step']:.1f} us (floor of the share: "
              f"{100 * fl['ppo_env_time_fraction_floor']:.1f} %)")
    if args.docs is not None:
        from ..io import write_between

        when = time.strftime("%Y-%m-%d", time.gmtime())
        write_between(args.docs, DOCS_MARKERS,
                      f"`coopnav bench{' --quick' if args.quick else ''}` on {when}:\n\n"
                      "```text\n" + "\n".join(printed) + "\n```")
    return 0


def _target(value: float, target: float, unit: str, higher: bool = True,
            show: bool = True) -> str:
    """'  [target >= 4000 steps/s: met]' beside a measured figure (empty if not ``show``)."""
    if not show:
        return ""
    ok = value >= target if higher else value <= target
    op = ">=" if higher else "<="
    return f"  [target {op} {target:g}{unit}: {'met' if ok else 'NOT met'}]"
