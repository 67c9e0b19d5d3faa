"""Physical faithfulness of the engine (spec/cpfa.md "Arena, robots, motion", "Pickup", "RETURNING").

Read from recorded trajectories (record_every=1) of both robot presets under both controllers, normal and
crowded: resources are conserved, speed and turn-rate limits hold every tick, robots never overlap nor
leave the walls, pickups happen within the pickup radius with the density the spec defines, deposits happen
inside the nest; and the continuous controller's two drive laws (continuous drive, turn-then-go) hold where
the target is known from outside (the nest).  The reference controller's own mechanisms are tested in
test_reference_controller.py.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from llmforage.config import ROBOT_PRESETS, footbot_example, merge, paper_cell
from llmforage.engine.codes import LogColumn as Col
from llmforage.engine.codes import RobotState
from llmforage.engine.sim import Simulation
from llmforage.engine.trajectory import LOG_KINDS
from llmforage.policies.cpfa import CPFAPolicy

# Recorded poses are float32: a position of a few metres carries ~5e-7 m of rounding.
F32_EPS = 1e-5
SEEDS = [11, 12, 13]
#: How deep two bodies of the reference controller may overlap (m).  As in ARGoS's dynamics2d, nothing
#: corrects an overlap: a contact exists once two bodies overlap, after one physics step of approach (at
#: most v / 160 s, under 2 mm), and stops them there; ARGoS's crowds overlap as deep (2 mm at most in 60
#: foot-bots at the nest).
PENETRATION = 0.004


def _pushable(configs) -> bool:
    return configs[0].controller == "reference" and configs[0].contact == "dynamics"


def _speed_bound(configs) -> float:
    """The fastest a body moves: its wheels' speed, and for bodies that push each other (engine.dynamics)
    also the surface speed of a turning robot dragging it."""
    p = configs[0].preset
    return p.linear_speed + (p.angular_speed * p.radius if _pushable(configs) else 0.0)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _batch(preset: str, duration: float, tick: float = 0.1, controller: str = "reference"):
    if preset == "turtlebot3":
        normal = paper_cell(6, 8.0, "powerlaw", duration=duration, tick=tick)
        crowded = paper_cell(10, 6.0, "random", duration=duration, tick=tick)
    else:
        normal = merge(footbot_example(duration=duration), trial={"tick": tick})
        crowded = merge(normal, arena={"size": 6.0}, resources={"count": 64}, trial={"robots": 10})
    normal, crowded = (merge(c, controller=controller) for c in (normal, crowded))
    return [normal] * len(SEEDS) + [crowded] * len(SEEDS), SEEDS + [s + 100 for s in SEEDS]


_RECORDED: dict = {}
RUNS = [(p, c) for p in ("turtlebot3", "footbot") for c in ("reference", "continuous")]


def _recorded(preset: str, controller: str = "reference"):
    """A recorded CPFA batch per preset and controller (3 normal + 3 crowded trials, 300 s), built once."""
    key = (preset, controller)
    if key not in _RECORDED:
        configs, seeds = _batch(preset, 300.0, controller=controller)
        sim = Simulation(configs, seeds, record_every=1)
        sim.run(CPFAPolicy())
        _RECORDED[key] = (preset, configs, sim, sim.trajectory())
    return _RECORDED[key]


@pytest.fixture(params=RUNS, ids=[f"{p}-{c}" for p, c in RUNS])
def run(request):
    return _recorded(*request.param)


@pytest.fixture(scope="module", params=["reference", "continuous"])
def fine_tick_run(request):
    configs, seeds = _batch("turtlebot3", 100.0, tick=1 / 32, controller=request.param)
    sim = Simulation(configs, seeds, record_every=1)
    sim.run(CPFAPolicy())
    return configs, sim, sim.trajectory()


def test_runs_are_not_degenerate(run):
    _preset, _configs, sim, traj = run
    assert all(r.deposited > 0 for r in sim.results())
    real = np.arange(traj.poses.shape[2])[None, :] < traj.robots[:, None]
    moving = np.any(np.diff(traj.poses, axis=0) != 0, axis=-1)[:, real]
    assert moving.mean() > 0.6


def test_conservation_at_every_frame(run):
    _preset, configs, sim, traj = run
    n = np.array([c.resources.count for c in configs])
    total = traj.deposited.astype(np.int64) + traj.carried() + traj.remaining
    assert np.all(total == n[None, :])
    assert np.all(np.diff(traj.deposited, axis=0) >= 0)
    assert np.all(np.diff(traj.remaining, axis=0) <= 0)
    for b, res in enumerate(sim.results()):
        assert res.deposited + res.carried + res.remaining == n[b]
        assert traj.deposited[-1, b] == res.deposited and traj.remaining[-1, b] == res.remaining
        assert len(traj.events_of(b, "deposit")) == res.deposited
        assert len(traj.events_of(b, "pickup")) == n[b] - res.remaining
        assert sum(res.deposits_by_robot) == res.deposited


def _limits(configs, traj):
    preset = configs[0].preset
    d = np.diff(traj.poses.astype(np.float64), axis=0)
    step = np.hypot(d[..., 0], d[..., 1])
    turn = np.abs(_wrap(d[..., 2]))
    real = np.arange(traj.poses.shape[2])[None, :] < traj.robots[:, None]
    return preset, step[:, real], turn[:, real]


def test_speed_and_turn_rate_limits(run):
    _name, configs, _sim, traj = run
    preset, step, turn = _limits(configs, traj)
    assert step.max() <= _speed_bound(configs) * traj.dt + F32_EPS
    assert turn.max() <= preset.angular_speed * traj.dt + F32_EPS
    # The limits are reached (the test would notice a robot that never moves).
    assert step.max() > 0.9 * preset.linear_speed * traj.dt
    assert turn.max() > 0.9 * preset.angular_speed * traj.dt
    # A robot that no other robot can reach within the tick moves no faster than its wheels.
    free, _d, _poses = _free_moves(
        configs, traj, margin_ticks=2.0 * _speed_bound(configs) / preset.linear_speed
    )
    assert free.sum() > 1000
    full = np.hypot(*np.diff(traj.poses[..., :2].astype(np.float64), axis=0).transpose(3, 0, 1, 2))
    assert full[free].max() <= preset.linear_speed * traj.dt + F32_EPS


def test_speed_and_turn_rate_limits_at_a_fine_tick(fine_tick_run):
    configs, _sim, traj = fine_tick_run
    preset, step, turn = _limits(configs, traj)
    assert traj.dt == 1 / 32
    assert step.max() <= _speed_bound(configs) * traj.dt + F32_EPS
    assert turn.max() <= preset.angular_speed * traj.dt + F32_EPS


def _free_moves(configs, traj, margin_ticks: float = 2.0):
    """(frame, trial, robot) of ticks in which a robot moved with no other robot near enough to slide
    against and no wall to clamp it, with its displacement and heading at both ends."""
    preset = configs[0].preset
    poses = traj.poses.astype(np.float64)
    xy = poses[..., :2]
    gap = np.linalg.norm(xy[:, :, :, None, :] - xy[:, :, None, :, :], axis=-1)
    nr = traj.robots
    idx = np.arange(poses.shape[2])
    real = idx[None, :] < nr[:, None]
    pair_real = real[:, :, None] & real[:, None, :] & (idx[:, None] != idx[None, :])[None]
    gap = np.where(pair_real[None], gap, np.inf).min(axis=3)[:-1]
    clear = 2 * preset.radius + margin_ticks * preset.linear_speed * traj.dt + 1e-3
    wall = traj.arena_size[None, :, None] / 2 - preset.radius
    inside = np.all(np.abs(xy[:-1]) < wall[..., None] - preset.linear_speed * traj.dt - 1e-3, axis=-1)
    if not preset.walls:
        inside = np.ones_like(inside)
    d = np.diff(poses, axis=0)
    step = np.hypot(d[..., 0], d[..., 1])
    free = (gap > clear) & inside & real[None] & (step > 1e-3)
    return free, d, poses


def test_robots_move_along_their_heading_when_free(run):
    # No sideways slip: away from other robots and walls the displacement follows the heading (the
    # mid-tick heading of continuous drive; for the reference controller, whose segments either turn or
    # drive, the heading of every tick in which it did not also turn).
    _name, configs, _sim, traj = run
    free, d, poses = _free_moves(configs, traj)
    if configs[0].controller == "reference":
        free &= np.abs(_wrap(d[..., 2])) < 1e-9
    assert free.sum() > 1000
    mid = poses[:-1, ..., 2] + 0.5 * _wrap(d[..., 2])
    direction = np.arctan2(d[..., 1], d[..., 0])
    err = np.abs(_wrap(direction - mid))[free]
    assert err.max() < 1e-3


def test_footbot_turns_then_goes():
    # Continuous controller, turn-then-go: in a tick where it translates, its heading changes by no more
    # than turn_tolerance (it turns by at most its heading error, which must be within the tolerance).
    _name, configs, _sim, traj = _recorded("footbot", "continuous")
    preset = configs[0].preset
    d = np.diff(traj.poses.astype(np.float64), axis=0)
    step = np.hypot(d[..., 0], d[..., 1])
    turn = np.abs(_wrap(d[..., 2]))
    moving = step > 1e-6
    assert moving.sum() > 1000
    assert turn[moving].max() <= preset.turn_tolerance + F32_EPS
    # ... and it does turn faster than that when standing (so the test above has something to see).
    assert turn[~moving].max() > preset.turn_tolerance


@pytest.fixture(scope="module")
def lone_robots():
    """Single-robot trials of the continuous controller: with nobody to yield to, a RETURNING robot's
    target is exactly the nest."""
    out = {}
    for name in ("turtlebot3", "footbot"):
        if name == "turtlebot3":
            cfg = paper_cell(1, 8.0, "powerlaw", duration=400.0)
        else:
            cfg = merge(footbot_example(duration=400.0), trial={"robots": 1})
        cfg = merge(cfg, controller="continuous")
        sim = Simulation([cfg] * 4, [21, 22, 23, 24], record_every=1)
        sim.run(CPFAPolicy())
        out[name] = (cfg, sim.trajectory())
    return out


def _towards_nest(traj):
    poses = traj.poses[:, :, 0].astype(np.float64)
    d = np.diff(poses, axis=0)
    step = np.hypot(d[..., 0], d[..., 1])
    err = np.abs(_wrap(np.arctan2(-poses[:-1, :, 1], -poses[:-1, :, 0]) - poses[:-1, :, 2]))
    returning = traj.robot_state[:-1, :, 0] == int(RobotState.RETURNING)
    outside = np.hypot(poses[:-1, :, 0], poses[:-1, :, 1]) > 0.1
    return step, err, returning & outside


def test_footbot_never_translates_while_its_heading_error_exceeds_the_tolerance(lone_robots):
    cfg, traj = lone_robots["footbot"]
    step, err, returning = _towards_nest(traj)
    moving = returning & (step > 1e-6)
    assert moving.sum() > 200 and (returning & (err > 0.5)).sum() > 5
    assert err[moving].max() <= cfg.preset.turn_tolerance + 1e-4
    # Aligned and far from the nest, it drives at full speed.
    aligned = returning & (err < 0.5 * cfg.preset.turn_tolerance)
    assert np.median(step[aligned]) == pytest.approx(cfg.preset.linear_speed * traj.dt, rel=1e-4)


def test_turtlebot_continuous_drive_slows_with_heading_error(lone_robots):
    cfg, traj = lone_robots["turtlebot3"]
    step, err, returning = _towards_nest(traj)
    assert returning.sum() > 200
    vmax = cfg.preset.linear_speed
    # v = vmax * max(0, cos(err)): never faster, and standing when facing away.
    bound = vmax * np.maximum(0.0, np.cos(err)) * traj.dt
    assert np.all(step[returning] <= bound[returning] + F32_EPS)
    assert np.all(step[returning & (err > math.pi / 2 + 1e-3)] <= F32_EPS)
    # It turns while driving: both at once in some ticks.
    turn = np.abs(_wrap(np.diff(traj.poses[:, :, 0, 2].astype(np.float64), axis=0)))
    assert np.any(returning & (step > 0.5 * vmax * traj.dt) & (turn > 0.01))


def _pairwise_min(xy: np.ndarray, n: int) -> float:
    p = xy[:n]
    d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
    d[np.diag_indices(n)] = np.inf
    return float(d.min())


def test_no_overlap_in_every_frame(run):
    _name, configs, _sim, traj = run
    preset = configs[0].preset
    depth = PENETRATION if _pushable(configs) else 0.0
    for b in range(traj.n_trials):
        n = int(traj.robots[b])
        xy = traj.poses[:, b, :n, :2].astype(np.float64)
        d = np.hypot(xy[:, :, None, 0] - xy[:, None, :, 0], xy[:, :, None, 1] - xy[:, None, :, 1])
        d[:, np.arange(n), np.arange(n)] = np.inf
        assert d.min() >= 2 * preset.radius - depth - F32_EPS, (b, d.min())


@pytest.mark.parametrize("controller", ["reference", "continuous"])
def test_turtlebots_stay_inside_the_walls_in_every_frame(controller):
    configs, seeds = _batch("turtlebot3", 300.0, controller=controller)
    sim = Simulation(configs, seeds, record_every=1)
    sim.run(CPFAPolicy())
    traj = sim.trajectory()
    radius = configs[0].preset.radius
    for b in range(traj.n_trials):
        xy = traj.poses[:, b, : traj.robots[b], :2].astype(np.float64)
        assert np.abs(xy).max() <= traj.arena_size[b] / 2 - radius + F32_EPS, b


@pytest.mark.parametrize("controller", ["reference", "continuous"])
def test_turtlebots_stay_inside_the_walls_without_contact(controller):
    # Away from the contact slide the walls hold: lone robots, every frame.
    cfg = merge(paper_cell(1, 6.0, "random", duration=300.0), controller=controller)
    sim = Simulation([cfg] * 4, [1, 2, 3, 4], record_every=1)
    sim.run(CPFAPolicy())
    traj = sim.trajectory()
    xy = traj.poses[:, :, 0, :2].astype(np.float64)
    wall = 3.0 - cfg.preset.radius
    assert np.abs(xy).max() <= wall + F32_EPS
    assert np.abs(xy).max() > wall - 0.3  # robots do get near the walls


@pytest.fixture
def one_thread():
    # Stepping one tick per call: a parallel region per call costs milliseconds on a loaded machine.
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


@pytest.mark.parametrize("name", ["turtlebot3", "footbot"])
@pytest.mark.parametrize("controller", ["reference", "continuous"])
def test_no_overlap_in_double_precision_every_tick_crowded(name, controller, one_thread):
    """The engine's own float64 state, tick by tick, in a crowded arena (10 robots, 6 m; and 10 foot-bots
    in a 4 m arena): centres never closer than two radii, turtlebots never through a wall."""
    if name == "turtlebot3":
        cfg = paper_cell(10, 6.0, "clustered", duration=200.0)
    else:
        cfg = merge(footbot_example(duration=200.0), arena={"size": 4.0}, resources={"count": 64})
        cfg = merge(cfg, trial={"robots": 10})
    cfg = merge(cfg, controller=controller)
    preset = ROBOT_PRESETS[name]
    sim = Simulation([cfg] * 2, [31, 32])
    policy = CPFAPolicy()
    worst = np.inf
    wall = cfg.arena.size / 2 - preset.radius
    ticks = 0
    while not sim.done:
        batch = sim.advance(until=sim.times + sim.dt)
        if len(batch):
            sim.apply(batch, policy.decide(batch))
        xy = np.stack([sim.robots["x"], sim.robots["y"]], axis=-1)
        for b in range(sim.n_trials):
            worst = min(worst, _pairwise_min(xy[b], cfg.trial.robots))
        if preset.walls:
            assert np.abs(xy).max() <= wall + 1e-12
        ticks += 1
    assert ticks >= int(200.0 / sim.dt)
    assert worst >= 2 * preset.radius - (PENETRATION if _pushable([cfg]) else 1e-9)
    # Crowded: robots do come into contact range.
    assert worst < 2 * preset.radius + 0.05
    assert all(r.deposited > 0 for r in sim.results())


def test_pickups_within_pickup_radius_with_the_spec_density(run):
    """A pickup takes an item within the pickup radius of the robot, at a 0.5 s check, and c = 1 + the
    items still on the ground within the density radius (sqrt(0.08) m): strictly within, as CPFA-ARGoS
    compares, for the reference controller."""
    _name, configs, _sim, traj = run
    preset = configs[0].preset
    reference = configs[0].controller == "reference"
    check_every = round(0.5 / traj.dt)
    kinds = {k: i for i, k in enumerate(LOG_KINDS)}
    checked = 0
    for b in range(traj.n_trials):
        items = traj.items[b]
        alive = np.ones(len(items), dtype=bool)
        for row in traj.events[b]:
            if row[Col.KIND] != kinds["pickup"]:
                continue
            t, r, item = row[Col.TIME], int(row[Col.ROBOT]), int(row[Col.PICKUP_ITEM])
            assert alive[item], "an item was picked up twice"
            alive[item] = False
            frame = int(round(t / traj.dt))
            assert frame % check_every == 0
            pos = traj.poses[frame, b, r, :2].astype(np.float64)
            assert np.hypot(*(items[item] - pos)) <= preset.pickup_radius + F32_EPS
            dist = np.hypot(*(items[alive] - pos).T)
            near = dist < preset.density_radius if reference else dist <= preset.density_radius
            assert int(row[Col.PICKUP_DENSITY]) == 1 + int(near.sum())
            dep = traj.events_of(b, "deposit")
            deposited_at_once = np.any(np.isclose(dep[:, Col.TIME], t + traj.dt) & (dep[:, Col.ROBOT] == r))
            if frame + 1 < traj.carrying.shape[0]:
                assert traj.carrying[frame, b, r] == 1
                assert traj.carrying[frame + 1, b, r] == 1 or deposited_at_once
            checked += 1
    assert checked > 50


def test_deposits_inside_the_nest(run):
    _name, configs, _sim, traj = run
    preset = configs[0].preset
    for b in range(traj.n_trials):
        dep = traj.events_of(b, "deposit")
        assert np.array_equal(dep[:, Col.DEPOSIT_TOTAL], np.arange(1, len(dep) + 1))
        for t, r in dep[:, [Col.TIME, Col.ROBOT]]:
            frame = int(round(t / traj.dt))
            x, y = traj.poses[frame, b, int(r), :2].astype(np.float64)
            assert math.hypot(x, y) <= preset.nest_radius + F32_EPS
            # Carried into the nest, or (an item near the nest edge) picked up in this very tick.
            picks = traj.events_of(b, "pickup")
            picked_at_once = np.any(np.isclose(picks[:, Col.TIME], t - traj.dt) & (picks[:, Col.ROBOT] == r))
            assert traj.carrying[frame - 1, b, int(r)] == 1 or picked_at_once
            assert traj.carrying[frame, b, int(r)] == 0
