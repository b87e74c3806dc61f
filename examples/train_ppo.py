"""Train the PPO scheduler for the 20 %-below-Fig. 8 goal and check the goal on unseen seeds.

The goal: a trained policy lowers the CAUV's mean eq. 7 error by at least 20 %
against the Fig. 8 schedule with no more time at the surface, over 100 seeds
never used in training, trained on a 2-core machine in 15 minutes or less.

Settings: the env defaults (600 s missions, 5 s slots, surfacing and diving
10 s, estimator alg2) with the team's surfacing budget = Fig. 8's
(``surfacing_budget="fig8"``: 125 vehicle-seconds, the budget shield's bound;
Fig. 8 itself spends 124.5 s). PPO on 64 batched copies, warm-started by
behaviour cloning of the information-greedy heuristic, with a difference
reward against periodic surfacing on the same seeds (variance reduction).
Equivalent command line::

    coopnav train --algo ppo --estimator alg2 --timesteps 2700000 --out runs/ppo_goal \\
        --seed 0 --n-envs 64 --reference periodic --warm-start greedy \\
        --learning-rate 1e-4 --ent-coef 0.001

Run (``--resume`` continues an interrupted run)::

    PYTHONPATH=$PWD python examples/train_ppo.py --out runs/ppo_goal [--timesteps 2700000]
"""

from __future__ import annotations

import argparse
import json
import os

from agents import EVAL_SEED, evaluate_policy, make_policy
from agents.evaluation import format_table, paired_change
from agents.learned.config import TrainConfig
from agents.learned.run import train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/ppo_goal")
    ap.add_argument("--timesteps", type=int, default=2_700_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args()

    cfg = TrainConfig(timesteps=args.timesteps, out=args.out, estimator="alg2", seed=args.seed,
                      n_envs=64, surfacing_budget="fig8", reference="periodic",
                      warm_start="greedy", learning_rate=1e-4, ent_coef=0.001,
                      env_kwargs={"reward_mode": "error", "surfacing_cost": 0.01})
    res = train(cfg, resume=args.resume, progress=True)
    print(f"trained {res.timesteps} steps in {res.wall_seconds:.0f} s "
          f"(load average now {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")

    meta = json.loads(res.model_path.with_suffix(".json").read_text())
    kw = meta["env_arguments"]
    kw = {"estimator": kw["estimator"], "surfacing_budget": kw["surfacing_budget"]}
    results = []
    for name in ("fig8", "greedy", str(res.model_path)):
        pol = make_policy(name, kw, seed=EVAL_SEED)
        results.append(evaluate_policy(pol, episodes=args.episodes, seed=EVAL_SEED,
                                       env_kwargs=kw, name=name))
    print(format_table(results, baseline="fig8"))
    fig8, greedy, ppo = results
    change, ci = paired_change(ppo, fig8)
    vs_greedy, ci_g = paired_change(ppo, greedy)
    no_more = ppo.per_episode["surfacing_seconds"].max() <= \
        fig8.per_episode["surfacing_seconds"].min() + 1e-9
    met = change <= -20.0 and no_more and res.wall_seconds <= 900.0
    print(f"\nPPO vs fig8: CAUV error {change:+.1f} ± {ci:.1f} % (goal <= -20 %), surfacing "
          f"{ppo.mean('surfacing_seconds'):.1f} s vs {fig8.mean('surfacing_seconds'):.1f} s "
          f"({'no more' if no_more else 'MORE'}), training {res.wall_seconds:.0f} s "
          f"(goal <= 900 s): goal {'MET' if met else 'NOT met'}")
    print(f"PPO vs greedy: CAUV error {vs_greedy:+.1f} ± {ci_g:.1f} %")


if __name__ == "__main__":
    main()
