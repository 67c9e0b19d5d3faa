"""Configuration models, validation messages, TOML loading and the config hash (llmforage.config).

design.md "config": frozen pydantic models with ``extra="forbid"`` (unknown options fail loudly), every
number range-checked with a message that names the dotted field and its allowed range.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from llmforage.config import (
    DISTRIBUTIONS,
    PARAM_BOUNDS,
    PARAM_NAMES,
    ROBOT_PRESETS,
    ArenaConfig,
    ConfigError,
    CPFAParams,
    DecisionConfig,
    ResourceConfig,
    SimConfig,
    TrialConfig,
    footbot_example,
    format_validation_error,
    load_params,
    load_sim_config,
    merge,
    paper_grid,
    paper_training_cell,
    validate,
)

# --- unknown keys ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"bogus": 1}, "bogus"),
        ({"arena": {"sise": 8.0}}, "arena.sise"),
        ({"params": {"p_x": 0.1}}, "params.p_x"),
        ({"trial": {"robots": 4, "ticks": 0.1}}, "trial.ticks"),
        ({"resources": {"count": 64, "layout": "random"}}, "resources.layout"),
        ({"decisions": {"starve": True}}, "decisions.starve"),
        ({"pheromones": {"cap": 3}}, "pheromones.cap"),
    ],
)
def test_unknown_keys_are_rejected_naming_the_key(data, field):
    with pytest.raises(ValidationError):
        SimConfig.model_validate(data)
    with pytest.raises(ConfigError) as info:
        validate(SimConfig, data, source="cfg.toml")
    assert str(info.value) == f"cfg.toml: {field}: unknown key"


def test_unknown_keyword_argument_is_rejected():
    with pytest.raises(ValidationError):
        CPFAParams(p_s=0.5, p_q=0.1)


# --- ranges ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "field", "allowed"),
    [
        ({"params": {"p_s": 1.5}}, "params.p_s", "allowed [0, 1]"),
        ({"params": {"p_r": -0.1}}, "params.p_r", "allowed [0, 1]"),
        ({"params": {"rho_u": 13.0}}, "params.rho_u", "allowed [0, 12.5664]"),
        ({"params": {"lambda_i": 21}}, "params.lambda_i", "allowed [0, 20]"),
        ({"params": {"lambda_sf": -1}}, "params.lambda_sf", "allowed [0, 20]"),
        ({"params": {"lambda_lp": 20.5}}, "params.lambda_lp", "allowed [0, 20]"),
        ({"params": {"lambda_d": 100}}, "params.lambda_d", "allowed [0, 20]"),
        ({"trial": {"robots": 0}}, "trial.robots", "allowed [1, 10000]"),
        ({"trial": {"duration": 0}}, "trial.duration", "allowed (0, 1e+07]"),
        ({"trial": {"tick": 0.6}}, "trial.tick", "allowed (0, 0.5]"),
        ({"arena": {"size": 0.5}}, "arena.size", "allowed [1, 1000]"),
        ({"resources": {"count": 0}}, "resources.count", "allowed [1, 1e+06]"),
        ({"pheromones": {"threshold": 1.0}}, "pheromones.threshold", "allowed (0, 1)"),
        ({"decisions": {"t_s": 0}}, "decisions.t_s", "allowed (0, 1e+06]"),
    ],
)
def test_out_of_range_values_name_the_field_and_range(data, field, allowed):
    with pytest.raises(ConfigError) as info:
        validate(SimConfig, data, source="cfg.toml")
    text = str(info.value)
    assert text.startswith(f"cfg.toml: {field}: "), text
    assert text.endswith(allowed), text
    # The offending value is echoed back.
    section, key = field.split(".")
    assert repr(data[section][key]) in text


@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(PARAM_NAMES), value=st.floats(-30.0, 30.0, allow_nan=False))
def test_params_accepted_exactly_within_their_bounds(name, value):
    lo, hi = PARAM_BOUNDS[name]
    if lo <= value <= hi:
        assert getattr(CPFAParams(**{name: value}), name) == value
    else:
        with pytest.raises(ConfigError, match=f"^params.{name}: "):
            validate(SimConfig, {"params": {name: value}})


def test_every_problem_gets_its_own_line():
    data = {"params": {"p_s": 2.0, "p_r": -1.0}, "arena": {"size": 0.0}, "nope": 1}
    with pytest.raises(ValidationError) as info:
        SimConfig.model_validate(data)
    lines = format_validation_error(info.value, SimConfig).splitlines()
    names = sorted(line.split(":")[0] for line in lines)
    assert names == ["arena.size", "nope", "params.p_r", "params.p_s"]


def test_bad_distribution_lists_the_choices():
    with pytest.raises(ConfigError) as info:
        validate(SimConfig, {"resources": {"distribution": "gaussian"}})
    text = str(info.value)
    assert text.startswith("resources.distribution:")
    for name in DISTRIBUTIONS:
        assert repr(name) in text


def test_models_are_frozen():
    cfg = SimConfig()
    with pytest.raises(ValidationError):
        cfg.arena = ArenaConfig(size=6.0)
    with pytest.raises(ValidationError):
        cfg.params.p_s = 0.1


# --- tick -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("tick", [0.5, 0.25, 0.1, 0.05, 1 / 32, 1 / 64, 0.02])
def test_ticks_dividing_the_check_are_accepted(tick):
    assert TrialConfig(tick=tick).tick == tick


@pytest.mark.parametrize("tick", [0.3, 0.07, 0.15, 0.2, 0.4, 0.11])
def test_tick_must_divide_the_half_second_check(tick):
    with pytest.raises(ConfigError) as info:
        validate(SimConfig, {"trial": {"tick": tick}})
    assert "trial.tick" in str(info.value)
    assert "0.5 s" in str(info.value)


# --- TOML -----------------------------------------------------------------------------------------------


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_load_sim_config_from_toml(tmp_path):
    path = _write(
        tmp_path,
        "sim.toml",
        """
