"""Scenario validation, presets and TOML loading."""

from __future__ import annotations

import math

import pytest

from coopnav_env.config import (
    PRESETS,
    AcousticConfig,
    GpsConfig,
    InitialConfig,
    MissionConfig,
    OdometryNoise,
    ScenarioConfig,
    load_toml,
    preset,
)

BAD = [
    (lambda: ScenarioConfig(n_auvs=1), r"n_auvs must be an integer in \[2, 64\], got 1"),
    (lambda: ScenarioConfig(n_auvs=2.5), r"n_auvs must be an integer in \[2, 64\], got 2.5"),
    (lambda: ScenarioConfig(dt=0), r"dt must be in \(0, 10\], got 0"),
    (lambda: ScenarioConfig(dt=float("nan")), r"dt must be a number, got nan"),
    (lambda: ScenarioConfig(duration=-5), r"duration must be in \(0, 1e\+06\], got -5"),
    (lambda: ScenarioConfig(duration=10.05), r"duration must be a positive multiple of dt=0.1"),
    (lambda: ScenarioConfig(observation_time=0.25),
     r"observation_time must be a positive multiple of dt=0.1, got 0.25"),
    (lambda: ScenarioConfig(observation_time=1.0),
     r"observation_time=1 must be greater than acoustic.guard_time=1"),
    (lambda: ScenarioConfig(gps=GpsConfig(vehicles=(5,))),
     r"gps.vehicles entries must be in \[0, 3\] \(n_auvs=4\), got 5"),
    (lambda: ScenarioConfig(gps=GpsConfig(period=0.15)), r"gps.period must be a multiple of dt"),
    (lambda: ScenarioConfig(gps=GpsConfig(schedule="random_every", interval=12.0)),
     r"gps.interval must be a multiple of observation_time=5, got 12.0"),
    (lambda: ScenarioConfig(mission="fig2"), r"mission must be a MissionConfig, got str"),
    (lambda: AcousticConfig(packet_loss=1.5), r"acoustic.packet_loss must be in \[0, 1\), got 1.5"),
    (lambda: AcousticConfig(packet_loss=1.0), r"acoustic.packet_loss must be in \[0, 1\), got 1.0"),
    (lambda: AcousticConfig(range_var=0.0), r"acoustic.range_var must be in \(0, 10000\], got 0.0"),
    (lambda: AcousticConfig(range_var="big"),
     r"acoustic.range_var must be a real number, got 'big'"),
    (lambda: AcousticConfig(sound_speed=-1), r"acoustic.sound_speed must be in \(0, inf\]"),
    (lambda: AcousticConfig(schedule="random"),
     r"acoustic.schedule must be one of 'round_robin', 'external', got 'random'"),
    (lambda: AcousticConfig(outlier_prob=2), r"acoustic.outlier_prob must be in \[0, 1\], got 2"),
    (lambda: AcousticConfig(frame_bytes=4),
     r"acoustic.frame_bytes must be an integer in \[8, 4096\]"),
    (lambda: AcousticConfig(oversize="truncate"),
     r"acoustic.oversize must be one of 'error', 'drop', got 'truncate'"),
    (lambda: AcousticConfig(quantize="yes"), r"acoustic.quantize must be true or false, got 'yes'"),
    (lambda: AcousticConfig(guard_time=0.0),
     r"acoustic.guard_time must be in \(0, observation_time\) when acoustic.sound_speed is finite"),
    (lambda: AcousticConfig(max_range=0), r"acoustic.max_range must be in \(0, inf\], got 0"),
    (lambda: GpsConfig(pos_std=0), r"gps.pos_std must be in \(0, 1000\], got 0"),
    (lambda: GpsConfig(schedule="sometimes"),
     r"gps.schedule must be one of 'none', 'always', 'random_every', 'external', got 'sometimes'"),
    (lambda: GpsConfig(vehicles=("a",)), r"gps.vehicles must be a tuple of vehicle indices"),
    (lambda: GpsConfig(surface_time=-1), r"gps.surface_time must be in \[0, 3600\], got -1"),
    (lambda: OdometryNoise(var_turn=-0.1), r"odometry.var_turn must be in \[0, 100\], got -0.1"),
    (lambda: OdometryNoise(gyro_bias=2), r"odometry.gyro_bias must be in \[-1, 1\], got 2"),
    (lambda: InitialConfig(area=-1), r"initial.area must be in \[0, 100000\], got -1"),
    (lambda: InitialConfig(random_heading=1), r"initial.random_heading must be true or false"),
    (lambda: MissionConfig(kind="zigzag"), r"mission.kind must be one of 'shared_survey'"),
    (lambda: MissionConfig(speed=0), r"mission.speed must be in \(0, 20\], got 0"),
    (lambda: MissionConfig(waypoints=()), r"mission.waypoints must be a non-empty list"),
    (lambda: MissionConfig(waypoints=((1.0, math.inf),)),
     r"mission.waypoints\[0\]\[1\] must be finite, got inf"),
    (lambda: preset("paper_table2"), r"preset must be one of .*paper_table1.*, got 'paper_table2'"),
    (lambda: preset("paper_table1", acoustic__loss=0.1),
     r"unknown config field 'acoustic.loss'; allowed: .*packet_loss"),
]


