"""Pages generated from the code at build time, so that they cannot drift from it.

At ``builder-inited`` (before Sphinx reads any source) this extension writes

* ``tasks/<name>.md``: one page per registered task (:mod:`coopnav_env.tasks`), from the
  task, its env's spaces and its observation spec;
* ``estimators/filters/<name>.md``: one page per registered estimator (:mod:`estimators`), from
  the registry and the module and class docstrings (which carry the maths);
* ``api/<module>.md``: one API page per public module (autodoc);
* ``_generated/*.md``: the module table of the architecture page and the env manual
  (the docstring of :mod:`coopnav_env.env`), included by hand-written pages.

A file is rewritten only when its text changes. The generated files are not committed
(``docs/.gitignore``). ``python docs/_ext/coopnav_pages.py`` writes them without Sphinx.
"""

from __future__ import annotations

import importlib
import inspect
import json
import math
import pkgutil
import re
import sys
import zlib
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parents[1]
ROOT = DOCS.parent

#: the layers of the architecture, bottom up (``tests/test_layering.py`` checks imports)
LAYERS = (
    ("kernels", "coopnav_kernels", "numba kernels' batch slicing and threads"),
    ("estimators", "estimators", "motion model, EKF primitives, messages, every algorithm"),
    ("simulator and envs", "coopnav_env",
     "config, world, runner, env core and drivers, tasks, observations, replay, CLI core"),
    ("agents", "agents", "policies, planner, evaluation, training, upper CLI commands"),
)
#: modules of the experiments layer that live inside ``coopnav_env`` (they import nothing
#: from ``agents``; the CLI finds the upper commands through entry points)
EXPERIMENT_MODULES = ("coopnav_env.cli", "coopnav_env.commands", "coopnav_env.reproduce",
                      "coopnav_env.sweep", "coopnav_env.bench")

NOT_MEASURED = "not measured yet"


# ---------------------------------------------------------------------------- helpers
def write_if_changed(path: Path, text: str) -> bool:
    """Write ``text`` to ``path`` unless it already holds it; True if written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists() and path.read_text() == text:
        return False
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return True


def first_line(doc: str | None) -> str:
    """The first sentence line of a docstring (for tables)."""
    for line in (doc or "").strip().splitlines():
        line = line.strip()
        if line:
            return line.rstrip(".").replace("|", "\\|")
    return ""


def rst_block(text: str) -> str:
    """A MyST ``eval-rst`` block holding reStructuredText (a docstring)."""
    body = inspect.cleandoc(text or "")
    return "```{eval-rst}\n" + body + "\n```\n"


def md_cell(x: Any) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def public_modules() -> list[str]:
    """Every public module of the four packages (no ``_private`` part), sorted."""
    out = []
    for _, pkg, _ in LAYERS:
        mod = importlib.import_module(pkg)
        out.append(pkg)
        for info in pkgutil.walk_packages(mod.__path__, prefix=pkg + "."):
            if not any(p.startswith("_") for p in info.name.split(".")):
                out.append(info.name)
    return sorted(set(out))


def layer_of(module: str) -> str:
    if module == "coopnav_env.commands" or module.startswith(EXPERIMENT_MODULES):
        return "experiments and CLI"
    if module.startswith("agents.commands"):
        return "experiments and CLI"
    top = module.split(".")[0]
    return next(name for name, pkg, _ in LAYERS if pkg == top)


def is_markdown_docstring(doc: str | None) -> bool:
    """A docstring written as Markdown (``## Heading`` lines), like the env manual."""
    return bool(doc) and re.search(r"(?m)^\s*#{2,3} \S", doc) is not None


def markdown_docstring_to_myst(doc: str) -> str:
    """The env manual's docstring as MyST: Sphinx roles written ``:role:`x``` become
    ``{role}`x```; headings move one level down under the including page's title."""
    text = inspect.cleandoc(doc)
    text = re.sub(r":(py:)?(class|func|mod|meth|attr|data|obj):`([^`]+)`", r"{\2}`\3`", text)
    return re.sub(r"(?m)^(#{2,3}) ", lambda m: "#" + m.group(1) + " ", text) + "\n"


# ---------------------------------------------------------------------------- inventories
def write_inventories() -> None:
    """``docs/_inventories/<project>.txt`` (``name role uri``) -> objects.inv files."""
    out = DOCS / "_build" / "inv"
    out.mkdir(parents=True, exist_ok=True)
    for src in sorted((DOCS / "_inventories").glob("*.txt")):
        lines = []
        for raw in src.read_text().splitlines():
            if raw.strip() and not raw.startswith("#"):
                name, role, uri = raw.split()
                lines.append(f"{name} {role} 1 {uri} -")
        head = (f"# Sphinx inventory version 2\n# Project: {src.stem}\n# Version: \n"
                "# The remainder of this file is compressed using zlib.\n")
        blob = head.encode() + zlib.compress(("\n".join(lines) + "\n").encode())
        target = out / f"{src.stem}.inv"
        if not target.exists() or target.read_bytes() != blob:
            target.write_bytes(blob)


# ---------------------------------------------------------------------------- tasks
def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "unlimited" if math.isinf(v) else f"{v:g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items()) + "}"
    return str(v)


