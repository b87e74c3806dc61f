"""A training run checked before it starts (:func:`prepare`), and what it leaves behind.

:func:`prepare` checks the whole run before anything is written (the configuration, its
env and teacher, the output folder, the checkpoint and a resume's agreement with the
interrupted run) and returns a :class:`Plan` that :func:`agents.learned.ppo.train_ppo` or
:func:`agents.learned.distill.train_distill` carries out (:func:`agents.learned.run.train`).

Outputs in ``out`` (each file written atomically):

``train_config.json``       the training configuration (written first; resume checks it)
``teacher_search.json``     the greedy teacher's search (with ``teacher_search``)
``warm_start.json``         the behaviour cloning's record (with ``warm_start``)
``checkpoints/step_*.zip``  periodic checkpoints (+ ``step_*.json``: timesteps, episode
                            batches, wall time, the weights' checksum)
``logs/segment_NN/``        SB3's ``progress.csv`` and TensorBoard events (one segment per
                            run/resume; TensorBoard when installed)
``model.zip``, ``model.json``  the final model and its metadata
                            (:func:`agents.learned.artifacts.run_metadata`)

Resume (``resume=True``): the latest checkpoint is loaded and training continues to the
*same* total timesteps, with the seed counter restored (no training episode is reused).
The optimizer state is restored with the model; the torch random state is not, so a
resumed run is not bit-identical to an uninterrupted one. A finished run is not started
again: :func:`agents.learned.run.train` returns its result with ``finished=True``. Ctrl-C
saves a checkpoint before exiting.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coopnav_env.io import to_jsonable

from .artifacts import check_weights, latest_checkpoint, read_json
from .config import TrainConfig
from .schema import resume_fields

__all__ = ["TrainResult", "Plan", "prepare", "saved_config"]


@dataclass
class TrainResult:
    """Where the model is, how many timesteps it has, how long the run took, and whether
    it resumed a checkpoint (``finished``: it had finished before; nothing was trained)."""

    model_path: Path
    timesteps: int
    wall_seconds: float
    resumed_from: str | None
    finished: bool = False


@dataclass
class Plan:
    """A checked run (:func:`prepare`): its config, output folder, env arguments and the
    checkpoint a resume continues from."""

    cfg: TrainConfig
    out: Path
    resume: bool
    checkpoint: Path | None
    env_kw: dict[str, Any]
    finished: TrainResult | None = None


def prepare(cfg: TrainConfig, resume: bool = False,
            origins: Mapping[str, str] | None = None) -> Plan:
    """Check the whole run before any output exists (see the module docstring).

    Raises
    ------
    ValueError
        One line naming the field (as ``origins`` says where it came from) or the file.
    """
    cfg.validate(origins)
    _check_policies(cfg, origins or {})
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: is an existing file, expected a folder")
    ckpt = latest_checkpoint(out)
    plan = Plan(cfg, out, bool(resume), ckpt, cfg.env_arguments())
    cfg_path = out / "train_config.json"
    if not resume:
        if ckpt is not None or (out / "model.zip").exists():
            raise ValueError(f"--out {out} already holds a training run; pass --resume to "
                             f"continue it or choose a new folder")
        return plan
    if not cfg_path.is_file():
        raise ValueError(f"--resume: {cfg_path} not found (nothing to resume in {out})")
    saved = read_json(cfg_path)
    mine = to_jsonable(cfg.to_dict())
    for k in resume_fields(TrainConfig):
        if k in saved and saved[k] != mine.get(k):
            raise ValueError(f"--resume: {k} differs from the interrupted run "
                             f"({saved[k]!r} there, {mine.get(k)!r} now)")
    if ckpt is not None:
        check_weights(ckpt, read_json(ckpt.with_suffix(".json")))
    if (out / "model.zip").is_file() and (out / "model.json").is_file():
        meta = read_json(out / "model.json")
        plan.finished = TrainResult(out / "model.zip", int(meta.get("timesteps", 0)),
                                    float(meta.get("wall_seconds", 0.0)),
                                    meta.get("resumed_from"), finished=True)
    elif cfg.method == "distill":
        raise ValueError("--resume is not supported with method 'distill' (start a new run; "
                         "its checkpoints are per iteration)")
    return plan


def _check_policies(cfg: TrainConfig, origins: Mapping[str, str]) -> None:
    """The run's teacher and reference build in its env (a planner needs v1 observations,
    periodic surfacing at the budget a finite budget)."""
    from coopnav_env.env import make_env_config

    from .teacher import reference_policy, teacher_policy

    env = make_env_config(**cfg.env_arguments())
    wanted = [("distill_teacher", lambda: teacher_policy(cfg.distill_teacher, env,
                                                          cfg.teacher_kwargs))] \
        if cfg.method == "distill" else []
    if cfg.method == "ppo" and cfg.warm_start is not None:
        wanted.append(("warm_start", lambda: teacher_policy(cfg.warm_start, env,
                                                            cfg.teacher_kwargs)))
    if cfg.method == "ppo" and cfg.reference is not None:
        wanted.append(("reference", lambda: reference_policy(cfg.reference, env)))
    for name, build in wanted:
        try:
            build()
        except ValueError as e:
            raise ValueError(f"{origins.get(name, name)} {getattr(cfg, name)!r}: {e}") from None


def saved_config(plan: Plan, advice_kwargs: dict[str, Any]) -> None:
    """Write ``train_config.json`` (the run's config, env and advice; what resume checks)."""
    from coopnav_env.io import atomic_write_json

    from .artifacts import obs_fingerprint

    atomic_write_json(plan.out / "train_config.json", {
        **plan.cfg.to_dict(), "env_arguments": plan.env_kw, "advice_kwargs": advice_kwargs,
        "obs_fingerprint": obs_fingerprint(plan.env_kw)})
