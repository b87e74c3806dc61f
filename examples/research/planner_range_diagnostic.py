r"""What the look-ahead planner's range target depends on (a diagnostic, not a test).

    PYTHONPATH=$PWD python examples/research/planner_range_diagnostic.py [--episodes 64] [--seed 0]

Plays ``--episodes`` episodes of ``--task`` (default ``coopnav/DeepSurfacing-v1``) with
:class:`agents.planner.LookaheadPlanner` (batched, training seeds ``seed ..``) and at
every slot records the planner's range target next to the targets of one-step rules
computed on the same slot:

* ``greedy``: :class:`agents.planner.GeometricGreedy` on the same observations (its
  line-of-sight gain from the *marginal* covariances of the observation);
* ``joint``: the exact reduction of the CAUV's position variance (trace of its x, y
  block) that a range to FAUV i would give in the CAUV's Alg2 SLAM EKF,
  :math:`[P H^T S^{-1} H P]_{CC}` with :math:`S = H P H^T + R`, at the SEKF prior
  of that update (Algorithm 2 steps i-iii: the CAUV's own REKF window and FAUV i's
  REKF window, the one its message would carry), times the observation's
  ``p_deliver``; argmax over the FAUVs not in transit. This uses the SEKF's joint
  covariance (the cross-covariances between the CAUV and every FAUV): beliefs, no truth;
* ``joint_cauv``: the same with only the CAUV's own window predicted (FAUV i's entry as
  the CAUV holds it, from its last transmission): what the CAUV alone knows before the
  message arrives;
* ``blockdiag``: the ``joint`` formula with the cross-covariances zeroed (same prior
  blocks, same geometry): separates what the correlations add from the rest;
* ``joint_team``: the same joint update scored like the planner's cost (CAUV std
  reduction over the 3-slot range horizon, plus the terminal term's share of FAUV i's
  std reduction: weights 3 + 0.2 * 3 / 4 and 0.2 * 3 / 4 for 4 vehicles).

Agreement is the fraction of slots where the two targets are equal; the 95 % CI treats
the episodes as clusters (the slots of one episode are not independent). Optional
parts: ``--policy-episodes N`` evaluates the joint-gain rule as a policy (greedy's
surfacing, joint-gain ranging) against greedy, paired (``agents.evaluation``), and
``--classifier`` fits a small MLP (torch, CPU) on the first 3/4 of the episodes to
predict the planner's target from the observation, with and without the joint gains,
and reports its agreement on the last 1/4.

Only training seeds (below ``agents.evaluation.TRAIN_SEED_LIMIT``) are accepted.
"""

from __future__ import annotations

import argparse
import math
import time
from types import SimpleNamespace

import numpy as np

from agents.evaluation import TRAIN_SEED_LIMIT, evaluate_policy, make_policy, paired_change
from agents.planner import GeometricGreedy
from estimators.alg2_slam_ekf import Alg2SlamEKF, sekf_predict_reference
from estimators.ekf import range_measurement
from estimators.models import wrap

RULES = ("greedy", "joint", "joint_cauv", "blockdiag", "joint_team")


