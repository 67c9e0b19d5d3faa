"""Mechanism by mechanism, the reference controller against CPFA-ARGoS (docs/reference-mechanics.md).

Each test sets up a small scenario (explicit items and start poses, robots put in a given CPFA state) on
the foot-bot preset and checks one mechanism of the reference: segment arithmetic, a new target not
interrupting a segment, uninformed search speed from step absorption, the survey after a pickup, the
first item in range with the robot's own position as the site, both robots reacting in an encounter, the
forage-range rule, the start-up towards the origin, and exact independence from the engine tick.  Each
one fails on the ``continuous`` controller, which has none of these mechanisms.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from llmforage.config import ArenaConfig, CPFAParams, ResourceConfig, SimConfig, TrialConfig, merge
from llmforage.engine.codes import LogColumn, RobotState
from llmforage.engine.motion_reference import forward_duration, turn_duration
from llmforage.engine.sim import Simulation
from llmforage.engine.trajectory import LOG_KINDS
from llmforage.policies.cpfa import CPFAPolicy

FOOTBOT = SimConfig(
    robot="footbot",
    arena=ArenaConfig(size=10.0),
    resources=ResourceConfig(count=1, distribution="random"),
    params=CPFAParams(p_r=0.0),
    trial=TrialConfig(robots=1, duration=60.0, tick=1 / 16),
)
KIND = {k: i for i, k in enumerate(LOG_KINDS)}
REF_UNINFORMED_SPEED = 0.0829  # m/s, argos-cpfa-behaviour.json searching_uninformed_search (random)
REF_PATH_PER_STEP = 0.0414  # m


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def scenario(poses, items=(), controller="reference", tick=1 / 16, duration=60.0, **params) -> Simulation:
    """A foot-bot trial with the given start poses and items, recording every tick."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    cfg = merge(
        FOOTBOT,
        controller=controller,
        params=params,
        trial={"robots": len(poses), "tick": tick, "duration": duration},
    )
    return Simulation(
        cfg, [1], record_every=1, layouts=[np.asarray(items, float).reshape(-1, 2)], poses=[poses]
    )


def put(sim: Simulation, r: int, state: RobotState, target=None, informed: int = 0) -> None:
    rob = sim.robots[0]
    rob["state"][r] = int(state)
    rob["informed"][r] = informed
    tx, ty = (rob["x"][r], rob["y"][r]) if target is None else target
    rob["tx"][r] = tx
    rob["ty"][r] = ty


def run(sim: Simulation) -> Simulation:
    sim.run(CPFAPolicy())
    return sim


# --- segment arithmetic (BaseController: ceil(ticks) + the period the last command still acts) ------------


def test_segment_durations_are_whole_periods_plus_one():
    cfg = merge(FOOTBOT, trial={"robots": 1})
    c = Simulation(cfg, [0]).consts[0]
    q = 1 / 16
    # 90 degrees: ceil(0.21 * 90) = 19 ticks commanded, 20 acted.
    assert turn_duration(math.pi / 2, c) == pytest.approx(20 * q)
    # 0.08 m forward: 8 ticks commanded at 1 cm per tick, 9 acted.
    assert forward_duration(0.08, c) == pytest.approx(9 * q)
    # Large turns under-rotate by about 14 %, small ones overshoot.
    for angle in (math.pi / 2, 2.5, math.pi):
        turned = turn_duration(angle, c) * c["yaw"]
        assert 0.84 < turned / angle < 0.92
    assert turn_duration(0.12, c) * c["yaw"] > 0.12


def test_turn_then_go_to_a_far_point_takes_two_or_three_turns_and_one_forward():
    sim = scenario([(0.0, 0.0, 0.0)], duration=30.0)
    put(sim, 0, RobotState.DEPARTING, target=(-3.0, 2.0), informed=1)
    traj = run(sim).trajectory()
    th = traj.poses[:, 0, 0, 2].astype(float)
    xy = traj.poses[:, 0, 0, :2].astype(float)
    turning = np.abs(_wrap(np.diff(th))) > 1e-6
    moving = np.hypot(*np.diff(xy, axis=0).T) > 1e-6
    # contiguous runs of turning before the first forward tick
    first_move = int(np.argmax(moving))
    runs = np.sum(np.diff(np.concatenate([[0], turning[:first_move].astype(int)])) == 1)
    assert 2 <= runs <= 3
    # segments are timed and never steered: the heading is constant while driving
    assert np.ptp(th[first_move + 1 : first_move + 100]) < 1e-6
    # and the robot arrives within the 0.05 m tolerance (it starts searching there)
    search = traj.events_of(0, "search")
    assert len(search) == 1 and math.hypot(search[0, 4] + 3.0, search[0, 5] - 2.0) < 0.05


