"""Every coopnav suite task as a BenchMARL task, on the native batched TorchRL env.

BenchMARL (``pip install "coopnav[marl]"``) trains on the batched env
:class:`coopnav_env.torchrl_env.CoopNavTorchRLEnv` directly: ``num_envs`` copies in one
world, no per-copy wrapper. Groups ``cauv`` (1 agent, ``Discrete(n + 1)``) and ``fauv``
(``n`` agents, ``Discrete(2)``), masks in ``(group, "action_mask")``, the global state
(every observation, no truth) for centralized critics (MAPPO, MASAC, QMIX ...).

From Python::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from coopnav_env.integrations.benchmarl import CoopNavTask

    experiment = Experiment(task=CoopNavTask.SPREAD.get_from_yaml(),
                            algorithm_config=MappoConfig.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(),
                            critic_model_config=MlpConfig.get_from_yaml(),
                            seed=0, config=ExperimentConfig.get_from_yaml())
    experiment.run()

From the command line (BenchMARL's hydra entry point, with this package's task configs
on hydra's search path)::

    python -m coopnav_env.integrations.benchmarl algorithm=mappo task=coopnav/spread

Each task's YAML (``conf/task/coopnav/<task>.yaml``) names the task id and extra
``parallel_env`` arguments (``env_kwargs``); ``CoopNavTask.X.get_task({"task": ...,
"env_kwargs": {...}})`` takes a config dict instead.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml
from benchmarl.environments.common import Task, TaskClass
from torchrl.data import Composite
from torchrl.envs import EnvBase

from ..tasks import get_task
from ..torchrl_env import GROUPS, CoopNavTorchRLEnv

__all__ = ["CoopNavClass", "CoopNavTask", "CONF_DIR", "task_key", "register"]

#: the folder with this package's hydra configs (``task/coopnav/<task>.yaml``)
CONF_DIR = Path(__file__).with_name("conf")


def task_key(task_id: str) -> str:
    """The BenchMARL name of a coopnav task: ``coopnav/LargeTeam-v1`` -> ``large_team``."""
    name = get_task(task_id).name
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


class CoopNavClass(TaskClass):
    """BenchMARL's view of one coopnav task (config keys ``task`` and ``env_kwargs``)."""

    def _task_id(self) -> str:
        return self.config.get("task") or get_task(self.name.lower()).id

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        kwargs = copy.deepcopy(dict(self.config.get("env_kwargs") or {}))
        task = self._task_id()
        return lambda: CoopNavTorchRLEnv(task=task, num_envs=num_envs, seed=seed,
                                         device=device, **kwargs)

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return env.venv.config.max_steps

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def _group_entries(self, env: EnvBase, key: str) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        for k in list(spec.keys()):
            if k not in GROUPS:
                del spec[k]
        for g in GROUPS:
            for k in list(spec[g].keys()):
                if k != key:
                    del spec[(g, k)]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._group_entries(env, "observation")

    def action_mask_spec(self, env: EnvBase) -> Composite:
        return self._group_entries(env, "action_mask")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return None

    def state_spec(self, env: EnvBase) -> Composite:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    @staticmethod
    def env_name() -> str:
        return "coopnav"


class CoopNavTask(Task):
    """The coopnav suite as BenchMARL tasks (one member per task of :mod:`coopnav_env.tasks`)."""

    DEEP_SURFACING = None
    HETEROGENEOUS = None
    LARGE_TEAM = None
    LONG_CYCLE = None
    PAPER = None
    SPREAD = None

    @staticmethod
    def associated_class():
        return CoopNavClass

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        """The task with its config from this package's YAML (or the file ``path``)."""
        file = CONF_DIR / "task" / "coopnav" / f"{self.name.lower()}.yaml" if path is None \
            else Path(path)
        with open(file) as f:
            config = yaml.safe_load(f) or {}
        config.pop("defaults", None)
        return self.get_task(config=config)


def register() -> None:
    """Make ``task=coopnav/<task>`` known to BenchMARL's hydra loader (idempotent)."""
    from benchmarl import environments

    for member in CoopNavTask:
        environments.task_config_registry[f"coopnav/{member.name.lower()}"] = member


def main() -> None:
    """BenchMARL's hydra entry point with the coopnav tasks registered.

    Without ``OMP_NUM_THREADS`` in the environment torch runs one thread: BenchMARL's
    small MLPs on the CPU gain nothing from more, and their threads contend with the
    simulator's (4x slower collection and training on 2 cores when they do)."""
    import os
    import sys

    if "OMP_NUM_THREADS" not in os.environ:
        import torch

        torch.set_num_threads(1)
    register()
    from benchmarl.run import hydra_experiment

    sys.argv.insert(1, f"hydra.searchpath=[file://{CONF_DIR}]")
    hydra_experiment()


if __name__ == "__main__":
    main()
