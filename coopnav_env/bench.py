"""``coopnav bench``: measured speed figures, side by side with reference points.

1. Table I at paper size (400 runs x 300 s, every estimator) against the same
   work written the usual way: one run at a time, one time step at a time,
   with filterpy's ``ExtendedKalmanFilter`` (prediction and Alg1 only, timed on
   a few runs and extrapolated to 400; labelled as extrapolated).
2. The PettingZoo env (one copy, random actions, Alg2, 4 AUVs, 50 sub-steps a
   step, and the :data:`V1_TASK`) against PettingZoo MPE ``simple_spread`` (N = 3)
   measured in the same process when the ``mpe2`` package is importable.
3. The batched vector env at B = 1, 64 and 1024.
4. SB3 PPO training: the share of the training wall time spent in the env,
   beside its floor: what the odometry noise and the measured-control chain alone
   cost per env step (:func:`bench_noise_floor`), against PPO's own time per step.

Figures are measured on the machine that runs the command; the README table
names the machine it came from.
"""

from __future__ import annotations

import math
import os
import platform
import time
from typing import Any

import numpy as np

__all__ = ["filterpy_table1_run", "bench_table1", "bench_filterpy", "bench_env", "bench_mpe",
           "bench_vector", "bench_env_vs_mpe", "bench_torchrl", "bench_ppo", "bench_noise_floor",
           "run_all", "machine", "random_actions"]


#: the v1 task the single env is also measured on beside MPE (the suite's most varied channel)
V1_TASK = "coopnav/Spread-v1"


def machine() -> dict[str, Any]:
    info = {"python": platform.python_version(), "numpy": np.__version__,
            "machine": platform.machine(), "cpus": os.cpu_count()}
    from coopnav_kernels import get_threads

    info["threads"] = get_threads()  # COOPNAV_THREADS (results do not depend on it)
    try:
        info["load_average_1min"] = os.getloadavg()[0]  # other work on the machine
    except OSError:  # pragma: no cover
        pass
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:  # pragma: no cover
        pass
    return info


