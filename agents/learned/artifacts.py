"""What a training run leaves behind, and loading it back: checkpoints, model files, metadata.

A model is an SB3 zip (``model.zip``, a checkpoint ``checkpoints/step_*.zip``, or a shipped
model under ``agents/pretrained/<Task>/``) beside a JSON file (``model.json``,
``step_*.json``; a checkpoint's run config is the run's ``train_config.json``). The JSON
carries

* ``weights_sha256``: the SHA-256 of the zip's ``policy.pth`` (the network's weights),
* ``task`` and ``obs_fingerprint``: the task id and the SHA-256 of the observation layout
  (version, team size, the ordered feature names and the task's units of position,
  heading, time and range; not the mission time and budget, which the fractions
  ``time_remaining`` and ``budget_remaining`` follow),

and :func:`load_policy` checks both: damaged or swapped weights, and a model run in an env
whose task or observation layout is not the one it was trained in, are refused with one
line naming the file, before torch reads anything. Models written before checksums
existed load with a warning.

:func:`save_model` is the one writer of a model and its JSON (checkpoints and final
models alike), :func:`run_metadata` the one builder of a run's ``model.json``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

from coopnav_env.env import one_of
from coopnav_env.io import atomic_write, atomic_write_json

from ..base import PolicySpec, spec_of, task_of
from ..registry import MODEL_LOADERS, register_policy
from ..seeds import training_seed_range
from .config import check_field
from .config_files import task_file_stem
from .pipeline import ACTIONS
from .policy import ModelPolicy

__all__ = ["save_model", "save_checkpoint", "check_weights", "latest_checkpoint", "run_metadata",
           "model_meta", "load_policy", "weights_checksum", "obs_fingerprint", "check_model_fits",
           "env_arguments_of", "training_seed_range", "intended_actions", "pretrained_path",
           "PRETRAINED", "PRETRAINED_DIR"]

#: the shipped models: ``pretrained/<Name>-v<k>/model.zip`` (central) and
#: ``decentralized.zip`` (decentralized), each with its ``.json``
PRETRAINED_DIR = Path(__file__).resolve().parents[1] / "pretrained"
PRETRAINED = {"pretrained": "central", "pretrained-decentralized": "decentralized"}
MODEL_FILE = {"central": "model.zip", "decentralized": "decentralized.zip"}


# ---------------------------------------------------------------------- fingerprints
def weights_checksum(path: str | Path) -> str:
    """SHA-256 (hex) of the ``policy.pth`` inside the SB3 zip ``path``.

    Raises
    ------
    ValueError
        For a file that is not a readable zip holding ``policy.pth``.
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as z:
            data = z.read("policy.pth")
    except KeyError:
        raise ValueError(f"{path}: no policy.pth inside: not an SB3 model zip") from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError) as e:
        raise ValueError(f"{path}: not a readable model zip ({e})") from None
    return hashlib.sha256(data).hexdigest()


def obs_fingerprint(env: Any) -> str:
    """SHA-256 (hex) of the observation layout of ``env`` (anything :func:`spec_of` takes):
    the spec's version, team size, ordered feature names and units (module docstring)."""
    lay = spec_of(env).layout
    layout = {"version": lay.version, "n_fauvs": lay.n,
              "features": [f.name for f in lay.features],
              "scales": {k: lay.scales[k] for k in ("pos", "head", "time", "range")}}
    return hashlib.sha256(json.dumps(layout).encode()).hexdigest()


# ---------------------------------------------------------------------- writing
def save_model(model: Any, path: Path, meta: dict[str, Any]) -> Path:
    """Write ``model`` to the zip ``path`` and ``meta`` plus the weights' checksum to the
    JSON beside it, each atomically (the zip first). Returns the JSON's path."""
    atomic_write(path, model.save, suffix=".zip")
    js = path.with_suffix(".json")
    atomic_write_json(js, {**meta, "weights_sha256": weights_checksum(path)})
    return js


def save_checkpoint(model: Any, out: str | Path, timesteps: int, state: dict[str, Any]
                    ) -> Path:
    """``out/checkpoints/step_<timesteps>.zip`` and its JSON (``num_timesteps``, the run's
    ``state``: episode batches, wall time, ...; the checksum) via :func:`save_model`."""
    p = Path(out) / "checkpoints" / f"step_{int(timesteps):010d}.zip"
    save_model(model, p, {"num_timesteps": int(timesteps), **state})
    return p


