"""Robots that push each other (engine.dynamics): the contact cases of ARGoS 3's dynamics2d, run with fixed
wheel commands in the engine, in ARGoS itself (data/argos_contact_cases.json) and in the pymunk oracle
(tests/contact_oracle.py), trajectories compared robot by robot.

A robot's displacement from its start must agree within 20 % or 1 cm, whichever is larger, at every
half second; the deadlock (two robots driving at each other) and the backed robot (a stopped robot
behind the one being pushed) must hold.  The geometric model (contact = "geometric": nobody is ever
pushed) fails these cases, which is why it is not the default.
"""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest

import contact_oracle
from llmforage.config import footbot_example, merge
from llmforage.engine.wheels import drive

ARGOS = json.loads(resources.files("llmforage").joinpath("data/argos_contact_cases.json").read_text())
CASES = ARGOS["cases"]
AXLE = 0.14  # m between the foot-bot's wheels
SAMPLE_S = 0.5


def _setup(name: str) -> tuple[np.ndarray, np.ndarray, float]:
    case = CASES[name]
    poses = np.array([[r["x"], r["y"], r["heading"]] for r in case["robots"]])
    # wheel speeds (cm/s) -> forward speed (m/s), turn rate (rad/s)
    left = np.array([r["left_cm_s"] for r in case["robots"]]) / 100.0
    right = np.array([r["right_cm_s"] for r in case["robots"]]) / 100.0
    commands = np.stack([(left + right) / 2.0, (right - left) / AXLE], axis=1)
    return poses, commands, float(case["seconds"])


def _engine(name: str, tick: float, contact: str = "dynamics"):
    poses, commands, seconds = _setup(name)
    cfg = merge(footbot_example(), trial={"tick": tick}, contact=contact)
    out, speeds = drive(cfg, poses, commands, seconds)
    every = int(round(SAMPLE_S / tick))
    return out[::every], speeds


def _oracle(name: str):
    poses, commands, seconds = _setup(name)
    out, speeds = contact_oracle.drive(poses, commands, seconds)
    return out[:: int(round(SAMPLE_S * 16))], speeds


def _argos(name: str):
    # ARGoS moves a body from the tick after the command: its tick k + 1 is the others' tick k
    poses = np.array(CASES[name]["poses"])
    shifted = poses[1:] - poses[1] + poses[0]
    return shifted[:: int(round(SAMPLE_S * 16))]


def _displacement(traj: np.ndarray) -> np.ndarray:
    return np.hypot(traj[:, :, 0] - traj[0, :, 0], traj[:, :, 1] - traj[0, :, 1])


def _agree(ours: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per sample and robot: displacements within 20 % or 1 cm of the reference's."""
    n = min(len(ours), len(ref))
    a = _displacement(ours[:n])
    b = _displacement(ref[:n])
    return np.abs(a - b) <= np.maximum(0.2 * b, 0.01)


@pytest.mark.parametrize("tick", [1 / 16, 0.1])
@pytest.mark.parametrize("name", sorted(CASES))
def test_engine_moves_bodies_as_the_oracle(name, tick):
    ours, _ = _engine(name, tick)
    ref, _ = _oracle(name)
    assert _agree(ours, ref).all(), (name, _displacement(ours)[-1], _displacement(ref)[-1])


@pytest.mark.parametrize("name", sorted(CASES))
def test_engine_moves_bodies_as_argos(name):
    ours, _ = _engine(name, 1 / 16)
    assert _agree(ours, _argos(name)).all(), (name, _displacement(ours)[-1], _displacement(_argos(name))[-1])


@pytest.mark.parametrize("name", sorted(CASES))
def test_oracle_is_argos(name):
    # pymunk is Chipmunk 7, ARGoS vendors Chipmunk 6.0.1: the oracle holds only if they agree
    ref, _ = _oracle(name)
    argos = _argos(name)
    n = min(len(ref), len(argos))
    assert np.abs(_displacement(ref[:n]) - _displacement(argos[:n])).max() < 2e-3


def test_a_driver_shoves_a_stopped_robot_at_half_speed():
    ours, speeds = _engine("centre_on", 0.1)
    disp = _displacement(ours)[-1]
    assert disp[1] > 0.25  # B is pushed along for as long as A drives
    assert speeds == pytest.approx([0.08, 0.08], abs=2e-3)


def test_two_pushers_move_a_stopped_robot_at_nearly_full_speed():
    _, speeds = _engine("two_pushers", 0.1)
    assert speeds[1] > 0.9 * 0.16


@pytest.mark.parametrize("name", ["backed_in_line", "backed_45", "gap"])
def test_a_robot_backed_by_another_holds(name):
    ours, speeds = _engine(name, 0.1)
    disp = _displacement(ours)[-1]
    assert disp[1:].max() < 2e-3  # the robots behind hold
    assert disp[0] < 0.07 and speeds[0] < 1e-3  # the driver stops dead


def test_head_on_drivers_deadlock():
    ours, speeds = _engine("head_on", 0.1)
    assert _displacement(ours)[-1].max() < 0.02
    assert speeds.max() < 1e-3


def test_turning_robots_drag_what_they_touch():
    # the only difference between the two grazes is B turning in place: its surface drags A
    still, _ = _engine("graze_45", 1 / 16)
    turning, _ = _engine("graze_45_turning", 1 / 16)
    assert not np.allclose(still[-1, :, :2], turning[-1, :, :2], atol=1e-3)


@pytest.mark.parametrize("name", ["centre_on", "two_pushers", "turning", "no_run_up"])
def test_the_geometric_model_pushes_nobody(name):
    """What the engine did before the contact dynamics: a stopped or turning robot is an immovable
    obstacle, so these cases come out differently from ARGoS."""
    ours, _ = _engine(name, 0.1, contact="geometric")
    assert not _agree(ours, _argos(name)).all()
    assert _displacement(ours)[-1, 1] < 1e-9  # the robot in the way never moves


def test_results_do_not_depend_on_the_tick():
    # the physics runs in whole steps of 1/160 s at either tick, the same trajectory at common times up to
    # where the solve starts: before it a body moves on its free path, which leaves out the servo's ramp
    # (a fraction of a millimetre; engine.dynamics)
    for name in CASES:
        a, _ = _engine(name, 1 / 16)
        b, _ = _engine(name, 0.1)
        n = min(len(a), len(b))
        assert np.abs(a[:n, :, :2] - b[:n, :, :2]).max() < 5e-4, name
