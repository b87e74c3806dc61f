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

import dataclasses
import importlib
import importlib.util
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
    """A MyST ``eval-rst`` block holding reStructuredText (a docstring). Its section
    titles become bold paragraphs: the API page shows the same docstring with its
    sections, and one section title in two pages would be a duplicate label."""
    body = "\n".join(escape_stars(x) for x in aligned_tables_to_definitions(
        inspect.cleandoc(text or "").splitlines()))
    body = re.sub(r"(?m)^(\S[^\n]*)\n([-=~^])\2{2,}$", r"**\1**", body)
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
    if isinstance(v, (list, tuple)) and len(v) > 4 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        return f"{len(v)} values from {_fmt(v[0])}, mean {sum(v) / len(v):.4g}"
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
    elif dataclasses.is_dataclass(refs):
        refs = dataclasses.asdict(refs)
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
    for m in list(sys.modules.values()):
        # vars(), not getattr: a module's __getattr__ may raise (SuperSuit's does)
        if isinstance(getattr(m, "__dict__", None), dict) and vars(m).get("TASK") is task:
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
        f"| PettingZoo id | `{task.pettingzoo_id}` "
        f"(`coopnav_env.parallel_env(task=\"{task.id}\")`) |",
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
        "The task's tables on {doc}`../results/suite` (the latest run written there):", "",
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


def estimator_names() -> list[str]:
    """One page per registered estimator; the old names of variants are listed on their
    variant's page (``available(aliases=False)`` where the registry has aliases)."""
    import estimators

    try:
        return estimators.available(aliases=False)
    except TypeError:  # a registry without aliases
        return estimators.available()


def aliases_of(name: str) -> list[str]:
    import estimators

    return [n for n in estimators.available() if n != name and n not in estimator_names()
            and _canonical(n) == name]


def _canonical(name: str) -> str:
    import estimators

    f = getattr(estimators, "canonical_name", None)
    return f(name) if callable(f) else name


def choices_of(name: str) -> list[tuple[str, Any]]:
    """The modules that describe a variant's non-default choices, as (what, module)."""
    import estimators

    obj = estimators.REGISTRY.get(name)
    out = []
    if getattr(obj, "fej", False):
        out.append(("first-estimates Jacobians (`fej`)", "estimators.centralized_fej"))
    if getattr(obj, "window", "first_order") != "first_order":
        out.append((f"window predictor `{obj.window}`", "estimators.second_order"))
    if getattr(obj, "ranges", "linear") != "linear":
        out.append((f"range updater `{obj.ranges}`", "estimators.range_second_order"))
    return [(what, importlib.import_module(m)) for what, m in out
            if importlib.util.find_spec(m) is not None]


def estimator_page(name: str) -> str:
    import estimators
    from estimators import estimator_class, family, make_estimator

    cls = estimator_class(name)
    mod = inspect.getmodule(cls)
    fam = family(name)
    variants = [v for v in estimator_names() if v != name and family(v) == name]
    est = make_estimator(name, n_vehicles=4, dt=0.1, q=(0.02, 0.02, 1e-4), range_var=0.5)
    up = getattr(est, "uplink", None)
    down = getattr(est, "downlink", None)
    choices = choices_of(name)
    eqs = paper_equations(mod.__doc__, cls.__doc__, *(m.__doc__ for _, m in choices))
    base = next((b for b in cls.__mro__[1:] if b.__module__.startswith("estimators")),
                None)
    derives = (f" (derives from {{class}}`~{base.__module__}.{base.__qualname__}`)"
               if base is not None else "")
    aliases = aliases_of(name)
    obj = estimators.REGISTRY.get(name)
    built = (f"`make_estimator(\"{obj.base}\", " + ", ".join(
        f"{k}={v!r}" for k, v in obj.options().items()) + ", ...)`"
        if hasattr(obj, "options") else f"`make_estimator(\"{name}\", ...)`")
    summary = first_line(mod.__doc__) if not choices else (
        f"{first_line(mod.__doc__)}, with " + ", ".join(w for w, _ in choices))
    lines = [
        f"# `{name}`", "",
        f"{summary}.", "",
        "| | |", "|---|---|",
        f"| registry name | `{name}` (`make_estimator(\"{name}\", ...)`, "
        f"`parallel_env(estimator=\"{name}\")`) |",
        f"| built as | {built} |",
        f"| also registered as | {', '.join(f'`{a}`' for a in aliases) or '-'} |",
        f"| class | {{class}}`~{cls.__module__}.{cls.__qualname__}`{derives} |",
        f"| family | `{fam}`" + (" (a variant)" if fam != name else "") + " |",
        f"| variants of it | {', '.join(f'[`{v}`]({v}.md)' for v in variants) or '-'} |",
        f"| uplink (FAUV to CAUV) | {f'`{up.name}`, {up.size} bytes' if up else 'none'} |",
        f"| reply (CAUV to FAUV) | {f'`{down.name}`, {down.size} bytes' if down else 'none'} |",
        f"| paper equations | {', '.join(f'eq. {e}' for e in eqs) or '-'} |", "",
        "## The algorithm", "",
        f"From the docstring of {{mod}}`{mod.__name__}`:", "",
        rst_block(f".. currentmodule:: {mod.__name__}\n\n" + inspect.cleandoc(mod.__doc__ or "")),
    ]
    for what, m in choices:
        lines += [f"## {what[0].upper()}{what[1:]}", "",
                  f"From the docstring of {{mod}}`{m.__name__}`:", "",
                  rst_block(f".. currentmodule:: {m.__name__}\n\n"
                            + inspect.cleandoc(m.__doc__ or ""))]
    if cls.__doc__ and cls.__module__ == mod.__name__:
        lines += ["## The class", "", "```{eval-rst}",
                  f".. autoclass:: {cls.__module__}.{cls.__qualname__}", "   :no-index:",
                  "```", ""]
    return "\n".join(lines) + "\n"


