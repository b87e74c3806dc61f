"""The documentation against the code: generated pages, the README's size and links.

The task, estimator, API and architecture pages are generated from the registries at build
time (``docs/_ext/coopnav_pages.py``); the task pages are also committed (the README links
to them), so a test compares the committed copy with what the generator writes today.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

import coopnav_env  # noqa: F401  (registers the task ids)
import estimators
from coopnav_env.tasks import suite_tasks

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = (ROOT / "README.md").read_text()


def _pages():
    spec = importlib.util.spec_from_file_location("coopnav_pages", DOCS / "_ext" /
                                                  "coopnav_pages.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("coopnav_pages", mod)
    spec.loader.exec_module(mod)
    return mod


PAGES = _pages()


@pytest.mark.parametrize("task", suite_tasks(), ids=lambda t: t.id)
def test_committed_task_page_is_what_the_generator_writes(task):
    page = DOCS / "tasks" / f"{task.name.lower()}-v{task.version}.md"
    assert page.is_file(), f"no page for {task.id}: run python docs/_ext/coopnav_pages.py"
    assert page.read_text() == PAGES.task_page(task, suite_tasks()), (
        f"{page.relative_to(ROOT)} is stale: run python docs/_ext/coopnav_pages.py")


@pytest.mark.parametrize("task", suite_tasks(), ids=lambda t: t.id)
def test_task_page_tables_every_observation_entry_of_its_spec(task):
    text = PAGES.task_page(task, suite_tasks())
    env = coopnav_env.parallel_env(task=task.id)
    spec = env.config.obs_spec
    for f in spec.features:
        name = re.sub(r"^(cauv\.)?fauv_\d+\.", lambda m: (m.group(1) or "") + "fauv_i.", f.name)
        row = next((r for r in text.splitlines() if r.startswith(f"| `{name}` |")), None)
        assert row is not None, f"{task.id}: {name} missing from the observation table"
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[1] == f.doc and (cells[4], cells[5]) == (f"{f.low:g}", f"{f.high:g}")
    for section in ("## Description", "## Parameters and their sources", "## Action space",
                    "## Observation space", "## Reward", "## Budget", "## Episode end",
                    "## Reference values and scores", "## Version history"):
        assert section in text
    assert f"Discrete({task.n_auvs})" in text and f"{task.surfacing_budget:g}" in text
    for src in task.sources:
        assert src in text


def test_references_show_when_the_accessor_returns_them(monkeypatch):
    import coopnav_env.tasks as tasks

    monkeypatch.delattr(tasks, "task_references", raising=False)
    assert PAGES.NOT_MEASURED in PAGES.references_section("coopnav/Paper-v1")
    monkeypatch.setattr(tasks, "task_references", lambda task_id: None, raising=False)
    assert PAGES.NOT_MEASURED in PAGES.references_section("coopnav/Paper-v1")
    monkeypatch.setattr(tasks, "task_references",
                        lambda task_id: {"best_fixed": 0.974, "privileged": {"error": 0.812}},
                        raising=False)
    text = PAGES.references_section("coopnav/Paper-v1")
    assert PAGES.NOT_MEASURED not in text
    assert "| best_fixed | 0.974 |" in text and "| privileged.error | 0.812 |" in text


@pytest.mark.parametrize("name", PAGES.estimator_names())
def test_every_estimator_page_carries_its_docstring_and_equations(name):
    text = PAGES.estimator_page(name)
    cls = estimators.estimator_class(name)
    mod = sys.modules[cls.__module__]
    assert text.startswith(f"# `{name}`")
    first = next(x for x in mod.__doc__.strip().splitlines() if x.strip())
    assert first.strip() in text
    for eq in PAGES.paper_equations(mod.__doc__, cls.__doc__):
        assert f"eq. {eq}" in text
    assert f"`{estimators.family(name)}`" in text
    for what, module in PAGES.choices_of(name):  # a variant's choices, described
        assert what in text and module.__name__ in text


def test_every_registered_estimator_name_has_a_page():
    names = set(PAGES.estimator_names())
    for name in estimators.available():  # an old name is listed on its variant's page
        assert name in names or any(name in PAGES.aliases_of(n) for n in names), name


def test_paper_equations_are_read_from_the_docstrings():
    assert PAGES.paper_equations("Section III, eqs. 5-6; eq. 2 and eq. 8") == [2, 5, 6, 8]
    assert 5 in PAGES.paper_equations(sys.modules["estimators.alg2_slam_ekf"].__doc__)


def test_architecture_lists_every_public_module_in_its_layer():
    mods = PAGES.public_modules()
    pkg_files = [p for top in ("coopnav_kernels", "estimators", "coopnav_env", "agents")
                 for p in (ROOT / top).rglob("*.py")
                 if not any(part.startswith("_") and part != "__init__.py"
                            for part in p.relative_to(ROOT).parts)]
    expected = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
                for p in pkg_files}
    assert expected == set(mods)
    assert PAGES.layer_of("coopnav_env.cli") == "experiments and CLI"
    assert PAGES.layer_of("coopnav_env.world") == "simulator and envs"
    assert PAGES.layer_of("estimators.ekf") == "estimators"
    assert "_generated/modules.md" in (DOCS / "architecture.md").read_text()


def test_plain_text_tables_of_docstrings_become_definition_lists():
    lines = ["Kinds:", "", "``a``    first entry", "         continued", "``bb``   second",
             "", "Code::", "", "    x    y", "    z    w"]
    out = PAGES.aligned_tables_to_definitions(lines)
    assert out[2:8] == ["``a``", "    first entry", "    continued", "``bb``", "    second", ""]
    assert out[-2:] == ["    x    y", "    z    w"]  # a literal block stays as it is
    table = ["=====  ====", "a      b", "=====  ===="]
    assert PAGES.aligned_tables_to_definitions(table) == table
    assert PAGES.escape_stars("f(**kwargs) and ``*x`` and *emph*") == \
        "f(\\*\\*kwargs) and ``*x`` and *emph*"


def test_readme_is_short_and_links_only_to_files_that_exist():
    assert len(README.splitlines()) <= 250
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README)
    assert len(links) >= 15
    for link in links:
        if not link.startswith("http"):
            assert (ROOT / link).exists(), f"README links to a missing file: {link}"
    # a newcomer's two questions are answered one click from the README
    assert "[Getting started](docs/getting-started.md)" in README
    assert "(docs/tasks/paper-v1.md#observation-space)" in README
    assert "## A first training run" in (DOCS / "getting-started.md").read_text()


def test_readme_markers_the_writers_fill_are_there():
    for name in ("suite-headline", "learned-headline"):
        assert f"<!-- {name} -->" in README and f"<!-- /{name} -->" in README
    suite = (DOCS / "results" / "suite.md").read_text()
    learned = (DOCS / "results" / "learned.md").read_text()
    assert "<!-- suite-tables -->" in suite and "<!-- /suite-tables -->" in suite
    assert "<!-- learned-tables -->" in learned and "<!-- /learned-tables -->" in learned
    # the learned headline's rows are those of the page its writer fills
    block = README.split("<!-- learned-headline -->")[1].split("<!-- /learned-headline -->")[0]
    for task in suite_tasks():
        head = next(r for r in block.splitlines() if r.startswith(f"| {task.id} |"))
        assert head.split("|")[2].strip() in learned


def test_readme_ten_line_example_runs():
    code = re.search(r"## A ten-line env example\n\n```python\n(.*?)```", README, re.S).group(1)
    assert len(code.strip().splitlines()) <= 10
    scope: dict = {}
    exec(compile(code, "README", "exec"), scope)
    env = scope["env"]
    assert env.agents == [] and env.truth_metrics()["cauv_error_m"] > 0
    assert "cauv_error_m" not in scope["infos"]["cauv"]  # no truth beside the observations


def _example(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_learned_writer_fills_the_page_and_the_readme_headline(tmp_path):
    learned = _example("learned_schedulers")
    page, readme = tmp_path / "learned.md", tmp_path / "README.md"
    page.write_text("<!-- learned-tables -->\n<!-- /learned-tables -->\n")
    readme.write_text("x\n<!-- learned-headline -->\n<!-- /learned-headline -->\ny\n")
    md = ("**coopnav/Paper-v1** (budget 125 veh-s)\n\n| policy | seeds | CAUV error (m) | "
          "score | vs greedy | vs planner | decision (ms) | actions | training |\n"
          "|---|---|---|---|---|---|---|---|---|\n"
          "| pretrained | 1000000000+300 | 0.915 ± 0.039 | 16.4 ± 17.5 | +11.2 ± 15.0 | "
          "-18.9 ± 28.4 (100 seeds) | 0.218 | mode | 9.8 min (distill) |\n"
          "| pretrained-decentralized | 1000000000+300 | 0.942 ± 0.038 | 2.3 ± 16.1 | "
          "-2.9 ± 14.8 | -39.7 ± 29.2 (100 seeds) | 0.191 | mode | 2.0 min (ppo) |\n"
          "| planner | 1000000000+100 | 0.909 ± 0.066 | 33.1 ± 25.8 | +30.1 ± 23.7 |  | "
          "8.191 |  |  |\n")
    learned.write_readme_tables(page, md, [], headline=readme)
    assert "| pretrained | 1000000000+300 | 0.915 ± 0.039 |" in page.read_text()
    text = readme.read_text()
    assert text.startswith("x\n") and text.endswith("y\n")
    assert ("| coopnav/Paper-v1 | 16.4 ± 17.5 | +11.2 ± 15.0 | -18.9 ± 28.4 (100 seeds) | "
            "0.218 (planner 8.191) | 9.8 min (distill) | 2.3 ± 16.1 |") in text
