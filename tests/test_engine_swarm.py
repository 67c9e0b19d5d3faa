"""Swarms (issue 11): the robot-pair spatial hash, robots in parallel inside a trial, start grids for any N.

The neighbour query is checked against brute force; a big trial's whole trajectory is the same on 1 and 2
threads, with its robots in parallel and one after another, and alone or in a batch; bodies never overlap
deeper than a physics step's approach, so a crowd that starts apart stays apart.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from llmforage.config import (
    SWARM_PRESETS,
    ArenaConfig,
    DecisionConfig,
    ResourceConfig,
    constant_density_swarm,
    merge,
    swarm,
    swarm_preset,
)
from llmforage.engine import sim as sim_module
from llmforage.engine.bodies import _gather
from llmforage.engine.codes import ALLOWED, Event, LogColumn
from llmforage.engine.neighbours import build, table_mask
from llmforage.engine.requests import Actions, DecisionBatch
from llmforage.engine.sim import INTRA_MIN_ROBOTS, PARALLEL_MIN_TRIALS, Simulation, kernel_choice
from llmforage.engine.trajectory import LOG_KINDS
from llmforage.policies.cpfa import CPFAPolicy

CROWD = constant_density_swarm(300, duration=40.0)  # above INTRA_MIN_ROBOTS: its robots run in parallel


def _gathered(px, py, h, room=64):
    n = len(px)
    mask = table_mask(n)
    cx = np.empty(n, np.int64)
    cy = np.empty(n, np.int64)
    start = np.empty(mask + 2, np.int64)
    fill = np.empty(mask + 1, np.int64)
    order = np.empty(n, np.int64)
    build(px, py, n, 1.0 / h, cx, cy, start, fill, order, mask)
    spx = px[order].copy()
    spy = py[order].copy()
    cand = np.full((n, room + 1), -1, np.int32)
    ncand = np.empty(n, np.int32)
    for i in range(n):
        _gather(i, px, py, cx, cy, start, order, spx, spy, mask, h * h, cand, ncand)
    return cand, ncand


@pytest.mark.parametrize(("n", "side"), [(50, 3.0), (400, 6.0), (1000, 200.0), (300, 0.6)])
def test_gathered_neighbours_are_the_brute_force_ones(n, side):
    rng = np.random.default_rng(n)
    px = rng.uniform(-side / 2, side / 2, n)
    py = rng.uniform(-side / 2, side / 2, n)
    h = 0.3
    cand, ncand = _gathered(px, py, h, room=n)
    d2 = (px[:, None] - px[None, :]) ** 2 + (py[:, None] - py[None, :]) ** 2
    for i in range(n):
        expected = {j for j in range(n) if j != i and d2[i, j] < h * h}
        got = cand[i, : ncand[i]].tolist()
        assert len(got) == len(set(got)) == ncand[i]  # no robot twice, even where two cells share a bucket
        assert set(got) == expected


def test_gather_counts_past_its_room_without_writing_outside_it():
    px = np.zeros(40)
    py = np.linspace(0.0, 0.01, 40)
    cand, ncand = _gathered(px, py, 0.3, room=8)
    assert np.all(ncand == 39)  # the true count, so the caller can grow the room and retry
    assert cand.shape == (40, 9)


def test_kernel_choice():
    assert kernel_choice(1, 6, 2) == "serial"
    assert kernel_choice(PARALLEL_MIN_TRIALS, 6, 2) == "trials"
    assert kernel_choice(1, INTRA_MIN_ROBOTS, 2) == "robots"
    assert kernel_choice(1, INTRA_MIN_ROBOTS - 1, 2) == "serial"
    assert kernel_choice(1, 10_000, 1) == "serial"
    assert kernel_choice(1, 10_000, 2, "continuous") == "serial"
    assert kernel_choice(2, 10_000, 2) == "trials"  # as many trials as threads: one each


def _trajectory(cfgs, seeds, threads, choice=None, monkeypatch=None):
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        if choice is not None:
            monkeypatch.setattr(sim_module, "kernel_choice", lambda *a, **k: choice)
        sim = Simulation(cfgs, seeds, record_every=1)
        results = sim.run(CPFAPolicy())
        if choice is not None:
            monkeypatch.undo()
        return sim.trajectory(), results
    finally:
        numba.set_num_threads(before)


@pytest.mark.slow
@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs 2 numba threads")
def test_a_big_trial_is_the_same_on_1_and_2_threads_serial_or_parallel_alone_or_in_a_batch(monkeypatch):
    ref, ref_res = _trajectory(CROWD, [7], 1, "serial", monkeypatch)
    runs = {
        "robots in parallel, 2 threads": _trajectory(CROWD, [7], 2, "robots", monkeypatch),
        "robots in parallel, 1 thread": _trajectory(CROWD, [7], 1, "robots", monkeypatch),
        "automatic, 2 threads": _trajectory(CROWD, [7], 2),
    }
    assert kernel_choice(1, CROWD.trial.robots, 2) == "robots"
    for name, (traj, res) in runs.items():
        np.testing.assert_array_equal(traj.poses[:, 0], ref.poses[:, 0], err_msg=name)
        assert res[0].deposited == ref_res[0].deposited, name
    # in a batch with a small trial of another configuration, trials in parallel
    small = CROWD.model_copy(
        update={
            "trial": CROWD.trial.model_copy(update={"robots": 6}),
            "arena": ArenaConfig(size=10.0),
            "resources": ResourceConfig(count=256, distribution="clustered"),
        }
    )
    traj, res = _trajectory([small, CROWD], [3, 7], 2)
    n = CROWD.trial.robots
    np.testing.assert_array_equal(traj.poses[:, 1, :n], ref.poses[:, 0], err_msg="in a batch")
    assert res[1].deposited == ref_res[0].deposited
    assert ref_res[0].remaining < CROWD.resources.count  # it foraged: the comparison covered pickups


class Pipelined:
    """An LLM-style policy: every allowed action in turn (by the request's uniforms, so infeasible site and
    pheromone choices too), answered ``latency`` s late and asynchronously, each answer in only after a few
    polls, so robots wait with their requests out while the trial goes on."""

    name = "pipelined"

    def __init__(self, latency: float = 1.3, polls: int = 3) -> None:
        self.latency = latency
        self.polls = polls

    def decide(self, batch: DecisionBatch) -> Actions:
        action = np.empty(len(batch), dtype=np.int8)
        for q, (event, u) in enumerate(zip(batch.event, batch.uniforms[:, 0], strict=True)):
            allowed = sorted(int(a) for a in ALLOWED[Event(int(event))])
            action[q] = allowed[int(u * len(allowed))]
        return Actions(action=action, latency=np.full(len(batch), self.latency))

    def planned_latency(self, batch: DecisionBatch) -> np.ndarray:
        return np.full(len(batch), self.latency)

    def submit(self, batch: DecisionBatch):
        policy = self

        class Handle:
            polled = 0

            def done(self) -> bool:
                self.polled += 1
                return self.polled > policy.polls

            def result(self) -> Actions:
                return policy.decide(batch)

        return Handle()


# 300 foot-bots, their items within 4 m of the nest: pickups, deposits, pheromones, give-ups and informed
# trips within minutes; the event log on (record_every=1)
BUSY = merge(swarm(300, 20.0, 3000, duration=300.0), params={"p_r": 0.05, "p_s": 0.3})
BUSY_ITEMS = np.random.default_rng(5).uniform(-4.0, 4.0, (3000, 2))
STARVING = BUSY.model_copy(update={"decisions": DecisionConfig(starvation=True, t_s=10.0, t_q=5.0)})


def _final(cfg, policy, threads, choice, monkeypatch):
    """A recorded trial's frames, events, results and final arrays, run with ``choice`` forced."""
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    monkeypatch.setattr(sim_module, "kernel_choice", lambda *a, **k: choice)
    try:
        sim = Simulation(cfg, [7], record_every=1, layouts=[BUSY_ITEMS])
        results = sim.run(policy)
    finally:
        monkeypatch.undo()
        numba.set_num_threads(before)
    traj = sim.trajectory()
    arrays = {
        "poses": traj.poses, "robot_state": traj.robot_state, "carrying": traj.carrying,
        "deposited": traj.deposited, "remaining": traj.remaining, "events": traj.events[0], "rng": sim.rng,
        "ialive": sim.ialive, "tick": sim.tick,
        **{f"robots.{f}": sim.robots[f] for f in sim.robots.dtype.names},
        **{f"trials.{f}": sim.trials[f] for f in sim.trials.dtype.names},
        **{f"pher.{f}": sim.pher[f] for f in sim.pher.dtype.names},
    }  # fmt: skip
    return arrays, results