def write_estimator_pages() -> list[str]:
    from estimators import estimator_class, family

    names = estimator_names()
    for n in names:
        write_if_changed(DOCS / "estimators" / "filters" / f"{n}.md", estimator_page(n))
    _remove_stale(DOCS / "estimators" / "filters", names, keep=set())
    rows = ["| name | family | what it is | paper equations |", "|---|---|---|---|"]
    for n in names:
        cls = estimator_class(n)
        mod = inspect.getmodule(cls)
        choices = choices_of(n)
        eqs = ", ".join(str(e) for e in paper_equations(
            mod.__doc__, cls.__doc__, *(m.__doc__ for _, m in choices))) or "-"
        what = first_line(mod.__doc__) + "".join(f", {w}" for w, _ in choices)
        rows.append(f"| [`{n}`](/estimators/filters/{n}.md) | `{family(n)}` | "
                    f"{md_cell(what)} | {eqs} |")
    write_if_changed(DOCS / "_generated" / "estimator_table.md", "\n".join(rows) + "\n")
    toc = ("```{toctree}\n:hidden:\n\n" + "\n".join(f"/estimators/filters/{n}" for n in names)
           + "\n```\n")
    write_if_changed(DOCS / "_generated" / "estimator_toctree.md", toc)
    return names


# ---------------------------------------------------------------------------- API, layers
def defined_names(module: str) -> list[str]:
    """Public names a module defines (classes and functions whose home it is, and names
    assigned at its top level), in source order: what its API page documents."""
    import ast

    mod = importlib.import_module(module)
    src = Path(inspect.getsourcefile(mod)).read_text()
    out = []
    for node in ast.parse(src).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names = [node.name]
        elif isinstance(node, ast.Assign):
            names = [tg.id for tg in node.targets if isinstance(tg, ast.Name)]
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names = [node.target.id]
        else:
            continue
        for n in names:
            if not n.startswith("_") and n not in out and hasattr(mod, n):
                out.append(n)
    for n in getattr(mod, "__all__", ()):  # made on first access (a module __getattr__)
        obj = getattr(mod, n, None)
        if n not in out and inspect.isclass(obj) and obj.__module__ == module:
            out.append(n)
            LAZY.add(f"{module}.{n}")
    return out


#: classes a module makes on first access (autodoc's module scan does not see them)
LAZY: set[str] = set()


def attr_docs(module: str) -> set[str]:
    """Module-level names with a ``#:`` doc comment (autodoc documents those itself), read
    from the source as Sphinx's analyzer does: a ``#:`` line right above the assignment or
    a trailing ``#:`` comment on it."""
    import ast

    src = Path(inspect.getsourcefile(importlib.import_module(module))).read_text()
    lines = src.splitlines()
    out = set()
    for node in ast.parse(src).body:
        targets = node.targets if isinstance(node, ast.Assign) else \
            [node.target] if isinstance(node, ast.AnnAssign) else []
        above = lines[node.lineno - 2].strip() if node.lineno > 1 else ""
        if above.startswith("#:") or "#:" in lines[node.lineno - 1]:
            out.update(tg.id for tg in targets if isinstance(tg, ast.Name))
    return out


