"""An ensemble of learned students: their logits averaged, measured against its members.

Each member is a model file of the same task and input (the same advice features); the
ensemble's decision is that of one :class:`~agents.learned.policy.ModelPolicy` whose
network logits are the mean of every member's (per action component), then decoded by
the mode and passed through the surfacing events and the budget shield as any model's.
Every policy plays the same seeds (default: 300 from 10**9, the table's test seeds), and
the ensemble is compared with each member, greedy and (optionally) the shipped model,
paired per episode, with 95 % CIs::

    python benchmarks/learned_ensemble.py --task coopnav/LongCycle-v1 \\
        --members runs/a/checkpoints/step_X.zip runs/b/checkpoints/step_Y.zip --shipped

Writes ``--out`` (JSON, atomic) with every policy's per-episode errors.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

import coopnav_env  # noqa: F401  (registers the tasks)
from agents import EVAL_SEED, evaluate_policy, make_policy
from agents.learned.artifacts import load_policy, pretrained_path
from agents.learned.pipeline import decode, network_logits
from agents.learned.policy import ModelPolicy
from coopnav_env.io import atomic_write_json
from coopnav_env.metrics import ci95


class EnsemblePolicy(ModelPolicy):
    """The first member's policy (its pipeline: advice, events, shield) deciding by the
    mode of the members' averaged logits."""

    def __init__(self, members: list[ModelPolicy]) -> None:
        first = members[0]
        if any(m.pipeline.extra != first.pipeline.extra for m in members):
            raise ValueError("the members must read the same input (the same advice)")
        self.__dict__.update(first.__dict__)
        self.members = members
        self.actions = "mode"
        self.name = f"ensemble of {len(members)}"

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        x = self.pipeline.augment(obs)  # once: the advisor keeps per-copy state
        per = [network_logits(m.model, x, threads=1) for m in self.members]
        logits = [np.mean([p[j] for p in per], axis=0) for j in range(len(per[0]))]
        return self.pipeline.apply(obs, decode(logits, obs, self.spec))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", required=True)
    ap.add_argument("--members", nargs="+", required=True, help="model zips (two or more)")
    ap.add_argument("--shipped", action="store_true", help="also the shipped central model")
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=EVAL_SEED)
    ap.add_argument("--out", default=None, help="JSON file of the per-episode errors")
    args = ap.parse_args()
    if len(args.members) < 2 or args.episodes < 2:
        raise SystemExit("--members needs two or more models and --episodes two or more")
    kw = {"task": args.task}
    policies = {f"member {i + 1} ({Path(m).parent.parent.name}/{Path(m).name})":
                load_policy(m, env=kw, actions="mode") for i, m in enumerate(args.members)}
    policies["ensemble"] = EnsemblePolicy([load_policy(m, env=kw, actions="mode")
                                           for m in args.members])
    if args.shipped:
        policies["shipped"] = load_policy(pretrained_path(args.task), env=kw)
    policies["greedy"] = make_policy("greedy", kw)
    print(f"load average {os.getloadavg()[0]:.1f}; {args.episodes} seeds from {args.seed}")
    err = {}
    for name, pol in policies.items():
        r = evaluate_policy(pol, episodes=args.episodes, seed=args.seed, env_kwargs=kw,
                            n_envs=min(args.episodes, 100), name=name)
        err[name] = r.per_episode["cauv_error_m"]
        print(f"{name}: {r.mean('cauv_error_m'):.4f} ± {r.ci('cauv_error_m'):.4f} m, "
              f"{r.mean('surfacing_seconds'):.0f} veh-s surfacing", flush=True)
    print("\n| ensemble minus | difference (m) | in % of it |\n|---|---|---|")
    for name in err:
        if name != "ensemble":
            d = err["ensemble"] - err[name]
            print(f"| {name} | {d.mean():+.4f} ± {ci95(d):.4f} | "
                  f"{100 * d.mean() / err[name].mean():+.2f} ± "
                  f"{100 * ci95(d) / err[name].mean():.2f} |")
    if args.out:
        atomic_write_json(args.out, {"task": args.task, "seed": args.seed,
                                     "episodes": args.episodes, "members": args.members,
                                     "cauv_error_m": {k: v.tolist() for k, v in err.items()}})


if __name__ == "__main__":
    main()
