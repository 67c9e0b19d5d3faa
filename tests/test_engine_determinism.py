"""Determinism of the batched engine (design.md "Randomness"; PettingZoo seed_test: whole trajectories).

A trial is a function of its configuration and its seed alone: the whole recorded trajectory (every frame,
the event log, the layout) is the same whether it runs alone or among 99 other trials of other seeds,
distributions, arenas, team sizes and parameters, and wherever it sits in the batch.
"""

from __future__ import annotations

import numpy as np
import pytest

from llmforage.config import CPFAParams, merge, paper_cell
from llmforage.engine.sim import Simulation, TrialSeeds
from llmforage.engine.trajectory import Trajectory
from llmforage.policies.cpfa import CPFAPolicy

DURATION = 240.0
TARGET_SEED = 424242
TARGET = paper_cell(6, 8.0, "powerlaw", duration=DURATION)


def _neighbours(n: int) -> list:
    """n configurations unlike each other and unlike TARGET (same preset, tick and duration)."""
    rng = np.random.default_rng(99)
    out = []
    for i in range(n):
        dist = ("clustered", "powerlaw", "random")[i % 3]
        arena = (6.0, 8.0, 10.0)[(i // 3) % 3]
        robots = (4, 6, 8, 10)[(i // 9) % 4]
        cfg = paper_cell(robots, arena, dist, duration=DURATION)
        if i % 2:
            params = CPFAParams(
                p_s=float(rng.uniform(0.1, 1)),
                p_r=float(rng.uniform(0, 0.05)),
                rho_u=float(rng.uniform(0, 1)),
                lambda_i=float(rng.uniform(0, 2)),
                lambda_sf=float(rng.uniform(0, 10)),
                lambda_lp=float(rng.uniform(0, 10)),
                lambda_d=float(rng.uniform(0.01, 0.3)),
            )
            cfg = merge(cfg, params=params.model_dump())
        out.append(cfg)
    return out


def _run(configs, seeds, record_every=1) -> tuple[Simulation, Trajectory]:
    sim = Simulation(configs, seeds, record_every=record_every)
    sim.run(CPFAPolicy())
    return sim, sim.trajectory()


def _trial_view(sim: Simulation, traj: Trajectory, b: int) -> dict:
    r = int(traj.robots[b])
    res = sim.results()[b].as_dict()
    return {
        "poses": traj.poses[:, b, :r],
        "state": traj.robot_state[:, b, :r],
        "carrying": traj.carrying[:, b, :r],
        "deposited": traj.deposited[:, b],
        "remaining": traj.remaining[:, b],
        "events": traj.events[b],
        "items": traj.items[b],
        "seed": traj.seeds[b],
        "result": res,
    }


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].shape == b[key].shape, key
            assert np.array_equal(a[key], b[key]), f"{key} differs"
        else:
            assert a[key] == b[key], key


@pytest.fixture(scope="module")
def alone():
    sim, traj = _run([TARGET], [TARGET_SEED])
    return _trial_view(sim, traj, 0)


@pytest.fixture(scope="module")
def batch_runs():
    """Two batches of 100: TARGET at index 37 (seeds 0..), and at index 99 with other neighbours."""
    others = _neighbours(99)
    configs = [*others[:37], TARGET, *others[37:]]
    seeds = [int(s) for s in range(1000, 1037)] + [TARGET_SEED] + [int(s) for s in range(1037, 1099)]
    first = _run(configs, seeds)
    configs2 = [*others[::-1], TARGET]
    seeds2 = [int(s) for s in range(5000, 5099)] + [TARGET_SEED]
    second = _run(configs2, seeds2)
    return configs, seeds, first, second


def test_trial_alone_is_not_degenerate(alone):
    # The comparison below means something only if the trial does something.
    assert alone["result"]["deposited"] > 3
    assert len(alone["events"]) > 30
    assert alone["poses"].shape[0] == int(DURATION / 0.1) + 1


def test_whole_trajectory_is_the_same_alone_and_in_a_batch_of_100(alone, batch_runs):
    _configs, _seeds, (sim1, traj1), (sim2, traj2) = batch_runs
    assert sim1.n_trials == 100 and sim2.n_trials == 100
    _assert_same(alone, _trial_view(sim1, traj1, 37))
    _assert_same(alone, _trial_view(sim2, traj2, 99))


def test_neighbours_are_the_same_alone_as_in_the_batch(batch_runs):
    # Other configurations (a 10-robot 10 m clustered cell, a random cell with other params) too.
    configs, seeds, (sim1, traj1), _ = batch_runs
    for b in (0, 13, 62, 98):
        sim, traj = _run([configs[b]], [seeds[b]])
        _assert_same(_trial_view(sim, traj, 0), _trial_view(sim1, traj1, b))


def test_same_seeds_twice_give_identical_batches(batch_runs):
    configs, seeds, (sim1, traj1), _ = batch_runs
    sim, traj = _run(configs, seeds)
    assert [r.as_dict() for r in sim.results()] == [r.as_dict() for r in sim1.results()]
    assert np.array_equal(traj.poses, traj1.poses)
    assert np.array_equal(traj.robot_state, traj1.robot_state)
    for a, b in zip(traj.events, traj1.events, strict=True):
        assert np.array_equal(a, b)


def test_different_seeds_differ(alone):
    sim, traj = _run([TARGET] * 3, [TARGET_SEED + 1, TARGET_SEED + 2, TARGET_SEED + 3])
    views = [_trial_view(sim, traj, b) for b in range(3)]
    for view in views:
        assert not np.array_equal(view["items"], alone["items"])
        assert not np.array_equal(view["poses"], alone["poses"])
    assert not np.array_equal(views[0]["poses"], views[1]["poses"])
    assert len({v["result"]["deposited"] for v in views} | {alone["result"]["deposited"]}) > 1


def test_unseeded_trial_records_its_seed_and_reproduces():
    cfg = paper_cell(4, 6.0, "clustered", duration=120.0)
    sim_a, traj_a = _run([cfg, cfg], [None, None])
    drawn = [r.seed for r in sim_a.results()]
    assert drawn[0] != drawn[1]
    assert all(isinstance(s, int) and 0 <= s < 2**63 for s in drawn)
    assert list(traj_a.seeds) == drawn
    sim_b, traj_b = _run([cfg, cfg], drawn)
    for b in range(2):
        _assert_same(_trial_view(sim_a, traj_a, b), _trial_view(sim_b, traj_b, b))


def test_config_seed_is_used_when_no_seeds_are_given():
    cfg = merge(paper_cell(4, 6.0, "random", duration=60.0), trial={"seed": 77})
    sim_a, traj_a = _run([cfg], None)
    sim_b, traj_b = _run([merge(cfg, trial={"seed": None})], [77])
    assert sim_a.results()[0].seed == 77
    view_a, view_b = _trial_view(sim_a, traj_a, 0), _trial_view(sim_b, traj_b, 0)
    # The config hash differs (the seed is part of the config); everything else is the same.
    view_a["result"].pop("config_hash")
    view_b["result"].pop("config_hash")
    _assert_same(view_a, view_b)


def test_recording_and_stepping_do_not_change_the_outcome():
    """Recording is passive: record_every 0 / 1 / 7, no event log, or advancing in uneven slices all give
    the same results and (where recorded) the same frames."""
    cfgs = [paper_cell(6, 8.0, "powerlaw", duration=150.0), paper_cell(8, 6.0, "random", duration=150.0)]
    seeds = [3, 4]
    ref, ref_traj = _run(cfgs, seeds, record_every=1)
    expect = [r.as_dict() for r in ref.results()]
    for record_every in (0, 7):
        sim = Simulation(cfgs, seeds, record_every=record_every)
        assert [r.as_dict() for r in sim.run(CPFAPolicy())] == expect
        if record_every:
            traj = sim.trajectory()
            assert np.array_equal(traj.poses, ref_traj.poses[::7])
            for a, b in zip(traj.events, ref_traj.events, strict=True):
                assert np.array_equal(a, b)
    sim = Simulation(cfgs, seeds, record_every=1, log_events=False)
    assert [r.as_dict() for r in sim.run(CPFAPolicy())] == expect
    assert all(len(e) == 0 for e in sim.trajectory().events)
    # Uneven slices with `until`, the two trials at different clocks.
    sim = Simulation(cfgs, seeds, record_every=1)
    policy = CPFAPolicy()
    rng = np.random.default_rng(0)
    while not sim.done:
        until = sim.times + rng.uniform(0.05, 7.0, size=sim.n_trials)
        batch = sim.advance(until=until)
        if len(batch):
            sim.apply(batch, policy.decide(batch))
    assert [r.as_dict() for r in sim.results()] == expect
    traj = sim.trajectory()
    assert np.array_equal(traj.poses, ref_traj.poses)
    for a, b in zip(traj.events, ref_traj.events, strict=True):
        assert np.array_equal(a, b)


def test_trial_seeds_children_are_a_function_of_the_seed():
    a, b = TrialSeeds.from_seed(5), TrialSeeds.from_seed(5)
    states = a.robot_states(6)
    assert np.array_equal(states, b.robot_states(6))
    assert len(set(states.tolist())) == 6
    assert not np.array_equal(states, TrialSeeds.from_seed(6).robot_states(6))
    # Robot r's stream does not depend on the team size.
    assert np.array_equal(TrialSeeds.from_seed(5).robot_states(4), states[:4])


def test_trial_seeds_robot_states_is_repeatable_on_one_object():
    seeds = TrialSeeds.from_seed(5)
    assert np.array_equal(seeds.robot_states(6), seeds.robot_states(6))


def test_trajectory_round_trips_through_npz(tmp_path, alone):
    sim, traj = _run([TARGET], [TARGET_SEED], record_every=5)
    loaded = Trajectory.load(traj.save(tmp_path / "t.npz"))
    _assert_same(_trial_view(sim, traj, 0), _trial_view(sim, loaded, 0))
    assert np.array_equal(loaded.poses[:, 0], alone["poses"][::5])