def test_a_new_target_does_not_interrupt_the_running_segment():
    results = {}
    for controller in ("reference", "continuous"):
        sim = scenario([(0.0, 0.0, 0.0)], controller=controller, duration=10.0)
        put(sim, 0, RobotState.DEPARTING, target=(4.0, 0.0), informed=1)
        sim.advance(until=3.0)
        x0 = float(sim.robots["x"][0, 0])
        # A new target behind the robot, mid-way through its 4 m forward segment.
        sim.robots["tx"][0, 0] = -4.0
        sim.advance(until=5.0)
        results[controller] = (float(sim.robots["x"][0, 0]) - x0, float(sim.robots["th"][0, 0]))
    dx, th = results["reference"]
    assert dx == pytest.approx(2.0 * 0.16, abs=1e-6) and th == pytest.approx(0.0, abs=1e-12)
    dx_c, th_c = results["continuous"]
    assert dx_c < 0.2 or abs(th_c) > 1.0, "the continuous controller turns to a new target at once"


# --- uninformed search: a new step every 0.5 s check, the running segment not interrupted -----------------


@pytest.mark.parametrize("tick", [1 / 16, 0.1])
def test_uninformed_search_speed_comes_from_step_absorption(tick):
    sim = scenario([(0.0, 0.0, 0.3)], tick=tick, duration=600.0)
    put(sim, 0, RobotState.SEARCHING)
    rob = run(sim).robots[0, 0]
    seconds = rob["t_search"][0]
    speed = rob["path_search"][0] / seconds
    per_step = rob["path_search"][0] / rob["steps_search"][0]
    assert seconds == pytest.approx(600.0, rel=1e-6)
    assert rob["steps_search"][0] == pytest.approx(2 * 600, abs=2)  # a step on every check
    # About every other 0.08 m step is absorbed: 0.041 m per step, 0.083 m/s (reference).
    assert speed == pytest.approx(REF_UNINFORMED_SPEED, rel=0.1)
    assert per_step == pytest.approx(REF_PATH_PER_STEP, rel=0.1)
    cont = scenario([(0.0, 0.0, 0.3)], controller="continuous", tick=tick, duration=600.0)
    put(cont, 0, RobotState.SEARCHING)
    c = run(cont).robots[0, 0]
    assert c["path_search"][0] / c["t_search"][0] > 1.5 * REF_UNINFORMED_SPEED


def test_a_lone_searcher_does_not_depend_on_the_tick():
    # Motion is exact in seconds and the search logic runs on 0.5 s checks: a lone uninformed searcher
    # follows the same path whatever the engine tick.
    ends = []
    for tick in (1 / 16, 0.1, 0.05):
        sim = scenario([(0.0, 0.0, 0.3)], tick=tick, duration=120.0)
        put(sim, 0, RobotState.SEARCHING)
        rob = run(sim).robots[0, 0]
        ends.append((rob["x"], rob["y"], rob["th"], rob["path"].sum()))
    np.testing.assert_allclose(ends[1], ends[0], atol=1e-9)
    np.testing.assert_allclose(ends[2], ends[0], atol=1e-9)


# --- pickup: the first item in range, the site at the robot's position; then SURVEYING ----------------------


def test_pickup_takes_the_first_item_in_range_and_remembers_the_robots_position():
    robot = (2.0, 1.0)
    # item 0 is farther than item 1 but placed first; item 2 is out of the 0.13 m range
    items = [(2.10, 1.0), (2.0, 1.05), (2.5, 1.0)]
    picked = {}
    for controller in ("reference", "continuous"):
        sim = scenario([(*robot, 0.0)], items=items, controller=controller, duration=2.0)
        put(sim, 0, RobotState.SEARCHING)
        traj = run(sim).trajectory()
        pick = traj.events_of(0, "pickup")[0]
        picked[controller] = pick
    ref = picked["reference"]
    assert int(ref[3]) == 0, "the first item in placement order"
    assert ref[4] == 2, "density: itself plus item 1 within sqrt(0.08) m"
    np.testing.assert_allclose(ref[5:7], robot, atol=1e-12)
    cont = picked["continuous"]
    assert int(cont[3]) == 1 and not np.allclose(cont[5:7], robot)


def _survey(heading: float, controller: str = "reference"):
    sim = scenario([(2.0, 1.0, heading)], items=[(2.0, 1.0)], controller=controller, duration=30.0)
    put(sim, 0, RobotState.SEARCHING)
    traj = run(sim).trajectory()
    return traj, traj.robot_state[:, 0, 0]


