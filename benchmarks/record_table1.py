"""Record (or compare against) the Table I eq. 7 errors of every estimator.

    PYTHONPATH=$PWD python benchmarks/record_table1.py --save before.npz
    PYTHONPATH=$PWD python benchmarks/record_table1.py --compare before.npz

Runs ``run_monte_carlo(preset("paper_table1"), table1_estimators(variants=True), runs=400,
seed=0)`` (all of Table I's rows: the paper's, the references and the variants) and
either saves every estimator's (runs, N) error array or prints the largest
relative difference against a saved file (the speed work must keep results to
~1e-9 relative). A saved file's estimators are matched by their grammar names
(:func:`estimators.canonical_name`), so files recorded under the variants' old names
(``alg2_fej_so``) compare with their rows (``alg2_fej_smw_sor``); a row missing from
either side is listed.
"""

from __future__ import annotations

import argparse

import numpy as np

from coopnav_env import preset
from coopnav_env.reproduce import table1_estimators
from coopnav_env.runner import run_monte_carlo
from estimators import canonical_name


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--save")
    p.add_argument("--compare")
    p.add_argument("--runs", type=int, default=400)
    args = p.parse_args()
    res = run_monte_carlo(preset("paper_table1"), table1_estimators(variants=True),
                          runs=args.runs, seed=0, progress=False)
    arrays = {f"err_{n}": res.err[n] for n in res.names}
    arrays.update({f"nees_{n}": res.nees[n] for n in res.names})
    if args.save:
        np.savez(args.save, **arrays)
        print(f"saved {args.save}")
    if args.compare:
        saved = np.load(args.compare)
        ref = {}
        for k in saved.files:
            kind, _, name = k.partition("_")
            ref[f"{kind}_{canonical_name(name)}"] = saved[k]
        missing = sorted(set(arrays) ^ set(ref))
        if missing:
            print(f"not in both: {', '.join(missing)}")
        worst = 0.0
        for k in sorted(set(arrays) & set(ref)):
            a, r = arrays[k], ref[k]
            rel = float(np.max(np.abs(a - r) / np.maximum(np.abs(r), 1e-300)))
            worst = max(worst, rel) if k.startswith("err_") else worst
            print(f"{k:22s} max rel diff {rel:.3e}   mean CAUV {a[:, 0].mean():.6f}")
        print(f"max relative difference of the eq. 7 errors: {worst:.3e}")


if __name__ == "__main__":
    main()
