"""`coopnav reproduce`: every experiment at small size, its outputs and the claims that hold.

Where coopnav disagrees with the paper the test pins what coopnav finds (README, Results).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from coopnav_env.cli import main
from coopnav_env.io import MARKER
from coopnav_env.reproduce import (
    PAPER_TABLE1,
    crossing_claims,
    fig2,
    fig4,
    fig5,
    fig7,
    fig8,
    obs_time_sweep,
    shift_factor,
    table1,
    table1_estimators,
)
from estimators import available


@pytest.fixture(scope="module")
def t1():
    return table1(runs=100, seed=0, out=None, progress=False)


def test_table1_command_writes_the_documented_json(tmp_path, capsys):
    out = tmp_path / "t1"
    assert main(["reproduce", "table1", "--runs", "12", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "Alg2" in printed and "paper mean" in printed
    assert {p.name for p in out.iterdir()} == {"table1.json", "table1.csv", "table1.png",
                                               "run.json", MARKER}
    data = json.loads((out / "table1.json").read_text())
    assert data["runs"] == 12
    # the paper's rows, the references, then the simulation's variants: every registered
    # estimator but the filters built for real data (odometry-bias states, invariant EKF)
    rows = table1_estimators(variants=True, real_data=False)
    assert list(data["algorithms"]) == rows
    real = {"prediction_bias", "alg2_bias", "cekf_bias", "alg2_inv", "cekf_inv",
            "alg2_bias_inv", "cekf_bias_inv", "alg2_inv_smw_sor", "cekf_inv_smw_sor"}
    assert sorted(rows) == sorted(set(available(aliases=False)) - real)
    assert set(table1_estimators(variants=True)) == set(available(aliases=False))
    assert table1_estimators()[:5] == list(PAPER_TABLE1)
    assert table1_estimators() == ["prediction", "cona", "cona_modified", "alg1", "alg2", "cekf",
                                   "ci"]
    # the variants follow the rows, prediction's first
    from estimators import family

    assert family(table1_estimators(variants=True)[7]) == "prediction"
    for s in data["algorithms"].values():
        assert s["mean_error_m"] > 0 and s["variance"] >= 0
    meta = json.loads((out / "run.json").read_text())
    assert meta["seed"] == 0 and meta["config"]["name"] == "paper_table1"
    assert "coopnav_version" in meta


def test_table1_claims_at_100_runs(t1):
    a = {n: s["mean_error_m"] for n, s in t1["algorithms"].items()}
    # the paper's ordering at observation time 5 s
    assert a["alg2"] < a["alg1"] < a["prediction"]
    # prediction only is near the paper's 8.2 m (the Q reading was chosen for it)
    assert 7.0 < a["prediction"] < 10.0
    # the paper finds CONA worse than prediction only, and modified CONA worse still
    # in its Table; coopnav agrees on the first (by a wider margin: ~17 m vs 11.6 m)
    assert a["cona"] > a["prediction"] and a["cona_modified"] > a["prediction"]
    # beyond the paper: Alg2 is as good as the centralized EKF, CI is conservative
    # (0.007 m here, 0.003 m at 400 runs; a slip such as moving the FAUVs that eq. 6 holds
    # still costs Alg2 > 0.1 m)
    assert abs(a["alg2"] - a["cekf"]) < 0.03
    assert a["alg2"] < a["ci"] < a["prediction"]
    assert t1["algorithms"]["alg1"]["nees_cauv"] > 2 * t1["algorithms"]["alg2"]["nees_cauv"]
    assert list(t1["algorithms"]) == table1_estimators(variants=True, real_data=False)


def test_table1_estimators_flag_chooses_the_rows(tmp_path, capsys):
    """--estimators all gives every registered estimator (the command's default rows
    bit-identical), a,b those rows; a bad value is one clear error, exit 2, nothing made."""
    out = tmp_path / "t1"
    assert main(["reproduce", "table1", "--runs", "6", "--out", str(out / "all"), "--quiet",
                 "--estimators", "all", "--json"]) == 0
    every = json.loads(capsys.readouterr().out)["algorithms"]
    assert list(every) == table1_estimators(variants=True)
    assert main(["reproduce", "table1", "--runs", "6", "--out", str(out / "two"), "--quiet",
                 "--estimators", "alg2,cekf_inv", "--json"]) == 0
    two = json.loads(capsys.readouterr().out)["algorithms"]
    assert list(two) == ["alg2", "cekf_inv"]
    assert two["alg2"] == every["alg2"] and two["cekf_inv"] == every["cekf_inv"]
    for bad, says in ((["nope"], "estimator must be one of"), (["alg1_fej"], "no fej choice"),
                      (["alg2,alg2"], "names a row twice"), ([","], "needs 'all' or names")):
        assert main(["reproduce", "table1", "--out", str(out / "bad"), "--estimators", *bad]) == 2
        err = capsys.readouterr().err
        assert err.startswith("coopnav: error: --estimators") and says in err, err
        assert len(err.strip().splitlines()) == 1 and not (out / "bad").exists()
    assert main(["reproduce", "fig5", "--out", str(out / "bad"), "--estimators", "all"]) == 2
    assert "use it with table1 or all" in capsys.readouterr().err


def test_observation_time_sweep_and_claims():
    sweep = obs_time_sweep(["prediction", "alg1", "alg2"], runs=30, seed=0,
                           obs_times=(1.0, 5.0, 40.0), progress=False)
    c = sweep["curves"]
    assert sweep["observation_times"] == [1.0, 5.0, 40.0]
    for n in c:
        assert len(c[n]["cauv"]) == 3 and len(c[n]["fauv"]) == 3
    # prediction does not depend on the observation time (common random numbers)
    assert np.ptp(c["prediction"]["cauv"]) < 1e-9
    # Alg2 better than Alg1 at short observation times (the paper's claim, below 10 s)
    claims = crossing_claims(sweep)
    assert claims["alg2_better_below_10s"]
    # errors grow with the observation time for the cooperative filters
    assert c["alg2"]["cauv"][2] > c["alg2"]["cauv"][0]
    s = shift_factor(sweep, "alg2")
    assert 0.5 <= s["best_shift_factor"] <= 8.0 and s["paper_shift_factor"] == 3.0


def test_fig4_writes_plot_and_shift(tmp_path):
    r = fig4(runs=10, seed=0, out=tmp_path / "f4", progress=False, obs_times=(2.0, 10.0, 30.0))
    assert set(r["shift"]) == {"alg1", "alg2"}
    assert (tmp_path / "f4" / "fig4.png").exists() and (tmp_path / "f4" / "fig4.json").exists()
    # the FAUV error exceeds the CAUV error (the paper's Fig. 4a)
    assert all(f > c for f, c in zip(r["curves"]["alg2"]["fauv"], r["curves"]["alg2"]["cauv"]))


def test_fig5_prediction_three_sigma_bound_holds(tmp_path):
    r = fig5(seed=0, out=tmp_path / "f5", bound_runs=6)
    d = r["vehicle_0"]
    assert len(d["x_error"]) == len(r["times"]) == 3001
    assert d["inside_3sigma_fraction_over_runs"] > 0.9
    assert (tmp_path / "f5" / "fig5.png").exists()


def test_fig7_cauv_error_stays_bounded_when_fauv1_is_surfaced(tmp_path):
    r = fig7(seed=0, out=tmp_path / "f7", bound_runs=8)
    w = r["vehicle_0"]["window_mean_error_over_runs_m"]
    assert r["times"][-1] == pytest.approx(700.0)
    # prediction only drifts without bound; Alg2 with FAUV1 at the surface does not
    assert w["prediction"][-1] > 4 * w["prediction"][0]
    assert w["alg2"][-1] < 5.0
    assert w["alg2"][-1] < 0.25 * w["prediction"][-1]
    assert r["vehicle_0"]["inside_3sigma_fraction_over_runs"] > 0.9


def test_fig8_reports_cauv_and_fauv1(tmp_path):
    r = fig8(seed=0, out=tmp_path / "f8", bound_runs=4)
    assert "vehicle_0" in r and "vehicle_1" in r
    w = r["vehicle_0"]["window_mean_error_over_runs_m"]
    assert w["alg2"][-1] < 0.25 * w["prediction"][-1]
    assert (tmp_path / "f8" / "fig8.png").exists()


def test_fig2_tracks(tmp_path):
    r = fig2(seed=0, out=tmp_path / "f2")
    assert r["mean_error_m"]["alg2"][0] < r["mean_error_m"]["prediction"][0]
    assert (tmp_path / "f2" / "fig2.png").read_bytes()[:4] == b"\x89PNG"


def test_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        main(["reproduce", "table9"])
    with pytest.raises(SystemExit):
        main(["reproduce", "table1", "--runs", "0"])
    assert "must be a positive integer" in capsys.readouterr().err