def test_survey_turns_to_the_four_absolute_headings_and_takes_about_ten_seconds():
    durations, rotations = [], []
    for heading in np.linspace(-3.0, 3.0, 9):
        traj, state = _survey(float(heading))
        surveying = np.nonzero(state == int(RobotState.SURVEYING))[0]
        assert len(surveying) > 0
        th = traj.poses[surveying, 0, 0, 2].astype(float)
        durations.append(len(surveying) * traj.dt)
        rotations.append(np.abs(_wrap(np.diff(th))).sum())
        # it passes within 0.1 rad of 0, pi/2, pi, 3 pi/2 and 2 pi, in that order
        visited = -1
        for k, target in enumerate([0.0, 1.57, 3.14, 4.71, 6.28]):
            near = np.nonzero(np.abs(_wrap(th - target)) < 0.1)[0]
            near = near[near > visited]
            assert len(near), f"survey heading {k} never reached from {heading:.2f}"
            visited = near[0]
        # then it returns to the nest
        assert state[surveying[-1] + 1] == int(RobotState.RETURNING)
    # Reference: 9.9-10.7 s and 520-550 degrees per pickup in whole runs, where a pickup often comes in
    # the middle of a search turn and avoidance adds turns; from a standstill a lone robot needs four
    # quarter turns plus the first one (about 450 degrees) in about 8.6 s.
    assert 7.5 <= np.mean(durations) <= 10.0 and max(durations) <= 11.5
    assert math.radians(400) <= np.mean(rotations) <= math.radians(520)
    _traj, state = _survey(0.7, controller="continuous")
    assert not np.any(state == int(RobotState.SURVEYING))


# --- collision avoidance: every robot, a +-37.5 deg cone, turn away then one step forward -------------------


def test_both_robots_react_in_a_head_on_encounter():
    for controller, both in (("reference", True), ("continuous", False)):
        poses = [(-0.5, 0.0, 0.0), (0.5, 0.0, math.pi)]
        sim = scenario(poses, controller=controller, duration=40.0)
        put(sim, 0, RobotState.DEPARTING, target=(2.0, 0.0), informed=1)
        put(sim, 1, RobotState.DEPARTING, target=(-2.0, 0.0), informed=1)
        traj = run(sim).trajectory()
        rob = sim.robots[0]
        avoided = rob["t_avoid"].sum(axis=1) > 0
        assert bool(avoided.all()) is both, (controller, rob["t_avoid"].sum(axis=1))
        if controller == "reference":
            assert np.all(rob["avoid_episodes"] >= 1)
            # each reaction is short: a turn of 37.5-75 degrees and one step forward ...
            assert np.all(rob["t_avoid"].sum(axis=1) / rob["avoid_episodes"] < 3.0)
            # ... then on to the target, where each starts its informed search
            for r, x in ((0, 2.0), (1, -2.0)):
                search = traj.events_of(0, "search")
                mine = search[search[:, LogColumn.ROBOT] == r]
                start = mine[0, LogColumn.SEARCH_X] - x, mine[0, LogColumn.SEARCH_Y]
                assert len(mine) == 1 and math.hypot(*start) < 0.05


def test_a_target_outside_the_forage_range_becomes_a_right_turn_in_place():
    f = 5.0 - 0.085
    sim = scenario([(f - 0.02, 0.0, 0.0)], duration=3.0)
    put(sim, 0, RobotState.SEARCHING)
    traj = run(sim).trajectory()
    rob = sim.robots[0, 0]
    assert rob["boundary_events"] >= 1
    th = traj.poses[:, 0, 0, 2].astype(float)
    # it turned right (clockwise) in place and stayed inside the range
    assert _wrap(th[16] - th[0]) < -0.3
    assert np.abs(traj.poses[:, 0, 0, 0]).max() <= f + 0.02


# --- start-up: every robot heads for the origin first -------------------------------------------------


def test_start_up_heads_for_the_origin_before_the_first_search_location():
    cfg = merge(
        SimConfig(robot="footbot", arena=ArenaConfig(size=10.0), resources=ResourceConfig(count=256)),
        trial={"robots": 6, "duration": 120.0},
    )
    for controller in ("reference", "continuous"):
        sim = Simulation(merge(cfg, controller=controller), [3], record_every=1)
        rob = run(sim).robots[0]
        first_edge = rob["first_edge_t"]
        if controller == "continuous":
            assert np.all(first_edge == 0.0)
            continue
        # robots crowd to the nest centre (about 40 s for six in the reference) before their first edge
        # target, and search only after that
        assert np.all(first_edge > 2.0) and 10.0 < first_edge.mean() < 90.0
        assert np.all(rob["first_search_t"] >= first_edge)