def feature_rows(spec: Any) -> list[str]:
    """One row per feature of the CAUV's block, its table (FAUV ``i``) and a FAUV's block."""
    rows = ["| name | meaning | unit | scale | min | max |", "|---|---|---|---|---|---|"]
    seen = set()
    for f in spec.features:
        name = re.sub(r"^fauv_\d+\.", "fauv_i.", f.name)
        name = re.sub(r"^cauv\.fauv_\d+\.", "cauv.fauv_i.", name)
        if name in seen:
            continue
        seen.add(name)
        unit = "" if f.unit == "flag" else f.unit
        scale = "flag" if f.unit == "flag" else f"{f.scale:g}"
        rows.append(f"| `{name}` | {md_cell(f.doc)} | {unit} | {scale} | {f.low:g} | "
                    f"{f.high:g} |")
    return rows


def suite_section(task_id: str) -> str | None:
    """The task's block of the suite results page (written by the suite command)."""
    page = DOCS / "results" / "suite.md"
    if not page.exists():
        return None
    m = re.search(r"(?ms)^#{2,4} " + re.escape(task_id) + r"\n(.*?)(?=^#{2,4} |^<!-- /)",
                  page.read_text())
    if m is None:
        return None
    # figures are referenced relative to the results page; this page sits beside it
    return m.group(1).strip() + "\n"


def references_section(task_id: str) -> str:
    """The reference values and scores shipped with the task version, when they exist."""
    from coopnav_env import tasks

    accessor = getattr(tasks, "task_references", None)
    refs = accessor(task_id) if callable(accessor) else None
    if not refs:
        return f"Reference values: {NOT_MEASURED}.\n"
    if hasattr(refs, "to_dict"):
        refs = refs.to_dict()
    if not isinstance(refs, dict):
        return f"Reference values: `{md_cell(refs)}`\n"
    rows = ["| reference | value |", "|---|---|"]
    rows += [f"| {md_cell(k)} | {md_cell(_fmt(v))} |" for k, v in _flat(refs).items()]
    return "Reference values shipped with this task version:\n\n" + "\n".join(rows) + "\n"


def shipped_models(task: Any) -> str:
    folder = ROOT / "agents" / "pretrained" / f"{task.name}-v{task.version}"
    rows = []
    for meta, policy in (("model.json", "pretrained"),
                         ("decentralized.json", "pretrained-decentralized")):
        p = folder / meta
        if p.exists():
            m = json.loads(p.read_text())
            cmd = m.get("command") or m.get("training", {}).get("command") or ""
            method = m.get("method") or m.get("algo") or ""
            rows.append(f"| `{policy}` | {md_cell(method)} | `{md_cell(cmd)}` |")
    if not rows:
        return "No learned scheduler ships for this task.\n"
    return ("| policy | method | training command |\n|---|---|---|\n" + "\n".join(rows)
            + f"\n\nEvaluate one: `coopnav evaluate --task {task.id} --policy pretrained "
            "--episodes 100 --json`.\n")


