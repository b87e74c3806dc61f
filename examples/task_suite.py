"""The task suite as a script: ``python examples/task_suite.py ARGS`` is ``coopnav suite ARGS``.

Every reference policy (round robin, Fig. 8, periodic surfacing at the budget, greedy,
the look-ahead planner, the privileged reference) on every task, in resumable chunks on
local processes or Ray, with normalized scores (see :mod:`agents.suite` and
``coopnav suite --help``)::

    python examples/task_suite.py --out results/task_suite --figures docs/figures \\
        --docs docs/results/suite.md --readme README.md
"""

from __future__ import annotations

import sys

from coopnav_env.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["suite", *sys.argv[1:]]))