robot = "footbot"
[arena]
size = 10.0
[resources]
count = 200
distribution = "clustered"
[params]
p_s = 0.25
lambda_d = 0.1
[trial]
robots = 4
duration = 300.0
tick = 0.03125
seed = 17
[decisions]
starvation = true
t_s = 45.0
""",
    )
    cfg = load_sim_config(path)
    assert cfg.robot == "footbot"
    assert cfg.arena.size == 10.0
    assert cfg.resources == ResourceConfig(count=200, distribution="clustered")
    assert cfg.params == CPFAParams(p_s=0.25, lambda_d=0.1)
    assert cfg.trial == TrialConfig(robots=4, duration=300.0, tick=1 / 32, seed=17)
    assert cfg.decisions == DecisionConfig(starvation=True, t_s=45.0)


def test_load_sim_config_errors_name_the_file_and_field(tmp_path):
    path = _write(tmp_path, "bad.toml", "[trial]\nrobots = 4\nspeed = 2\n[params]\np_r = 3\n")
    with pytest.raises(ConfigError) as info:
        load_sim_config(path)
    lines = str(info.value).splitlines()
    assert len(lines) == 2
    assert all(line.startswith(f"{path}: ") for line in lines)
    assert any("trial.speed: unknown key" in line for line in lines)
    assert any("params.p_r:" in line and "allowed [0, 1]" in line for line in lines)


def test_missing_and_malformed_toml(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_sim_config(tmp_path / "absent.toml")
    path = _write(tmp_path, "broken.toml", "[arena\nsize = 3\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_sim_config(path)


def test_load_params_table_with_provenance(tmp_path):
    path = _write(
        tmp_path,
        "params.toml",
        "[params]\np_s = 0.3\np_r = 0.02\nrho_u = 0.5\nlambda_i = 1.0\nlambda_sf = 2.0\n"
        'lambda_lp = 3.0\nlambda_d = 0.05\n[provenance]\nsource = "ga"\ngenerations = 30\n',
    )
    assert load_params(path) == CPFAParams(
        p_s=0.3, p_r=0.02, rho_u=0.5, lambda_i=1.0, lambda_sf=2.0, lambda_lp=3.0, lambda_d=0.05
    )


def test_load_params_top_level_and_errors(tmp_path):
    path = _write(tmp_path, "p.toml", 'p_s = 0.9\nlambda_sf = 7.0\n[provenance]\nnote = "hand"\n')
    assert load_params(path) == CPFAParams(p_s=0.9, lambda_sf=7.0)
    bad = _write(tmp_path, "bad.toml", "[params]\np_s = 2.0\n")
    with pytest.raises(ConfigError) as info:
        load_params(bad)
    assert "params.p_s" in str(info.value) and "allowed [0, 1]" in str(info.value)
    unknown = _write(tmp_path, "unknown.toml", "p_s = 0.5\nomega = 0.1\n")
    with pytest.raises(ConfigError, match="omega: unknown key"):
        load_params(unknown)


def test_merge_validates_again():
    base = paper_training_cell()
    merged = merge(base, trial={"robots": 4})
    assert merged.trial.robots == 4 and merged.trial.duration == base.trial.duration
    assert merged.arena == base.arena
    with pytest.raises(ConfigError, match=r"trial\.robots"):
        merge(base, trial={"robots": -3})


# --- config hash ----------------------------------------------------------------------------------------


def test_config_hash_is_stable_and_discriminating():
    a = SimConfig(arena=ArenaConfig(size=6.0), trial=TrialConfig(robots=4, seed=3))
    b = SimConfig(trial=TrialConfig(seed=3, robots=4), arena=ArenaConfig(size=6.0))
    assert a.config_hash() == b.config_hash()
    assert len(a.config_hash()) == 16
    int(a.config_hash(), 16)
    assert SimConfig.model_validate_json(a.model_dump_json()).config_hash() == a.config_hash()
    variants = [
        a,
        merge(a, trial={"robots": 5}),
        merge(a, arena={"size": 8.0}),
        merge(a, params={"p_s": 0.5}),
        merge(a, resources={"distribution": "random"}),
        merge(a, decisions={"starvation": True}),
        merge(a, pheromones={"capacity": 8}),
        merge(a, robot="footbot"),
        merge(a, trial={"tick": 1 / 32}),
    ]
    hashes = [v.config_hash() for v in variants]
    assert len(set(hashes)) == len(hashes)


def test_config_hash_is_the_same_in_another_process():
    cfg = footbot_example(duration=900.0)
    code = "from llmforage.config import footbot_example;print(footbot_example(duration=900.0).config_hash())"
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == cfg.config_hash()


# --- presets and defaults (spec/cpfa.md) ----------------------------------------------------------------


def test_param_defaults_are_the_cpfa_example_and_bounds_the_ga_table():
    p = CPFAParams()
    assert (p.p_s, p.p_r, p.lambda_i, p.lambda_sf, p.lambda_lp, p.lambda_d) == (
        0.504,
        0.001,
        0.28,
        4.27,
        3.75,
        0.03,
    )
    assert p.rho_u == pytest.approx(math.radians(7.0))
    assert PARAM_NAMES == ("p_s", "p_r", "rho_u", "lambda_i", "lambda_sf", "lambda_lp", "lambda_d")
    expected = {"p_s": 1.0, "p_r": 1.0, "rho_u": 4 * math.pi}
    for name in PARAM_NAMES:
        lo, hi = PARAM_BOUNDS[name]
        assert lo == 0.0
        assert hi == pytest.approx(expected.get(name, 20.0))
    assert list(CPFAParams.from_array(p.as_array()).as_array()) == list(p.as_array())


PRESET_SPEC = {
    # name: (linear m/s, angular rad/s, radius, pickup radius, nest radius, motion, walls, start)
    "turtlebot3": (0.3, 1.0, 0.105, 0.3, 0.5, "continuous", True, "grid"),
    # the foot-bot: 16 cm/s wheels, +-8 cm/s on a 0.14 m axis when turning (8/7 rad/s)
    "footbot": (0.16, 0.16 / 0.14, 0.085036758, 0.13, 0.25, "turn_then_go", False, "grid"),
}
#: name: (mass kg, drive force N, friction between two bodies, physics step s, solver iterations,
#: proximity curve, gripper bump m): the foot-bot's are ARGoS 3's (dynamics2d_footbot_model.cpp: 1.6 kg
#: base and 1.6 / 20 kg gripper, 15 N, 0.7 per shape; footbot_proximity_default_sensor.cpp; 16 ticks of 10
#: steps, 10 iterations), the TurtleBot's its own body with the same engine (1 kg, traction mu m g, mu = 1)
CONTACT_SPEC = {
    "turtlebot3": (1.0, 9.81, 0.49, 1 / 160, 10, "exponential", 0.0),
    "footbot": (1.68, 15.0, 0.49, 1 / 160, 10, "footbot", 0.01),
}


@pytest.mark.parametrize("name", sorted(PRESET_SPEC))
def test_robot_presets_match_the_spec(name):
    p = ROBOT_PRESETS[name]
    got = (p.linear_speed, p.angular_speed, p.radius, p.pickup_radius, p.nest_radius)
    assert (*got, p.motion, p.walls, p.start) == PRESET_SPEC[name]
    # One search step = the preset's speed over a 0.5 s check (0.08 m foot-bot, 0.15 m TurtleBot).
    assert p.search_step == pytest.approx(p.linear_speed * 0.5)
    assert p.density_radius == pytest.approx(math.sqrt(0.08))
    *numbers, curve, bump = CONTACT_SPEC[name]
    got = (p.mass, p.drive_force, p.contact_friction, p.physics_step, p.solver_iterations)
    assert got == pytest.approx(tuple(numbers), rel=1e-12)
    assert (p.proximity_curve, p.gripper_bump) == (curve, bump)


def test_paper_grid_and_footbot_example():
    grid = paper_grid()
    assert len(grid) == 36
    assert len({c.config_hash() for c in grid}) == 36
    for cfg in grid:
        assert cfg.resources.count == {6.0: 64, 8.0: 128, 10.0: 256}[cfg.arena.size]
        assert cfg.trial.duration == 1200.0
        assert cfg.trial.robots in (4, 6, 8, 10)
    train = paper_training_cell()
    assert (train.trial.robots, train.arena.size, train.resources.count) == (6, 8.0, 128)
    assert (train.resources.distribution, train.trial.duration) == ("powerlaw", 720.0)
    fb = footbot_example(duration=3600)
    assert fb.robot == "footbot" and fb.preset is ROBOT_PRESETS["footbot"]
    assert (fb.trial.robots, fb.arena.size, fb.resources.count) == (6, 10.0, 256)
    assert (fb.resources.distribution, fb.trial.duration) == ("powerlaw", 3600.0)
