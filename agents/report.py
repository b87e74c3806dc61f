"""Tables of evaluation results: the paired change against a baseline and the Markdown table.

Every "+- %" figure coopnav reports comes from :func:`paired_change`: the relative change
of a metric against a baseline with its 95 % CI, paired over the episodes when both ran
the same seeds; :func:`format_table` is ``coopnav evaluate``'s and the examples' table.
"""

from __future__ import annotations

import math

import numpy as np

from coopnav_env.metrics import ci95

from .results import METRICS, EvalResult

__all__ = ["paired_change", "format_table"]


def paired_change(result: EvalResult, base: EvalResult, key: str = "cauv_error_m"
                  ) -> tuple[float, float]:
    """Relative change of ``key`` vs ``base`` and its 95 % CI half-width, both in %.

    Paired over episodes when both ran the same seeds (the env's noise is the
    same for every policy on a seed, so the paired difference is much less
    noisy), unpaired otherwise.
    """
    a, b = result.per_episode[key], base.per_episode[key]
    m = float(np.mean(b))
    if result.seed == base.seed and a.shape == b.shape:
        d = a - b
        return 100.0 * float(np.mean(d)) / m, 100.0 * ci95(d) / m
    return 100.0 * (float(np.mean(a)) / m - 1.0), 100.0 * math.hypot(ci95(a), ci95(b)) / m


def format_table(results: list[EvalResult], baseline: str | None = "fig8") -> str:
    """A Markdown table of mean +- 95 % CI per policy (and the CAUV change vs ``baseline``,
    paired over the seeds, with its 95 % CI)."""
    base = next((r for r in results if r.policy == baseline), None)
    compare = base is not None  # no baseline among the results: no comparison column
    head = ("| policy | CAUV error (m) | FAUV error (m) | surfacing (veh-s) | surfacings | "
            "reward |" + (f" CAUV vs {baseline} |" if compare else ""))
    lines = [head, "|" + "---|" * (7 if compare else 6)]
    for r in results:
        cells = [r.policy]
        for k in METRICS[:5]:
            fmt = "{:.3f} ± {:.3f}" if k.endswith("_m") else "{:.1f} ± {:.1f}"
            ci = r.ci(k)
            cells.append(fmt.format(r.mean(k), 0.0 if math.isnan(ci) else ci))
        if compare and base is not r:
            d, h = paired_change(r, base)
            cells.append(f"{d:+.1f} ± {0.0 if math.isnan(h) else h:.1f} %")
        elif compare:
            cells.append("")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
