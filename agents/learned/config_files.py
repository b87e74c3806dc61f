"""Training config files: the per-task TOML files and ``coopnav train --config FILE``.

A file holds a ``[central]`` and/or a ``[decentralized]`` table of
:class:`~agents.learned.config.TrainConfig` fields, each with optional sub-tables
``[<scheduler>.distill]`` (keys that override the table's with method ``distill``) and
``[<scheduler>.teacher_search]`` (the greedy teacher's search grid); a file of one's own
may also name its ``task`` at the top level. ``agents/train_configs/<Name>-v<k>.toml``
is the task's file (:func:`train_config_path`).

Every key is checked at every depth against the fields' metadata (unknown keys, types,
booleans, ranges; the message names the file, the table and the key) before anything
runs; the greedy parameters inside ``teacher_search`` and ``teacher_kwargs`` are checked
against the heuristic by :meth:`TrainConfig.validate`, which names the file's table too.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from coopnav_env.config import read_toml
from coopnav_env.env import make_env_config
from coopnav_env.tasks import get_task

from .config import SCHEDULERS, TrainConfig, check_field, check_greedy_kwargs, check_teacher_search
from .schema import check, metas, table_fields

__all__ = ["CONFIG_DIR", "train_config_path", "task_file_stem", "read_config_file",
           "task_train_config"]

#: one TOML file per task id (``Spread-v1.toml``), sections ``[central]`` and ``[decentralized]``
CONFIG_DIR = Path(__file__).resolve().parents[1] / "train_configs"


def task_file_stem(task: Any) -> str:
    """``Spread-v1`` for the task ``coopnav/Spread-v1`` (an id or Task)."""
    return get_task(task).id.split("/", 1)[1]


def train_config_path(task: Any) -> Path:
    """``agents/train_configs/<Name>-v<k>.toml`` of ``task`` (a task id or Task)."""
    return CONFIG_DIR / f"{task_file_stem(task)}.toml"


def _check_args(scheduler: str, method: str | None) -> None:
    check_field("scheduler", scheduler)
    if method is not None:
        check_field("method", method)


def _table(doc: dict, key: str, where: str) -> dict[str, Any]:
    value = doc.get(key, {})
    if not isinstance(value, dict):
        raise ValueError(f"{where} must be a table ([{key}]), got {value!r}")
    return value


def _checked(table: dict[str, Any], where: str) -> tuple[dict[str, Any], dict[str, str]]:
    """The fields of one table (sub-table ``distill`` left out), each value checked."""
    values, origins = table_fields(TrainConfig, table, where, subtables=("distill",))
    meta = metas(TrainConfig)
    for k, v in values.items():
        values[k] = check(meta[k], k, v, origins[k])
    return values, origins


def _check_nested(fields: dict[str, Any], origins: dict[str, str], task: str | None) -> None:
    """The greedy parameters and env arguments inside an (unused) table, in ``task``'s env."""
    kw = {"task": task} if task is not None else {}
    try:
        env = make_env_config(**{**kw, **fields.get("env_kwargs", {})})
    except ValueError as e:
        raise ValueError(f"{origins.get('env_kwargs', 'env_kwargs')}: {e}") from None
    if "teacher_kwargs" in fields:
        check_greedy_kwargs(env, fields["teacher_kwargs"], origins["teacher_kwargs"])
    if fields.get("teacher_search") is not None:
        check_teacher_search(env, fields["teacher_search"], fields.get("teacher_kwargs", {}),
                             origins["teacher_search"])


def read_config_file(path: str | Path, scheduler: str = "central", method: str | None = None,
                     task: str | None = None
                     ) -> tuple[dict[str, Any], dict[str, str], str | None]:
    """The fields a config file sets for ``scheduler``, where each came from, and its task.

    ``method`` (default: the table's ``method``, else ``"ppo"``): with ``"distill"`` the
    table's ``[scheduler.distill]`` sub-table overrides its keys; with ``"ppo"`` the
    sub-table is left out. Every table of the file is checked, the unused ones too (their
    greedy parameters and env arguments in the env of ``task``, else the file's task;
    :meth:`TrainConfig.validate` checks the used one's).

    Raises
    ------
    ValueError
        One line naming the file (and table and key): a missing or unreadable file, a
        TOML syntax error, an unknown key at any depth, a value of the wrong type or range.
    """
    _check_args(scheduler, method)
    path = Path(path)
    doc = read_toml(path, "training config")
    unknown = sorted(set(doc) - {"task", *SCHEDULERS})
    if unknown:
        raise ValueError(f"{path}: unknown top-level key{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(unknown)}; allowed: task and the tables "
                         f"{', '.join(f'[{s}]' for s in SCHEDULERS)} of training fields")
    file_task = doc.get("task")
    if file_task is not None and not isinstance(file_task, str):
        raise ValueError(f"{path}: task must be a task id string, got {file_task!r}")
    if task is None and file_task is not None:
        try:
            task = get_task(file_task).id
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None
    chosen: tuple[dict, dict, dict, dict] | None = None
    for s in SCHEDULERS:
        table = _table(doc, s, f"{path}: {s}")
        fields, origins = _checked(table, f"{path}: [{s}]")
        sub = _table(table, "distill", f"{path}: {s}.distill")
        dfields, dorigins = _checked(sub, f"{path}: [{s}.distill]")
        if s == scheduler:
            chosen = fields, origins, dfields, dorigins
        else:
            _check_nested(fields, origins, task)
            _check_nested({**fields, **dfields}, {**origins, **dorigins}, task)
    fields, origins, dfields, dorigins = chosen
    if method is None:
        method = fields.get("method", "ppo")
    if method == "distill":
        fields.update(dfields)
        origins.update(dorigins)
    fields["method"] = method
    return fields, origins, file_task


def task_train_config(task: Any, scheduler: str = "central",
                      method: str | None = None) -> dict[str, Any]:
    """The :class:`TrainConfig` fields of ``task``'s config file for ``scheduler`` (the
    ``[scheduler]`` table, with ``method``'s sub-table as :func:`read_config_file`; only
    ``{"method": ...}`` when the task has no file).

    Raises
    ------
    ValueError
        For a bad scheduler or method, or a key that is not a :class:`TrainConfig` field
        (naming the file and the allowed ones).
    """
    _check_args(scheduler, method)
    p = train_config_path(task)
    if not p.is_file():
        return {} if method is None else {"method": method}
    return read_config_file(p, scheduler, method, get_task(task).id)[0]