def type_name(obj: Any) -> str:
    t = type(obj)
    return t.__qualname__ if t.__module__ == "builtins" else f"{t.__module__}.{t.__qualname__}"


def defining_module(package: str, name: str, obj: Any) -> str | None:
    """Where a package's export is defined (its documented home), or None."""
    mod = getattr(obj, "__module__", None)
    if isinstance(mod, str) and mod.startswith(package) and (inspect.isclass(obj)
                                                            or inspect.isfunction(obj)):
        return mod
    pkg = importlib.import_module(package)
    for info in pkgutil.iter_modules(pkg.__path__, prefix=package + "."):
        if info.name.rpartition(".")[2].startswith("_"):
            continue  # private modules, and __main__ (which runs the CLI)
        sub = importlib.import_module(info.name)
        if getattr(sub, name, None) is obj and name in getattr(sub, "__all__", ()):
            return info.name
    return None


def api_page(module: str) -> str:
    """A module's API page: autodoc of what it defines. A package's page holds its
    docstring and links to its exports' documented homes (no second copy of them)."""
    mod = importlib.import_module(module)
    own = defined_names(module)
    code = [n for n in own if inspect.isclass(getattr(mod, n)) or callable(getattr(mod, n))]
    data = [n for n in own if n not in code]
    # constants without a ``#:`` comment get a bare entry (a link target): autodoc takes an
    # instance of an imported class (a MessageLayout, a dict) for an imported name
    commented = attr_docs(module)
    lazy = [n for n in code if f"{module}.{n}" in LAZY]
    listed = [n for n in own if (n in code or n in commented) and n not in lazy]
    members = (f"   :members: {', '.join(listed)}\n   :undoc-members:\n"
               "   :ignore-module-all:\n" if listed else "   :no-members:\n")
    consts = "".join(f"\n.. py:data:: {n}\n   :type: {type_name(getattr(mod, n))}\n"
                     for n in data if n not in commented)
    consts += "".join(f"\n.. autoclass:: {n}\n   :members:\n   :show-inheritance:\n"
                      for n in lazy)
    head = (f"# `{module}`\n\n```{{eval-rst}}\n.. automodule:: {module}\n{members}"
            f"   :show-inheritance:\n   :member-order: bysource\n{consts}```\n")
    if not hasattr(mod, "__path__"):
        return head
    rows = []
    for name in getattr(mod, "__all__", ()):
        obj = getattr(mod, name)
        home = defining_module(module, name, obj)
        if home is None or home == module:
            rows.append(f"| `{name}` | defined here |")
        else:
            role = "class" if inspect.isclass(obj) else "func" if callable(obj) else "data"
            rows.append(f"| `{name}` | {{py:{role}}}`{home}.{name}` |")
    subs = [f"[`{s}`](/api/{s}.md)" for s in public_modules()
            if s.startswith(module + ".") and s.count(".") == module.count(".") + 1]
    out = head
    if rows:
        out += "\n## Exports\n\n| name | documented at |\n|---|---|\n" + "\n".join(rows) + "\n"
    if subs:
        out += "\n## Modules\n\n" + "\n".join(f"* {s}" for s in subs) + "\n"
    return out


def write_api_pages() -> list[str]:
    mods = public_modules()
    for m in mods:
        write_if_changed(DOCS / "api" / f"{m}.md", api_page(m))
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


#: pages other branches write, wired into the toctrees once they exist (in this order)
GUIDE_PAGES = ("environments", "tasks", "scheduling", "planner", "research", "scores",
               "suite", "training", "marl", "calibration", "extending", "simulator-features",
               "sweeps")
ESTIMATOR_PAGES = ("consistency", "observability", "mrclam", "variants")


def toctree_of(folder: str, order: tuple[str, ...], caption: str | None = None,
               skip: tuple[str, ...] = ("index",)) -> str:
    """A toctree of the pages of ``docs/folder`` that exist: ``order`` first, then any
    other page of the folder (so a page added by someone else is never left out)."""
    have = {p.stem for p in (DOCS / folder).glob("*.md")} - set(skip)
    names = [n for n in order if n in have] + sorted(have - set(order))
    opts = f":caption: {caption}\n" if caption else ""
    return ("```{toctree}\n" + opts + ":maxdepth: 1\n\n"
            + "\n".join(f"/{folder}/{n}" for n in names) + "\n```\n")


#: optional libraries whose coopnav adapters are documented even where they cannot be
#: imported (RLlib, for one, needs dm-tree): Sphinx's autodoc mock stands in for them
OPTIONAL_IMPORTS = ("ray.rllib", "benchmarl", "torchrl", "tianshou")