def reward_text(task: Any) -> str:
    who = "the team's mean" if task.team_reward else "the CAUV's"
    if task.reward_mode == "error":
        e = (f"{who} *true* position error averaged over the slot's sub-steps (the paper's "
             "eq. 7 restricted to the slot; the truth enters the reward only)")
    else:
        e = f"{who} belief position std sqrt(P_xx + P_yy) at the slot end (no truth)"
    return (f"One team reward per step (slot), identical for every agent, in metres: "
            f"`r = -e - surfacing_cost * S` with `e` {e}, `S` the vehicle-seconds spent "
            f"away from depth in the slot and `surfacing_cost = {task.surfacing_cost:g}` "
            f"m per vehicle-second (`reward_mode = \"{task.reward_mode}\"`, "
            f"`team_reward = {task.team_reward}`).\n")


def task_page(task: Any, all_tasks: list[Any]) -> str:
    from coopnav_env.config import preset
    from coopnav_env.env import parallel_env

    mod = inspect.getmodule(task.__class__)
    env = parallel_env(task=task.id)
    spec = env.config.obs_spec
    n = task.n_auvs - 1
    steps = env.config.max_steps
    doc = None
    for m in sys.modules.values():
        if getattr(m, "TASK", None) is task:
            doc = m.__doc__
            mod = m
    base = _flat(preset("default").to_dict())
    mine = _flat(task.scenario.to_dict())
    changed = [k for k in mine if k != "name" and mine[k] != base.get(k)]
    params = ["| field | value | default preset |", "|---|---|---|"]
    params += [f"| `{k}` | {md_cell(_fmt(mine[k]))} | {md_cell(_fmt(base.get(k, '-')))} |"
               for k in changed]
    budget = ("unlimited" if math.isinf(task.surfacing_budget)
              else f"{task.surfacing_budget:g} vehicle-seconds")
    cauv_space = env.action_space("cauv")
    fauv_space = env.action_space("fauv_1")
    obs_c, obs_f = env.observation_space("cauv"), env.observation_space("fauv_1")
    env.close()
    versions = [t for t in all_tasks if t.name == task.name]
    history = "\n".join(f"* v{t.version}: {md_cell(t.description)}"
                        + (" (this page)" if t is task else "") for t in versions)
    suite = suite_section(task.id)
    lines = [
        f"# {task.id}", "",
        f"{task.description}.", "",
        "| | |", "|---|---|",
        f"| Gymnasium id | `{task.id}` (`gymnasium.make(\"{task.id}\")`, central scheduler) |",
        f"| PettingZoo id | `{task.pettingzoo_id}` (`coopnav_env.parallel_env(task=\"{task.id}\")`) |",
        f"| AUVs | {task.n_auvs} (CAUV + {n} FAUVs) |",
        f"| slot (one step) | {task.observation_time:g} s |",
        f"| episode | {task.mission_time:g} s = {steps} steps |",
        f"| observation filter | `{task.estimator}` |",
        f"| observation spec | `{task.observation}` ({spec.dim} entries in all) |",
        f"| surfacing budget | {budget} per episode, whole team |",
        f"| defined in | `{mod.__name__ if mod else '?'}` |", "",
        "## Description", "", rst_block(doc or ""),
        "## Parameters and their sources", "",
        "Scenario fields that differ from the `default` preset (the paper's layout):", "",
        *params, "",
        "Sources:", "", *[f"* {md_cell(s)}" for s in task.sources], "",
        "## Action space", "",
        "| agent | space | meaning |", "|---|---|---|",
        f"| `cauv` | `{cauv_space}` | 0: silence in this slot; i: range FAUV i (1..{n}) |",
        f"| `fauv_i` (i = 1..{n}) | `{fauv_space}` | 0: stay at / dive to depth; "
        "1: go to / stay at the surface |",
        f"| central scheduler (Gymnasium) | `MultiDiscrete({[n + 1] + [2] * n})` | the CAUV's "
        "target, then each FAUV's command |", "",
        "A masked action (ranging a FAUV in transit, surfacing once the budget is spent) is "
        "a no-op: silence, or stay at depth. Masks are in `infos[agent][\"action_mask\"]`.", "",
        "## Observation space", "",
        f"`cauv`: `Box{obs_c.shape}`, `fauv_i`: `Box{obs_f.shape}`, float32, every entry "
        "`clip((x - offset) / scale, min, max)` of a physical value `x` from the vehicles' "
        "beliefs and the schedule state, never the truth. Read entries by name through "
        "`env.config.obs_spec` ({class}`~coopnav_env.observation.ObservationSpec`: "
        "`spec.table(obs, \"rel_x\")`, `spec.own(obs, \"surfaced\")`). `fauv_i` observes "
        "its own block only; the CAUV its own block and one table row per FAUV "
        f"(`cauv.fauv_i.*`, i = 1..{n}); scales are in the unit shown.", "",
        *feature_rows(spec), "",
        "## Reward", "", reward_text(task),
        "## Budget", "",
        f"The team may spend {budget} away from depth per episode (ascent, time at the "
        "surface, dive). Once a new surfacing event would exceed it, the FAUVs' action 1 is "
        "masked; the fixed-schedule and learned policies are kept inside it by the budget "
        "shield.", "",
        "## Episode end", "",
        f"No termination: every agent is truncated after {task.mission_time:g} s "
        f"({steps} steps); the `agents` list is then empty.", "",
        "## Reference values and scores", "",
        references_section(task.id), "",
        "The suite run (`python examples/task_suite.py`, see {doc}`../results/suite`) on "
        "100 held-out seeds:", "",
        suite if suite else f"Suite results: {NOT_MEASURED}.\n", "",
        "## Learned schedulers", "", shipped_models(task),
        "## Version history", "", history, "",
    ]
    return "\n".join(lines)