@pytest.mark.slow
@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs 2 numba threads")
@pytest.mark.parametrize(("cfg", "policy"), [(BUSY, CPFAPolicy), (STARVING, Pipelined)], ids=["cpfa", "llm"])
def test_the_parallel_logic_is_the_serial_logic(cfg, policy, monkeypatch):
    """With robots in parallel, the quiet robots' logic runs on every thread before the others' in index
    order (controller_reference.logic_parallel): every frame, event, result and final array is the serial
    kernel's, on 1 and on 2 threads."""
    assert cfg.trial.robots >= INTRA_MIN_ROBOTS
    ref, ref_res = _final(cfg, policy(), 1, "serial", monkeypatch)
    kinds = {k: int((ref["events"][:, LogColumn.KIND] == i).sum()) for i, k in enumerate(LOG_KINDS)}
    assert min(kinds.values()) >= 5, kinds  # every kind of logged step, several times (give-ups rarest)
    assert ref_res[0].deposited >= 10 and ref_res[0].requests >= 20
    if cfg.decisions.starvation:  # starvation requests, answered by continuing or going home
        assert np.count_nonzero(ref["robots.starve_n"]) > 0
    for threads in (1, 2):
        got, res = _final(cfg, policy(), threads, "robots", monkeypatch)
        assert res == ref_res, threads
        for name, want in ref.items():
            np.testing.assert_array_equal(got[name], want, err_msg=f"{name}, {threads} threads")


