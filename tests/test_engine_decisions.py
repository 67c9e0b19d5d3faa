"""Decision points as the engine's interface (paper Sec. 4; spec/llm-foraging.md; engine.codes ALLOWED):
which event a nest arrival raises, starvation timing, validation in ``apply``, infeasible actions and
latency (a waiting robot stands still in simulated time).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from llmforage.config import DecisionConfig, merge, paper_cell
from llmforage.engine.codes import ALLOWED, Action, Event, RobotState
from llmforage.engine.codes import LogColumn as Col
from llmforage.engine.requests import Actions, DecisionBatch
from llmforage.engine.sim import Simulation
from llmforage.engine.trajectory import LOG_KINDS
from llmforage.policies.cpfa import CPFAPolicy

KIND = {k: i for i, k in enumerate(LOG_KINDS)}
STARVING = DecisionConfig(starvation=True)


class Scripted:
    """Nest events -> ``nest``; starvation -> ``starve`` (an action, or a callable of the batch); every
    answer delayed by ``latency`` s; every batch kept."""

    def __init__(self, nest=None, starve=Action.CONTINUE_SEARCH, latency: float = 0.0):
        self.nest = nest
        self.starve = starve
        self.latency = latency
        self.batches: list[DecisionBatch] = []

    def decide(self, batch: DecisionBatch) -> Actions:
        self.batches.append(batch)
        act = CPFAPolicy().decide(batch).action.copy()
        if self.nest is not None:
            act[batch.event != int(Event.SEARCH_STARVATION_DECISION)] = int(self.nest)
        starving = batch.event == int(Event.SEARCH_STARVATION_DECISION)
        starve = self.starve(batch) if callable(self.starve) else np.full(len(batch), int(self.starve))
        act[starving] = np.asarray(starve)[starving]
        return Actions(action=act, latency=np.full(len(batch), self.latency))

    def rows(self):
        """Every request as (batch, row index)."""
        return [(b, q) for b in self.batches for q in range(len(b))]


def _run(configs, seeds, policy, record_every=1):
    sim = Simulation(configs, seeds, record_every=record_every)
    sim.run(policy)
    return sim, sim.trajectory() if record_every else None


def _robot_events(traj, b, r):
    ev = traj.events[b]
    return ev[ev[:, Col.ROBOT] == r]


# --- which event a nest arrival raises -------------------------------------------------------------------


@pytest.fixture(scope="module")
def vanilla():
    cfg = merge(paper_cell(6, 8.0, "powerlaw", duration=900.0), params={"p_r": 0.02})
    policy = Scripted()
    sim, traj = _run([cfg] * 4, [1, 2, 3, 4], policy, record_every=10)
    return cfg, sim, traj, policy


def test_nest_arrivals_raise_post_deposit_or_central_zone(vanilla):
    _cfg, sim, traj, policy = vanilla
    counts = {Event.POST_DEPOSIT_DECISION: 0, Event.CENTRAL_ZONE_ARRIVAL_DECISION: 0}
    for b in range(traj.n_trials):
        for r in range(6):
            ev = _robot_events(traj, b, r)
            for i in np.nonzero(ev[:, Col.KIND] == KIND["request"])[0]:
                event = Event(int(ev[i, Col.REQUEST_EVENT]))
                prior = ev[:i][ev[:i, Col.KIND] != KIND["pheromone"]]
                assert len(prior) > 0
                if event == Event.POST_DEPOSIT_DECISION:
                    # Right after its deposit, at the same instant.
                    assert prior[-1, Col.KIND] == KIND["deposit"] and prior[-1, Col.TIME] == ev[i, Col.TIME]
                else:
                    assert event == Event.CENTRAL_ZONE_ARRIVAL_DECISION
                    assert prior[-1, Col.KIND] == KIND["give_up"]
                assert np.hypot(ev[i, Col.REQUEST_X], ev[i, Col.REQUEST_Y]) <= traj.nest_radius + 1e-9
                counts[event] += 1
            # Every deposit and every give-up (that got home in time) leads to its request.
            n_dep = int((ev[:, Col.KIND] == KIND["deposit"]).sum())
            n_post = int(((ev[:, Col.KIND] == KIND["request"]) & (ev[:, Col.REQUEST_EVENT] == 0)).sum())
            assert n_post == n_dep
    assert counts[Event.POST_DEPOSIT_DECISION] > 100 and counts[Event.CENTRAL_ZONE_ARRIVAL_DECISION] > 20
    assert sum(r.requests for r in sim.results()) == sum(counts.values())
    events = np.concatenate([b.event for b in policy.batches])
    assert not np.any(events == int(Event.SEARCH_STARVATION_DECISION))


def test_request_flags_per_event(vanilla):
    _cfg, _sim, _traj, policy = vanilla
    for batch, q in policy.rows():
        assert not batch.carrying[q]
        if batch.event[q] == int(Event.CENTRAL_ZONE_ARRIVAL_DECISION):
            # After a give-up the fidelity flag is clear: only pheromone or uninformed remain.
            assert not batch.fidelity[q]
        else:
            assert batch.fidelity[q] and batch.has_site[q] and batch.density[q] >= 1
        assert batch.lambda_sf[q] == pytest.approx(4.27) and batch.p_r[q] == pytest.approx(0.02)
        assert batch.uniforms[q].min() >= 0 and batch.uniforms[q].max() < 1


# --- starvation -----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def starvation_run():
    # p_r = 1 would end every search at once; with starvation on, p_r is off and searches run long.
    cfg = merge(paper_cell(6, 10.0, "clustered", duration=900.0), params={"p_r": 1.0})
    cfg = cfg.model_copy(update={"decisions": STARVING})
    policy = Scripted(starve=Action.CONTINUE_SEARCH)
    sim, traj = _run([cfg] * 4, [11, 12, 13, 14], policy, record_every=10)
    return cfg, sim, traj, policy


def test_starvation_comes_at_t_s_then_every_t_q(starvation_run):
    _cfg, _sim, traj, policy = starvation_run
    rows = [(b, q) for b, q in policy.rows() if b.event[q] == int(Event.SEARCH_STARVATION_DECISION)]
    assert len(rows) > 50
    seen = set()
    for batch, q in rows:
        n = int(batch.starvation_count[q])
        assert n >= 1
        due = 60.0 + 30.0 * (n - 1)
        # On the first 0.5 s check at or after the due time (an informed search starts between checks).
        assert due - 1e-6 <= batch.search_elapsed[q] < due + 0.5 + 1e-6
        assert batch.t_q == 30.0
        seen.add(n)
    assert {1, 2, 3} <= seen
    # p_r is off: not one p_r give-up although p_r = 1.
    for b in range(traj.n_trials):
        give_ups = traj.events_of(b, "give_up")
        assert not np.any(give_ups[:, Col.GIVE_UP_BY_DECISION] == 0.0)


def _starvation_gaps(policy) -> list[float]:
    """Simulated time between consecutive starvation requests of one search (count n -> n + 1)."""
    by_robot: dict = {}
    for batch, q in policy.rows():
        if batch.event[q] == int(Event.SEARCH_STARVATION_DECISION):
            key = (int(batch.trial[q]), int(batch.robot[q]))
            by_robot.setdefault(key, []).append((float(batch.time[q]), int(batch.starvation_count[q])))
    return [
        t1 - t0 for seq in by_robot.values() for (t0, n0), (t1, n1) in itertools.pairwise(seq) if n1 == n0 + 1
    ]


def test_starvation_requests_are_about_t_q_apart(starvation_run):
    gaps = np.array(_starvation_gaps(starvation_run[3]))
    assert len(gaps) > 20
    assert np.all((gaps >= 30.0 - 1e-6) & (gaps <= 30.5 + 1e-6))


def test_starvation_requests_are_exactly_t_q_apart(starvation_run):
    gaps = np.array(_starvation_gaps(starvation_run[3]))
    np.testing.assert_allclose(gaps, 30.0, atol=1e-6)


def test_return_for_info_sends_the_robot_home_without_fidelity():
    cfg = paper_cell(6, 10.0, "clustered", duration=600.0).model_copy(update={"decisions": STARVING})
    policy = Scripted(starve=Action.RETURN_FOR_INFO)
    _sim, traj = _run([cfg] * 3, [21, 22, 23], policy, record_every=10)
    returns = 0
    for b in range(traj.n_trials):
        ev = traj.events[b]
        acts = ev[:, Col.KIND] == KIND["action"]
        returned = acts & (ev[:, Col.ACTION_TAKEN] == int(Action.RETURN_FOR_INFO))
        for i in np.nonzero(returned)[0]:
            r = ev[i, Col.ROBOT]
            later = ev[i + 1 :][ev[i + 1 :, Col.ROBOT] == r]
            assert later[0, Col.KIND] == KIND["give_up"] and later[0, Col.GIVE_UP_BY_DECISION] == 1.0
            if len(later) > 1:
                nxt = later[1]
                assert nxt[Col.KIND] == KIND["request"]
                assert nxt[Col.REQUEST_EVENT] == int(Event.CENTRAL_ZONE_ARRIVAL_DECISION)
            returns += 1
    assert returns > 10
    # Every starvation request was the first of its search (the robot went home each time).
    starve = [(b, q) for b, q in policy.rows() if b.event[q] == int(Event.SEARCH_STARVATION_DECISION)]
    assert all(b.starvation_count[q] == 1 for b, q in starve)


# --- apply() validation ---------------------------------------------------------------------------------


def _first_batch(cfg, seed=5):
    sim = Simulation([cfg], [seed])
    batch = sim.advance()
    while len(batch) == 0:
        batch = sim.advance()
    return sim, batch


def test_apply_rejects_actions_not_allowed_for_the_event():
    cfg = paper_cell(6, 8.0, "powerlaw", duration=600.0)
    sim, batch = _first_batch(cfg)
    event = Event(int(batch.event[0]))
    assert event in (Event.POST_DEPOSIT_DECISION, Event.CENTRAL_ZONE_ARRIVAL_DECISION)
    forbidden = [a for a in Action if a not in ALLOWED[event]]
    assert forbidden == [Action.CONTINUE_SEARCH, Action.RETURN_FOR_INFO]
    for bad in forbidden:
        with pytest.raises(ValueError, match="not allowed"):
            sim.apply(batch, Actions.of([bad] * len(batch)))
    with pytest.raises(ValueError, match="not allowed"):
        sim.apply(batch, Actions(action=np.full(len(batch), 9, dtype=np.int8)))
    with pytest.raises(ValueError, match="not allowed"):
        sim.apply(batch, Actions(action=np.full(len(batch), -1, dtype=np.int8)))
    with pytest.raises(ValueError):
        sim.apply(batch, Actions.of([Action.UNINFORMED_SEARCH] * (len(batch) + 1)))
    with pytest.raises(ValueError, match="finite"):
        sim.apply(batch, Actions.of([Action.UNINFORMED_SEARCH] * len(batch), latency=[np.inf] * len(batch)))
    # A rejected answer changed nothing: the same request can still be answered, once.
    sim.apply(batch, Actions.of([Action.UNINFORMED_SEARCH] * len(batch)))
    with pytest.raises(ValueError, match="no outstanding request"):
        sim.apply(batch, Actions.of([Action.UNINFORMED_SEARCH] * len(batch)))


def test_apply_rejects_nest_actions_for_starvation():
    cfg = paper_cell(6, 10.0, "clustered", duration=900.0).model_copy(update={"decisions": STARVING})
    sim = Simulation([cfg], [11])
    policy = CPFAPolicy()
    while True:
        batch = sim.advance()
        starving = batch.event == int(Event.SEARCH_STARVATION_DECISION)
        if starving.any():
            break
        sim.apply(batch, policy.decide(batch))
    rows = batch.select(starving)
    for bad in (Action.USE_SITE_FIDELITY, Action.FOLLOW_PHEROMONE, Action.UNINFORMED_SEARCH):
        with pytest.raises(ValueError, match="SEARCH_STARVATION_DECISION"):
            sim.apply(rows, Actions.of([bad] * len(rows)))
    sim.apply(rows, Actions.of([Action.CONTINUE_SEARCH] * len(rows)))


# --- infeasible actions ---------------------------------------------------------------------------------


def test_infeasible_follow_pheromone_degrades_to_uninformed_and_is_counted():
    cfg = paper_cell(6, 8.0, "powerlaw", duration=900.0)
    policy = Scripted(nest=Action.FOLLOW_PHEROMONE)
    sim, traj = _run([cfg] * 4, [31, 32, 33, 34], policy, record_every=10)
    expected = [0] * 4
    degraded = informed = 0
    for batch, q in policy.rows():
        b, r, t = int(batch.trial[q]), int(batch.robot[q]), float(batch.time[q])
        ev = _robot_events(traj, b, r)
        i = np.nonzero((ev[:, Col.KIND] == KIND["action"]) & np.isclose(ev[:, Col.TIME], t))[0][0]
        nxt = ev[i + 1] if i + 1 < len(ev) else None
        if batch.pheromone_count[q] == 0:
            expected[b] += 1
            # Uninformed: no informed search follows (only a p_s search, or nothing yet).
            assert nxt is None or not (nxt[Col.KIND] == KIND["search"] and nxt[Col.SEARCH_INFORMED] == 1.0)
            degraded += 1
        elif nxt is not None:
            assert nxt[Col.KIND] == KIND["search"] and nxt[Col.SEARCH_INFORMED] == 1.0
            informed += 1
    assert [r.infeasible for r in sim.results()] == expected
    assert degraded > 5 and informed > 20


def test_pheromone_that_expires_during_latency_is_infeasible():
    # lambda_d = 20: a pheromone lives 0.35 s; a 1 s answer always finds it gone.  (One robot per trial:
    # nobody else lays a fresh one meanwhile for the roulette to pick at execution time.)
    cfg = merge(paper_cell(1, 8.0, "powerlaw", duration=1200.0), params={"lambda_lp": 0.0, "lambda_d": 20.0})
    policy = Scripted(nest=Action.FOLLOW_PHEROMONE, latency=1.0)
    sim, _traj = _run([cfg] * 2, [41, 42], policy, record_every=10)
    rows = policy.rows()
    seen = [b.pheromone_count[q] for b, q in rows]
    assert max(seen) >= 1  # pheromones were there at request time ...
    results = sim.results()
    answered = [0, 0]
    for batch, q in rows:
        if batch.time[q] + 1.0 <= cfg.trial.duration - 0.1 + 1e-9:
            answered[int(batch.trial[q])] += 1
    # ... yet every FOLLOW_PHEROMONE carried out was infeasible.
    assert [r.infeasible for r in results] == answered


# --- latency --------------------------------------------------------------------------------------------


def _unreachable(traj, cfg, b, r, frames):
    """Per frame: no other robot of trial b can touch robot r in the tick that starts there (their bodies
    are farther apart than both can travel in it); only such a robot is surely not pushed."""
    p = cfg.preset
    reach = 2 * p.radius + 2 * (p.linear_speed + p.angular_speed * p.radius) * traj.dt + 1e-4
    xy = traj.poses[frames, b, : traj.robots[b], :2].astype(np.float64)
    gap = np.hypot(xy[..., 0] - xy[:, r : r + 1, 0], xy[..., 1] - xy[:, r : r + 1, 1])
    gap[:, r] = np.inf
    return gap.min(axis=1) > reach


@pytest.mark.parametrize("latency", [5.0, 0.37])
def test_latency_keeps_the_robot_still(latency):
    cfg = paper_cell(6, 8.0, "powerlaw", duration=500.0)
    policy = Scripted(latency=latency)
    _sim, traj = _run([cfg] * 2, [51, 52], policy, record_every=1)
    dt = traj.dt
    checked = 0
    for batch, q in policy.rows():
        b, r, t = int(batch.trial[q]), int(batch.robot[q]), float(batch.time[q])
        start = int(round(t / dt))
        end = int(np.ceil((t + latency) / dt - 1e-9))
        if end + 1 >= traj.poses.shape[0]:
            continue
        window = traj.poses[start : end + 1, b, r].astype(np.float64)
        # its wheels hold it: its heading never changes, and it moves only when another robot pushes it
        assert np.all(window[:, 2] == window[0, 2]), "a robot turned while waiting for its answer"
        step = np.hypot(*np.diff(window[:, :2], axis=0).T)
        alone = _unreachable(traj, cfg, b, r, np.arange(start, end))
        assert np.all(step[alone] == 0), "a robot moved while waiting for its answer"
        assert np.all(traj.robot_state[start:end, b, r] == int(RobotState.WAITING))
        # Acting at the first tick at or after the release, then moving on.
        ev = _robot_events(traj, b, r)
        act = ev[(ev[:, Col.KIND] == KIND["action"]) & (ev[:, Col.TIME] > t - 1e-9)][0]
        assert t + latency - 1e-9 <= act[Col.TIME] < t + latency + dt
        assert traj.robot_state[end + 1, b, r] != int(RobotState.WAITING)
        checked += 1
    assert checked > 30
    # Time spent waiting costs deposits relative to answering at once (measurably so at 30 s an answer:
    # at 5 s the cost is within the noise of a few short trials).
    if latency == 5.0:
        seeds = list(range(51, 57))
        quick, _ = _run([cfg] * 6, seeds, Scripted(), record_every=0)
        slow, _ = _run([cfg] * 6, seeds, Scripted(latency=30.0), record_every=0)
        assert sum(r.deposited for r in slow.results()) < 0.9 * sum(r.deposited for r in quick.results())


def test_other_robots_keep_moving_while_one_waits():
    cfg = paper_cell(6, 8.0, "powerlaw", duration=300.0)
    policy = Scripted(latency=20.0)
    _sim, traj = _run([cfg], [53], policy, record_every=1)
    waiting = traj.robot_state[:, 0, :6] == int(RobotState.WAITING)
    frames = np.nonzero(waiting.any(axis=1) & ~waiting.all(axis=1))[0]
    assert len(frames) > 100
    step = np.hypot(*np.diff(traj.poses[:, 0, :6, :2], axis=0).transpose(2, 0, 1))
    f = frames[frames < len(step)]
    # Waiting at both ends of a tick: did not move; not waiting at either end: drives on.
    still = waiting[f] & waiting[f + 1]
    free = ~waiting[f] & ~waiting[f + 1]
    assert still.sum() > 100 and free.sum() > 100
    # nobody near enough to push it: it does not move
    alone = np.stack([_unreachable(traj, cfg, 0, r, f) for r in range(6)], axis=1)
    assert (still & alone).sum() > 100
    assert np.all(step[f][still & alone] == 0)
    # The others drive on: they drive or turn in place (the reference controller) in most ticks.
    turn = np.abs(np.diff(traj.poses[:, 0, :6, 2], axis=0))
    assert step[f][free].mean() > 0.003 and ((step[f] > 0) | (turn[f] > 0))[free].mean() > 0.6