# --------------------------------------------------------------------------
# the joint gain
# --------------------------------------------------------------------------
def joint_gains(view, range_var: float, team_weights: tuple[float, float] = (3.15, 0.15)
                ) -> dict[str, np.ndarray]:
    """(B, n) CAUV x, y variance removed by a range to FAUV i, per variant (module doc),
    from the CAUV's Alg2 SEKF in a belief view's filter state (``view.state.filters``:
    ``x`` (B, 3N), ``P`` (B, 3N, 3N)).

    ``joint_team``: ``team_weights`` (w_C, w_F) times the *std* reductions of the CAUV and
    of FAUV i (sqrt of the x, y trace) in the same joint update: the planner's cost in
    one step (CAUV belief std over its range horizon, plus the terminal term's share of
    the team's mean std)."""
    filters = view.state.filters
    if not issubclass(filters.kind, Alg2SlamEKF):
        raise ValueError(f"the joint gain reads Alg2's SEKF: the task's estimator must be "
                         f"'alg2' (or a subclass), got {filters.kind.__name__}")
    est = SimpleNamespace(**filters.state)
    mean, cov = view.mean, view.cov
    B, N = mean.shape[:2]
    out = {k: np.empty((B, N - 1)) for k in ("joint", "joint_cauv", "blockdiag", "joint_team")}
    for i in range(1, N):
        s = np.full(B, i, np.int64)
        absolute = est.absolute[:, i]
        # steps i-iii with the message FAUV i would send now (Alg2SlamEKF.make_message:
        # its REKF window, or its full covariance after a GPS fix), or with none
        m_cov = np.where(absolute[:, None, None], cov[:, i], est.rekf_P[:, i])
        common = (est.x, est.P, est.anchor, est.rekf_d, est.rekf_P, mean[:, 0, 2], est.table, s)
        # the SEKF's own Jacobians (first estimates with FEJ: a setting, named by the variant)
        fej = (est.first, "fej" in filters.name.split("_"))
        variants = {
            "joint": sekf_predict_reference(*common, True, est.rekf_d[:, i],
                                            wrap(mean[:, i, 2]), m_cov, absolute,
                                            mean[:, i, 0], mean[:, i, 1], *fej)[:2],
            "joint_cauv": sekf_predict_reference(*common, False, *([None] * 6), *fej)[:2]}
        x_p, P_p = variants["joint"]
        Pd = np.zeros_like(P_p)
        for v in range(N):
            o = slice(3 * v, 3 * v + 3)
            Pd[:, o, o] = P_p[:, o, o]
        variants["blockdiag"] = (x_p, Pd)
        for name, (x_p, P_p) in variants.items():
            xr = x_p.reshape(B, N, 3)
            _, Ha, Hb = range_measurement(xr[:, 0, :2], xr[:, 0, 2], None, xr[:, i, :2],
                                          xr[:, i, 2], None)
            H = np.zeros((B, 3 * N))
            H[:, :3] = Ha
            H[:, 3 * i:3 * i + 3] += Hb
            PH = np.einsum("bij,bj->bi", P_p, H)
            S = np.einsum("bi,bi->b", H, PH) + range_var
            out[name][:, i - 1] = (PH[:, 0] ** 2 + PH[:, 1] ** 2) / S
            if name == "joint":
                o = 3 * i
                vc = P_p[:, 0, 0] + P_p[:, 1, 1]
                vf = P_p[:, o, o] + P_p[:, o + 1, o + 1]
                rf = (PH[:, o] ** 2 + PH[:, o + 1] ** 2) / S
                dc = np.sqrt(vc) - np.sqrt(np.maximum(vc - out[name][:, i - 1], 0.0))
                df = np.sqrt(vf) - np.sqrt(np.maximum(vf - rf, 0.0))
                out["joint_team"][:, i - 1] = team_weights[0] * dc + team_weights[1] * df
    return out


def pick(gain: np.ndarray, obs: np.ndarray, layout) -> np.ndarray:
    """(B,) argmax + 1 of p_deliver * gain over the FAUVs not in transit (0: none)."""
    g = np.where(layout.in_transit(obs), -np.inf, layout.table(obs, "p_deliver") * gain)
    best = np.argmax(g, axis=1)
    return np.where(np.isfinite(g[np.arange(len(g)), best]), best + 1, 0)


class JointGainGreedy(GeometricGreedy):
    """Greedy's surfacing events + the joint-gain range target (reads the env's SEKF)."""

    name = "joint_greedy"
    needs_view = True  # it reads the filters' SEKF

    def act_view(self, view) -> np.ndarray:
        obs = view.obs
        self._state(obs)
        a = np.zeros((obs.shape[0], 1 + self.spec.n_fauvs), np.int64)
        a[:, 0] = pick(joint_gains(view, self.spec.range_var)["joint"], obs, self.layout)
        a[:, 1:], self.holds = self.surfacing(obs, self.holds)
        return a


