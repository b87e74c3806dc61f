"""The paper's fixed schedules as policies: Table I, Fig. 7, Fig. 8 and periodic surfacing.

Runs each schedule over the same seeded episodes of the PettingZoo/Gymnasium
environment (vector env, alg2 by default) and prints one Markdown table of the
CAUV and FAUV eq. 7 errors, time away from depth and reward (95 % CIs)::

    PYTHONPATH=$PWD python examples/fixed_schedules.py [--episodes 100] [--estimator alg2]

It also shows the one policy interface on a single PettingZoo episode.
"""

from __future__ import annotations

import argparse

from agents import EVAL_SEED, Fig8Schedule, evaluate_policy, make_policy
from agents.evaluation import format_table
from coopnav_env import parallel_env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=EVAL_SEED)
    ap.add_argument("--estimator", default="alg2")
    ap.add_argument("--surfacing-per-hour", type=float, default=750.0,
                    help="budget of the periodic schedule (vehicle-seconds per hour)")
    args = ap.parse_args()

    # one PettingZoo episode driven by a policy: {agent: obs} -> {agent: action}
    env = parallel_env(estimator=args.estimator)
    policy = Fig8Schedule(env, seed=0)
    obs, _ = env.reset(seed=args.seed)
    err = 0.0
    while env.agents:
        obs, rew, _, _, infos = env.step(policy.act(obs))
        err += infos["cauv"]["cauv_error_m"]  # truth: evaluation only, never a policy input
    print(f"one Fig. 8 episode (seed {args.seed}): CAUV eq. 7 error "
          f"{err / env.config.max_steps:.3f} m\n")

    kw = dict(estimator=args.estimator)
    results = []
    for name, extra in (("round_robin", {}), ("fig7", {}), ("fig8", {}),
                        ("periodic", {"surfacing_seconds_per_hour": args.surfacing_per_hour})):
        pol = make_policy(name, kw, **extra)  # the policy seed is its own (0)
        results.append(evaluate_policy(pol, episodes=args.episodes, seed=args.seed,
                                       env_kwargs=kw, name=name))
    print(format_table(results, baseline="fig8"))
    print(f"\n{args.episodes} episodes, seeds {args.seed}..{args.seed + args.episodes - 1}, "
          f"estimator {args.estimator}, env defaults (600 s, surfacing/diving 10 s)")


if __name__ == "__main__":
    main()