def check_weights(path: Path, meta: dict[str, Any]) -> None:
    """``ValueError`` if the zip's weights do not match ``meta``'s checksum (a warning when
    ``meta`` has none: a model written before checksums)."""
    got = weights_checksum(path)
    want = meta.get("weights_sha256")
    if want is None:
        warnings.warn(f"{path}: its metadata has no weights checksum (a model written before "
                      f"checksums): loaded unchecked", stacklevel=3)
    elif got != want:
        raise ValueError(f"{path}: the weights do not match the checksum of its metadata "
                         f"(sha256 {got[:12]}.. vs {want[:12]}..): a damaged file, or not the "
                         f"model its JSON describes")


def latest_checkpoint(out: str | Path) -> Path | None:
    """The checkpoint with the most timesteps in ``out/checkpoints`` that has its JSON
    (None if there is none)."""
    d = Path(out) / "checkpoints"
    found = [(int(m.group(1)), p) for p in (d.glob("step_*.zip") if d.is_dir() else ())
             if (m := re.fullmatch(r"step_(\d+)\.zip", p.name))
             and p.with_suffix(".json").is_file()]
    return max(found)[1] if found else None


def run_metadata(cfg: Any, venv: Any, env_kw: dict[str, Any], advice_kwargs: dict[str, Any],
                 *, timesteps: int, wall_seconds: float, **extra: Any) -> dict[str, Any]:
    """A run's ``model.json`` (before the checksum): what it trained (task, scheduler,
    env, spec, shield, events, advice), on which seeds, for how long, and ``extra`` (the
    method's own record: warm start, teacher search, distillation, speeds)."""
    lo, hi = venv.seed_range()
    meta = {"algo": cfg.algo, "method": cfg.method, "task": cfg.task,
            "scheduler": cfg.scheduler, "command": cfg.command,
            "policy_spec": venv.policy_spec.to_dict(), "env_arguments": env_kw,
            "obs_fingerprint": obs_fingerprint(venv.policy_spec),
            "shield": cfg.shield, "events": cfg.events, "surface_stride": cfg.surface_stride,
            "reference": cfg.reference if cfg.method == "ppo" else None,
            "advice": cfg.advice, "advice_candidates": cfg.advice_candidates,
            "advice_kwargs": advice_kwargs, "actions": cfg.actions, "train_seed": cfg.seed,
            "training_seeds": [lo, lo + venv.episode_batches * venv.num_envs],
            "training_seed_range": [lo, hi], "timesteps": int(timesteps),
            "wall_seconds": wall_seconds, "config": cfg.to_dict(),
            "cpu_count": os.cpu_count(), "load_average": list(os.getloadavg()),
            "torch_threads": cfg.torch_threads}
    meta.update(extra)
    return meta


# ---------------------------------------------------------------------- reading
def read_json(path: Path) -> dict[str, Any]:
    """A JSON object from ``path``; one line naming the file if it is not one."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot be read ({e})") from None
    if not text.strip():
        raise ValueError(f"{path}: empty file, expected the model's JSON metadata")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def model_meta(path: str | Path) -> dict[str, Any]:
    """model.json beside the zip, or for a checkpoint its run's train_config.json with the
    checkpoint's own checksum."""
    path = Path(path)
    own = path.with_suffix(".json")
    state: dict[str, Any] = {}
    if own.is_file():
        meta = read_json(own)
        if "policy_spec" in meta or "env_arguments" in meta:
            return meta
        state = meta
    for p in (path.parent / "train_config.json", path.parent.parent / "train_config.json"):
        if p.is_file():
            meta = read_json(p)
            if "env_arguments" in meta:
                return {**meta, **{k: state[k] for k in ("weights_sha256",) if k in state}}
    raise ValueError(f"no model config found beside {path} (expected {own} or a "
                     f"train_config.json of its run)")


def env_arguments_of(meta: dict[str, Any]) -> dict[str, Any]:
    """The env arguments a model was trained with (its budget in vehicle-seconds)."""
    from ..budget import Budget

    kw = dict(meta.get("env_arguments", {}))
    b = kw.get("surfacing_budget")
    kw["surfacing_budget"] = math.inf if b in (None, "Infinity") else \
        Budget.parse(b, "surfacing_budget of the model").resolve(kw)
    return kw