def write_task_pages() -> list[str]:
    from coopnav_env.tasks import suite_tasks

    tasks = suite_tasks()
    names = []
    for t in tasks:
        stem = f"{t.name.lower()}-v{t.version}"
        write_if_changed(DOCS / "tasks" / f"{stem}.md", task_page(t, tasks))
        names.append(stem)
    _remove_stale(DOCS / "tasks", names, keep={"index"})
    rows = ["| id | AUVs | slot (s) | episode (s) | budget (veh-s) | description |",
            "|---|---|---|---|---|---|"]
    for t, stem in zip(tasks, names):
        rows.append(f"| [{t.id}](/tasks/{stem}.md) | {t.n_auvs} | {t.observation_time:g} | "
                    f"{t.mission_time:g} | {_fmt(t.surfacing_budget)} | "
                    f"{md_cell(t.description)} |")
    write_if_changed(DOCS / "_generated" / "task_table.md", "\n".join(rows) + "\n")
    return names


# ---------------------------------------------------------------------------- estimators
EQ = re.compile(r"\beqs?\.\s*(\d+)(?:\s*[-,]\s*(\d+))?", re.I)


def paper_equations(*docs: str | None) -> list[int]:
    out: set[int] = set()
    for d in docs:
        for m in EQ.finditer(d or ""):
            a, b = int(m.group(1)), int(m.group(2) or m.group(1))
            out.update(range(a, b + 1) if b >= a and b - a < 10 else (a, b))
    return sorted(out)


def estimator_page(name: str) -> str:
    import estimators
    from estimators import estimator_class, family, make_estimator

    cls = estimator_class(name)
    mod = inspect.getmodule(cls)
    fam = family(name)
    variants = [v for v in estimators.available() if v != name and family(v) == name]
    est = make_estimator(name, n_vehicles=4, dt=0.1, q=(0.02, 0.02, 1e-4), range_var=0.5)
    up = getattr(est, "uplink", None)
    down = getattr(est, "downlink", None)
    eqs = paper_equations(mod.__doc__, cls.__doc__)
    base = next(b for b in cls.__mro__[1:] if b.__module__.startswith("estimators"))
    lines = [
        f"# `{name}`", "",
        f"{first_line(mod.__doc__)}.", "",
        "| | |", "|---|---|",
        f"| registry name | `{name}` (`make_estimator(\"{name}\", ...)`, "
        f"`parallel_env(estimator=\"{name}\")`) |",
        f"| class | {{class}}`~{cls.__module__}.{cls.__qualname__}` (derives from "
        f"{{class}}`~{base.__module__}.{base.__qualname__}`) |",
        f"| family | `{fam}`" + (" (a variant)" if fam != name else "") + " |",
        f"| variants of it | {', '.join(f'[`{v}`]({v}.md)' for v in variants) or '-'} |",
        f"| uplink (FAUV to CAUV) | {f'`{up.name}`, {up.size} bytes' if up else 'none'} |",
        f"| reply (CAUV to FAUV) | {f'`{down.name}`, {down.size} bytes' if down else 'none'} |",
        f"| paper equations | {', '.join(f'eq. {e}' for e in eqs) or '-'} |", "",
        "## The algorithm", "",
        f"From the docstring of {{mod}}`{mod.__name__}`:", "",
        rst_block(mod.__doc__ or ""),
    ]
    if cls.__doc__ and cls.__module__ == mod.__name__:
        lines += ["## The class", "", rst_block(cls.__doc__)]
    return "\n".join(lines) + "\n"


