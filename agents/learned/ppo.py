"""SB3 PPO training of the team scheduler on the training env; checkpoints and resume.

The policy is one central scheduler (``MultiDiscrete([n + 1] + [2] * n)``: the CAUV's
range target and each FAUV's surfacing command), an SB3 ``MlpPolicy`` or, with
``scheduler="decentralized"``, :class:`agents.learned.decentralized.FactorizedActorCritic`.

Initialisation: the action head's bias gives a prior of rare surfacing and rare silence
(``surface_prior``, ``silence_prior``: :func:`agents.learned.model.apply_action_prior`); with
``warm_start="greedy"`` the actor is first cloned from the greedy heuristic
(:func:`agents.learned.distill.warm_start`; ``"planner"`` clones the look-ahead planner)
on ``warm_start_episodes`` training episode batches, and PPO improves from there. With
``teacher_search`` the greedy teacher's parameters are first searched on the run's first
training episodes (:func:`agents.learned.teacher.search_teacher`).
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path
from typing import Any

import numpy as np

from coopnav_env import runner
from coopnav_env.io import atomic_write_json

from .artifacts import read_json, run_metadata, save_checkpoint, save_model
from .config import SEED_STRIDE, TrainConfig
from .env import TrainingVectorEnv
from .model import finite_weights, new_model
from .plan import Plan, TrainResult, saved_config

__all__ = ["train_ppo"]


def _callback(cfg: TrainConfig, out: Path, venv: TrainingVectorEnv, progress: bool,
              t_start: float, wall_before: float) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    every = cfg.checkpoint_every or max(cfg.n_steps * cfg.n_envs, cfg.timesteps // 10)

    class CoopnavCallback(BaseCallback):
        """Progress bar, episode metrics in the logger, periodic atomic checkpoints."""

        def __init__(self) -> None:
            super().__init__()
            self.bar = None
            self.last_ckpt = 0
            # per copy: the sums over this episode of the CAUV error, surfacing and reward
            self.sums = np.zeros((venv.num_envs, 3))
            self.slots = 0
            self.episodes: list[np.ndarray] = []  # per finished batch: (B, 3) episode means

        def _on_training_start(self) -> None:
            self.last_ckpt = self.num_timesteps
            if self.num_timesteps == 0:  # the starting point (after any warm start)
                self.save_checkpoint()
            self.bar = runner.progress_bar(cfg.timesteps,
                                           f"train {cfg.algo} {cfg.estimator}", progress)
            self.bar.update(self.num_timesteps)

        def _on_step(self) -> bool:
            infos = self.locals["infos"]
            self.sums += np.column_stack([[i["cauv_error_m"] for i in infos],
                                          [i["surface_seconds"] for i in infos],
                                          np.asarray(self.locals["rewards"], float)])
            self.slots += 1
            if self.locals["dones"].all():  # the error's mean over slots, the others' sums
                self.episodes.append(self.sums / [self.slots, 1.0, 1.0])
                self.sums[:] = 0.0
                self.slots = 0
            self.bar.update(len(infos))
            return True

        def _on_rollout_start(self) -> None:
            # parameters here are the result of training on exactly num_timesteps steps
            if self.num_timesteps - self.last_ckpt >= every:
                self.save_checkpoint()

        def _on_rollout_end(self) -> None:
            if self.episodes:
                means = np.concatenate(self.episodes).mean(axis=0)
                for key, v in zip(("cauv_error_m", "surface_seconds", "episode_reward"), means):
                    self.logger.record(f"coopnav/{key}", float(v))
                self.episodes.clear()
            self.logger.record("coopnav/wall_seconds", self.wall())

        def wall(self) -> float:
            return wall_before + time.perf_counter() - t_start

        def save_checkpoint(self) -> None:
            save_checkpoint(self.model, out, self.num_timesteps, {
                "episode_batches": venv.episode_batches, "wall_seconds": self.wall()})
            self.last_ckpt = self.num_timesteps

        def _on_training_end(self) -> None:
            self.bar.close()

    return CoopnavCallback()


def _teacher(plan: Plan, progress: bool) -> tuple[dict[str, Any], dict | None, int]:
    """The greedy teacher's parameters, the search's record and the episode batches the
    search used (the PPO and warm-start episodes come after them)."""
    cfg = plan.cfg
    if not cfg.teacher_search:
        return dict(cfg.teacher_kwargs), None, 0
    batches = -(-(cfg.teacher_search_episodes + cfg.teacher_search_refine_episodes
                  * (cfg.teacher_search_top > 0)) // cfg.n_envs)
    spath = plan.out / "teacher_search.json"
    if plan.resume and spath.is_file():
        search = read_json(spath)
    else:
        from coopnav_env.env import make_env_config

        from .teacher import search_teacher

        t_s = time.perf_counter()
        search = search_teacher(make_env_config(**plan.env_kw), cfg.teacher_search,
                                cfg.seed * SEED_STRIDE, cfg.teacher_search_episodes,
                                base=dict(cfg.teacher_kwargs), progress=progress,
                                top=cfg.teacher_search_top,
                                refine=cfg.teacher_search_refine_episodes)
        search["seconds"] = time.perf_counter() - t_s
        atomic_write_json(spath, search)
    return dict(search["best"]), search, batches


def train_ppo(plan: Plan, progress: bool = True) -> TrainResult:
    """Train (or resume) a PPO scheduler as :func:`agents.learned.run.prepare` planned."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor

    from coopnav_env.vector_env import SB3VecEnv

    from .distill import warm_start
    from .teacher import teacher_policy

    cfg, out, resume, ckpt = plan.cfg, plan.out, plan.resume, plan.checkpoint
    torch.set_num_threads(cfg.torch_threads)
    out.mkdir(parents=True, exist_ok=True)
    teacher_kw, search, search_batches = _teacher(plan, progress)
    venv = TrainingVectorEnv(num_envs=cfg.n_envs, train_seed=cfg.seed, shield=cfg.shield,
                             events=cfg.events, reference=cfg.reference, advice=cfg.advice,
                             advice_candidates=cfg.advice_candidates,
                             advice_kwargs=teacher_kw,
                             surface_stride=cfg.surface_stride, **plan.env_kw)
    venv.episode_batches = search_batches
    # VecMonitor adds SB3's "episode" infos, so rollout/ep_rew_mean and ep_len_mean are logged
    sb3env = VecMonitor(SB3VecEnv(vector_env=venv))
    if not resume:
        saved_config(plan, teacher_kw)

    wall_before = search["seconds"] if search is not None and not resume else 0.0
    resumed_from = None
    bc_info: dict[str, float] | None = None
    t_setup = time.perf_counter()
    if resume and ckpt is not None:
        model = PPO.load(str(ckpt), env=sb3env, device="cpu")
        state = read_json(ckpt.with_suffix(".json"))
        venv.episode_batches = int(state["episode_batches"])
        wall_before = float(state.get("wall_seconds", 0.0))
        resumed_from = str(ckpt)
        set_random_seed(cfg.seed + model.num_timesteps)
    else:
        set_random_seed(cfg.seed)
        model = new_model(cfg, sb3env, venv)
        if cfg.warm_start is not None:
            t_bc = time.perf_counter()
            bc = warm_start(model, venv, teacher_policy(cfg.warm_start, venv.config, teacher_kw),
                            cfg.warm_start_episodes, cfg.gamma, epochs=cfg.warm_start_epochs,
                            progress=progress, cache=cfg.warm_start_cache)
            bc["seconds"] = time.perf_counter() - t_bc
            bc_info = bc
    segment = len(list((out / "logs").glob("segment_*"))) if (out / "logs").is_dir() else 0
    formats = ["csv"] + (["tensorboard"] if importlib.util.find_spec("tensorboard") else [])
    model.set_logger(configure(str(out / "logs" / f"segment_{segment:02d}"), formats))

    if bc_info is not None:
        wall_before += time.perf_counter() - t_setup
        atomic_write_json(out / "warm_start.json", bc_info)
    t_start = time.perf_counter()
    start_steps = int(model.num_timesteps)
    env_before = venv.env_seconds  # the warm start's teacher episodes are not PPO's
    cb = _callback(cfg, out, venv, progress, t_start, wall_before)
    remaining = cfg.timesteps - model.num_timesteps
    try:
        if remaining > 0:
            model.learn(remaining, callback=cb, reset_num_timesteps=False,
                        log_interval=1, progress_bar=False)
    except KeyboardInterrupt:
        cb.save_checkpoint()
        raise
    except ValueError:
        if finite_weights(model):
            raise
        raise ValueError(f"training diverged at step {model.num_timesteps}: the network's "
                         f"weights are no longer finite (learning_rate "
                         f"{cfg.learning_rate:g}: try a smaller one)") from None
    finally:
        model.logger.close()  # this segment's progress.csv / event files
    wall = wall_before + time.perf_counter() - t_start
    learn_wall = time.perf_counter() - t_start
    steps_done = int(model.num_timesteps) - start_steps
    env_wall = venv.env_seconds - env_before
    meta = run_metadata(
        cfg, venv, plan.env_kw, teacher_kw, timesteps=int(model.num_timesteps),
        wall_seconds=wall, teacher_search=search, warm_start=bc_info,
        resumed_from=resumed_from,
        # this segment's PPO loop (env plus learner) and the env's part of it
        steps_per_second=steps_done / max(learn_wall, 1e-9),
        env_steps_per_second=steps_done / max(env_wall, 1e-9),
        env_share=env_wall / max(learn_wall, 1e-9),
        warm_start_seconds=None if bc_info is None else bc_info["seconds"])
    save_model(model, out / "model.zip", meta)
    sb3env.close()
    return TrainResult(out / "model.zip", int(model.num_timesteps), wall, resumed_from)