# --------------------------------------------------------------------------
# the rollout
# --------------------------------------------------------------------------
def rollout(task: str, episodes: int, seed: int, replan_seed: int | None = None
            ) -> dict[str, np.ndarray]:
    """Planner episodes; per slot (E, T): targets of the planner and every rule, gains.

    ``replan_seed``: a second planner with this seed decides on the same slots (its
    decisions are recorded, never played): the planner's own repeatability there."""
    from coopnav_env.env import Core, make_env_config

    planner = make_policy("planner", {"task": task})
    greedy = make_policy("greedy", {"task": task})
    rules = RULES
    if replan_seed is not None:
        other = make_policy("planner", {"task": task}, seed=replan_seed)
        rules = RULES + ("planner_2",)
    config = make_env_config(task=task)
    core = Core(config, episodes)  # the engine of the vector env, episode b on seed + b
    core.reset([np.random.SeedSequence(seed + b) for b in range(episodes)])
    lay, T, n = config.obs_spec, config.max_steps, config.n_fauvs
    rv = planner.spec.range_var
    rec = {k: np.zeros((episodes, T), np.int64) for k in ("planner",) + rules}
    rec["obs"] = np.zeros((episodes, T, core.obs.shape[1]), np.float32)
    rec["gain"] = np.zeros((episodes, T, n))
    rec["p_deliver"] = np.zeros((episodes, T, n))
    rec["greedy_gain"] = np.zeros((episodes, T, n))
    err = np.zeros(episodes)
    for k in range(T):
        view = core.belief_view()
        o = np.array(view.obs)
        g = joint_gains(view, rv)
        rec["obs"][:, k] = o
        rec["gain"][:, k] = g["joint"]
        rec["p_deliver"][:, k] = lay.table(o, "p_deliver")
        for name in ("joint", "joint_cauv", "blockdiag", "joint_team"):
            rec[name][:, k] = pick(g[name], o, lay)
        rec["greedy"][:, k] = greedy.act_batch(o)[:, 0]
        rec["greedy_gain"][:, k] = greedy.gains(o, update=False)
        if replan_seed is not None:
            rec["planner_2"][:, k] = other.act(view)[:, 0]
        a = planner.act(view)
        rec["planner"][:, k] = a[:, 0]
        core.step(a[:, 0], a[:, 1:] == 1)  # the planner's actions are within the masks
        err += core.err[:, 0]
    rec["cauv_error_m"] = err / T
    rec["decision_ms"] = np.array(planner.decision_ms())
    return rec


