"""Learning from a teacher: behaviour cloning (the PPO warm start) and DAgger distillation.

* :func:`warm_start`: before PPO, the actor learns the teacher's actions and the critic the
  teacher's discounted returns on :func:`teacher_data` (episodes the teacher plays);
* :func:`distill`: the look-ahead planner (:class:`agents.planner.LookaheadPlanner`, which
  decides from the env's beliefs, never the truth) is imitated DAgger-style: the planner
  plays the first episode batches, then the student plays more and more of the slots
  while the planner labels every slot visited, and the SB3 policy network maximizes the
  log-likelihood of the planner's actions on the aggregated data (the CAUV's logits
  masked as at execution). The result is an SB3 PPO zip like any other, at a forward pass
  per decision; the wall time counts the planner's labelling.
"""

from __future__ import annotations

import copy
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from coopnav_env import runner
from coopnav_env.io import atomic_write

from ..base import Policy
from ..greedy import GeometricGreedy
from ..planner import LookaheadPlanner
from .branch import BranchPoints, branch_labels, decision_starts, relevant, student_actions
from .env import TrainingVectorEnv

__all__ = ["teacher_data", "surfacing_weights", "warm_start", "student_actions", "relevant",
           "distill", "train_distill"]


def _teacher_action(teacher: Policy, venv: TrainingVectorEnv, raw: np.ndarray) -> np.ndarray:
    # the teacher reads the env's own observations (without any advice features), a
    # planner the env's beliefs (its view)
    if teacher.needs_view:
        return teacher.act(venv.privileged_view() if teacher.privileged else venv.belief_view())
    return teacher.act(raw)


