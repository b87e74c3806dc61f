"""Sphinx configuration of the coopnav documentation (MyST Markdown, furo).

Build (from the repository root; what ``.ci/run`` does)::

    python -m sphinx -W -n -b html docs docs/_build/html

The task, estimator, API and architecture pages are generated from the registries
and the docstrings at build time (``docs/_ext/coopnav_pages.py``), and the tutorials
in ``docs/tutorials_src/`` are run by sphinx-gallery during the build.
"""

from __future__ import annotations

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(DOCS / "_ext"))

project = "coopnav"
author = "coopnav developers"
copyright = "2026, coopnav developers"
release = "0.1.0"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "sphinx_gallery.gen_gallery",
    "coopnav_pages",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "_generated", "_inventories", "tutorials_src", "**/*.ipynb",
                    "tutorials/*.py", "tutorials/*.json", "tutorials/*.zip",
                    "tutorials/*.md5", "tutorials/*.codeobj.json"]
templates_path: list[str] = []

html_theme = "furo"
html_title = "coopnav"
html_static_path = ["_static"]
html_favicon = "_static/coopnav.svg"

myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# numpy-style docstrings; parameter types as text, not cross-references (they are shapes
# such as "(B, N, 3) array", which no inventory can resolve)
napoleon_numpy_docstring = True
napoleon_google_docstring = False
napoleon_use_param = False
napoleon_use_rtype = False
napoleon_use_ivar = True
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_typehints_format = "short"
autodoc_preserve_defaults = True
# an override without a docstring of its own gets none (not Gymnasium's, Google style)
autodoc_inherit_docstrings = False

# -- cross-references -------------------------------------------------------------------
# No network here: the inventories are local files. Python's comes with Debian's
# python3.11-doc package (.ci/run installs it); numpy's and Gymnasium's are the short lists
# of names these docs reference, in docs/_inventories/*.txt (written to objects.inv files
# at build time by coopnav_pages).
PY_INV = Path("/usr/share/doc/python3.11/html/objects.inv")
intersphinx_mapping = {
    "python": ("https://docs.python.org/3", str(PY_INV)),
    "numpy": ("https://numpy.org/doc/stable", str(DOCS / "_build" / "inv" / "numpy.inv")),
    "gymnasium": ("https://gymnasium.farama.org",
                  str(DOCS / "_build" / "inv" / "gymnasium.inv")),
}
intersphinx_timeout = 5

# an ambiguous short name in a type field ("(mean, cov)") links to one of its targets
suppress_warnings = ["ref.python"]
nitpicky = True
nitpick_ignore_regex = [
    # third-party packages without a reachable inventory
    (r"py:.*", r"(pettingzoo|stable_baselines3|sb3_contrib|torch|numba|tqdm|ray|sympy|torchrl"
              r"|tensordict|benchmarl)(\..*)?"),
    # gymnasium's inventory lists VectorWrapper under gymnasium.vector only
    (r"py:class", r"gymnasium\.vector\.vector_env\.VectorWrapper"),
    # annotations spelled through module aliases (np., npt.)
    (r"py:.*", r"(np|npt)\..*"),
    # numpy-style type fields are prose and shapes ("(B, N, 3) array", "length 3n",
    # "T+1"): what napoleon turns into cross-references but is no Python name
    (r"py:class", r".*[^\w.].*|\d.*|\.+|[A-Z]|[a-z]|[a-z]+\d"),
    # private helpers and base classes named in docstrings are not in the reference
    (r"py:.*", r"(.*\.)?_[A-Za-z]\w*(\..*)?"),
]

# -- tutorials (sphinx-gallery: each script runs during the build) ------------------------
sphinx_gallery_conf = {
    "examples_dirs": str(DOCS / "tutorials_src"),
    "gallery_dirs": str(DOCS / "tutorials"),
    "filename_pattern": r"/tutorial_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "sphinx_gallery.sorting.FileNameSortKey",
    "abort_on_example_error": True,
    "show_memory": False,
    "min_reported_time": 1,
    "matplotlib_animations": False,
    "write_computation_times": False,
}
