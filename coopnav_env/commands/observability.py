"""``coopnav observability``: rank of the nonlinear observability matrix (Section V).

For 2..``--max-auvs`` AUVs and the measurement cases ``none`` (ranges CAUV to
every FAUV), ``position`` (+ GPS position of one FAUV) and ``pose`` (+ GPS pose,
eq. 9), prints the generic rank of the Lie-derivative observability matrix of the
unicycle team (eq. 8) and the state dimension 3n, names the unobservable
directions and compares with the ranks claimed in the paper. ``--json`` prints
exactly ``{"cases": [{"n_auvs": 2, "gps": "none", "rank": 3, "dim": 6}, ...]}``.
"""

from __future__ import annotations

import argparse

NAME = "observability"
OUT_KIND = "file"
USES_KERNELS = False  # sympy only
HELP = "nonlinear observability rank (Lie derivatives) of the AUV team, Section V"
DESCRIPTION = __doc__


def _team_size(text: str) -> int:
    from estimators.observability import MAX_AUVS

    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--max-auvs must be an integer in [2, {MAX_AUVS}], got {text!r}") from None
    if not 2 <= v <= MAX_AUVS:
        raise argparse.ArgumentTypeError(
            f"--max-auvs must be an integer in [2, {MAX_AUVS}], got {text!r}")
    return v



def add_arguments(p: argparse.ArgumentParser) -> None:
    from .common import nonneg_int, positive_int

    p.add_argument("--max-auvs", type=_team_size, default=5, metavar="N",
                   help="largest team analysed, from 2 AUVs up (default: 5, at most 10)")
    p.add_argument("--json", action="store_true",
                   help='print {"cases": [{"n_auvs", "gps", "rank", "dim"}, ...]} only')
    p.add_argument("--mode", choices=("fields", "drift"), default="fields",
                   help="Lie derivatives along each control field of eq. 8 (default) or along "
                        "F(x)u with constant symbolic controls (the paper's literal recipe)")
    p.add_argument("--gps-vehicle", type=positive_int, default=1, metavar="K",
                   help="FAUV index that has GPS (default: 1); teams from K+1 AUVs are "
                        "analysed")
    p.add_argument("--stationary", type=nonneg_int, nargs="+", default=(), metavar="IDX",
                   help="vehicles with zero controls (indices >= n are ignored for small teams)")
    p.add_argument("--points", type=positive_int, default=3,
                   help="random evaluation points per case (default: 3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation points")
    p.add_argument("--max-order", type=positive_int, default=4,
                   help="highest Lie-derivative order tried (default: 4)")
    p.add_argument("--certify", action="store_true",
                   help="exact rank bounds (rational arithmetic) for every team size, "
                        "not only two AUVs")
    p.add_argument("--out", metavar="FILE", help="also write the detailed results as JSON")


def check(args: argparse.Namespace) -> None:
    """sympy, and ``--gps-vehicle`` against ``--max-auvs``."""
    from .common import require_extra

    require_extra("observability", "sympy", what="coopnav observability")
    if args.gps_vehicle >= args.max_auvs:
        raise ValueError(f"--gps-vehicle must be a FAUV index in [1, {args.max_auvs - 1}] "
                         f"for --max-auvs {args.max_auvs}, got {args.gps_vehicle}")


