"""BenchMARL: every suite task registered with its YAML, and a MAPPO experiment of a few
iterations on the native batched env with the masks obeyed."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("benchmarl")
torch = pytest.importorskip("torch")

from coopnav_env.integrations.benchmarl import (  # noqa: E402
    CONF_DIR,
    CoopNavTask,
    register,
    task_key,
)
from coopnav_env.tasks import suite_tasks  # noqa: E402
from coopnav_env.torchrl_env import CoopNavTorchRLEnv  # noqa: E402


def test_every_suite_task_is_a_benchmarl_task_with_its_yaml():
    keys = {task_key(t.id) for t in suite_tasks()}
    assert keys == {m.name.lower() for m in CoopNavTask}
    assert keys == {p.stem for p in (CONF_DIR / "task" / "coopnav").glob("*.yaml")}
    for t in suite_tasks():
        task = CoopNavTask[task_key(t.id).upper()].get_from_yaml()
        assert task.config["task"] == t.id
        env = task.get_env_fun(num_envs=2, continuous_actions=False, seed=0, device="cpu")()
        assert isinstance(env, CoopNavTorchRLEnv) and env.task.id == t.id
        assert task.max_steps(env) == env.venv.config.max_steps
        assert set(task.group_map(env)) == {"cauv", "fauv"}
        obs = task.observation_spec(env)
        assert set(obs.keys(True, True)) == {("cauv", "observation"), ("fauv", "observation")}
        masks = task.action_mask_spec(env)
        assert set(masks.keys(True, True)) == {("cauv", "action_mask"), ("fauv", "action_mask")}
        assert set(task.state_spec(env).keys()) == {"state"}
        assert task.info_spec(env) is None  # no truth for the learner
        assert not task.supports_continuous_actions() and task.supports_discrete_actions()
    register()
    from benchmarl import environments

    assert environments.task_config_registry["coopnav/spread"] is CoopNavTask.SPREAD


def test_mappo_experiment_of_a_few_iterations(tmp_path):
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    torch.set_num_threads(1)
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_iters, cfg.max_n_frames = 2, None
    cfg.on_policy_n_envs_per_worker = 4
    cfg.on_policy_collected_frames_per_batch = 4 * 90
    cfg.on_policy_minibatch_size, cfg.on_policy_n_minibatch_iters = 180, 1
    cfg.evaluation_interval, cfg.evaluation_episodes = 4 * 90, 2
    cfg.loggers, cfg.render, cfg.create_json = ["csv"], False, False
    cfg.save_folder = str(tmp_path)
    exp = Experiment(task=CoopNavTask.LONG_CYCLE.get_from_yaml(),
                     algorithm_config=MappoConfig.get_from_yaml(),
                     model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg)
    exp.run()
    assert exp.total_frames == 2 * 4 * 90
    scal = next(tmp_path.rglob("eval_cauv_reward_episode_reward_mean.csv"))
    rows = np.loadtxt(scal, delimiter=",", ndmin=2)
    assert len(rows) >= 1 and np.all(np.isfinite(rows)) and np.all(rows[:, 1] < 0)
    # the trained policy samples only allowed actions on the batched env
    env = CoopNavTorchRLEnv(task="coopnav/LongCycle-v1", num_envs=3, seed=5)
    td = env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        for _ in range(30):
            td = exp.policy(td)
            cm, fm = td["cauv", "action_mask"], td["fauv", "action_mask"]
            a, s = td["cauv", "action"], td["fauv", "action"]
            assert cm.gather(-1, a[..., None]).all() and fm.gather(-1, s[..., None]).all()
            td = env.step(td)
            td = td["next"]
            assert not env.venv.core.invalid_cauv.any()


def test_hydra_entry_point_knows_the_coopnav_tasks(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "coopnav_env.integrations.benchmarl", "algorithm=ippo",
         "task=coopnav/paper", "--cfg", "job"],
        capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "task: coopnav/Paper-v1" in out.stdout


EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "marl"


def _example(name: str):
    """The module ``examples/marl/<name>.py``."""
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run_training_example(argv: list[str]):
    """``benchmarl_train.py``'s module and ``main(argv)`` (its folder on the path)."""
    pytest.importorskip("matplotlib")
    sys.path.insert(0, str(EXAMPLES))
    try:
        mod = _example("benchmarl_train")
        return mod, mod.main(argv)
    finally:
        sys.path.remove(str(EXAMPLES))