# ----------------------------------------------------------------------------- filterpy loop
def filterpy_table1_run(seed: int, algorithm: str = "alg1", duration: float = 300.0) -> float:
    """One Table I run written the usual way (per step, per vehicle, filterpy EKFs).

    Returns the CAUV's eq. 7 error. ``algorithm`` is ``"prediction"`` or ``"alg1"``.
    The simulation mirrors coopnav's Table I setting (4 AUVs on one shared
    survey, Q of ``paper_table1``, R = 0.5, round-robin ranging every 5 s) but
    draws its own noise: the point is the time, not the number.
    """
    from filterpy.kalman import ExtendedKalmanFilter

    from .config import preset
    from .missions import make_mission

    cfg = preset("paper_table1")
    rng = np.random.default_rng(seed)
    dt, N = cfg.dt, cfg.n_auvs
    q = np.array(cfg.odometry.q)
    R = cfg.acoustic.range_var
    steps = int(round(duration / dt))
    every = cfg.slot_steps
    mission = make_mission(cfg.mission, N)
    u_all = mission.controls(np.arange(steps) * dt)
    truth = np.zeros((N, 3))
    truth[:, :2] = rng.uniform(-50, 50, (N, 2))
    truth[:, 2] = rng.uniform(-np.pi, np.pi, N)
    filters = []
    for n in range(N):
        f = ExtendedKalmanFilter(dim_x=3, dim_z=1)
        f.x = truth[n].copy()
        f.P = np.zeros((3, 3))
        filters.append(f)

    def step(x, u):
        c, s = math.cos(x[2]), math.sin(x[2])
        return x + dt * np.array([c * u[0] - s * u[1], s * u[0] + c * u[1], u[2]])

    err_sum = 0.0
    for k in range(steps):
        for n in range(N):
            u_true = u_all[k, n]
            truth[n] = step(truth[n], u_true)
            u = u_true + rng.normal(0.0, np.sqrt(q))
            f = filters[n]
            th = f.x[2]
            c, s = math.cos(th), math.sin(th)
            F = np.array([[1, 0, -dt * (s * u[0] + c * u[1])], [0, 1, dt * (c * u[0] - s * u[1])],
                          [0, 0, 1]])
            G = dt * np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
            f.x = step(f.x, u)
            f.P = F @ f.P @ F.T + G @ np.diag(q) @ G.T
        if algorithm == "alg1" and (k + 1) % every == 0:
            j = 1 + ((k + 1) // every - 1) % (N - 1)
            z = np.hypot(*(truth[0, :2] - truth[j, :2])) + rng.normal(0, math.sqrt(R))
            aug = ExtendedKalmanFilter(dim_x=6, dim_z=1)
            aug.x = np.concatenate([filters[0].x, filters[j].x])
            aug.P = np.zeros((6, 6))
            aug.P[:3, :3], aug.P[3:, 3:] = filters[0].P, filters[j].P
            aug.R = np.array([[R]])

            def hx(x):
                return np.array([np.hypot(x[0] - x[3], x[1] - x[4])])

            def HJ(x):
                d = np.hypot(x[0] - x[3], x[1] - x[4])
                ux, uy = (x[0] - x[3]) / d, (x[1] - x[4]) / d
                return np.array([[ux, uy, 0, -ux, -uy, 0]])

            aug.update(np.array([z]), HJ, hx)
            filters[0].x, filters[0].P = aug.x[:3].copy(), aug.P[:3, :3].copy()
            filters[j].x, filters[j].P = aug.x[3:].copy(), aug.P[3:, 3:].copy()
        err_sum += math.hypot(*(truth[0, :2] - filters[0].x[:2]))
    return err_sum / steps


def bench_filterpy(runs_timed: int = 2, runs_total: int = 400) -> dict[str, Any]:
    """Time the filterpy loop (prediction and Alg1) on a few runs; extrapolate to 400."""
    per = {alg: 1.0 / _rate(lambda s, alg=alg: filterpy_table1_run(s, alg), 0.0, runs_timed)
           for alg in ("prediction", "alg1")}
    total = sum(per.values()) * runs_total
    return {"seconds_per_run": per, "runs_timed": runs_timed,
            "extrapolated_to_runs": runs_total, "extrapolated_seconds": total}


def bench_table1(runs: int = 400, repeat: int = 1) -> dict[str, Any]:
    """Wall seconds of Table I at paper size, every registered Table I estimator."""
    from .reproduce import table1, table1_estimators

    names = table1_estimators()
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        table1(runs=runs, seed=0, out=None, progress=False, estimators=names)
        best = min(best, time.perf_counter() - t0)
    return {"seconds": best, "runs": runs, "estimators": names}


# ----------------------------------------------------------------------------- envs
def random_actions(steps: int, B: int, n_fauvs: int, seed: int = 0) -> np.ndarray:
    """(steps, B, 1 + n_fauvs) uniformly random central-scheduler actions: the CAUV's range
    target (0 = silence) and each FAUV's surfacing command."""
    rng = np.random.default_rng(seed)
    a = np.zeros((steps, B, 1 + n_fauvs), np.int64)
    a[..., 0] = rng.integers(0, n_fauvs + 1, (steps, B))
    a[..., 1:] = rng.integers(0, 2, (steps, B, n_fauvs))
    return a


def _rate(step, seconds: float, steps: int | None) -> float:
    """Calls ``step(i)`` per wall second: for ``seconds``, or exactly ``steps`` calls."""
    n, t0 = 0, time.perf_counter()
    while n < steps if steps else time.perf_counter() - t0 < seconds:
        step(n)
        n += 1
    return n / (time.perf_counter() - t0)


def bench_env(seconds: float = 3.0, estimator: str | None = None, steps: int | None = None,
              actions: np.ndarray | None = None, task: str | None = None) -> dict[str, Any]:
    """One PettingZoo ParallelEnv copy (v0 with ``estimator``, default Alg2, or the ``task``),
    random actions (incl. surfacing) or ``actions`` (steps, 1, 1 + n_fauvs): env steps/s,
    over ``seconds`` or exactly ``steps`` steps."""
    from . import parallel_env

    env = parallel_env(estimator=estimator or "alg2") if task is None else \
        parallel_env(task=task, estimator=estimator)
    env.reset(seed=0)
    names = env.possible_agents
    acts = random_actions(4096, 1, len(names) - 1) if actions is None else actions
    dicts = [dict(zip(names, a.tolist())) for a in acts[:, 0]]

    def step(i: int) -> None:
        env.step(dicts[i % len(dicts)])
        if not env.agents:
            env.reset()

    for i in range(50):  # warm-up (first numba/cache touches, imports)
        step(i)
    rate = _rate(step, seconds, steps)
    scen = env.config.scenario
    return {"steps_per_s": rate, "sim_seconds_per_wall_second": rate * scen.observation_time,
            "substeps_per_step": scen.slot_steps, "estimator": env.config.estimator,
            "n_auvs": len(names), "task": task}


def bench_mpe(seconds: float = 3.0) -> dict[str, Any] | None:
    """PettingZoo MPE simple_spread (N = 3) with random actions, if ``mpe2`` is importable."""
    import importlib

    mod = None
    for version in ("simple_spread_v4", "simple_spread_v3"):  # mpe2 >= 1.2 ships v4
        try:
            mod = importlib.import_module(f"mpe2.{version}")
            break
        except ImportError:
            continue
    if mod is None:
        return None
    env = mod.parallel_env(N=3, max_cycles=25)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [{a: int(rng.integers(5)) for a in env.possible_agents} for _ in range(4096)]

    def step(i: int) -> None:
        env.step(acts[i % len(acts)])
        if not env.agents:
            env.reset()

    return {"steps_per_s": _rate(step, seconds, None), "N": 3, "env": version}


def bench_env_vs_mpe(rounds: int = 3, seconds: float = 2.0, task: str | None = None
                     ) -> dict[str, Any] | None:
    """The PettingZoo env (v0, or ``task``) and MPE simple_spread alternated ``rounds``
    times in one process: both rates per round and their ratios (None without ``mpe2``)."""
    if bench_mpe(seconds=0.05) is None:
        return None
    env, mpe = [], []
    for _ in range(rounds):
        env.append(bench_env(seconds=seconds, task=task)["steps_per_s"])
        mpe.append(bench_mpe(seconds=seconds)["steps_per_s"])
    ratios = [e / m for e, m in zip(env, mpe)]
    return {"env_steps_per_s": env, "mpe_steps_per_s": mpe, "ratios": ratios,
            "median_ratio": float(np.median(ratios)), "task": task}


def bench_vector(B: int, seconds: float = 3.0, estimator: str = "alg2",
                 steps: int | None = None, actions: np.ndarray | None = None) -> float:
    """Env steps/s (copies x steps / wall s) of the batched vector env at B copies, random
    actions or ``actions`` (steps, B, 1 + n_fauvs), over ``seconds`` or ``steps`` steps."""
    from .vector_env import CoopNavVectorEnv

    venv = CoopNavVectorEnv(num_envs=B, estimator=estimator)
    venv.reset(seed=list(range(B)))
    acts = random_actions(64, B, venv.n_fauvs) if actions is None else actions
    for a in acts[:3]:
        venv.step(a)
    return B * _rate(lambda i: venv.step(acts[i % len(acts)]), seconds, steps)


def bench_torchrl(B: int = 1024, steps: int = 30, rounds: int = 3,
                  task: str | None = "coopnav/Paper-v1") -> dict[str, Any] | None:
    """The native TorchRL env (:mod:`coopnav_env.torchrl_env`) against the raw vector env it
    wraps, side by side: ``rounds`` alternations of ``steps`` random-action steps at ``B``
    copies each (TorchRL: ``env.rollout``, which also stacks the steps' TensorDicts).

    Returns copies x steps / wall s of both (best round) and their ratio; None when torchrl
    is not importable."""
    try:
        from .torchrl_env import CoopNavTorchRLEnv
    except ImportError:
        return None
    from .vector_env import CoopNavVectorEnv

    venv = CoopNavVectorEnv(num_envs=B, task=task)
    venv.reset(seed=0)
    tenv = CoopNavTorchRLEnv(task=task, num_envs=B, seed=0)
    from torchrl.envs.utils import step_mdp

    td = tenv.reset()

    def collect(k: int):
        out = tenv.rollout(k, tensordict=td, break_when_any_done=False, auto_reset=False)
        return step_mdp(out[..., -1])

    acts = random_actions(64, B, venv.n_fauvs)
    for a in acts[:3]:  # warm-up
        venv.step(a)
    td = collect(3)
    raw, trl = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for i in range(steps):
            venv.step(acts[i % len(acts)])
        raw.append(B * steps / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        td = collect(steps)
        trl.append(B * steps / (time.perf_counter() - t0))
    return {"B": B, "task": task, "steps": steps, "rounds": rounds,
            "vector_env_steps_per_s": max(raw), "torchrl_env_steps_per_s": max(trl),
            "ratio": max(trl) / max(raw),
            "ratios_per_round": [t / r for t, r in zip(trl, raw)]}


def bench_ppo(timesteps: int = 61440, n_envs: int = 64, estimator: str = "alg2") -> dict:
    """SB3 PPO on the vector env (the hyperparameters of ``coopnav train``): the share of
    training wall time spent in the env (``step_wait`` and ``reset``)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnvWrapper

    from .vector_env import SB3VecEnv

    class Timed(VecEnvWrapper):
        def __init__(self, venv):
            super().__init__(venv)
            self.env_seconds = 0.0

        def reset(self):
            t = time.perf_counter()
            obs = self.venv.reset()
            self.env_seconds += time.perf_counter() - t
            return obs

        def step_wait(self):
            t = time.perf_counter()
            out = self.venv.step_wait()
            self.env_seconds += time.perf_counter() - t
            return out

    torch.set_num_threads(max(1, (os.cpu_count() or 1)))
    venv = Timed(SB3VecEnv(num_envs=n_envs, estimator=estimator))
    # the PPO settings of ``coopnav train`` (agents.training.TrainConfig defaults): one
    # 120-step episode per rollout and copy, minibatches of a quarter rollout, 10 epochs
    n_steps = 120
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=n_steps * n_envs // 4,
                n_epochs=10, seed=0, verbose=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    wall = time.perf_counter() - t0
    return {"timesteps": timesteps, "n_envs": n_envs, "wall_s": wall,
            "env_s": venv.env_seconds, "env_time_fraction": venv.env_seconds / wall}


def bench_noise_floor(B: int = 64, seconds: float = 1.0) -> dict[str, Any]:
    """What an env step costs per copy before any estimator runs: the floor of the env's time.

    Two pieces no env of this model can skip, each timed as the env runs it (the same
    code, threads included), at 50 sub-steps and 4 AUVs:

    * the odometry noise: every copy owns its own numpy generator (a run's numbers
      depend on its seed alone) and every sub-step of every vehicle needs three normal
      draws, 600 float32 normals per copy and env step (``draws_us_per_copy_step``);
    * the measured controls and their dead-reckoning chain, which every estimator
      reads: one cosine and one sine per vehicle and sub-step (``chain_us_per_copy_step``).
    """
    from .block import measured_controls
    from .config import preset
    from .world import World

    cfg = preset("paper_table1")
    N, T, dt = cfg.n_auvs, cfg.slot_steps, cfg.dt
    world = World(cfg, seeds=0, batch=B)
    # an odometry bank as the world's own (its streams, shape, chunk and float32 draws)
    bank = world.streams.bank("odometry", (N, 3), "normal", chunk=T * 8, dtype=np.float32)
    odo_sq = np.tile(np.sqrt(np.array(cfg.odometry.q, float)), (N, 1))
    for _ in range(16):  # warm-up: both buffers allocated and mapped
        bank.take(T)
    draws_s = 1.0 / (B * _rate(lambda i: bank.take(T), seconds, None))
    # the chain, as World.step_slot computes it (controls shared by every run: open loop)
    u = np.full((1, T, N, 3), 0.5)
    noise = bank.take(T)

    def chain(i: int = 0) -> None:
        measured_controls(u, noise, odo_sq, world.bias, dt)

    chain()
    chain_s = 1.0 / (B * _rate(chain, seconds / 2, None))
    draws = T * N * 3
    return {"B": B, "draws_per_copy_step": draws, "ns_per_draw": 1e9 * draws_s / draws,
            "draws_us_per_copy_step": 1e6 * draws_s, "chain_us_per_copy_step": 1e6 * chain_s,
            "us_per_copy_step": 1e6 * (draws_s + chain_s)}


def run_all(quick: bool = False, progress: bool = True) -> dict[str, Any]:
    """Every benchmark of ``coopnav bench`` (quick: smaller sizes, for tests)."""
    from coopnav_kernels import set_twin_mode

    set_twin_mode("always")  # the parallel twins from the start (compiled once, cached)
    try:
        return _run_all(quick, progress)
    finally:
        set_twin_mode(None)


def _run_all(quick: bool, progress: bool) -> dict[str, Any]:
    say = (lambda m: print(m, flush=True)) if progress else (lambda m: None)
    secs = 0.2 if quick else 3.0
    out: dict[str, Any] = {"machine": machine()}
    say("table I at paper size ...")
    t1 = bench_table1(runs=4 if quick else 400, repeat=1 if quick else 2)
    out["table1_s"] = t1["seconds"]
    out["table1_runs"] = t1["runs"]
    out["table1_estimators"] = len(t1["estimators"])
    say("filterpy per-run loop ...")
    fp = bench_filterpy(runs_timed=1 if quick else 3, runs_total=t1["runs"])
    out["filterpy_table1_s_extrapolated"] = fp["extrapolated_seconds"]
    out["filterpy"] = fp
    out["table1_speedup_vs_filterpy"] = fp["extrapolated_seconds"] / t1["seconds"]
    say("single env ...")
    env = bench_env(seconds=secs)
    out["env_steps_per_s"] = env["steps_per_s"]
    out["env"] = env
    say("MPE simple_spread ...")
    mpe = bench_mpe(seconds=secs)
    out["mpe_steps_per_s"] = None if mpe is None else mpe["steps_per_s"]
    if mpe is None:
        out["mpe_note"] = "mpe2 is not installed: pip install 'coopnav[bench]' to measure it"
    say("vector env ...")
    sizes = (1, 4, 8) if quick else (1, 64, 1024)
    out["vector_env_steps_per_s"] = {str(B): bench_vector(B, seconds=secs) for B in sizes}
    say("PettingZoo env and MPE alternated ...")
    out["env_vs_mpe"] = bench_env_vs_mpe(rounds=1 if quick else 3, seconds=secs)
    out["env_vs_mpe_v1"] = bench_env_vs_mpe(rounds=1 if quick else 3, seconds=secs,
                                            task=V1_TASK)
    say("TorchRL env beside the vector env ...")
    out["torchrl_env"] = bench_torchrl(B=8 if quick else 1024, steps=3 if quick else 30,
                                       rounds=1 if quick else 3)
    say("SB3 PPO ...")
    try:
        ppo = bench_ppo(timesteps=480 if quick else 61440, n_envs=4 if quick else 64)
        out["ppo_env_time_fraction"] = ppo["env_time_fraction"]
        # the floor of that share: the env's noise draws and odometry chain against PPO's time
        floor = bench_noise_floor(B=ppo["n_envs"], seconds=0.2 if quick else 1.0)
        ppo["non_env_us_per_step"] = 1e6 * (ppo["wall_s"] - ppo["env_s"]) / ppo["timesteps"]
        ppo["env_us_per_step"] = 1e6 * ppo["env_s"] / ppo["timesteps"]
        floor["ppo_env_time_fraction_floor"] = floor["us_per_copy_step"] / (
            floor["us_per_copy_step"] + ppo["non_env_us_per_step"])
        # an env share of 10 % allows the env a ninth of PPO's own time per step
        ppo["env_budget_us_per_step_at_10pct"] = ppo["non_env_us_per_step"] / 9.0
        out["ppo"] = ppo
        out["noise_floor"] = floor
    except ImportError:
        out["ppo_env_time_fraction"] = None
        out["ppo_note"] = "stable-baselines3 is not installed: pip install 'coopnav[rl]'"
    return out
