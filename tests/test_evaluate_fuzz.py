"""Property: random bad command lines of ``coopnav evaluate`` are refused cleanly.

Hypothesis draws one to three corruptions of a valid command line (flags of the wrong
type, out of range, NaN or infinite; unknown policy, task and estimator names; a policy
flag given to a policy that does not read it; unwritable or wrong-kind output paths;
sizes beyond the machine's memory; unknown flags), each invalid whatever the others
are, plus harmless valid flags. Every case must exit 2 with one ``coopnav: error:``
line, no traceback, and leave the working folder untouched (``tests/cli_fuzz.py``).
"""

from __future__ import annotations

from cli_fuzz import refusal_checker
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

BASE = ["evaluate", "--policy", "round_robin", "--episodes", "1", "--mission-time", "10",
        "--quiet"]

BAD_INT = ["0", "-1", "-100", "abc", "1.5", "nan", "inf", "", "1e3", "0x10", "True", "--"]
BAD_FLOAT = ["abc", "", "nan", "inf", "-inf", "NaN", "1,5", "--"]
HUGE = "1000000000000"

CORRUPTIONS = {
    "episodes": st.sampled_from(BAD_INT).map(lambda v: ["--episodes", v]),
    "n_envs": st.sampled_from(BAD_INT).map(lambda v: ["--n-envs", v]),
    "seed": st.sampled_from(["-1", "-7", "x", "1.5", "nan", ""]).map(lambda v: ["--seed", v]),
    "mission_time": st.sampled_from(["7", "-5", "0", "3.3", "1e7", "1e300", "-inf"]
                                    + BAD_FLOAT).map(lambda v: ["--mission-time", v]),
    "estimator": st.sampled_from(["nope", "", "ALG2", "alg 2", "alg2 "]).map(
        lambda v: ["--estimator", v]),
    "budget": st.sampled_from(["-1", "0", "nan", "abc", "-inf", "", "fig9"]).map(
        lambda v: ["--surfacing-budget", v]),
    "policy": st.sampled_from(["nope", "", "PERIODIC", "missing.zip", "adir.zip",
                               "pretrained", "pretrained-decentralized", "model.zip/x"]).map(
        lambda v: ["--policy", v]),
    "task": st.sampled_from(["nope", "", "coopnav/Nope-v1", "coopnav/Paper-v9", "Paper"]).map(
        lambda v: ["--task", v]),
    "foreign_flag": st.sampled_from([
        ["--policy", "greedy", "--surfacing-per-hour", "500"],
        ["--policy", "fig8", "--surfacing-per-hour", "-1"],
        ["--policy", "round_robin", "--threshold", "2"],
        ["--policy", "periodic", "--threshold", "1"],
        ["--policy", "fig7", "--threshold", "nan"]]),
    "flag_value": st.sampled_from([
        ["--policy", "periodic", "--surfacing-per-hour", v] for v in ("-1", "0", "nan", "inf")]
        + [["--policy", "greedy", "--threshold", v] for v in ("-1", "nan", "inf", "-inf")]),
    "out": st.sampled_from(["adir", "afile/r.json", "/proc/coopnav-fuzz/r.json", "",
                            "afile/sub/r.json", "."]).map(lambda v: ["--out", v]),
    "huge": st.sampled_from([["--episodes", HUGE, "--n-envs", HUGE],
                             ["--episodes", HUGE + "0"],
                             ["--episodes", HUGE, "--n-envs", "100000000"]]),
    "unknown": st.sampled_from([["--bogus"], ["--episodes"], ["extra"], ["--n-envz", "3"],
                                ["--json=1"], ["--policy"]]),
}
# valid flags (given before the corruptions, they cannot repair one)
VALID = st.sampled_from([["--json"], ["--seed", "1000000000"], ["--out", "new/r.json"],
                         ["--out", "r.json"], ["--quiet"], ["--seed", "2000000000"]])


@st.composite
def bad_command_lines(draw):
    kinds = draw(st.lists(st.sampled_from(sorted(CORRUPTIONS)), min_size=1, max_size=3,
                          unique=True))
    # the valid flags first: argparse keeps a repeated flag's last value, the corruption's
    parts = draw(st.lists(VALID, max_size=2)) + draw(st.permutations(
        [draw(CORRUPTIONS[k]) for k in kinds]))
    return BASE + [x for p in parts for x in p]


@settings(max_examples=500, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                 HealthCheck.too_slow])
@given(argv=bad_command_lines())
def test_bad_evaluate_command_lines_are_refused_cleanly(argv, tmp_path_factory):
    work = tmp_path_factory.getbasetemp() / "evaluate-fuzz"
    if not work.exists():
        work.mkdir()
        (work / "afile").write_text("a file, not a folder")
        (work / "adir").mkdir()
        (work / "adir" / "mine.txt").write_text("someone's own file")
        (work / "adir.zip").mkdir()
        (work / "r.json").write_text("{}\n")  # a previous result
    with refusal_checker(work) as check:
        check(argv)
