"""The layers and the module boundaries, read from the source with ``ast``.

Layers, bottom up: ``estimators`` -> ``coopnav_env`` (simulator, envs, drivers) ->
``agents`` -> experiments and the CLI (``examples``, ``benchmarks``; the CLI finds the
upper layers' commands through entry points). No module imports a package above its own,
not even inside a function. No module uses another module's private names (``_x``):
what two modules share is public in one of them.

Private attributes (``x._name``) follow the same rule:

* on another object (``odo._window``, ``env._renderer``) they are read only in the module
  that defines them (a module's own classes, its module-level objects, attributes it sets
  by keyword, e.g. ``set_defaults(_run=...)``);
* on the object itself (``self._x``, ``cls._x``, ``type(self)._x``) they must not come from
  another package of the project: a subclass may use its base class's private state and
  hooks within a package (``Estimator._reset_extra``), not across packages (an ``agents``
  class reading a private attribute its ``coopnav_env`` base class sets);
* through ``super()`` likewise: an override that calls the private method it overrides in
  another package's class is a cross-package use;
* names the project defines nowhere belong to a third-party base class, whose protected
  hooks are its documented extension points (SB3's ``_build``); dunder names are public.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYER = {"coopnav_kernels": -1, "estimators": 0, "coopnav_env": 1, "agents": 2, "examples": 3,
         "benchmarks": 3}

# Private names knowingly used across modules (none today; an entry needs a reason).
KNOWN_PRIVATE: set[tuple[str, str]] = set()

# Private attributes still read across modules, each fixed in parallel on another branch:
# empty this as they land (the test fails for an entry that is no longer read).
KNOWN_PRIVATE_ATTRIBUTES: set[tuple[str, str]] = {
    # the renderer kept on the env by the render helpers (render-memory work)
    # a benchmark greedy variant calls GeometricGreedy's private state update (it needs a
    # public one in agents/)
    ("examples/research/planner_range_diagnostic.py", "self._state"),
}


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _module_of(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(dotted: str, root: Path) -> bool:
    p = root.joinpath(*dotted.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def imports(path: Path, root: Path = ROOT) -> list[tuple[str, str | None, int]]:
    """``(module, name or None, line)`` of every import in ``path`` (relative ones made
    absolute; ``name`` for ``from module import name``; ``importlib.import_module`` of a
    literal), and every attribute of an imported module read as ``alias.attribute``."""
    tree = ast.parse(path.read_text(), str(path))
    here = _module_of(path, root)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    out, aliases = [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                out.append((a.name, None, node.lineno))
                if a.asname:
                    aliases[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            for a in node.names:
                out.append((base, a.name, node.lineno))
                if _is_module(f"{base}.{a.name}", root):
                    aliases[a.asname or a.name] = f"{base}.{a.name}"
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(
                node.func, "id", None)) == "import_module" and node.args and isinstance(
                node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            out.append((node.args[0].value, None, node.lineno))
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and node.value.id in aliases:
            out.append((aliases[node.value.id], node.attr, node.lineno))
    return out


def _sources(root: Path) -> list[Path]:
    return sorted(p for top in LAYER for p in (root / top).rglob("*.py"))


def upward_imports(root: Path = ROOT) -> list[str]:
    """``file:line imports module`` for every import of a package above the file's own."""
    bad = []
    for path in _sources(root):
        own = LAYER[path.relative_to(root).parts[0]]
        for module, _, line in imports(path, root):
            top = module.split(".")[0]
            if top in LAYER and LAYER[top] > own:
                bad.append(f"{path.relative_to(root)}:{line} imports {module}")
    return bad


def private_uses(root: Path = ROOT) -> list[tuple[str, str, int]]:
    """``(file, module.name, line)`` for every private name (or private module of another
    package) a module uses; a package's private modules are its own modules'."""
    found = []
    for path in _sources(root):
        here = _module_of(path, root)
        for module, name, line in imports(path, root):
            used = f"{module}.{name}" if name else module
            parts = used.split(".")
            if module == here or not any(_private(p) for p in parts):
                continue
            owner = ".".join(parts[: next(i for i, p in enumerate(parts) if _private(p))])
            if owner and here.startswith(owner + ".") and not (name and _private(name)):
                continue
            found.append((str(path.relative_to(root)), used, line))
    return found


def _defined(tree: ast.AST) -> tuple[set[str], dict[str, set[str]]]:
    """Private names a module defines (functions, classes, assignments, attributes it
    stores on its own objects, keyword arguments it passes), and per class the names its
    body and methods define (``def _x``, ``_x = ...``, ``self._x = ...``)."""
    names: set[str] = set()
    by_class: dict[str, set[str]] = {}

    def store(node: ast.AST, into: set[str]) -> None:
        for sub in ast.walk(node):
            if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                into.add(sub.name)
            elif isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Store):
                into.add(sub.id)
            elif isinstance(sub, ast.Attribute) and isinstance(sub.ctx, (ast.Store, ast.Del)) \
                    and _receiver(sub) == "self":  # its own objects' attributes, not others'
                into.add(sub.attr)
            elif isinstance(sub, ast.keyword) and sub.arg:
                into.add(sub.arg)
            elif isinstance(sub, ast.arg):
                into.add(sub.arg)

    store(tree, names)
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            own: set[str] = set()
            for item in node.body:
                store(item, own)
            by_class[node.name] = own
    return names, by_class


def _receiver(node: ast.Attribute) -> str:
    """``self``, ``super`` or ``other``: what a private attribute is read on."""
    v = node.value
    if isinstance(v, ast.Name) and v.id in ("self", "cls"):
        return "self"
    if isinstance(v, ast.Call) and isinstance(v.func, ast.Name) and not v.keywords:
        if v.func.id == "super" and not v.args:
            return "super"
        if v.func.id == "type" and len(v.args) == 1 and isinstance(v.args[0], ast.Name) \
                and v.args[0].id in ("self", "cls"):
            return "self"
    return "other"