def missing_optional() -> list[str]:
    """The :data:`OPTIONAL_IMPORTS` that do not import here."""
    missing = []
    for name in OPTIONAL_IMPORTS:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    return missing


def generate(missing: list[str] | None = None) -> dict[str, list[str]]:
    """Write every generated page; returns the names per kind. ``missing``: the
    :func:`missing_optional` libraries, if the caller has looked already."""
    from sphinx.ext.autodoc.mock import mock

    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    write_inventories()
    with mock(missing_optional() if missing is None else missing):
        out = {"tasks": write_task_pages(), "estimators": write_estimator_pages(),
               "api": write_api_pages()}
        write_env_manual()
        write_if_changed(DOCS / "_generated" / "guide_toctree.md",
                         toctree_of("guide", GUIDE_PAGES, caption="User guide"))
        write_if_changed(DOCS / "_generated" / "estimators_toctree.md",
                         toctree_of("estimators", ESTIMATOR_PAGES))
    return out


# ---------------------------------------------------------------------------- Sphinx hooks
def _docstring(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    """A Markdown docstring (the env manual) is its own page; the API links there."""
    if what == "module" and is_markdown_docstring("\n".join(lines)):
        lines[:] = [first_line("\n".join(lines)) + ".", "",
                    "The module's docstring is the env manual: :doc:`/guide/environments`."]


ALIGNED = re.compile(r"^(\s*)(``[^`]+``|\S+)( {2,})(\S.*)$")
BORDER = re.compile(r"^\s*=+( +=+)+\s*$")
STAR = re.compile(r"(?<![\w*\\`])(\*\*?)([A-Za-z_]\w*)\b(?![*`])")


def aligned_tables_to_definitions(lines: list[str]) -> list[str]:
    """Plain-text two-column tables of the docstrings (``key``, spaces, text, and
    continuation lines indented to the text) as reStructuredText definition lists."""
    out: list[str] = []
    keep = set()  # paragraphs with a reST table border or a doctest stay as they are
    start = 0
    for k in range(len(lines) + 1):
        if k == len(lines) or not lines[k].strip():
            para = lines[start:k]
            if any(BORDER.match(x) or x.lstrip().startswith(">>>") for x in para):
                keep.update(range(start, k))
            start = k + 1
    i = 0
    literal = None  # indent of the line that opened a literal block (``::``)
    while i < len(lines):
        line = lines[i]
        indent = len(line) - len(line.lstrip())
        if literal is not None and (not line.strip() or indent > literal):
            out.append(line)
            i += 1
            continue
        literal = indent if line.rstrip().endswith("::") else None
        m = None if i in keep else ALIGNED.match(lines[i])
        col = m and len(m.group(1)) + len(m.group(2)) + len(m.group(3))
        block = []
        j = i
        while m is not None and len(m.group(1) + m.group(2) + m.group(3)) == col:
            ind = m.group(1)
            entry = [ind + m.group(2), ind + "    " + m.group(4)]
            j += 1
            while j < len(lines) and lines[j].startswith(" " * col) and lines[j].strip():
                entry.append(ind + "    " + lines[j][col:])
                j += 1
            block.append(entry)
            m = ALIGNED.match(lines[j]) if j < len(lines) and j not in keep else None
        if len(block) >= 2:
            if out and out[-1].strip():
                out.append("")
            for entry in block:
                out += entry
            out.append("")
            i = j
        else:
            out.append(lines[i])
            i += 1
    return out


def escape_stars(line: str) -> str:
    """``*args``, ``**kwargs`` and ``(B, *shape)`` outside literals are no emphasis."""
    def esc(m: re.Match) -> str:
        stars = len(m.group(1))  # *emphasis* or **strong**: closed later on the line
        if re.compile(r"[^\s*]" + r"\*" * stars + r"(?!\*)").search(m.string, m.end()):
            return m.group(0)
        return m.group(1).replace("*", "\\*") + m.group(2)

    parts = line.split("``")
    for k in range(0, len(parts), 2):
        parts[k] = STAR.sub(esc, parts[k])
    return "``".join(parts)


def _clean_docstring(app: Any, what: str, name: str, obj: Any, options: Any,
                     lines: list[str]) -> None:
    lines[:] = [escape_stars(x) for x in aligned_tables_to_definitions(lines)]


def locate(path: str) -> tuple[Any, str] | None:
    """The object at a dotted ``path`` and its documented name, or None: a class or
    function is documented in the module that defines it, a class attribute in the first
    public class of the owner's MRO that defines it (not a private base)."""
    parts = path.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except Exception:
            continue
        home = ".".join(parts[:k])
        for name in parts[k:]:
            if not hasattr(obj, name):
                return None
            owner, obj = obj, getattr(obj, name)
            if inspect.isclass(owner):
                base = next((c for c in owner.__mro__ if name in vars(c)
                             and not c.__name__.startswith("_")), None)
                if base is not None:
                    home = f"{base.__module__}.{base.__qualname__}.{name}"
                    continue
            mod = getattr(obj, "__module__", None)
            if (inspect.isclass(obj) or inspect.isfunction(obj)) and isinstance(mod, str) \
                    and mod.split(".")[0] in PACKAGES and "<locals>" not in obj.__qualname__:
                home = f"{mod}.{obj.__qualname__}"
            else:
                home = f"{home}.{name}"
        return obj, home
    return None


PACKAGES = {pkg for _, pkg, _ in LAYERS}


def _data_homes() -> dict[str, list[str]]:
    """Module-level names assigned in each public module (where a constant is documented)."""
    import ast

    out: dict[str, list[str]] = {}
    for m in public_modules():
        src = inspect.getsourcefile(importlib.import_module(m))
        for node in ast.parse(Path(src).read_text()).body:
            targets = node.targets if isinstance(node, ast.Assign) else \
                [node.target] if isinstance(node, ast.AnnAssign) else []
            for tg in targets:
                if isinstance(tg, ast.Name):
                    out.setdefault(tg.id, []).append(m)
    return out


_DATA: dict[str, list[str]] = {}
_CLASSES: dict[str, str] = {}


def _class_homes() -> dict[str, str]:
    """Class name -> its module, for the classes the packages define (unique names only)."""
    seen: dict[str, set[str]] = {}
    for m in public_modules():
        mod = importlib.import_module(m)
        for n in defined_names(m):
            if inspect.isclass(getattr(mod, n)):
                seen.setdefault(n, set()).add(f"{m}.{n}")
    return {n: next(iter(h)) for n, h in seen.items() if len(h) == 1}


def _resolve_alias(app: Any, env: Any, node: Any, contnode: Any) -> Any:
    """Resolve a Python reference that names an object through a re-export
    (``estimators.drive_block``) or by a name short for the current module's context
    (``Core`` in :mod:`coopnav_env.vector_env`) to where the object is documented."""
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"].lstrip("~.")
    module, cls = node.get("py:module"), node.get("py:class")
    tries = [target]
    if module:
        tries += [f"{module}.{cls}.{target}" if cls else "", f"{module}.{target}"]
    head = target.split(".")[0]
    if not _CLASSES:
        _CLASSES.update(_class_homes())
    if head in _CLASSES:
        tries.append(_CLASSES[head] + target[len(head):])
    dom = env.get_domain("py")
    for path in filter(None, tries):
        hit = locate(path)
        if hit is None:
            continue
        homes = [hit[1]]
        if not (inspect.isclass(hit[0]) or callable(hit[0])):  # a constant: where assigned
            if not _DATA:
                _DATA.update(_data_homes())
            homes += [f"{m}.{target.rpartition('.')[2]}" for m in
                      _DATA.get(target.rpartition(".")[2], [])]
        for home in homes:
            if home == path and home == node["reftarget"]:
                continue
            for role in (node["reftype"], "obj"):
                ref = dom.resolve_xref(env, node["refdoc"], app.builder, role, home, node,
                                       contnode)
                if ref is not None:
                    return ref
    return None


def _napoleon_plain_attributes() -> None:
    """napoleon reads an attribute's ``#:`` comment "x: y" as "type: description"
    (Google style); in this code base it is prose (``#: acc_P: the covariance ...``)."""
    from sphinx.ext.napoleon.docstring import GoogleDocstring

    GoogleDocstring._parse_attribute_docstring = lambda self: self._consume_to_end()


def _config_inited(app: Any, config: Any) -> None:
    missing = missing_optional()
    config.autodoc_mock_imports = list(config.autodoc_mock_imports) + missing
    generate(missing)


def setup(app: Any) -> dict[str, Any]:
    _napoleon_plain_attributes()
    app.connect("missing-reference", _resolve_alias)
    app.connect("autodoc-process-docstring", _clean_docstring, priority=400)
    app.connect("config-inited", _config_inited)
    app.connect("autodoc-process-docstring", _docstring)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    print({k: len(v) for k, v in generate().items()})