def run(args: argparse.Namespace) -> int:
    import json

    from estimators.observability import (
        GPS_CASES,
        analyze,
        certified_rank,
        paper_rank,
        symbolic_rref,
    )

    from ..io import atomic_write_json

    first = max(2, args.gps_vehicle + 1)        # smallest team that has FAUV k
    results = []
    for n in range(first, args.max_auvs + 1):
        stationary = tuple(v for v in args.stationary if v < n)
        for gps in GPS_CASES:
            r = analyze(n, gps, gps_vehicle=args.gps_vehicle, mode=args.mode,
                        stationary=stationary, max_order=args.max_order, points=args.points,
                        seed=args.seed)
            cert = None
            if n == 2 or args.certify:
                cert = certified_rank(n, gps, order=r.order, seed=args.seed,
                                      gps_vehicle=args.gps_vehicle, mode=args.mode,
                                      stationary=stationary)
            results.append((r, cert))

    cases = [r.summary() for r, _ in results]
    if args.out:
        detail = []
        for r, cert in results:
            d = r.summary()
            d.update(mode=r.mode, gps_vehicle=r.gps_vehicle, stationary=list(r.stationary),
                     lie_order=r.order, ranks_by_order=r.ranks_by_order,
                     ranks_at_points=r.ranks_at_points, log10_singular_gap=r.log10_gap,
                     unobservable_directions=r.null_space,
                     certified_rank_bounds=list(cert) if cert else None,
                     paper_rank=paper_rank(r.n_auvs, r.gps) if not r.stationary else None)
            detail.append(d)
        atomic_write_json(args.out, {"seed": args.seed, "points": args.points, "cases": detail})
    if args.json:
        print(json.dumps({"cases": cases}))
        return 0

    how = ("Lie derivatives along each control field f_j of eq. 8" if args.mode == "fields"
           else "Lie derivatives along F(x)u, constant symbolic controls")
    print(f"Nonlinear observability of the AUV team ({how}); "
          f"{args.points} random points, seed {args.seed}")
    if args.stationary:
        print(f"stationary vehicles (zero controls): {', '.join(map(str, args.stationary))}")
    head = (f"{'AUVs':>4} {'gps':<9}{'rank/dim':>9} {'order':>5}  {'rank by order':<14}"
            f"{'exact':>7}  unobservable directions")
    print(head)
    print("-" * len(head))
    legend = ("order: highest Lie-derivative order used (stops when the rank reaches 3n or "
              "stops growing);\nexact: rank proven in rational arithmetic "
              "(lower..upper if not tight), shown for two AUVs or with --certify;\n"
              "vehicle i is 0-based (0 = CAUV); symbols x1, y1, theta1, x2, ... use the "
              "paper's 1-based subscripts")
    for r, cert in results:
        exact = "" if cert is None else (f"{cert[0]}" if cert[0] == cert[1]
                                         else f"{cert[0]}..{cert[1]}")
        if not r.consistent:
            exact += " (!)"
        null = ("-" if r.null_space == [] else "unexplained" if r.null_space is None
                else ", ".join(r.null_space))
        print(f"{r.n_auvs:>4} {r.gps:<9}{f'{r.rank}/{r.dim}':>9} {r.order:>5}  "
              f"{','.join(map(str, r.ranks_by_order)):<14}{exact:>7}  {null}")
    print(legend)
    if any(not r.consistent for r, _ in results):
        print("(!) the rank differed between evaluation points: "
              + "; ".join(f"{r.n_auvs} {r.gps}: {r.ranks_at_points}"
                          for r, _ in results if not r.consistent))
    if not args.stationary:
        print("\nPaper (Section V): two AUVs rank 3, 5, 6 of 6; eq. 9 (pose) full rank for n AUVs")
        for r, _ in results:
            claim = paper_rank(r.n_auvs, r.gps)
            if claim is not None:
                verdict = "agrees" if claim == r.rank else "DISAGREES"
                print(f"  {r.n_auvs} AUVs, gps {r.gps:<9}: paper {claim}/{r.dim}, "
                      f"here {r.rank}/{r.dim}  {verdict}")
        if any(r.n_auvs == 2 and r.gps == "position" and r.rank != 5 for r, _ in results):
            drift = analyze(2, "position", mode="drift", max_order=args.max_order,
                            points=args.points, seed=args.seed)
            still = analyze(2, "position", stationary=(1,), mode=args.mode,
                            max_order=args.max_order, points=args.points, seed=args.seed)
            print("  two AUVs, GPS position: the FAUV heading is observable from its GPS track "
                  "and known\n  body-frame velocity (d/dt x2 = vx2 cos(theta2) - vy2 "
                  "sin(theta2)). Rank 5 appears only\n  after first-order Lie derivatives "
                  f"along F(x)u (ranks by order {','.join(map(str, drift.ranks_by_order))});"
                  f"\n  with the FAUV at rest the rank is {still.rank}/6 "
                  f"({', '.join(still.null_space or ['unexplained'])}).")
        two = analyze(2, "none", mode=args.mode, max_order=args.max_order, points=1,
                      seed=args.seed)
        ref = symbolic_rref(2, "none", order=two.order, mode=args.mode, seed=args.seed)
        print("\nReduced row echelon form, two AUVs, ranges only (symbolic):")
        for i in range(ref.shape[0]):
            print("  [" + ", ".join(f"{str(e):>8}" for e in ref.row(i)) + "]")
    if args.out:
        print(f"wrote {args.out}")
    return 0