def private_attribute_reads(root: Path = ROOT) -> list[tuple[str, str, int]]:
    """``(file, expression, line)`` for every private attribute read against the rules of
    the module docstring."""
    trees = {p: ast.parse(p.read_text(), str(p)) for p in _sources(root)}
    defined = {p: _defined(t) for p, t in trees.items()}
    package: dict[str, set[str]] = {}  # private names defined anywhere in a package
    definers: dict[tuple[str, str], set[tuple[Path, str]]] = {}  # (package, name) -> classes
    for p, (names, by_class) in defined.items():
        top = p.relative_to(root).parts[0]
        package.setdefault(top, set()).update(names)
        for cls, own in by_class.items():
            for name in own:
                definers.setdefault((top, name), set()).add((p, cls))
    found = []
    for p, tree in trees.items():
        top = p.relative_to(root).parts[0]
        names, _ = defined[p]
        classes = [n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)]
        owner = {id(sub): c.name for c in classes for sub in ast.walk(c)}
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Attribute) and _private(node.attr)):
                continue
            kind = _receiver(node)
            elsewhere = {t for t, known in package.items() if t != top and node.attr in known}
            if kind == "self":
                ok = node.attr in package[top] or not elsewhere
            elif kind == "super":
                ok = bool(definers.get((top, node.attr), set()) - {(p, owner.get(id(node)))}) \
                    or not elsewhere
            else:
                ok = node.attr in names
            if not ok:
                found.append((str(p.relative_to(root)), ast.unparse(node), node.lineno))
    return found


def test_no_private_attribute_is_read_across_modules():
    reads = private_attribute_reads()
    bad = [f"{f}:{line} reads {expr}" for f, expr, line in reads
           if (f, expr) not in KNOWN_PRIVATE_ATTRIBUTES]
    assert not bad, "private attributes read across modules:\n" + "\n".join(bad)
    fixed = KNOWN_PRIVATE_ATTRIBUTES - {(f, expr) for f, expr, _ in reads}
    assert not fixed, f"fixed already, drop them from KNOWN_PRIVATE_ATTRIBUTES: {sorted(fixed)}"


def test_nothing_imports_upward():
    bad = upward_imports()
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_no_module_uses_another_modules_private_names():
    uses = private_uses()
    bad = [f"{f}:{line} uses {used}" for f, used, line in uses if (f, used) not in KNOWN_PRIVATE]
    assert not bad, "private names used across modules:\n" + "\n".join(bad)
    fixed = KNOWN_PRIVATE - {(f, used) for f, used, _ in uses}
    assert not fixed, f"fixed already, drop them from KNOWN_PRIVATE: {sorted(fixed)}"


def _tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return root


@pytest.mark.parametrize("src", [
    "def f():\n    import agents.training\n",
    "from agents.training import model_meta\n",
    "import importlib\nimportlib.import_module('agents.commands')\n",
    "import agents.training as t\nt.train()\n",
])
def test_the_layer_check_sees_lazy_and_indirect_imports(tmp_path, src):
    root = _tree(tmp_path, {"coopnav_env/__init__.py": "", "agents/__init__.py": "",
                            "coopnav_env/sub/__init__.py": "", "coopnav_env/sub/probe.py": src,
                            "agents/fine.py": "import coopnav_env\n"})
    bad = upward_imports(root)
    assert bad and all(b.startswith("coopnav_env/sub/probe.py:") for b in bad)


def test_the_private_check_sees_names_modules_and_attributes(tmp_path):
    root = _tree(tmp_path, {
        "estimators/__init__.py": "", "estimators/_kern.py": "def _k(): pass\nK = 1\n",
        "estimators/threads.py": "from ._kern import K\n_TWINS = {}\n",
        "coopnav_env/__init__.py": "",
        "coopnav_env/probe.py": "from estimators.threads import _TWINS\n"
                                "from estimators import threads\nthreads._TWINS.clear()\n"
                                "from estimators._kern import K\n"})
    uses = {(f, used) for f, used, _ in private_uses(root)}
    assert uses == {("coopnav_env/probe.py", "estimators.threads._TWINS"),
                    ("coopnav_env/probe.py", "estimators._kern.K")}


def test_the_private_attribute_check_sees_other_objects_super_and_base_classes(tmp_path):
    root = _tree(tmp_path, {
        "estimators/__init__.py": "",
        "estimators/models.py": "class Block:\n    def __init__(self):\n"
                                "        self._window = 1\n    def _hook(self):\n"
                                "        return self._window\n",
        "estimators/base.py": "from .models import Block\n"
                              "class Est(Block):\n    def _hook(self):\n"
                              "        return super()._hook() + self._window\n"
                              "def use(b):\n    return b._window + b.__class__ and b._mine\n"
                              "_mine = 0\nclass Own:\n    _mine = 1\n",
        "coopnav_env/__init__.py": "",
        "coopnav_env/core.py": "class Core:\n    def _seeds(self):\n        self._c = 1\n",
        "agents/__init__.py": "",
        "agents/training.py": "from coopnav_env.core import Core\n"
                              "class Env(Core):\n    def _seeds(self):\n"
                              "        return super()._seeds() or self._c or self._own\n"
                              "    def reset(self):\n        self._own = 1\n"
                              "        return type(self)._own\n",
    })
    reads = {(f, expr) for f, expr, _ in private_attribute_reads(root)}
    assert reads == {("estimators/base.py", "b._window"),
                     ("agents/training.py", "super()._seeds"),
                     ("agents/training.py", "self._c")}