@pytest.mark.slow
def test_a_crowd_that_starts_apart_stays_apart():
    cfg = constant_density_swarm(400, duration=60.0)
    traj, _ = _trajectory(cfg, [11], numba.get_num_threads())
    radius = cfg.preset.radius
    xy = traj.poses[:, 0, :, :2]
    worst = math.inf
    for frame in xy[::5]:
        d = np.hypot(frame[:, None, 0] - frame[None, :, 0], frame[:, None, 1] - frame[None, :, 1])
        d[np.diag_indices(len(frame))] = np.inf
        worst = min(worst, float(d.min()))
    # bodies overlap at most by one physics step of approach (test_engine_motion.PENETRATION)
    assert worst >= 2 * radius - 0.004
    moved = np.hypot(*(xy[-1] - xy[0]).T)
    assert np.median(moved) > 0.5  # the crowd left its start grid (edge start): the check saw it mix


def test_swarm_presets():
    for name, (robots, arena, items, depots) in SWARM_PRESETS.items():
        cfg = swarm_preset(name, duration=10.0)
        assert (cfg.trial.robots, cfg.arena.size, cfg.resources.count) == (robots, arena, items)
        assert cfg.robot == "footbot" and cfg.resources.distribution == "random"
        assert cfg.nests.dynamic and cfg.nests.count == depots and cfg.nests.layout == "grid"
        # the MPFA experiment's density: 0.24 robots per m^2, 16 items and a sixth of a depot per robot
        assert robots / arena**2 == pytest.approx(0.24, rel=1e-3)
        assert items == 16 * robots and depots == pytest.approx(robots / 6, rel=0.05)
        assert cfg.pheromones.capacity >= robots
    with pytest.raises(ValueError, match="swarm-1k"):
        swarm_preset("swarm-2k")
    cfg = constant_density_swarm(600)
    assert cfg.arena.size == pytest.approx(100.0) and cfg.resources.count == 25_600


@pytest.mark.slow
def test_swarm_1k_runs_and_forages():
    cfg = swarm_preset("swarm-1k", duration=120.0)
    (result,) = Simulation(cfg, [5]).run(CPFAPolicy())
    # every item is somewhere: at a depot, still out, or held; the depots' counts are the robots' deposits
    assert result.deposited + result.remaining + result.carried == cfg.resources.count
    assert sum(result.deposits_by_robot) == result.deposited and len(result.deposits_by_robot) == 1_000
    assert sum(result.nest["deposits_by_nest"]) == result.deposited
    assert result.carried <= cfg.trial.robots
    # the swarm forages at every depot: well over a deposit per robot in 120 s (the one-nest swarm of the
    # same size brings home a handful, docs/mpfa.md "Swarms")
    assert result.deposited > 1_000
    assert sum(1 for d in result.nest["deposits_by_nest"] if d) > 0.9 * cfg.nests.count
    assert max(result.nest["depot_moving_s"]) > 0


def test_start_nest_is_the_reference_rule_and_edge_starts_on_edge_targets():
    base = constant_density_swarm(24, duration=1.0)
    assert base.trial.start == "edge"
    nest = base.model_copy(update={"trial": base.trial.model_copy(update={"start": "nest"})})
    targets = {}
    for name, cfg in (("nest", nest), ("edge", base)):
        sim = Simulation(cfg, [3])
        targets[name] = np.stack([sim.robots[0]["tx"][:24], sim.robots[0]["ty"][:24]], axis=1)
    assert np.all(targets["nest"] == 0.0)
    half = Simulation(base, [3]).arenas[0].forage_half
    assert np.allclose(np.abs(targets["edge"]).max(axis=1), half)  # a point on the forage square's edge