@pytest.mark.parametrize("make, message", BAD, ids=[m[:40] for _, m in BAD])
def test_bad_fields_raise_naming_the_field_and_range(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_presets_are_valid_and_paper_settings_hold():
    for name, cfg in PRESETS.items():
        assert cfg.name == name
    t1 = preset("paper_table1")
    assert (t1.n_auvs, t1.duration, t1.observation_time, t1.dt) == (4, 300.0, 5.0, 0.1)
    assert t1.gps.schedule == "none" and t1.acoustic.range_var == 0.5
    assert t1.mission.kind == "shared_survey" and t1.initial.random_heading
    assert preset("paper_fig7").gps.schedule == "always"
    assert preset("paper_fig8").gps.interval == 100.0
    assert preset("paper_fig2").mission.circle_speed == 0.2
    assert t1.n_steps == 3000 and t1.slot_steps == 50 and t1.n_slots == 60


def test_with_and_dict_roundtrip():
    cfg = preset("paper_table1", acoustic__packet_loss=0.1, n_auvs=5)
    assert cfg.acoustic.packet_loss == 0.1 and cfg.n_auvs == 5
    d = cfg.to_dict()
    assert d["acoustic"]["max_range"] == "inf"
    again = ScenarioConfig.from_dict(d)
    assert again == cfg


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_from_dict_and_load_toml_share_one_base_rule(tmp_path, name):
    # no preset key: both start from the "default" preset, not the dataclass defaults
    default = preset("default")
    assert ScenarioConfig.from_dict({}) == default != ScenarioConfig()
    (tmp_path / "empty.toml").write_text("")
    assert load_toml(tmp_path / "empty.toml") == default
    # a preset key names the base, in a dict and in a file alike
    changes = {"duration": 150.0, "acoustic": {"packet_loss": 0.2}}
    want = preset(name, duration=150.0, acoustic__packet_loss=0.2)
    assert ScenarioConfig.from_dict({"preset": name, **changes}) == want
    (tmp_path / "p.toml").write_text(f'preset = "{name}"\nduration = 150.0\n'
                                     f'[acoustic]\npacket_loss = 0.2\n')
    assert load_toml(tmp_path / "p.toml") == want
    assert ScenarioConfig.from_dict({"preset": name}) == preset(name) == PRESETS[name]
    assert ScenarioConfig.from_dict(preset(name).to_dict()) == preset(name)
    with pytest.raises(ValueError, match="either base or a 'preset' key"):
        ScenarioConfig.from_dict({"preset": name}, base=default)


def test_toml_loading(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('preset = "paper_table1"\nn_auvs = 5\n[acoustic]\npacket_loss = 0.25\n'
                 'max_range = "inf"\n[gps]\nvehicles = [1, 2]\n')
    cfg = load_toml(p)
    assert cfg.n_auvs == 5 and cfg.acoustic.packet_loss == 0.25
    assert cfg.gps.vehicles == (1, 2) and math.isinf(cfg.acoustic.max_range)
    assert cfg.mission.kind == "shared_survey"
    bad = tmp_path / "bad.toml"
    bad.write_text("[acoustic]\npacket_loss = 3\n")
    with pytest.raises(ValueError, match=r"bad.toml: acoustic.packet_loss must be in \[0, 1\)"):
        load_toml(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("n_auvs = = 3\n")
    with pytest.raises(ValueError, match="broken.toml: not valid TOML"):
        load_toml(broken)
    unknown = tmp_path / "u.toml"
    unknown.write_text("[gps]\nrate = 2\n")
    with pytest.raises(ValueError, match="unknown config field 'gps.rate'"):
        load_toml(unknown)


def test_numpy_scalars_pass_the_shared_validators_and_serialize():
    import json

    import numpy as np

    cfg = preset("paper_table1", n_auvs=np.int64(3), duration=np.float32(100.0))
    assert cfg.n_auvs == 3 and cfg.duration == 100.0
    assert json.loads(json.dumps(cfg.to_dict()))["n_auvs"] == 3
    assert ScenarioConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match=r"n_auvs must be an integer in \[2, 64\], got True"):
        preset("paper_table1", n_auvs=True)
