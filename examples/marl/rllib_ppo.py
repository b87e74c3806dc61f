"""PPO from RLlib (new API stack) on a coopnav task: one module for the CAUV, one shared by
the FAUVs, RLlib's action-masking module, the team return reported once.

    PYTHONPATH=$PWD python examples/marl/rllib_ppo.py --task coopnav/Paper-v1 --iterations 5

On a Ray cluster, start the head (``ray start --head``) and the workers
(``ray start --address HEAD_IP:6379``) with coopnav installed on every node, then run the
same script on the head with ``--address auto --env-runners 16``: the env runners spread
over the cluster's CPUs, the learner stays on the driver.

RLlib pins gymnasium (``ray[rllib]`` 2.61: gymnasium 1.2.2), so install it in an env of
its own: ``pip install torch==2.13.0 "ray[rllib]==2.61.0"`` and coopnav.
"""

from __future__ import annotations

import argparse
import json


def build_config(task: str, env_runners: int = 0, batch: int = 2000, minibatch: int = 500,
                 epochs: int = 4, lr: float = 3e-4, seed: int = 0):
    """The PPOConfig: two modules (``cauv``, ``fauv``) with action masking."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.rllib.examples.rl_modules.classes.action_masking_rlm import (
        ActionMaskingTorchRLModule,
    )

    from coopnav_env.integrations.rllib import CoopNavRLlibEnv, policy_mapping_fn

    module = RLModuleSpec(module_class=ActionMaskingTorchRLModule,
                          model_config={"head_fcnet_hiddens": [64, 64]})
    return (
        PPOConfig()
        .environment(CoopNavRLlibEnv, env_config={"task": task})
        .env_runners(num_env_runners=env_runners)
        .multi_agent(policies={"cauv", "fauv"}, policy_mapping_fn=policy_mapping_fn)
        .rl_module(rl_module_spec=MultiRLModuleSpec(
            rl_module_specs={"cauv": module, "fauv": module}))
        .training(train_batch_size_per_learner=batch, minibatch_size=minibatch,
                  num_epochs=epochs, lr=lr)
        .debugging(seed=seed)
    )


def main(argv: list[str] | None = None) -> list[dict]:
    import ray

    from coopnav_env.tasks import task_ids

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="coopnav/Paper-v1", choices=task_ids())
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--batch", type=int, default=2000, help="agent steps per iteration")
    ap.add_argument("--env-runners", type=int, default=0)
    ap.add_argument("--address", default=None, help="a Ray cluster ('auto'); default: local")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.iterations < 1 or args.batch < 1 or args.env_runners < 0:
        ap.error("--iterations and --batch must be positive, --env-runners >= 0")
    ray.init(address=args.address, include_dashboard=False, ignore_reinit_error=True,
             log_to_driver=False)
    algo = build_config(args.task, args.env_runners, args.batch,
                        minibatch=min(500, args.batch), seed=args.seed).build_algo()
    rows = []
    try:
        for i in range(args.iterations):
            res = algo.train()
            env = res.get("env_runners", {})
            row = {"iteration": i + 1,
                   "team_return_mean": env.get("episode_return_mean"),
                   "episode_len_mean": env.get("episode_len_mean"),
                   "agent_steps": res.get("num_agent_steps_sampled_lifetime")}
            rows.append(row)
            print(json.dumps(row))
    finally:
        algo.stop()
    return rows


if __name__ == "__main__":
    main()