def agreement(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """Pooled agreement (%) of a and b (E, T) over ``mask`` and its 95 % CI half-width,
    episodes as clusters (ratio estimator)."""
    hit = ((a == b) & mask).sum(axis=1).astype(float)
    cnt = mask.sum(axis=1).astype(float)
    r = hit.sum() / max(cnt.sum(), 1.0)
    E = len(cnt)
    d = hit - r * cnt
    se = math.sqrt(E / max(E - 1, 1) * float((d * d).sum())) / max(cnt.sum(), 1.0)
    return 100 * r, 100 * 1.96 * se


def paired_diff(a1, b1, a2, b2, mask) -> tuple[float, float]:
    """Agreement(a1, b1) - agreement(a2, b2) in points, 95 % CI over episode clusters."""
    cnt = mask.sum(axis=1).astype(float)
    diff = (((a1 == b1) & mask).sum(axis=1) - ((a2 == b2) & mask).sum(axis=1)).astype(float)
    r = diff.sum() / cnt.sum()
    d = diff - r * cnt
    E = len(cnt)
    se = math.sqrt(E / max(E - 1, 1) * float((d * d).sum())) / cnt.sum()
    return 100 * r, 100 * 1.96 * se


# --------------------------------------------------------------------------
# the classifier
# --------------------------------------------------------------------------
def classifier(rec: dict[str, np.ndarray], n_train: int, seed: int, epochs: int) -> dict:
    """Held-out agreement of an MLP (obs -> planner target) with and without the gains."""
    import torch

    E, T, D = rec["obs"].shape
    n = rec["gain"].shape[2]
    y = rec["planner"]
    g = rec["gain"] * rec["p_deliver"]
    feats = {"observation": rec["obs"].astype(np.float64),
             "observation + joint gains": np.concatenate(
                 [rec["obs"], np.log10(np.maximum(g, 1e-6)),
                  g / np.maximum(g.max(axis=2, keepdims=True), 1e-12)], axis=2)}
    out = {}
    for name, X in feats.items():
        torch.manual_seed(seed)
        Xtr, ytr = X[:n_train].reshape(-1, X.shape[2]), y[:n_train].reshape(-1)
        Xte = X[n_train:].reshape(-1, X.shape[2])
        mu, sd = Xtr.mean(0), Xtr.std(0) + 1e-6
        tr = torch.tensor((Xtr - mu) / sd, dtype=torch.float32)
        te = torch.tensor((Xte - mu) / sd, dtype=torch.float32)
        yt = torch.tensor(ytr)
        net = torch.nn.Sequential(torch.nn.Linear(X.shape[2], 128), torch.nn.Tanh(),
                                  torch.nn.Linear(128, 128), torch.nn.Tanh(),
                                  torch.nn.Linear(128, n + 1))
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        gen = torch.Generator().manual_seed(seed)
        for _ in range(epochs):
            perm = torch.randperm(len(tr), generator=gen)
            for j in range(0, len(tr), 256):
                idx = perm[j:j + 256]
                loss = torch.nn.functional.cross_entropy(net(tr[idx]), yt[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
        with torch.no_grad():
            p_tr = net(tr).argmax(1).numpy()
            p_te = net(te).argmax(1).numpy()
        out[name] = (100 * float((p_tr == ytr).mean()),
                     agreement(p_te.reshape(E - n_train, T), y[n_train:],
                               np.ones((E - n_train, T), bool)))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="coopnav/DeepSurfacing-v1", help="task id")
    p.add_argument("--episodes", type=int, default=64, help="planner episodes (default 64)")
    p.add_argument("--seed", type=int, default=0, help="first training seed (default 0)")
    p.add_argument("--policy-episodes", type=int, default=0,
                   help="also evaluate the joint-gain greedy against greedy on this many "
                        "episodes from --seed (default 0: skip)")
    p.add_argument("--replan-seed", type=int, default=None,
                   help="a second planner with this seed decides on the same slots (not "
                        "played): the planner's repeatability (default: skip)")
    p.add_argument("--classifier", action="store_true",
                   help="fit an MLP on the first 3/4 of the episodes, test on the rest")
    p.add_argument("--epochs", type=int, default=30, help="classifier epochs (default 30)")
    args = p.parse_args()
    if args.episodes < 2:
        p.error(f"--episodes must be an integer >= 2, got {args.episodes}")
    if args.seed < 0:
        p.error(f"--seed must be a non-negative integer, got {args.seed}")
    if args.policy_episodes < 0:
        p.error(f"--policy-episodes must be a non-negative integer, got {args.policy_episodes}")
    last = args.seed + max(args.episodes, args.policy_episodes)
    if last > TRAIN_SEED_LIMIT:
        p.error(f"--seed + episodes must stay within the training seeds [0, "
                f"{TRAIN_SEED_LIMIT}), got up to {last - 1}")

    t0 = time.perf_counter()
    rec = rollout(args.task, args.episodes, args.seed, args.replan_seed)
    rules = RULES + (("planner_2",) if args.replan_seed is not None else ())
    E, T = rec["planner"].shape
    print(f"{args.task}: {E} planner episodes, seeds {args.seed}..{args.seed + E - 1}, "
          f"{E * T} slots, {time.perf_counter() - t0:.0f} s "
          f"({float(rec['decision_ms']):.1f} ms/decision); planner CAUV error "
          f"{rec['cauv_error_m'].mean():.3f} m")
    pl = rec["planner"]
    masks = {"all slots": np.ones_like(pl, bool), "planner ranges (target != 0)": pl != 0,
             "planner ranges, greedy != joint": (pl != 0) & (rec["greedy"] != rec["joint"])}
    print(f"planner target 0 (silence) on {100 * (pl == 0).mean():.1f} % of the slots; "
          f"greedy and joint choose the same FAUV on "
          f"{agreement(rec['greedy'], rec['joint'], masks['all slots'])[0]:.1f} %")
    print()
    print("| slots | n | " + " | ".join(f"planner vs {r}" for r in rules) + " |")
    print("| --- | --- |" + " --- |" * len(rules))
    for label, m in masks.items():
        cells = [f"{a:.1f} ± {c:.1f} %" for a, c in (agreement(pl, rec[r], m) for r in rules)]
        print(f"| {label} | {int(m.sum())} | " + " | ".join(cells) + " |")
    print()
    for label, m in list(masks.items())[:2]:
        d, c = paired_diff(pl, rec["joint"], pl, rec["greedy"], m)
        print(f"joint minus greedy agreement ({label}): {d:+.1f} ± {c:.1f} points")
    # how much of the best one-step gain the planner's choice keeps where it disagrees
    for rule, gain in (("joint", rec["gain"] * rec["p_deliver"]), ("greedy", rec["greedy_gain"])):
        m = (pl != 0) & (pl != rec[rule])
        chosen = np.take_along_axis(gain, np.maximum(pl - 1, 0)[..., None], axis=2)[..., 0]
        ratio = chosen[m] / np.maximum(gain.max(axis=2)[m], 1e-300)
        q = np.percentile(ratio, [25, 50, 75])
        print(f"where the planner ranges another FAUV than {rule} ({int(m.sum())} slots): its "
              f"choice has {q[1]:.2f} of {rule}'s best gain (quartiles {q[0]:.2f}, "
              f"{q[2]:.2f}); >= 0.9 on {100 * (ratio >= 0.9).mean():.0f} %")

    if args.policy_episodes:
        n_ep = args.policy_episodes
        env = {"task": args.task}
        print()
        res_g = evaluate_policy(make_policy("greedy", env), n_ep, args.seed, env, n_envs=n_ep)
        res_j = evaluate_policy(JointGainGreedy(env), n_ep, args.seed, env, n_envs=n_ep)
        ch, ci = paired_change(res_j, res_g)
        print(f"joint-gain greedy vs greedy, {n_ep} episodes from seed {args.seed} (paired): "
              f"CAUV error {res_j.mean('cauv_error_m'):.3f} m vs "
              f"{res_g.mean('cauv_error_m'):.3f} m, {ch:+.1f} ± {ci:.1f} %")
        if n_ep == E:
            d = rec["cauv_error_m"] - res_g.per_episode["cauv_error_m"]
            from coopnav_env.metrics import ci95
            m = float(res_g.mean("cauv_error_m"))
            print(f"planner vs greedy on the same seeds (paired): "
                  f"{100 * d.mean() / m:+.1f} ± {100 * ci95(d) / m:.1f} %")

    if args.classifier:
        n_train = (3 * E) // 4
        print()
        print(f"classifier (MLP 2 x 128, {args.epochs} epochs): trained on episodes "
              f"0..{n_train - 1}, tested on {n_train}..{E - 1} (of this run)")
        print("| input | train agreement | held-out agreement with the planner |")
        print("| --- | --- | --- |")
        for name, (tr, (a, c)) in classifier(rec, n_train, args.seed, args.epochs).items():
            print(f"| {name} | {tr:.1f} % | {a:.1f} ± {c:.1f} % |")


if __name__ == "__main__":
    main()
