"""The shape of the modules: no import circle anywhere, no module of agents/ over 500 lines,
and the learned package's one home for each concept."""

from __future__ import annotations

import sys
from pathlib import Path

from test_layering import LAYER, ROOT, imports

MAX_LINES = 500
#: import circles known today (each needs a reason; the test says when one is gone): none
KNOWN_CYCLES: list[list[str]] = []


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Module -> the modules of the repository it imports (at the top or inside functions;
    ``from package import module`` counts as the module)."""
    def module_of(path: Path) -> str:
        parts = list(path.relative_to(root).with_suffix("").parts)
        return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)

    def is_module(dotted: str) -> bool:
        p = root.joinpath(*dotted.split("."))
        return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()

    graph = {}
    for path in sorted(p for top in LAYER for p in (root / top).rglob("*.py")):
        here = module_of(path)
        deps = set()
        for module, name, _ in imports(path, root):
            target = f"{module}.{name}" if name and is_module(f"{module}.{name}") else module
            if is_module(target) and target != here:
                deps.add(target)
        graph[here] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10_000))
    try:
        for v in sorted(graph):
            if v not in index:
                visit(v)
    finally:
        sys.setrecursionlimit(limit)
    return found


def test_no_import_circle_between_modules():
    found = cycles(import_graph())
    new = [c for c in found if c not in KNOWN_CYCLES]
    assert not new, f"import circles: {new}"
    gone = [c for c in KNOWN_CYCLES if c not in found]
    assert not gone, f"fixed already, drop them from KNOWN_CYCLES: {gone}"


def test_the_cycle_check_sees_imports_inside_functions(tmp_path):
    for rel, text in {"agents/__init__.py": "", "agents/a.py": "def f():\n    from . import b\n",
                      "agents/b.py": "from .a import f\n"}.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    assert cycles(import_graph(tmp_path)) == [["agents.a", "agents.b"]]


#: modules of agents/ over the limit today (each needs a reason; the test says when one is
#: back under it): none
KNOWN_LONG: set[str] = set()


def test_no_module_of_agents_is_over_500_lines():
    long = {str(p.relative_to(ROOT)): n for p in (ROOT / "agents").rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not set(long) - KNOWN_LONG, long
    assert not KNOWN_LONG - set(long), f"back under {MAX_LINES}: drop from KNOWN_LONG"


def test_evaluation_does_not_import_the_learned_package():
    """The registry learns of model files from agents.learned, not the other way round."""
    graph = import_graph()
    for mod in ("agents.evaluation", "agents.registry", "agents.results", "agents.report",
                "agents.seeds", "agents.greedy"):
        assert not any(m.startswith("agents.learned") for m in graph[mod]), mod
    from agents.evaluation import MODEL_LOADERS, policy_names

    assert ".zip" in MODEL_LOADERS and {"pretrained", "pretrained-decentralized"} <= \
        set(policy_names())


def test_the_old_import_paths_lead_to_the_new_homes():
    """Scripts, docs and the shipped models' pickles name these paths: each is the object of
    its one home (a re-export, not a copy)."""
    import importlib

    homes = {
        "agents.evaluation": {"make_policy": "agents.registry", "register_policy":
                              "agents.registry", "policy_names": "agents.registry",
                              "POLICY_FACTORIES": "agents.registry",
                              "MODEL_LOADERS": "agents.registry", "EvalResult": "agents.results",
                              "METRICS": "agents.results", "paired_change": "agents.report",
                              "format_table": "agents.report", "EVAL_SEED": "agents.seeds",
                              "TRAIN_SEED_LIMIT": "agents.seeds"},
        "agents.planner": {"GeometricGreedy": "agents.greedy"},
        "agents.decentralized": {"FactorizedActorCritic": "agents.learned.decentralized"},
        "agents.training": {"TrainConfig": "agents.learned.config",
                            "search_teacher": "agents.learned.teacher"},
        "agents.learned.config": {"SEED_STRIDE": "agents.seeds", "MAX_TRAIN_SEED": "agents.seeds"},
        "agents.learned.artifacts": {"training_seed_range": "agents.seeds"},
    }
    for old, names in homes.items():
        mod = importlib.import_module(old)
        for name, home in names.items():
            assert getattr(mod, name) is getattr(importlib.import_module(home), name), \
                (old, name)
