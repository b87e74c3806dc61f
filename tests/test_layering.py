"""The layers and the module boundaries, read from the source with ``ast``.

Layers, bottom up: ``estimators`` -> ``coopnav_env`` (simulator, envs, drivers) ->
``agents`` -> experiments and the CLI (``examples``, ``benchmarks``; the CLI finds the
upper layers' commands through entry points). No module imports a package above its own,
not even inside a function. No module uses another module's private names (``_x``):
what two modules share is public in one of them.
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