def write_estimator_pages() -> list[str]:
    import estimators
    from estimators import estimator_class, family

    names = estimators.available()
    for n in names:
        write_if_changed(DOCS / "estimators" / "filters" / f"{n}.md", estimator_page(n))
    _remove_stale(DOCS / "estimators" / "filters", names, keep=set())
    rows = ["| name | family | what it is | paper equations |", "|---|---|---|---|"]
    for n in names:
        cls = estimator_class(n)
        mod = inspect.getmodule(cls)
        eqs = ", ".join(str(e) for e in paper_equations(mod.__doc__, cls.__doc__)) or "-"
        rows.append(f"| [`{n}`](/estimators/filters/{n}.md) | `{family(n)}` | {first_line(mod.__doc__)} | "
                    f"{eqs} |")
    write_if_changed(DOCS / "_generated" / "estimator_table.md", "\n".join(rows) + "\n")
    toc = "```{toctree}\n:hidden:\n\n" + "\n".join(f"/estimators/filters/{n}" for n in names) + "\n```\n"
    write_if_changed(DOCS / "_generated" / "estimator_toctree.md", toc)
    return names


# ---------------------------------------------------------------------------- API, layers
def write_api_pages() -> list[str]:
    mods = public_modules()
    for m in mods:
        text = (f"# `{m}`\n\n```{{eval-rst}}\n.. automodule:: {m}\n   :members:\n"
                "   :show-inheritance:\n```\n")
        write_if_changed(DOCS / "api" / f"{m}.md", text)
    _remove_stale(DOCS / "api", mods, keep={"index"})
    rows = []
    for layer in ("kernels", "estimators", "simulator and envs", "agents",
                  "experiments and CLI"):
        rows += [f"| {layer} | [`{m}`](/api/{m}.md) | "
                 f"{first_line(importlib.import_module(m).__doc__)} |"
                 for m in mods if layer_of(m) == layer]
    table = "| layer | module | what it holds |\n|---|---|---|\n" + "\n".join(rows) + "\n"
    write_if_changed(DOCS / "_generated" / "modules.md", table)
    api_rows = [f"| [`{m}`](/api/{m}.md) | {first_line(importlib.import_module(m).__doc__)} |"
                for m in mods]
    write_if_changed(DOCS / "_generated" / "api_table.md",
                     "| module | summary |\n|---|---|\n" + "\n".join(api_rows) + "\n")
    return mods


def write_env_manual() -> None:
    import coopnav_env.env as env_module

    write_if_changed(DOCS / "_generated" / "env_manual.md",
                     markdown_docstring_to_myst(env_module.__doc__))


def _remove_stale(folder: Path, names: list[str], keep: set[str]) -> None:
    for p in folder.glob("*.md"):
        if p.stem not in names and p.stem not in keep:
            p.unlink()


def generate() -> dict[str, list[str]]:
    """Write every generated page; returns the names per kind."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    write_inventories()
    out = {"tasks": write_task_pages(), "estimators": write_estimator_pages(),
           "api": write_api_pages()}
    write_env_manual()
    return out


# ---------------------------------------------------------------------------- Sphinx hooks
def _docstring(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    """A Markdown docstring (the env manual) is its own page; the API links there."""
    if what == "module" and is_markdown_docstring("\n".join(lines)):
        lines[:] = [first_line("\n".join(lines)) + ".", "",
                    "The module's docstring is the env manual: :doc:`/guide/environments`."]


def setup(app: Any) -> dict[str, Any]:
    app.connect("config-inited", lambda app, config: generate())
    app.connect("autodoc-process-docstring", _docstring)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    print({k: len(v) for k, v in generate().items()})
