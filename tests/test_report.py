"""paired_change and format_table (every "± %" figure coopnav reports), on hand-computed
values, and the teacher search's refine path on a scripted evaluation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.report import format_table, paired_change
from agents.results import METRICS, EvalResult


def result(policy: str, cauv, seed: int = 10**9, **metrics) -> EvalResult:
    """A result whose CAUV errors are ``cauv``; other metrics from ``metrics`` or fixed."""
    n = len(cauv)
    per = {"cauv_error_m": np.asarray(cauv, float), "fauv_error_m": np.ones(n),
           "surfacing_seconds": np.full(n, 100.0), "surfacings": np.full(n, 2.0),
           "reward": np.full(n, -1.0), "cauv_std_m": np.ones(n)}
    per.update({k: np.asarray(v, float) for k, v in metrics.items()})
    assert set(per) == set(METRICS)
    return EvalResult(policy=policy, episodes=n, seed=seed, env_kwargs={}, per_episode=per)


def test_paired_change_on_the_same_seeds_is_the_mean_paired_difference():
    base = result("fig8", [2.0, 4.0, 6.0])
    # every episode 1 m better on a 4 m mean: -25 %, no spread in the differences
    assert paired_change(result("a", [1.0, 3.0, 5.0]), base) == (-25.0, 0.0)
    # d = (1, 0) on a 3 m mean: +16.67 %; CI 1.96 * std(d, ddof=1) / sqrt(2) / 3 = 32.67 %
    d, h = paired_change(result("b", [3.0, 4.0]), result("fig8", [2.0, 4.0]))
    assert d == pytest.approx(100 * 0.5 / 3)
    assert h == pytest.approx(100 * 1.96 * math.sqrt(0.5) / math.sqrt(2) / 3)
    assert h == pytest.approx(32.6666667)
    # the pairing removes the noise both share: unpaired, the same errors give a wide CI
    assert paired_change(result("c", [2.5, 4.5, 6.5]), base) == (pytest.approx(12.5), 0.0)
    d, h = paired_change(result("c", [2.5, 4.5, 6.5], seed=1), base)
    assert d == pytest.approx(12.5) and h == pytest.approx(100 * math.hypot(2.263, 2.263) / 4,
                                                          rel=1e-3)


def test_paired_change_falls_back_to_unpaired_on_other_seeds_or_lengths():
    # means 2 and 3: -33.3 %; CIs 1.96 each (std sqrt(2) over sqrt(2)), combined in quadrature
    a, b = result("a", [1.0, 3.0], seed=5), result("fig8", [2.0, 4.0], seed=7)
    d, h = paired_change(a, b)
    assert d == pytest.approx(-100 / 3)
    assert h == pytest.approx(100 * math.hypot(1.96, 1.96) / 3)
    # the same first seed but another episode count: not paired either
    d2, h2 = paired_change(result("a", [1.0, 3.0, 2.0]), result("fig8", [2.0, 4.0]))
    assert d2 == pytest.approx(100 * (2.0 / 3 - 1))
    assert h2 == pytest.approx(100 * math.hypot(1.96 * 1 / math.sqrt(3), 1.96) / 3)


def test_paired_change_of_another_metric_and_of_one_episode():
    a = result("a", [1.0, 1.0], surfacing_seconds=[90.0, 110.0])
    b = result("fig8", [1.0, 1.0], surfacing_seconds=[100.0, 100.0])
    d, h = paired_change(a, b, key="surfacing_seconds")
    assert d == 0.0 and h == pytest.approx(100 * 1.96 * math.sqrt(200) / math.sqrt(2) / 100)
    assert paired_change(a, b) == (0.0, 0.0)  # the CAUV errors are equal
    d, h = paired_change(result("a", [3.0]), result("fig8", [2.0]))
    assert d == pytest.approx(50.0) and math.isnan(h)  # one episode: no CI


def test_format_table_rows_hand_computed():
    base = result("fig8", [2.0, 4.0, 6.0], surfacing_seconds=[100.0, 120.0, 140.0],
                  surfacings=[1.0, 2.0, 3.0], reward=[-1.0, -2.0, -3.0])
    greedy = result("greedy", [1.0, 3.0, 5.0])
    text = format_table([base, greedy])
    lines = text.split("\n")
    assert lines[0] == ("| policy | CAUV error (m) | FAUV error (m) | surfacing (veh-s) | "
                        "surfacings | reward | CAUV vs fig8 |")
    assert lines[1] == "|---|---|---|---|---|---|---|"
    # CI of (2, 4, 6): 1.96 * 2 / sqrt(3) = 2.263; of (100, 120, 140): 22.6; of (1, 2, 3): 1.1
    assert lines[2] == ("| fig8 | 4.000 ± 2.263 | 1.000 ± 0.000 | 120.0 ± 22.6 | 2.0 ± 1.1 | "
                        "-2.0 ± 1.1 |  |")
    assert lines[3] == ("| greedy | 3.000 ± 2.263 | 1.000 ± 0.000 | 100.0 ± 0.0 | 2.0 ± 0.0 | "
                        "-1.0 ± 0.0 | -25.0 ± 0.0 % |")
    assert len(lines) == 4


def test_format_table_without_its_baseline_and_with_one_episode():
    one = result("greedy", [1.5])
    text = format_table([one])  # no fig8 among the results: no comparison column
    assert text.split("\n") == [
        "| policy | CAUV error (m) | FAUV error (m) | surfacing (veh-s) | surfacings | reward |",
        "|---|---|---|---|---|---|",
        "| greedy | 1.500 ± 0.000 | 1.000 ± 0.000 | 100.0 ± 0.0 | 2.0 ± 0.0 | -1.0 ± 0.0 |"]
    assert format_table([one], baseline=None) == text
    # another baseline by name; a one-episode pair has no CI: printed as 0.0
    rows = format_table([result("rr", [2.0]), one], baseline="rr").split("\n")
    assert rows[0].endswith("| CAUV vs rr |")
    assert rows[3].endswith("| -25.0 ± 0.0 % |")


class _Scripted:
    """Mean CAUV errors by (threshold_m, first seed, episodes): what the search sees."""

    def __init__(self, table):
        self.table, self.calls = table, []

    def __call__(self, policy, episodes, seed, env_kwargs, n_envs):
        key = (policy.threshold_m, seed, episodes)
        self.calls.append(key)
        value = self.table[key]

        class R:
            def mean(self, k):
                return {"cauv_error_m": value, "surfacing_seconds": 0.0}[k]
        return R()


def test_the_teacher_search_ranks_finalists_on_all_their_episodes(monkeypatch):
    """The refine path on a scripted evaluation: the first round's best (0.3) falls behind
    after its 4 more episodes; the winner is the lowest mean over 3 + 4 episodes."""
    import agents.learned.teacher as teacher
    from coopnav_env.env import make_env_config

    S = 5 * 10**7
    fake = _Scripted({(0.3, S, 3): 1.0, (1.0, S, 3): 1.1, (3.0, S, 3): 2.0,
                      (0.3, S + 3, 4): 1.5, (1.0, S + 3, 4): 1.0})
    monkeypatch.setattr(teacher, "evaluate_policy", fake)
    out = teacher.search_teacher(make_env_config(task="coopnav/Paper-v1"),
                                 {"threshold_m": [0.3, 1.0, 3.0]}, S, 3, top=2, refine=4)
    assert out["best"] == {"threshold_m": 1.0}
    assert out["seeds"] == [S, S + 7]
    refined = {r["kwargs"]["threshold_m"]: r.get("refined_cauv_error_m")
               for r in out["results"]}
    # (1.0 * 3 + 1.5 * 4) / 7 and (1.1 * 3 + 1.0 * 4) / 7; the third is no finalist
    assert refined[0.3] == pytest.approx(9 / 7) and refined[1.0] == pytest.approx(7.3 / 7)
    assert refined[3.0] is None
    assert fake.calls == [(0.3, S, 3), (1.0, S, 3), (3.0, S, 3), (0.3, S + 3, 4),
                          (1.0, S + 3, 4)]
    # top larger than the grid: every combination is a finalist; refine 0: no second round
    fake.table.update({(3.0, S + 3, 4): 0.1})
    fake.calls.clear()
    out = teacher.search_teacher(make_env_config(task="coopnav/Paper-v1"),
                                 {"threshold_m": [0.3, 1.0, 3.0]}, S, 3, top=5, refine=4)
    assert out["best"] == {"threshold_m": 3.0}  # (2.0 * 3 + 0.1 * 4) / 7 = 0.914 wins
    assert len(fake.calls) == 6
    fake.calls.clear()
    out = teacher.search_teacher(make_env_config(task="coopnav/Paper-v1"),
                                 {"threshold_m": [0.3, 1.0, 3.0]}, S, 3, top=2, refine=0)
    assert out["best"] == {"threshold_m": 0.3} and out["seeds"] == [S, S + 3]
    assert len(fake.calls) == 3