def test_training_example_writes_curve_and_paired_evaluation(tmp_path):
    import json

    mod, res = _run_training_example(["--task", "coopnav/LongCycle-v1", "--algorithm", "ippo",
                                      "--frames", "360", "--n-envs", "4",
                                      "--minibatch", "180", "--epochs", "1",
                                      "--eval-episodes", "2", "--test-episodes", "3",
                                      "--out", str(tmp_path)])
    out = tmp_path / "LongCycle-v1_ippo_s0"
    data = json.loads((out / "eval.json").read_text())
    assert data == json.loads(json.dumps(res))
    for who in ("test", "greedy"):
        assert data[who]["episode_seeds"] == [10**9, 10**9 + 1, 10**9 + 2]
        assert len(data[who]["per_episode"]["cauv_error_m"]) == 3
    assert set(data["vs_greedy"]) == {"pct", "ci95_pct"}
    assert (out / "curve.png").stat().st_size > 0
    lines = (out / "curve.csv").read_text().splitlines()
    assert lines[0] == "frames,wall_s,eval_cauv_error_m" and len(lines) >= 2
    assert "score" in data["test"] and "score_pairing" in data["greedy"]
    with pytest.raises(SystemExit):
        mod.parse(["--frames", "0"])
    tab = _example("baselines_table")
    rows = tab.main([str(tmp_path), "--figure", str(tmp_path / "c.png")])
    assert len(rows) == 1 and rows[0]["algorithm"] == "ippo"
    assert rows[0]["vs_greedy_pct"] == pytest.approx(data["vs_greedy"]["pct"])
    assert (tmp_path / "c.png").stat().st_size > 0
    suite = tmp_path / "suite"
    suite.mkdir()
    (suite / "LongCycle-v1.json").write_text(json.dumps({"task": "coopnav/LongCycle-v1",
        "policies": {"planner": {"summary": {"score": 49.1, "score_ci95": 22.3}}}}))
    readme = tmp_path / "README.md"
    readme.write_text("a\n<!-- marl-headline -->\nold\n<!-- /marl-headline -->\nb\n")
    tab.main([str(tmp_path), "--suite", str(suite), "--readme", str(readme)])
    text = readme.read_text()
    assert "old" not in text and text.startswith("a\n") and text.endswith("b\n")
    row = next(line for line in text.splitlines() if line.startswith("| coopnav/LongCycle"))
    assert "49.1 ± 22.3" in row and f"{rows[0]['vs_greedy_pct']:+.0f}" in row
    with pytest.raises(SystemExit):  # a file without the markers: refused before any work
        tab.main([str(tmp_path), "--readme", str(tmp_path / "eval_none.md")])


def test_training_example_stops_at_its_time_budget(tmp_path):
    """--minutes ends training after the iteration that spends the budget: with a budget
    shorter than one iteration, one batch (4 copies x 90 slots) of the ten asked for."""
    import json

    _, res = _run_training_example(["--task", "coopnav/LongCycle-v1", "--algorithm", "mappo",
                                    "--frames", "3600", "--n-envs", "4", "--minibatch", "360",
                                    "--epochs", "1", "--eval-episodes", "1",
                                    "--test-episodes", "2", "--minutes", "0.001",
                                    "--out", str(tmp_path)])
    assert res["frames"] == 360 and res["minutes_budget"] == 0.001
    lines = (tmp_path / "LongCycle-v1_mappo_s0" / "curve.csv").read_text().splitlines()
    assert len(lines) == 2 and lines[1].startswith("360,")
    data = json.loads((tmp_path / "LongCycle-v1_mappo_s0" / "eval.json").read_text())
    assert len(data["test"]["per_episode"]["cauv_error_m"]) == 2
