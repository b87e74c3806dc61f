"""Train MAPPO or IPPO with BenchMARL on a coopnav task, then evaluate on held-out seeds.

    PYTHONPATH=$PWD python examples/marl/benchmarl_train.py --task coopnav/Paper-v1 \\
        --algorithm mappo --frames 300000 --out runs/marl

BenchMARL trains on the native batched TorchRL env (:mod:`coopnav_env.torchrl_env`,
``--n-envs`` copies in one world). Every iteration collects one episode per copy and
BenchMARL evaluates the policy (deterministic actions) on ``--eval-episodes`` fixed
episodes. Written to ``OUT/<task>_<algorithm>_s<seed>/``:

* ``curve.csv`` / ``curve.png``: the learning curve, frames and wall seconds against the
  evaluation episodes' CAUV error (m; the tasks' reward is minus the CAUV's error over the
  slot, so the eq. 7 error is minus the team return over the episode length);
* ``eval.json``: the trained policy on ``--test-episodes`` held-out seeds from 10**9
  (never used in training: BenchMARL seeds its training copies from ``--seed``),
  per-episode metrics beside greedy's on the same seeds (paired), both normalized task
  scores (:mod:`agents.scores`), the wall time and the load average
  (``baselines_table.py`` tabulates a folder of runs);
* BenchMARL's own folder (CSV logs, final checkpoint).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from marl_common import (  # noqa: E402
    BudgetSpent,
    TimeBudget,
    episode_json,
    evaluate_module,
    greedy_result,
    paired,
)

ALGORITHMS = ("mappo", "ippo")


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    from coopnav_env.tasks import task_ids

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="coopnav/Paper-v1", choices=task_ids())
    ap.add_argument("--algorithm", default="mappo", choices=ALGORITHMS)
    ap.add_argument("--minutes", type=float, default=None,
                    help="stop training after the first iteration that ends past this many "
                         "minutes of wall time (a budget on a shared machine; default: none)")
    ap.add_argument("--frames", type=int, default=300_000,
                    help="training frames (team steps of all copies)")
    ap.add_argument("--n-envs", type=int, default=64, help="copies collected in one world")
    ap.add_argument("--minibatch", type=int, default=2048)
    ap.add_argument("--epochs", type=int, default=4, help="passes over each batch")
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--eval-episodes", type=int, default=32)
    ap.add_argument("--test-episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("runs/marl"))
    args = ap.parse_args(argv)
    for k in ("frames", "n_envs", "minibatch", "epochs", "eval_episodes", "test_episodes"):
        if getattr(args, k) < 1:
            ap.error(f"--{k.replace('_', '-')} must be a positive integer")
    if not args.lr > 0:
        ap.error("--lr must be > 0")
    if args.minutes is not None and not args.minutes > 0:
        ap.error("--minutes must be > 0")
    return args


def build(args: argparse.Namespace, folder: Path):
    """The BenchMARL experiment of ``args`` (logging to ``folder``)."""
    from benchmarl.algorithms import IppoConfig, MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from coopnav_env.integrations.benchmarl import CoopNavTask, task_key
    from coopnav_env.tasks import get_task

    task = get_task(args.task)
    steps = int(round(task.mission_time / task.observation_time))
    per_batch = args.n_envs * steps
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = max(per_batch, args.frames // per_batch * per_batch)
    cfg.max_n_iters = None
    cfg.on_policy_n_envs_per_worker = args.n_envs
    cfg.on_policy_collected_frames_per_batch = per_batch
    cfg.on_policy_minibatch_size = min(args.minibatch, per_batch)
    cfg.on_policy_n_minibatch_iters = args.epochs
    cfg.lr = args.lr
    cfg.evaluation_interval = per_batch
    cfg.evaluation_episodes = args.eval_episodes
    cfg.evaluation_static = True
    cfg.render = False
    cfg.loggers = ["csv"]
    cfg.create_json = False
    cfg.save_folder = str(folder)
    cfg.checkpoint_at_end = True
    algo = (MappoConfig if args.algorithm == "mappo" else IppoConfig).get_from_yaml()
    member = CoopNavTask[task_key(task.id).upper()]
    callbacks = [] if args.minutes is None else [TimeBudget(60.0 * args.minutes)]
    exp = Experiment(task=member.get_from_yaml(), algorithm_config=algo,
                     model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=args.seed, config=cfg,
                     callbacks=callbacks)
    return exp, steps


def curve(exp_folder: Path, steps: int, out: Path, title: str) -> list[dict]:
    """The learning curve from BenchMARL's CSV logs: ``curve.csv`` and ``curve.png``."""
    scal = next(exp_folder.rglob("scalars"))

    def col(name: str) -> np.ndarray:
        f = scal / f"{name}.csv"
        return np.loadtxt(f, delimiter=",", ndmin=2)[:, 1] if f.exists() else np.zeros(0)

    ret = col("eval_cauv_reward_episode_reward_mean")
    frames = col("counters_total_frames")
    wall = col("timers_total_time")
    k = min(len(ret), len(frames), len(wall))
    rows = [{"frames": int(frames[i]), "wall_s": float(wall[i]),
             "eval_cauv_error_m": float(-ret[i] / steps)} for i in range(k)]
    tmp = out / "curve.csv.tmp"
    with open(tmp, "w") as f:
        f.write("frames,wall_s,eval_cauv_error_m\n")
        for r in rows:
            f.write(f"{r['frames']},{r['wall_s']:.2f},{r['eval_cauv_error_m']:.5f}\n")
    os.replace(tmp, out / "curve.csv")
    from coopnav_env.plotting import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([r["frames"] for r in rows], [r["eval_cauv_error_m"] for r in rows], "o-", ms=3)
    ax.set_xlabel("training frames (team steps)")
    ax.set_ylabel("CAUV eq. 7 error on the evaluation episodes (m)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "curve.tmp.png", dpi=100)
    plt.close(fig)
    os.replace(out / "curve.tmp.png", out / "curve.png")
    return rows


def main(argv: list[str] | None = None) -> dict:
    import torch

    torch.set_num_threads(1)  # tiny networks: more threads only contend with the simulator
    args = parse(argv)
    name = f"{args.task.split('/')[1]}_{args.algorithm}_s{args.seed}"
    out = args.out / name
    out.mkdir(parents=True, exist_ok=True)
    bench_dir = out / "benchmarl"
    bench_dir.mkdir(exist_ok=True)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    exp, steps = build(args, bench_dir)
    try:
        exp.run()
    except BudgetSpent:  # --minutes: the iterations logged so far are the run
        exp.close()
    train_s = time.perf_counter() - t0
    load1 = os.getloadavg()[0]
    rows = curve(Path(exp.folder_name), steps, out, f"{args.algorithm.upper()} on {args.task}")
    test_r = evaluate_module(exp.policy, args.task, args.test_episodes, name=args.algorithm)
    base_r = greedy_result(args.task, args.test_episodes)
    test, base = episode_json(test_r), episode_json(base_r)
    from agents.scores import score_fields

    test.update(score_fields(test_r))  # the normalized task score (None without references)
    base.update(score_fields(base_r))
    result = {"task": args.task, "algorithm": args.algorithm, "seed": args.seed,
              # frames trained: a --minutes stop discards the collection it interrupted
              "frames": rows[-1]["frames"] if rows else int(exp.total_frames),
              "train_wall_s": train_s, "minutes_budget": args.minutes,
              "load_average_1min": {"start": load0, "end": load1},
              "config": {k: (str(v) if isinstance(v, Path) else v)
                         for k, v in vars(args).items()},
              "curve": rows, "test": test, "greedy": base,
              "vs_greedy": paired(test_r, base_r)}
    tmp = out / "eval.json.tmp"
    tmp.write_text(json.dumps(result, indent=1))
    os.replace(tmp, out / "eval.json")
    v = result["vs_greedy"]
    print(f"{name}: {result['frames']} frames in {train_s / 60:.1f} min (load {load0:.1f}-"
          f"{load1:.1f}); test CAUV error {test['mean_cauv_error_m']:.3f} m, greedy "
          f"{base['mean_cauv_error_m']:.3f} m: {v['pct']:+.1f} +- {v['ci95_pct']:.1f} % "
          f"(paired over {args.test_episodes} seeds from 10**9)")
    return result


if __name__ == "__main__":
    main()