def teacher_data(venv: TrainingVectorEnv, teacher: Policy, episodes: int, gamma: float,
                 progress: bool = False, cache: str | Path | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The warm start's data: ``episodes`` episode batches of ``venv`` played by ``teacher``.

    Returns the policy inputs X (S, D), the teacher's actions A (S, 1 + n) and the
    discounted returns R (S,). With ``cache`` (an ``.npz`` path) the data are read from it
    when it holds the same teacher, seeds and env, else collected and written to it (the
    teacher is deterministic on given seeds, so the cache only saves time: the planner
    takes minutes). The env's seed counter moves on either way.
    """
    key = json.dumps({"teacher": teacher.name, "episodes": episodes, "gamma": gamma,
                      "first_batch": venv.episode_batches, "num_envs": venv.num_envs,
                      "seed_range": list(venv.seed_range()), "advice": venv.advisor is not None,
                      "advice_candidates": venv.advice_candidates,
                      "config": repr(venv.config)}, sort_keys=True)
    if cache is not None and Path(cache).is_file():
        try:
            with np.load(cache, allow_pickle=False) as z:
                if str(z["key"]) == key:  # as collected: the reset, then one batch an episode
                    venv.episode_batches += episodes + 1
                    return z["X"], z["A"], z["R"]
        except (OSError, ValueError, KeyError, EOFError) as e:
            raise ValueError(f"warm_start_cache {cache}: not a readable teacher-data cache "
                             f"({e}); remove it or choose another file") from None
    teacher.reset()
    obs_l, act_l, rew_l = [], [], []
    obs, _ = venv.reset()
    steps = venv.config.max_steps
    bar = runner.progress_bar(episodes * steps * venv.num_envs,
                              f"warm start ({teacher.name})", progress)
    for _ in range(episodes):
        r_ep = []
        for _ in range(steps):
            a = _teacher_action(teacher, venv, venv.raw_obs if venv.advisor is not None else obs)
            obs_l.append(obs.copy())
            act_l.append(a)
            obs, r, _, _, _ = venv.step(a)
            r_ep.append(r)
            bar.update(venv.num_envs)
        ret, rets = np.zeros_like(r_ep[0]), []
        for r in reversed(r_ep):  # the discounted returns, from the episode's end
            ret = r + gamma * ret
            rets.append(ret)
        rew_l += rets[::-1]
    bar.close()
    X, A, R = np.concatenate(obs_l), np.concatenate(act_l), np.concatenate(rew_l)
    if cache is not None:
        atomic_write(cache, lambda tmp: np.savez_compressed(tmp, X=X, A=A, R=R,
                                                           key=np.array(key)), suffix=".npz")
    return X, A, R


def surfacing_weights(A: Any, M: Any, cap: float) -> Any:
    """Per-sample weights (torch, like the mask ``M``) of the teacher's actions ``A``
    (S, 1 + n): ``M`` itself, with each surfacing dimension's starts weighted up to
    balance its classes among the samples where it counts (``M > 0``), at most ``cap``.
    Surfacing starts are rare (a few per episode): unbalanced, the deterministic (mode)
    policy would never surface."""
    import torch

    W = M.clone()
    for d in range(1, A.shape[1]):
        pos = ((A[:, d] == 1) & (M[:, d] > 0)).float()
        kpos, krel = pos.sum().item(), M[:, d].sum().item()
        if 0 < kpos < krel:
            W[:, d] = M[:, d] * torch.where(pos > 0, min((krel - kpos) / kpos, cap), 1.0)
    return W


def warm_start(model: Any, venv: TrainingVectorEnv, teacher: Policy, episodes: int,
               gamma: float, epochs: int = 20, batch: int = 2048, lr: float = 1e-3,
               progress: bool = False, cache: str | Path | None = None) -> dict[str, float]:
    """Behaviour cloning from ``teacher`` before PPO: the actor learns the teacher's
    actions, the critic the teacher's discounted returns.

    ``episodes`` episode batches of the training env (its seed counter moves on:
    these episodes are training episodes) are played by the teacher; the policy
    network then minimizes ``-log pi(a_teacher | obs)`` and the value head the
    squared error to the Monte Carlo returns (``gamma``), ``epochs`` passes with
    Adam. Returns the final losses and how often the deterministic policy picks
    the teacher's whole action, before and after.
    """
    import torch

    X, A, R = teacher_data(venv, teacher, episodes, gamma, progress, cache)
    X = torch.as_tensor(X, dtype=torch.float32)
    A = torch.as_tensor(A, dtype=torch.long)
    R = torch.as_tensor(R, dtype=torch.float32)
    pol = model.policy
    opt = torch.optim.Adam(pol.parameters(), lr=lr)
    n = X.shape[0]
    batch = max(32, min(batch, n // 16))  # small data sets: smaller batches, more steps
    W = surfacing_weights(A, torch.ones(A.shape, dtype=torch.float32), 20.0)
    rs = max(R.abs().mean().item(), 1e-6)

    def agreement() -> float:
        with torch.no_grad():
            return (pol.get_distribution(X).mode() == A).all(dim=1).float().mean().item()

    before = agreement()
    g = torch.Generator().manual_seed(0)
    for _ in range(epochs):
        perm = torch.randperm(n, generator=g)
        for i in range(0, n, batch):
            idx = perm[i:i + batch]
            dist = pol.get_distribution(X[idx])
            logp = torch.stack([c.log_prob(A[idx, d]) for d, c in
                                enumerate(dist.distribution)], dim=1)
            values = pol.predict_values(X[idx]).flatten()
            loss = -(W[idx] * logp).sum(dim=1).mean() + ((values - R[idx]) / rs).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        values, logp, _ = pol.evaluate_actions(X, A)
        vloss = ((values.flatten() - R) ** 2).mean().item()
    return {"nll": float(-logp.mean()), "value_mse": vloss, "return_var": R.var().item(),
            "agreement": agreement(), "agreement_before": before, "samples": int(n)}


def _fit(pol: Any, opt: Any, g: Any, data: dict[str, Any], epochs: int, batch: int,
         weight_cap: float, temperature: float | None) -> tuple[float, float | None]:
    """The actor's fit of the aggregated DAgger data; returns the last loss and the soft
    labels' temperature scale (None: 0/1 labels)."""
    import torch

    X = torch.as_tensor(np.concatenate(data["X"]), dtype=torch.float32)
    A = torch.as_tensor(np.concatenate(data["A"]), dtype=torch.long)
    M = torch.as_tensor(np.concatenate(data["M"]), dtype=torch.float32)
    T = torch.as_tensor(np.concatenate(data["T"]))
    W = surfacing_weights(A, M, float(weight_cap))
    S = X.shape[0]
    P = A[:, 1:].float()  # the surfacing targets: the teacher's choices, or soft labels
    tau = None
    if temperature is not None:
        V = torch.as_tensor(np.concatenate(data["V"]), dtype=torch.float32)
        C = torch.as_tensor(np.concatenate(data["C"]))
        if C.any():
            tau = float(temperature) * max(V[C].abs().median().item(), 1e-12)
            P = torch.where(C, torch.sigmoid(V / tau), P)
    bs = max(32, min(batch, S // 16))
    for _ in range(epochs):
        perm = torch.randperm(S, generator=g)
        for i in range(0, S, bs):
            idx = perm[i:i + bs]
            dist = pol.get_distribution(X[idx])
            comps = dist.distribution
            cl = comps[0].logits.clone()
            cl[:, 1:] = cl[:, 1:].masked_fill(T[idx], -1e9)
            logp = [torch.log_softmax(cl, dim=1).gather(1, A[idx, :1]).squeeze(1)]
            if tau is None:  # the 0/1 choices (this path keeps earlier runs bit-identical)
                logp += [c.log_prob(A[idx, d]) for d, c in enumerate(comps) if d > 0]
            else:
                for d, c in enumerate(comps[1:]):  # cross-entropy with the soft labels
                    lp = torch.log_softmax(c.logits, dim=1)
                    p1 = P[idx, d]
                    logp.append(p1 * lp[:, 1] + (1.0 - p1) * lp[:, 0])
            loss = -(W[idx] * torch.stack(logp, dim=1)).sum(dim=1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    return float(loss.item()), tau


def distill(model: Any, venv: TrainingVectorEnv, teacher: Policy, *, iterations: int,
            first_episodes: int, episodes: int, beta: float, epochs: int, lr: float,
            batch: int, weight_cap: float, surface_slots: str = "all",
            surface_labels: str = "action", temperature: float = 1.0,
            branch_points: int = 0, branch_slots: int = 12,
            progress: bool = False, on_iteration: Any = None) -> dict[str, Any]:
    """DAgger distillation of ``teacher`` (the look-ahead planner) into ``model``'s actor.

    Iteration 0 plays ``first_episodes`` episode batches of ``venv`` with the teacher;
    iteration ``k >= 1`` plays ``episodes`` batches with a per-slot mixture: each copy
    takes the teacher's action with probability ``beta ** k``, else the student's
    deterministic action (:func:`student_actions`). Every visited slot is labelled with
    the teacher's action (the teacher decides from the env's beliefs, never the truth;
    its event holds are set to the events the env actually runs, so that its label is
    the decision it would take in the state the student brought about). After each
    iteration the actor fits the aggregated data (``epochs`` passes of Adam at ``lr``,
    minibatches of ``batch``) by maximizing the log-likelihood of the teacher's actions,
    the CAUV's logits masked as at execution, each FAUV's command only where it decides
    anything (:func:`relevant`), surfacing starts weighted up to balance the classes
    (at most ``weight_cap``); with ``surface_slots="teacher"`` the FAUVs' commands are
    learned only in the slots where the teacher weighs surfacing (the planner's
    ``last_decision().weighs_surfacing``; every slot for the greedy). With
    ``surface_labels="value"`` a FAUV the teacher weighed starting is taught a soft label
    instead of its 0/1 choice: ``sigmoid(dV / tau)``, ``dV`` how much lower the teacher
    scored starting its event than starting none (:meth:`PlannerDecision.start_values`),
    ``tau`` ``temperature`` times the median ``|dV|`` of the data; a start worth little
    is then a coin toss rather than a certainty, so the student deviates from "none"
    only where the teacher's scores say it pays.
    With ``branch_points > 0`` (the planner as teacher, events on) each iteration also
    branches that many of its episodes at their decision slots and adds the planner's
    labels of the decision slots in the ``branch_slots`` slots after each branch
    (:mod:`agents.learned.branch`; ``decision_labels`` and ``branch_labels`` count them).
    ``on_iteration(k, env_steps, info)`` is called after each fit (checkpoints).
    The critic is not trained.

    Returns the per-iteration record (samples, agreement with the teacher on the new
    data before the fit, teacher/env/fit seconds) and the totals.
    """
    import torch

    pol = model.policy
    opt = torch.optim.Adam(pol.parameters(), lr=lr)
    rng = np.random.default_rng(venv.train_seed)
    g = torch.Generator().manual_seed(int(venv.train_seed))
    steps = venv.config.max_steps
    B = venv.num_envs
    total = (first_episodes + iterations * episodes) * steps * B
    bar = runner.progress_bar(total, f"distill ({teacher.name})", progress)
    # inputs, teacher actions, relevance masks, CAUV targets the mask forbids (in transit),
    # the teacher's start values and which starts it weighed
    data: dict[str, list[np.ndarray]] = {k: [] for k in "XAMTVC"}
    values = surface_labels == "value"
    if values and not isinstance(teacher, LookaheadPlanner):
        raise ValueError(f"surface_labels='value' needs a teacher with start values (the "
                         f"planner), got {teacher.name!r}")
    if branch_points and not (isinstance(teacher, LookaheadPlanner) and venv.events is not None):
        raise ValueError("branch_points needs the planner as the teacher and surfacing events "
                         "(its decision slots and event holds)")
    brancher = copy.deepcopy(teacher) if branch_points else None
    history = []
    env_steps = 0
    teacher.reset()
    obs, _ = venv.reset()  # later episodes: the env's automatic resets
    for k in range(iterations + 1):
        p_teacher = 1.0 if k == 0 else float(beta) ** k
        t_teacher = t_env = t_student = 0.0
        agree, record = [], []
        n_decisions = 0
        for _ in range(first_episodes if k == 0 else episodes):
            ep = {"seeds": np.asarray(venv.seeds.last_seeds), **{key: [] for key in (
                "actions", "weights", "obs", "starts")}}
            record.append(ep)
            for _ in range(steps):
                raw = venv.raw_obs if venv.advisor is not None else obs
                t0 = time.perf_counter()
                a_t = _teacher_action(teacher, venv, raw)
                t1 = time.perf_counter()
                rel = relevant(venv, raw, teacher if surface_slots == "teacher" else None)
                for key, x in zip("XAMT", (obs.copy(), a_t, rel,
                                           venv.policy_spec.layout.in_transit(raw))):
                    data[key].append(x)
                if values:
                    v, c = teacher.last_decision().start_values(venv.n_fauvs)
                    data["V"].append(v)
                    data["C"].append(c & rel[:, 1:])
                if p_teacher < 1.0:
                    a_s = student_actions(model, venv, obs)
                    agree.append(((a_s == a_t) | ~rel).all(axis=1))
                    use_t = rng.random(B) < p_teacher
                    a = np.where(use_t[:, None], a_t, a_s)
                else:
                    a = a_t
                if isinstance(teacher, LookaheadPlanner):
                    starts = decision_starts(teacher.last_decision(), B, venv.n_fauvs)
                    n_decisions += int(starts.any(axis=1).sum())
                    if brancher is not None:
                        for key, x in zip(("actions", "weights", "obs", "starts"),
                                          (a, teacher.w.copy(), obs.copy(), starts)):
                            ep[key].append(x)
                t2 = time.perf_counter()
                obs, _, _, _, _ = venv.step(a)
                t3 = time.perf_counter()
                if venv.events is not None and isinstance(teacher, GeometricGreedy):
                    # the events the env runs (the student's or the teacher's)
                    teacher.sync_events(venv.events)
                t_teacher += t1 - t0
                t_student += t2 - t1
                t_env += t3 - t2
                env_steps += B
                bar.update(B)
        n_branch, t_branch = 0, time.perf_counter()
        points = None if brancher is None else BranchPoints.draw(
            [{key: np.asarray(v) for key, v in ep.items()} for ep in record], branch_points,
            venv.train_seed, k)
        if points is not None:
            lab = branch_labels(model, venv, brancher, points, branch_slots, surface_slots,
                                values)
            for key in data:
                data[key] += lab[key]
            n_branch = len(lab["where"])
            t_teacher += lab["teacher_seconds"]
            t_env += lab["env_seconds"]
        t_branch = time.perf_counter() - t_branch
        t_fit = time.perf_counter()
        loss, tau = _fit(pol, opt, g, data, epochs, batch, weight_cap,
                         temperature if values else None)
        S = int(sum(len(x) for x in data["X"]))
        rec = {"iteration": k, "teacher_probability": p_teacher,
               "samples": S, "env_steps": int(env_steps),
               "agreement_before_fit": float(np.concatenate(agree).mean()) if agree else None,
               "teacher_seconds": t_teacher, "env_seconds": t_env,
               "student_seconds": t_student, "fit_seconds": time.perf_counter() - t_fit,
               "final_loss": loss, "temperature_scale": tau, "decision_labels": n_decisions,
               "branch_labels": n_branch, "branch_seconds": t_branch}
        history.append(rec)
        if on_iteration is not None:
            on_iteration(k, env_steps, rec)
    bar.close()
    tot = {key: float(sum(h[key] for h in history))
           for key in ("teacher_seconds", "env_seconds", "student_seconds", "fit_seconds")}
    return {"iterations": history, "env_steps": int(env_steps), "samples": S, **tot}


def train_distill(plan: Any, progress: bool = True) -> Any:
    """``method="distill"``: :func:`distill` of the teacher into a fresh PPO model, one
    checkpoint per iteration (``num_timesteps``: env steps played so far; the wall time
    counts the teacher's labelling), then ``model.zip``/``model.json`` as PPO's."""
    import torch
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor

    from coopnav_env.vector_env import SB3VecEnv

    from .artifacts import run_metadata, save_checkpoint, save_model
    from .model import new_model
    from .plan import TrainResult, saved_config
    from .teacher import teacher_policy

    cfg, out = plan.cfg, plan.out
    t_start, c_start = time.perf_counter(), time.process_time()
    torch.set_num_threads(cfg.torch_threads)
    out.mkdir(parents=True, exist_ok=True)
    venv = TrainingVectorEnv(num_envs=cfg.n_envs, train_seed=cfg.seed, shield=cfg.shield,
                             events=cfg.events, reference=None, advice=cfg.advice,
                             advice_candidates=cfg.advice_candidates,
                             advice_kwargs=dict(cfg.teacher_kwargs),
                             surface_stride=cfg.surface_stride, **plan.env_kw)
    sb3env = VecMonitor(SB3VecEnv(vector_env=venv))
    saved_config(plan, dict(cfg.teacher_kwargs))
    set_random_seed(cfg.seed)
    model = new_model(cfg, sb3env, venv)
    teacher = teacher_policy(cfg.distill_teacher, venv.config, cfg.teacher_kwargs)

    def checkpoint(k: int, env_steps: int, rec: dict[str, Any]) -> None:
        model.num_timesteps = env_steps
        save_checkpoint(model, out, env_steps, {
            "episode_batches": venv.episode_batches,
            "wall_seconds": time.perf_counter() - t_start,
            "cpu_seconds": time.process_time() - c_start, "iteration": rec})

    info = distill(model, venv, teacher, iterations=cfg.distill_iterations,
                   first_episodes=cfg.distill_first_episodes, episodes=cfg.distill_episodes,
                   beta=cfg.distill_beta, epochs=cfg.distill_epochs, lr=cfg.distill_lr,
                   batch=cfg.distill_batch, weight_cap=cfg.distill_weight_cap,
                   surface_slots=cfg.distill_surface_slots,
                   surface_labels=cfg.distill_surface_labels,
                   temperature=cfg.distill_temperature,
                   branch_points=cfg.distill_branch_points,
                   branch_slots=cfg.distill_branch_slots, progress=progress,
                   on_iteration=checkpoint)
    wall, cpu = time.perf_counter() - t_start, time.process_time() - c_start
    steps = info["env_steps"]
    loop = info["teacher_seconds"] + info["env_seconds"] + info["student_seconds"]
    meta = run_metadata(
        cfg, venv, plan.env_kw, dict(cfg.teacher_kwargs), timesteps=steps, wall_seconds=wall,
        teacher_search=None, warm_start=None, distill=info, cpu_seconds=cpu,
        resumed_from=None,
        # the whole loop (teacher labelling, env, student, fits) and the env's part
        steps_per_second=steps / max(wall, 1e-9),
        env_steps_per_second=steps / max(info["env_seconds"], 1e-9),
        env_share=info["env_seconds"] / max(wall, 1e-9),
        teacher_share=info["teacher_seconds"] / max(wall, 1e-9),
        collection_seconds=loop, warm_start_seconds=None)
    save_model(model, out / "model.zip", meta)
    sb3env.close()
    return TrainResult(out / "model.zip", int(steps), wall, None)
