"""The nest measures of engine.nest (issue 11, item 4), each recomputed here another way: the queue and the
robot-time by distance from frames recorded every tick, the throughput from the deposit events, the
avoidance by distance by stepping the trial one tick at a time and reading the robots' counters; then
their totals against the behaviour counters, and their determinism (alone vs in a batch, 1 vs 2 threads).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from llmforage.config import footbot_example, merge
from llmforage.engine.codes import LogColumn, LogKind
from llmforage.engine.nest import DISTANCE_BANDS, DISTANCE_EDGES_M, QUEUE_RADIUS_M
from llmforage.engine.sim import Simulation
from llmforage.policies.cpfa import CPFAPolicy


def _crowd(robots: int = 12, duration: float = 150.0, **over) -> object:
    return merge(footbot_example(duration=duration), trial={"robots": robots}, **over)


def _band(d: np.ndarray) -> np.ndarray:
    return np.searchsorted(np.asarray(DISTANCE_EDGES_M), d, side="right")


@pytest.fixture(scope="module", params=["reference", "continuous"])
def recorded(request):
    """Two trials (12 and 7 robots) recorded at every tick, with their event logs."""
    configs = [_crowd(12, controller=request.param), _crowd(7, controller=request.param)]
    sim = Simulation(configs, [31, 32], record_every=1)
    sim.run(CPFAPolicy())
    return sim


def test_the_queue_and_the_time_by_distance_are_those_of_the_recorded_frames(recorded):
    sim = recorded
    traj = sim.trajectory()
    for b in range(sim.n_trials):
        n = int(traj.robots[b])
        xy = traj.poses[: sim.n_ticks, b, :n, :2].astype(np.float64)  # frame i: the poses tick i starts from
        d = np.hypot(xy[..., 0], xy[..., 1])
        per_tick = (d < QUEUE_RADIUS_M).sum(axis=1)
        nest = sim.results()[b].nest
        width = round(nest["queue_bin_s"] / sim.dt)
        bins = [per_tick[k : k + width].mean() for k in range(0, sim.n_ticks, width)]
        assert nest["queue_within_1m_by_bin"] == pytest.approx(bins, rel=1e-12)
        assert nest["queue_within_1m_mean"] == pytest.approx(per_tick.mean(), rel=1e-12)
        assert nest["queue_within_1m_max"] == per_tick.max()
        assert 0 < per_tick.max() <= n  # every team starts at the nest
        band_time = np.bincount(_band(d).ravel(), minlength=len(DISTANCE_BANDS)) * sim.dt
        assert nest["robot_s_by_distance"] == pytest.approx(band_time.tolist(), rel=1e-9, abs=1e-9)
        assert sum(nest["robot_s_by_distance"]) == pytest.approx(n * sim.n_ticks * sim.dt)


def test_the_throughput_is_that_of_the_deposit_events(recorded):
    sim = recorded
    profile = sim.profile()
    rates = []
    for b, result in enumerate(sim.results()):
        events = sim.ev[b, : sim.ev_n[b]]
        deposits = events[events[:, LogColumn.KIND] == LogKind.DEPOSIT, LogColumn.TIME]
        ticks = np.round(deposits / sim.dt).astype(int)
        width = round(result.nest["deposit_bin_s"] / sim.dt)
        bins = -(-sim.n_ticks // width)
        expected = np.bincount(np.minimum(ticks // width, bins - 1), minlength=bins)
        assert result.nest["deposits_by_bin"] == expected.tolist()
        assert sum(result.nest["deposits_by_bin"]) == result.deposited
        rates.append(result.deposited / (sim.n_ticks * sim.dt / 60.0))
    assert sum(rates) > 0  # the check compared deposits, not empty bins
    assert profile["nest"]["deposits_per_minute"]["mean"] == pytest.approx(np.mean(rates))
    # 150 s: bins of 60, 60 and 30 s, each a rate over its own length
    per_bin = [
        [
            n / (s / 60.0)
            for n, s in zip(r.nest["deposits_by_bin"], r.nest["deposit_bin_seconds"], strict=True)
        ]
        for r in sim.results()
    ]
    assert [s for s in sim.results()[0].nest["deposit_bin_seconds"]] == pytest.approx([60.0, 60.0, 30.0])
    series = profile["nest_series"]["deposits_per_minute"]["mean"]
    assert series == pytest.approx(np.mean(per_bin, axis=0).tolist())


def test_avoidance_by_distance_tick_by_tick_and_against_the_counters():
    """Step one trial a tick at a time: each tick's avoidance, read off the robots' counters, goes to the
    band of the pose the tick started from."""
    cfg = _crowd(16, duration=60.0)
    sim = Simulation([cfg], [7])
    policy = CPFAPolicy()
    trigger = np.zeros(len(DISTANCE_BANDS))
    active = np.zeros(len(DISTANCE_BANDS))
    for i in range(sim.n_ticks):
        while True:  # to the start of tick i, its logic done: the poses its bodies start from
            batch = sim.advance(until=i * sim.dt)
            if not len(batch):
                break
            sim.apply(batch, policy.decide(batch))
        rob = sim.robots[0, :16]
        band = _band(np.hypot(rob["x"], rob["y"]))
        trig0, act0 = rob["avoid_trigger_t"].copy(), rob["t_avoid"].sum(axis=1)
        while True:
            batch = sim.advance(until=(i + 1) * sim.dt)
            if not len(batch):
                break
            sim.apply(batch, policy.decide(batch))
        rob = sim.robots[0, :16]
        np.add.at(trigger, band, rob["avoid_trigger_t"] - trig0)
        np.add.at(active, band, rob["t_avoid"].sum(axis=1) - act0)
    nest = sim.results()[0].nest
    assert trigger.sum() > 1.0 and active.sum() > trigger.sum()  # a crowd of 16 at the nest avoids
    assert nest["avoidance_trigger_s_by_distance"] == pytest.approx(trigger.tolist(), abs=1e-9)
    assert nest["avoidance_active_s_by_distance"] == pytest.approx(active.tolist(), abs=1e-9)
    rob = sim.robots[0, :16]
    assert sum(nest["avoidance_trigger_s_by_distance"]) == pytest.approx(rob["avoid_trigger_t"].sum())
    assert sum(nest["avoidance_active_s_by_distance"]) == pytest.approx(rob["t_avoid"].sum())


def test_profile_ratios_of_the_nest_section(recorded):
    sim = recorded
    b = 0
    nest = sim.results()[b].nest
    section = sim.profile()["nest"]
    robot_s = np.array(nest["robot_s_by_distance"])
    active = np.array(nest["avoidance_active_s_by_distance"])
    trials = [r.nest for r in sim.results()]
    for k, band in enumerate(DISTANCE_BANDS):
        fracs = [
            t["avoidance_active_s_by_distance"][k] / t["robot_s_by_distance"][k]
            for t in trials
            if t["robot_s_by_distance"][k] > 0
        ]
        got = section["avoidance_active_frac_by_distance"][band]["mean"]
        assert (got is None) == (not fracs)
        if fracs:
            assert got == pytest.approx(np.mean(fracs))
        assert 0.0 <= active[k] <= robot_s[k] + 1e-9
    shares = [section["avoidance_active_share_by_distance"][band]["mean"] for band in DISTANCE_BANDS]
    assert math.isclose(sum(shares), 1.0)
    # the 10 x 10 m forage range reaches 6.95 m from the nest: no robot-time beyond 8 m
    assert section["robot_time_frac_by_distance"]["8m+"]["mean"] == 0.0


def test_nest_measures_alone_and_in_a_batch_are_the_same():
    target = _crowd(10, duration=120.0)
    others = [_crowd(r, duration=120.0) for r in (6, 24, 3)]
    alone = Simulation([target], [55])
    alone.run(CPFAPolicy())
    batch = Simulation([others[0], target, *others[1:]], [1, 55, 2, 3])
    batch.run(CPFAPolicy())
    assert alone.results()[0].nest == batch.results()[1].nest
    assert alone.results()[0].nest["queue_within_1m_max"] == 10


def test_nest_measures_do_not_depend_on_the_thread_count():
    """A 300-robot trial runs its robots in parallel with 2 threads (engine.bodies), serially with 1."""
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 numba threads")
    cfg = merge(footbot_example(duration=20.0), arena={"size": 30.0}, trial={"robots": 300})
    before = numba.get_num_threads()
    runs = []
    try:
        for threads in (1, 2):
            numba.set_num_threads(threads)
            sim = Simulation([cfg], [9])
            sim.run(CPFAPolicy())
            runs.append(sim.results()[0].nest)
    finally:
        numba.set_num_threads(before)
    assert runs[0] == runs[1]
    assert sum(runs[0]["avoidance_trigger_s_by_distance"]) > 0