def check_model_fits(meta: dict[str, Any], env: Any, where: str) -> None:
    """``ValueError`` unless the env's task and observation layout are the model's
    (``where``: the model file, for the message)."""
    want = meta.get("obs_fingerprint")
    if want is not None and obs_fingerprint(env) != want:
        raise ValueError(f"{where}: the model was trained on another observation layout "
                         f"(task {meta.get('task')}, {meta.get('policy_spec', {}).get('n_fauvs')}"
                         f" FAUVs) than this env's")
    if isinstance(env, PolicySpec) or "task" not in meta:
        return
    task = task_of(env)
    got = None if task is None else task.id
    if got != meta["task"]:
        raise ValueError(f"{where}: the model was trained on task {meta['task'] or 'none (v0)'}"
                         f", not {got or 'none (v0)'}: evaluate it on its own task")


def intended_actions(meta: dict[str, Any]) -> str:
    """How the model of ``meta`` is meant to act (``mode`` or ``sample``): its
    ``actions`` (a run's ``train_config.json`` has it too), ``mode`` for files written
    before the choice existed."""
    a = meta.get("actions") or (meta.get("config") or {}).get("actions")
    return "mode" if a is None else str(a)


def load_policy(path: str | Path, env: Any = None, actions: str | None = None,
                seed: int | None = 0) -> ModelPolicy:
    """Load ``path`` (a ``model.zip`` or a checkpoint) with its config, checked.

    ``env`` (optional): the env the policy will act in; by default the env the model was
    trained in (its config). ``actions``: ``mode`` or ``sample`` (None: what the model is
    meant for, :func:`intended_actions`); ``seed``: the policy's seed, which keys the
    sampled actions (:class:`~agents.learned.policy.ModelPolicy`).

    Raises
    ------
    ValueError
        One line naming the file: missing or unreadable metadata, weights that do not
        match their checksum, an env of another task or observation layout, a zip SB3
        cannot load.
    """
    path = Path(path)
    if actions is not None:
        one_of("actions", actions, ACTIONS)
    if not path.is_file():
        raise ValueError(f"policy model {str(path)!r} not found")
    meta = model_meta(path)
    check_weights(path, meta)
    if env is not None:
        check_model_fits(meta, env, str(path))
    from stable_baselines3 import PPO

    try:
        model = PPO.load(str(path), device="cpu")
    except Exception as e:  # torch and SB3 raise many kinds on a foreign zip
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise ValueError(f"{path}: SB3 cannot load it as a model ({type(e).__name__}: "
                         f"{first[:200]})") from None
    pol = ModelPolicy(model, env if env is not None else env_arguments_of(meta),
                      shield=meta.get("shield", True), events=meta.get("events", False),
                      meta=meta, advice=bool(meta.get("advice", False)),
                      advice_candidates=bool(meta.get("advice_candidates", False)),
                      advice_kwargs=meta.get("advice_kwargs") or {},
                      surface_stride=int(meta.get("surface_stride", 0)),
                      actions=intended_actions(meta) if actions is None else actions,
                      seed=seed)
    pol.name = str(path)
    return pol


# ---------------------------------------------------------------------- shipped models
def pretrained_path(task: Any, scheduler: str = "central") -> Path:
    """The shipped model of ``task`` (``scheduler`` central or decentralized).

    Raises
    ------
    ValueError
        If the task has no shipped model of that kind (naming the tasks that have).
    """
    check_field("scheduler", scheduler)
    p = PRETRAINED_DIR / task_file_stem(task) / MODEL_FILE[scheduler]
    if not p.is_file():
        have = sorted(d.name for d in PRETRAINED_DIR.glob("*")
                      if (d / MODEL_FILE[scheduler]).is_file())
        raise ValueError(f"no pretrained {scheduler} model for task {task!r}; tasks with "
                         f"one: {', '.join(have) or 'none'}")
    return p


def _pretrained(which: str) -> Any:
    def make(env: Any, seed: int | None, actions: str | None = None) -> ModelPolicy:
        task = task_of(env)
        if task is None:
            raise ValueError(f"policy {which!r} needs a task (the shipped models are per task; "
                             f"coopnav evaluate --task ID)")
        pol = load_policy(pretrained_path(task, PRETRAINED[which]), env=env, actions=actions,
                          seed=seed)
        pol.name = which
        return pol
    return make


for _which in PRETRAINED:
    register_policy(_which, _pretrained(_which))
MODEL_LOADERS[".zip"] = load_policy
