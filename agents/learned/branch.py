"""Branched episodes for the distillation: the planner's labels where the students lose.

Also the distillation's two per-slot helpers that the branches share with it:
:func:`student_actions` (the student's deterministic actions) and :func:`relevant` (which
action components a label teaches).

A surfacing decision (a slot where the planner weighs starting an event: some FAUV may
start one, in a slot of its ``surface_stride``) is about 1 in 60 of a distillation's
labelled slots, and it is where distilled students fall behind the planner. With
``distill_branch_points = P`` each DAgger iteration, after playing its episodes, draws
P of their decision slots and **branches** the episode there (:func:`branch_labels`):

* a second training env replays the episode (its seed, its actions up to the branch
  slot: the env is seeded and batch-independent, so the replay *is* the episode, every
  wrapper's state included; checked against the recorded input at the branch slot);
* at the branch slot it takes another surfacing choice than the episode did (no event
  where the episode started one, else one of the events the planner weighed), drawn from
  a stream keyed by the episode's seed and the slot;
* the student then plays ``distill_branch_slots`` more slots, and the planner labels the
  **decision slots** among them only; in the others it only advances its direction
  weights (:meth:`agents.greedy.GeometricGreedy.gains`), so each label is the decision it
  would take had it followed the branch from the start.

A replay rather than :meth:`coopnav_env.core.Core.restart_from`: the training env's state
is more than the core's (the events adapter's holds, the shield, the advice's weights),
and env steps are a few percent of a distillation's time; the replay needs no planner.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from coopnav_env.schedules import event_holds
from coopnav_env.views import BeliefView

from ..base import Policy
from ..planner import LookaheadPlanner
from .env import TrainingVectorEnv
from .pipeline import decode, network_logits

__all__ = ["student_actions", "relevant", "decision_starts", "BranchPoints", "branch_labels"]


def student_actions(model: Any, venv: TrainingVectorEnv, obs: np.ndarray) -> np.ndarray:
    """The deterministic actions of ``model`` for the policy inputs ``obs`` (B, D) of
    ``venv``, decoded as the loaded model's (:class:`ActionPipeline`), before the env's
    events and shield."""
    raw = venv.raw_obs if venv.advisor is not None else obs
    return decode(network_logits(model, obs), raw, venv.policy_spec)


def relevant(venv: TrainingVectorEnv, raw: np.ndarray, teacher: Policy | None = None
             ) -> np.ndarray:
    """(B, 1 + n) which action components decide anything in this slot: the CAUV's range
    target always; FAUV i's command only while it is at depth and not in an event (the
    events adapter holds the command during an event and ignores it in transit), and,
    given a look-ahead planner ``teacher`` that has just decided this slot, only in the
    copies whose slot it weighed surfacing in (its
    :meth:`~agents.planner.LookaheadPlanner.last_decision`)."""
    lay = venv.policy_spec.layout
    m = np.ones((raw.shape[0], 1 + venv.n_fauvs), bool)
    away = lay.in_transit(raw) | lay.surfaced(raw)
    if venv.events is not None:
        # the adapter's holds (stale at slot 0 of a new episode: it clears them there)
        away = away | (event_holds(venv.events.holds_left, lay.slot_index(raw),
                                   venv.n_fauvs) > 0)
    m[:, 1:] = ~away
    if isinstance(teacher, LookaheadPlanner) and teacher.last_decision() is not None:
        m[:, 1:] &= teacher.last_decision().weighs_surfacing[:, None]
    return m


def decision_starts(decision: Any, B: int, n: int) -> np.ndarray:
    """(B, n) bool: the FAUVs whose event start the planner's ``decision`` (a
    :class:`agents.decisions.PlannerDecision` of B copies) weighed; a copy with any is at
    a decision slot."""
    out = np.zeros((B, n), bool)
    c = (decision.stage == 1) & (decision.start > 0)
    out[decision.copy[c], decision.start[c] - 1] = True
    return out


@dataclass
class BranchPoints:
    """P branch points: episode ``seeds`` (P,), branch ``slot`` (P,), the episode's
    ``actions`` (P, T, 1 + n; row ``slot`` already the branch's own choice), the planner's
    direction ``weights`` after the branch slot (P, n) and the policy input ``obs`` at it
    (P, D: the replay's check)."""

    seeds: np.ndarray
    slot: np.ndarray
    actions: np.ndarray
    weights: np.ndarray
    obs: np.ndarray

    @classmethod
    def draw(cls, episodes: list[dict[str, np.ndarray]], count: int, train_seed: int,
             iteration: int) -> BranchPoints | None:
        """``count`` of the decision slots of ``episodes`` (each the record of one episode
        batch: ``seeds`` (B,), per slot ``actions`` (T, B, 1 + n), ``weights`` (T, B, n),
        ``obs`` (T, B, D), ``starts`` (T, B, n): :func:`decision_starts`), drawn without
        replacement on a stream of (``train_seed``, ``iteration``); None if there is none.
        The branch's choice: no event where the episode started one of the weighed
        events, else one of them (a stream keyed by the episode's seed and the slot)."""
        cand = [(e, t, b) for e, ep in enumerate(episodes)  # with a slot after the branch
                for t, b in zip(*np.nonzero(ep["starts"][:-1].any(axis=2)))]
        if not cand or count < 1:
            return None
        rng = np.random.default_rng([int(train_seed), int(iteration)])
        pick = sorted(rng.choice(len(cand), size=min(count, len(cand)), replace=False))
        rows = {k: [] for k in ("seeds", "slot", "actions", "weights", "obs")}
        for e, t, b in (cand[i] for i in pick):
            ep = episodes[e]
            a = ep["actions"][:, b].copy()
            weighed = np.nonzero(ep["starts"][t, b])[0]
            taken = [i for i in weighed if a[t, 1 + i] == 1]
            options = [0] + [int(i) + 1 for i in weighed if i not in taken[:1]]
            if not taken:
                options.remove(0)
            choice = options[np.random.default_rng([int(ep["seeds"][b]), int(t)]).integers(
                len(options))]
            a[t, 1 + weighed] = 0
            if choice:
                a[t, choice] = 1
            for k, v in (("seeds", ep["seeds"][b]), ("slot", t), ("actions", a),
                         ("weights", ep["weights"][t, b]), ("obs", ep["obs"][t, b])):
                rows[k].append(v)
        return cls(**{k: np.asarray(v) for k, v in rows.items()})


def branch_labels(model: Any, venv: Any, teacher: Any, points: BranchPoints, slots: int,
                  surface_slots: str = "teacher", values: bool = False) -> dict[str, Any]:
    """Replay ``points``' episodes in a training env like ``venv`` (P copies), branch each
    at its slot, let ``model`` (the student, deterministic) play ``slots`` more, and label
    their decision slots with ``teacher`` (a :class:`agents.planner.LookaheadPlanner`;
    its own instance: its per-copy state is set here). Module docstring.

    Returns the labels as :func:`agents.learned.distill.distill` aggregates them (lists
    ``X``, ``A``, ``M``, ``T`` and with ``values`` ``V``, ``C``), ``where`` ((point, slot)
    of every label), ``teacher_seconds`` and ``env_seconds``.

    Raises
    ------
    RuntimeError
        If a replay does not reach the recorded input at its branch slot.
    """
    P = len(points.seeds)
    benv = TrainingVectorEnv(**{**venv.arguments, "num_envs": P, "reference": None})
    obs, _ = benv.reset(seed=[int(s) for s in points.seeds])
    lay, n = benv.policy_spec.layout, benv.n_fauvs
    teacher.reset()
    W = np.ones((P, n))
    end = min(int(points.slot.max()) + slots + 1, benv.config.max_steps)
    out: dict[str, Any] = {k: [] for k in "XAMTVC"}
    out.update(where=[], teacher_seconds=0.0, env_seconds=0.0)
    for t in range(end):
        raw = benv.raw_obs if benv.advisor is not None else obs
        at = points.slot == t
        if not np.array_equal(obs[at], points.obs[at]):
            raise RuntimeError(f"branch replay diverged from its episode at slot {t}")
        holds = event_holds(benv.events.holds_left, lay.slot_index(raw), n)
        live = (points.slot < t) & (t <= points.slot + slots)
        may = teacher.eligible(raw, holds)[0].any(axis=1) & (t % teacher.surface_stride == 0)
        idx = np.nonzero(live & may & (teacher.surface_options > 0))[0]
        a = student_actions(model, benv, obs)
        replay = points.slot >= t
        a[replay] = points.actions[replay, t]
        if idx.size:
            t0 = time.perf_counter()
            teacher.w, teacher.holds = W[idx].copy(), holds[idx]
            v = benv.belief_view()
            a_t = teacher.act(BeliefView(config=v.config, obs=v.obs[idx], slot=v.slot[idx],
                                         episode_key=v.episode_key[idx],
                                         state=v.state.take(idx)))
            d = teacher.last_decision()
            out["teacher_seconds"] += time.perf_counter() - t0
            keep = decision_starts(d, idx.size, n).any(axis=1)  # the planner's own record
            rel = relevant(benv, raw)[idx]
            if surface_slots == "teacher":
                rel[:, 1:] &= d.weighs_surfacing[:, None]
            for key, x in zip("XAMT", (obs[idx], a_t, rel, lay.in_transit(raw)[idx])):
                out[key].append(x[keep])
            if values:
                sv, sc = d.start_values(n)
                out["V"].append(sv[keep])
                out["C"].append((sc & rel[:, 1:])[keep])
            out["where"] += [(int(j), t) for j in idx[keep]]
        teacher.w = W  # every copy's weights advanced by this slot (the same arithmetic)
        teacher.gains(raw)
        W = teacher.w
        W[at] = points.weights[at]
        if t + 1 < end:
            t0 = time.perf_counter()
            obs = benv.step(a)[0]
            out["env_seconds"] += time.perf_counter() - t0
    return out
