"""Missions: the true controls u = (vx, vy, turn rate) each vehicle follows.

Open-loop missions give controls as a function of time only (the same for every
run; vectorized over time). Closed-loop missions (waypoints, user callables
with ``closed_loop=True``) compute each step's control from the true pose.

Build one with :func:`make_mission` from a :class:`~coopnav_env.config.MissionConfig`
(each ``kind`` is a builder registered in :data:`MISSIONS`), or wrap any callable with
:class:`CallableMission`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from estimators.registry import Registry

from .config import MissionConfig

__all__ = ["Mission", "OpenLoopMission", "SharedSurvey", "StaggeredSurvey", "Circles", "Lanes",
           "Stations", "survey_controls", "lane_survey_controls", "lane_turns",
           "CallableMission", "make_mission", "MISSIONS"]


def survey_controls(t: np.ndarray, speed: float, leg_length: float, turn_rate: float,
                    phase: float = 0.0) -> np.ndarray:
    """Lawnmower survey controls at times ``t`` (T,): array (T, 3).

    Straight legs of ``leg_length`` m at ``speed`` joined by 180-degree turns
    at ``turn_rate`` rad/s, alternating left and right (a boustrophedon).
    """
    t_leg = leg_length / speed
    t_turn = np.pi / turn_rate
    period = 2 * (t_leg + t_turn)
    tau = np.mod(np.asarray(t, float) + phase, period)
    u = np.zeros(tau.shape + (3,))
    u[..., 0] = speed
    first_turn = (tau >= t_leg) & (tau < t_leg + t_turn)
    second_turn = tau >= 2 * t_leg + t_turn
    u[..., 2] = np.where(first_turn, turn_rate, 0.0) + np.where(second_turn, -turn_rate, 0.0)
    return u


def lane_turns(speed: float, turn_rate: float, width: float) -> int:
    """Turns per sweep of a lane ``width`` m wide (even, at least 2): each 180-degree
    turn at ``speed`` and ``turn_rate`` moves the survey line by 2 speed / turn_rate."""
    step = 2.0 * speed / turn_rate
    return max(2, 2 * int(width / step // 2))


def lane_survey_controls(t: np.ndarray, speed: float, leg_length: float, turn_rate: float,
                         width: float) -> np.ndarray:
    """Lawnmower controls that stay in a lane ``width`` m wide: array (T, 3).

    Legs of ``leg_length`` m along the lane at ``speed``, joined by 180-degree turns at
    ``turn_rate``; :func:`lane_turns` m turns sweep across the lane (alternately left
    and right, the survey line moving by 2 speed / turn_rate each time), the next m
    sweep back (alternately right and left), so the vehicle returns to its start pose
    every 2 m legs and never leaves its lane (starting at heading 0 on the lane's edge).
    """
    m = lane_turns(speed, turn_rate, width)
    t_leg = leg_length / speed
    t_turn = np.pi / turn_rate
    seg = t_leg + t_turn
    tau = np.mod(np.asarray(t, float), 2 * m * seg)
    j = np.minimum((tau // seg).astype(int), 2 * m - 1)
    turning = tau - j * seg >= t_leg
    # turn j: +, -, +, .. across the lane, then -, +, -, .. back
    sign = np.where(j % 2 == 0, 1.0, -1.0) * np.where(j < m, 1.0, -1.0)
    u = np.zeros(tau.shape + (3,))
    u[..., 0] = speed
    u[..., 2] = np.where(turning, sign * turn_rate, 0.0)
    return u


class Mission:
    """Base mission. Subclasses set ``closed_loop`` and implement ``controls``/``control``."""

    closed_loop = False

    def __init__(self, n_vehicles: int):
        self.N = n_vehicles

    def nominal_start(self) -> np.ndarray:
        """Nominal start poses (N, 3) before the random perturbation of the scenario."""
        return np.zeros((self.N, 3))

    def controls(self, t: np.ndarray) -> np.ndarray:  # open loop
        """Controls at times ``t`` (T,): array (T, N, 3)."""
        raise NotImplementedError

    def control(self, t: float, pose: np.ndarray, state: dict) -> np.ndarray:  # closed loop
        """Control (B, N, 3) at time ``t`` from true poses (B, N, 3); ``state`` persists."""
        raise NotImplementedError


class OpenLoopMission(Mission):
    """An open-loop mission of ``N`` vehicles: :meth:`controls` depends on time only.

    Subclasses set ``self._starts`` (N, 3) and implement ``controls``. They are
    module-level classes holding plain data (the mission config), so that envs and
    worlds pickle at any time (subprocess vector envs, checkpointing tools, Ray).
    """

    def __init__(self, cfg: MissionConfig, n_vehicles: int) -> None:
        super().__init__(n_vehicles)
        self.cfg = cfg
        self._starts = np.zeros((n_vehicles, 3))

    def nominal_start(self) -> np.ndarray:
        return self._starts.copy()


class _Waypoints(Mission):
    """Pure-pursuit heading control through waypoints relative to each start."""

    closed_loop = True

    def __init__(self, cfg: MissionConfig, n_vehicles: int, accept: float = 2.0):
        super().__init__(n_vehicles)
        self.wps = np.asarray(cfg.waypoints, float)
        self.speed = cfg.speed
        self.turn_rate = cfg.turn_rate
        self.accept = accept
        self.gain = 1.0

    def nominal_start(self) -> np.ndarray:
        s = np.zeros((self.N, 3))
        s[:, 1] = 30.0 * np.arange(self.N)
        return s

    def control(self, t: float, pose: np.ndarray, state: dict) -> np.ndarray:
        if "origin" not in state:
            state["origin"] = pose[..., :2].copy()
            state["idx"] = np.zeros(pose.shape[:2], int)
        target = state["origin"] + self.wps[state["idx"]]
        delta = target - pose[..., :2]
        dist = np.hypot(delta[..., 0], delta[..., 1])
        reached = dist < self.accept
        state["idx"] = np.where(reached, (state["idx"] + 1) % len(self.wps), state["idx"])
        err = np.arctan2(delta[..., 1], delta[..., 0]) - pose[..., 2]
        err = (err + np.pi) % (2 * np.pi) - np.pi
        u = np.zeros(pose.shape)
        u[..., 0] = self.speed
        u[..., 2] = np.clip(self.gain * err, -self.turn_rate, self.turn_rate)
        return u


class CallableMission(Mission):
    """Any user callable.

    Open loop (default): ``fn(t) -> (T, N, 3)`` controls at times ``t`` (T,).
    Closed loop: ``fn(t, pose) -> (B, N, 3)`` from the true poses (B, N, 3).
    """

    def __init__(self, n_vehicles: int, fn: Callable, closed_loop: bool = False,
                 starts: np.ndarray | None = None):
        super().__init__(n_vehicles)
        self.fn = fn
        self.closed_loop = closed_loop
        self._starts = np.zeros((n_vehicles, 3)) if starts is None else np.asarray(starts, float)
        if self._starts.shape != (n_vehicles, 3):
            raise ValueError(f"starts must have shape ({n_vehicles}, 3), got {self._starts.shape}")

    def nominal_start(self) -> np.ndarray:
        return self._starts.copy()

    def _check(self, u: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
        u = np.asarray(u, float)
        if u.shape != shape:
            raise ValueError(f"mission callable must return controls of shape {shape}, "
                             f"got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError("mission callable returned non-finite controls")
        return u

    def controls(self, t: np.ndarray) -> np.ndarray:
        return self._check(self.fn(t), (len(t), self.N, 3))

    def control(self, t: float, pose: np.ndarray, state: dict) -> np.ndarray:
        return self._check(self.fn(t, pose), pose.shape)


#: ``mission.kind`` -> ``builder(cfg, n_vehicles) -> Mission`` (vehicle 0 = CAUV)
MISSIONS = Registry("mission.kind")


def make_mission(cfg: MissionConfig, n_vehicles: int) -> Mission:
    """The mission described by ``cfg`` for ``n_vehicles`` vehicles (vehicle 0 = CAUV)."""
    return MISSIONS.get(cfg.kind)(cfg, n_vehicles)


@MISSIONS.register("shared_survey")
class SharedSurvey(OpenLoopMission):
    """Every vehicle follows the CAUV's lawnmower survey controls (Table I), from the origin."""

    def controls(self, t: np.ndarray) -> np.ndarray:
        cfg, N = self.cfg, self.N
        u = survey_controls(t, cfg.speed, cfg.leg_length, cfg.turn_rate)
        return np.broadcast_to(u[:, None, :], (len(t), N, 3)).copy()


@MISSIONS.register("survey")
class StaggeredSurvey(OpenLoopMission):
    """Parallel lawnmower surveys 25 m apart, vehicle n a fraction n / N of a period ahead."""

    def __init__(self, cfg: MissionConfig, n_vehicles: int) -> None:
        super().__init__(cfg, n_vehicles)
        self.period = 2 * (cfg.leg_length / cfg.speed + np.pi / cfg.turn_rate)
        self._starts[:, 1] = 25.0 * np.arange(n_vehicles)

    def controls(self, t: np.ndarray) -> np.ndarray:
        cfg, N = self.cfg, self.N
        sv = (cfg.speed, cfg.leg_length, cfg.turn_rate)
        return np.stack([survey_controls(t, *sv, phase=n * self.period / N) for n in range(N)],
                        1)


@MISSIONS.register("fig2")
@MISSIONS.register("circles")
class Circles(OpenLoopMission):
    """FAUVs on circles (alternately left and right turns); ``kind="fig2"``: the CAUV
    surveys (the paper's Fig. 2 layout), ``"circles"``: every vehicle circles."""

    def __init__(self, cfg: MissionConfig, n_vehicles: int) -> None:
        super().__init__(cfg, n_vehicles)
        N = n_vehicles
        starts = self._starts
        if cfg.kind == "fig2":
            # FAUVs spread over the CAUV's survey area (legs along x, stacked in y)
            spacing = 2 * cfg.speed / cfg.turn_rate
            for i in range(1, N):
                frac = i / N
                starts[i, 0] = cfg.leg_length * (0.2 + 0.6 * ((i - 1) % 2))
                starts[i, 1] = spacing * (1.5 * frac * (N - 1) / 2)
        else:
            starts[:, 0] = 3 * cfg.circle_radius * np.arange(N)

    def controls(self, t: np.ndarray) -> np.ndarray:
        cfg, N = self.cfg, self.N
        w = cfg.circle_speed / cfg.circle_radius
        first_circler = 1 if cfg.kind == "fig2" else 0
        u = np.zeros((len(t), N, 3))
        if first_circler == 1:
            u[:, 0] = survey_controls(t, cfg.speed, cfg.leg_length, cfg.turn_rate)
        u[:, first_circler:, 0] = cfg.circle_speed
        sign = np.where(np.arange(first_circler, N) % 2 == 1, 1.0, -1.0)
        u[:, first_circler:, 2] = w * sign
        return u


@MISSIONS.register("lanes")
class Lanes(OpenLoopMission):
    """Each vehicle surveys a lane of its own (:func:`lane_survey_controls`)."""

    def __init__(self, cfg: MissionConfig, n_vehicles: int) -> None:
        super().__init__(cfg, n_vehicles)
        N = n_vehicles
        # lane l spans y in [(l - mid) spacing, (l - mid + 1) spacing); the CAUV takes the
        # middle lane, the FAUVs the others in order
        mid = (N - 1) // 2
        lanes = [mid] + [lane for lane in range(N) if lane != mid]
        self.speeds = [cfg.speed] + [cfg.fauv_speed] * (N - 1)
        self._starts[:, 1] = (np.array(lanes) - mid) * cfg.spacing

    def controls(self, t: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        return np.stack([lane_survey_controls(t, self.speeds[n], cfg.leg_length, cfg.turn_rate,
                                              cfg.spacing) for n in range(self.N)], 1)


@MISSIONS.register("stations")
class Stations(OpenLoopMission):
    """FAUV i circles station (i spacing, +-spacing) beside the CAUV's transect along x."""

    def __init__(self, cfg: MissionConfig, n_vehicles: int) -> None:
        super().__init__(cfg, n_vehicles)
        starts = self._starts
        for i in range(1, n_vehicles):
            side = 1.0 if i % 2 == 1 else -1.0
            # on the circle below (left turns) or above (right turns) the station, heading 0
            starts[i, 0] = i * cfg.spacing
            starts[i, 1] = side * cfg.spacing - side * cfg.circle_radius

    def controls(self, t: np.ndarray) -> np.ndarray:
        cfg, N = self.cfg, self.N
        w = cfg.circle_speed / cfg.circle_radius
        u = np.zeros((len(t), N, 3))
        u[:, 0, 0] = cfg.speed
        u[:, 1:, 0] = cfg.circle_speed
        u[:, 1:, 2] = w * np.where(np.arange(1, N) % 2 == 1, 1.0, -1.0)
        return u


MISSIONS.register("waypoints", _Waypoints)
