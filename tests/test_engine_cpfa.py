"""The CPFA behaviour the engine and the cascade implement (spec/cpfa.md "State machine", "Next trip",
"Pheromones"): pheromone lifetime, site fidelity, the p_r and p_s tests, the Poisson-CDF cascade.

Expectations are computed here independently of the engine (scipy's Poisson CDF, pheromone weights from the
laying events and the definition of each decay clock), and compared with what the engine did (its event
log) and what it showed the policy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from llmforage.config import merge, paper_cell
from llmforage.engine import pheromones as P
from llmforage.engine import state as S
from llmforage.engine.cascade import cascade_actions, poisson_cdf
from llmforage.engine.codes import Action, Event
from llmforage.engine.codes import LogColumn as Col
from llmforage.engine.cpfa_logic import poisson_cdf as kernel_poisson_cdf
from llmforage.engine.requests import Actions, DecisionBatch
from llmforage.engine.sim import Simulation
from llmforage.engine.trajectory import LOG_KINDS
from llmforage.policies.cpfa import CPFAPolicy

KIND = {k: i for i, k in enumerate(LOG_KINDS)}


class Recorder:
    """Wraps a policy and keeps every batch it was shown."""

    def __init__(self, inner=None):
        self.inner = inner or CPFAPolicy()
        self.batches: list[DecisionBatch] = []

    def decide(self, batch: DecisionBatch) -> Actions:
        self.batches.append(batch)
        return self.inner.decide(batch)

    def field(self, name: str) -> np.ndarray:
        return np.concatenate([getattr(b, name) for b in self.batches])


class Always:
    """Answers every nest event with one action (and starvation with CONTINUE_SEARCH)."""

    def __init__(self, action: Action):
        self.action = action

    def decide(self, batch: DecisionBatch) -> Actions:
        starving = batch.event == int(Event.SEARCH_STARVATION_DECISION)
        act = np.where(starving, int(Action.CONTINUE_SEARCH), int(self.action)).astype(np.int8)
        return Actions(action=act)


def _run(configs, seeds, policy, record_every=10):
    sim = Simulation(configs, seeds, record_every=record_every)
    sim.run(policy)
    return sim, sim.trajectory()


def _next_event(events: np.ndarray, i: int) -> np.ndarray | None:
    """The next event of the same robot after row i of a trial's log."""
    robot = events[i, Col.ROBOT]
    later = np.nonzero(events[i + 1 :, Col.ROBOT] == robot)[0]
    return events[i + 1 + later[0]] if len(later) else None


# --- Poisson CDF ----------------------------------------------------------------------------------------


def test_poisson_cdf_matches_scipy():
    ks = np.array([-1, 0, 1, 2, 3, 5, 8, 13, 30])
    for lam in (0.0, 0.3, 1.0, 3.75, 4.27, 10.0, 20.0):
        expected = stats.poisson.cdf(ks, lam) if lam > 0 else (ks >= 0).astype(float)
        np.testing.assert_allclose(poisson_cdf(ks, np.full(len(ks), lam)), expected, atol=1e-12)
        for k, e in zip(ks, expected, strict=True):
            assert kernel_poisson_cdf(int(k), lam) == pytest.approx(e, abs=1e-12)
    # floor(c): a non-integer density counts its integer part.
    assert poisson_cdf(np.array([2.9]), np.array([2.0]))[0] == pytest.approx(stats.poisson.cdf(2, 2.0))


# --- the cascade against its definition, over many synthetic rows ----------------------------------------


def _synthetic_batch(rng: np.random.Generator, k: int) -> DecisionBatch:
    event = rng.choice([0, 1, 2], size=k, p=[0.45, 0.35, 0.2]).astype(np.int8)
    fidelity = (rng.random(k) < 0.6) & (event == 0)
    has_site = fidelity | (rng.random(k) < 0.5)
    density = np.where(has_site, rng.choice([1, 2, 3, 5, 8], size=k), 0).astype(np.int64)
    pher = rng.choice([0, 0, 1, 4], size=k).astype(np.int64)
    nan = np.full(k, np.nan)
    zeros = np.zeros(k)
    return DecisionBatch(
        trial=rng.integers(0, 50, size=k),
        robot=rng.integers(0, 10, size=k),
        event=event,
        time=rng.uniform(0, 1200, size=k),
        x=zeros,
        y=zeros,
        heading=zeros,
        carrying=np.zeros(k, dtype=bool),
        fidelity=fidelity,
        has_site=has_site,
        site_x=np.where(has_site, 1.0, np.nan),
        site_y=np.where(has_site, 1.0, np.nan),
        density=density,
        since_pickup=zeros,
        search_elapsed=zeros,
        starvation_count=np.zeros(k, dtype=np.int64),
        deposited_by_robot=np.zeros(k, dtype=np.int64),
        pheromone_count=pher,
        pheromone_nearest=np.where(pher > 0, 1.0, np.nan),
        pheromone_strongest=np.where(pher > 0, 0.5, 0.0),
        pheromone_strongest_x=nan,
        pheromone_strongest_y=nan,
        pheromone_pick=np.where(pher > 0, rng.integers(0, 4, size=k), -1),
        uniforms=rng.random((k, 3)),
        p_r=rng.choice([0.001, 0.01, 0.05], size=k),
        lambda_sf=rng.choice([0.5, 2.0, 4.27, 10.0], size=k),
        seeds=np.zeros(k, dtype=np.int64),
    )


def _within_binomial(hits: int, n: int, p: float, sigmas: float = 5.0) -> bool:
    sd = math.sqrt(max(p * (1 - p), 1e-12) / n)
    return abs(hits / n - p) <= sigmas * sd + 1.0 / n


def test_cascade_frequencies_match_the_poisson_cdf():
    rng = np.random.default_rng(2024)
    batch = _synthetic_batch(rng, 20_000)
    act = cascade_actions(batch)
    a = act.action
    nest = batch.event != int(Event.SEARCH_STARVATION_DECISION)
    eligible = nest & batch.fidelity & batch.has_site
    cells = 0
    for c in np.unique(batch.density[eligible]):
        for lam in np.unique(batch.lambda_sf):
            rows = eligible & (batch.density == c) & (batch.lambda_sf == lam)
            n = int(rows.sum())
            assert n > 100
            hits = int((a[rows] == int(Action.USE_SITE_FIDELITY)).sum())
            p = float(stats.poisson.cdf(c, lam))
            assert _within_binomial(hits, n, p), (c, lam, hits / n, p)
            cells += 1
    assert cells == 20
    # Without the fidelity flag (after a give-up) site fidelity is never chosen.
    assert not np.any(a[nest & ~batch.fidelity] == int(Action.USE_SITE_FIDELITY))
    # Otherwise: a pheromone if there is one (the roulette pick), else uninformed.
    rest = nest & (a != int(Action.USE_SITE_FIDELITY))
    assert np.all(a[rest & (batch.pheromone_count > 0)] == int(Action.FOLLOW_PHEROMONE))
    assert np.all(a[rest & (batch.pheromone_count == 0)] == int(Action.UNINFORMED_SEARCH))
    follow = a == int(Action.FOLLOW_PHEROMONE)
    assert np.array_equal(act.pheromone[follow], batch.pheromone_pick[follow])
    assert np.all(act.latency == 0)
    # Starvation (the vanilla fallback): give-up odds over T_q = 30 s of 0.5 s checks.
    starving = ~nest
    for p_r in np.unique(batch.p_r):
        rows = starving & (batch.p_r == p_r)
        hits = int((a[rows] == int(Action.RETURN_FOR_INFO)).sum())
        assert _within_binomial(hits, int(rows.sum()), 1 - (1 - p_r) ** 60)
        assert np.all(np.isin(a[rows], [int(Action.RETURN_FOR_INFO), int(Action.CONTINUE_SEARCH)]))


def test_cascade_is_row_independent():
    # A row's answer depends on its own fields only, not on the rest of the batch.
    rng = np.random.default_rng(7)
    batch = _synthetic_batch(rng, 500)
    whole = cascade_actions(batch).action
    idx = rng.permutation(500)[:123]
    assert np.array_equal(cascade_actions(batch.select(idx)).action, whole[idx])


# --- the engine's own requests --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cpfa_run():
    """30 trials of the paper's training cell with the CPFA policy, every request recorded."""
    cfg = paper_cell(6, 8.0, "powerlaw", duration=720.0)
    rec = Recorder()
    sim, traj = _run([cfg] * 30, list(range(300, 330)), rec)
    return cfg, sim, traj, rec


def test_request_uniforms_are_uniform(cpfa_run):
    _cfg, _sim, _traj, rec = cpfa_run
    u = rec.field("uniforms")
    assert u.shape[0] > 1000 and u.shape[1] == 3
    for col in range(3):
        assert stats.kstest(u[:, col], "uniform").pvalue > 1e-3
    corr = np.corrcoef(u.T)
    assert np.all(np.abs(corr[np.triu_indices(3, 1)]) < 5 / math.sqrt(len(u)))
    assert len(np.unique(u)) == u.size


def _executed(traj, batch) -> np.ndarray:
    """The action the engine carried out for every row of a request batch (its event log)."""
    out = np.empty(len(batch), dtype=np.int64)
    for q in range(len(batch)):
        ev = traj.events[int(batch.trial[q])]
        rows = ev[
            (ev[:, Col.KIND] == KIND["action"])
            & (ev[:, Col.ROBOT] == batch.robot[q])
            & np.isclose(ev[:, Col.TIME], batch.time[q])
        ]
        assert len(rows) == 1
        out[q] = int(rows[0, Col.ACTION_TAKEN])
    return out


def test_engine_site_fidelity_choices_follow_the_poisson_cdf(cpfa_run):
    _cfg, _sim, traj, rec = cpfa_run
    fid = rec.field("fidelity") & rec.field("has_site")
    p = stats.poisson.cdf(rec.field("density"), rec.field("lambda_sf"))[fid]
    chose = np.concatenate([b.uniforms[:, 0] for b in rec.batches])[fid] < p
    executed = np.concatenate([_executed(traj, b) for b in rec.batches])[fid]
    assert np.array_equal(executed == int(Action.USE_SITE_FIDELITY), chose)
    # ... and the count of site-fidelity choices is what the CDF predicts (z-test).
    z = (chose.sum() - p.sum()) / math.sqrt((p * (1 - p)).sum())
    assert abs(z) < 5
    assert 0.05 < chose.mean() < 0.95


def test_engine_request_fields_are_consistent_with_the_log(cpfa_run):
    _cfg, _sim, traj, rec = cpfa_run
    for batch in rec.batches:
        for q in range(len(batch)):
            b, r, t = int(batch.trial[q]), int(batch.robot[q]), float(batch.time[q])
            ev = traj.events[b]
            mine = ev[(ev[:, Col.ROBOT] == r) & (ev[:, Col.TIME] <= t + 1e-9)]
            assert batch.deposited_by_robot[q] == int((mine[:, Col.KIND] == KIND["deposit"]).sum())
            picks = mine[mine[:, Col.KIND] == KIND["pickup"]]
            assert bool(batch.has_site[q]) == (len(picks) > 0)
            if len(picks):
                last = picks[-1]
                # the site is the robot's own position at the pickup (CPFA-ARGoS), logged with it
                site = last[[Col.PICKUP_SITE_X, Col.PICKUP_SITE_Y]]
                np.testing.assert_allclose((batch.site_x[q], batch.site_y[q]), site, atol=0)
                item = traj.items[b][int(last[Col.PICKUP_ITEM])]
                assert math.hypot(*(item - site)) < traj.robot_radius + 0.3
                assert batch.density[q] == int(last[Col.PICKUP_DENSITY])
                assert batch.since_pickup[q] == pytest.approx(t - last[Col.TIME])
            assert not batch.carrying[q]
            assert math.hypot(batch.x[q], batch.y[q]) <= traj.nest_radius + 1e-9


# --- pheromones -----------------------------------------------------------------------------------------


def _records(lambda_d: float, threshold: float = 0.001, clock: int = 0):
    """A TRIAL record and a CONSTS record with just what the pheromone kernels read."""
    trials = np.zeros(1, dtype=S.TRIAL)
    trials[0]["lambda_d"] = lambda_d
    consts = np.zeros(1, dtype=S.CONSTS)
    consts[0]["pher_thresh"] = threshold
    consts[0]["pher_clock"] = clock
    return trials[0], consts[0]


def _pher(n: int) -> np.ndarray:
    pher = np.zeros((1, n), dtype=S.PHEROMONE)
    pher["t"] = S.EMPTY_SLOT
    pher["t_laid"] = S.EMPTY_SLOT
    return pher


def _lay(pher, slot, x, y, t, clock=0):
    pher[0, slot] = (x, y, t if clock == 0 else math.floor(t), t, 0, 1.0)  # on nest 0's list


def _reference_weight(t_laid: float, t: float, lambda_d: float) -> float:
    # CPFA-ARGoS: stamped with the whole second it was laid in, weight 1 until the next 0.5 s update,
    # then exp(-lambda_d (t_update - stamp)) at the latest update.
    updated = math.floor(t / 0.5 + 1e-9) * 0.5
    return 1.0 if updated <= t_laid + 1e-9 else math.exp(-lambda_d * (updated - math.floor(t_laid)))


@pytest.mark.parametrize("lambda_d", [0.03, 0.1, 1.0, 7.5])
def test_pheromone_lifetime_is_ln1000_over_lambda_d(lambda_d):
    life = math.log(1000) / lambda_d
    tr, c = _records(lambda_d)
    pher = _pher(4)
    _lay(pher, 1, 1.0, -2.0, 5.0)
    assert P.weight(pher[0, 1], 5.0, lambda_d, 0) == 1.0
    assert P.weight(pher[0, 1], 5.0 + life * (1 - 1e-9), lambda_d, 0) > 0.001
    assert P.weight(pher[0, 1], 5.0 + life * (1 + 1e-9), lambda_d, 0) <= 0.001
    # The per-tick decay w <- w exp(-lambda_d dt) is the same function.
    w = 1.0
    for _ in range(100):
        w *= math.exp(-lambda_d * 0.1)
    assert P.weight(pher[0, 1], 15.0, lambda_d, 0) == pytest.approx(w, rel=1e-12)
    # At the nest, one pheromone laid at t=5 is counted until its lifetime and gone a tick later.
    dt = 0.1
    before = P.summary(pher, tr, c, 0, 5.0 + life - dt / 2, 0.0, 0.0, 0)
    after = P.summary(pher, tr, c, 0, 5.0 + life + dt / 2, 0.0, 0.0, 0)
    assert before[0] == 1 and before[1] == pytest.approx(math.sqrt(5.0)) and before[3:] == (1.0, -2.0)
    assert after[0] == 0 and math.isnan(after[1]) and after[2] == 0.0
    assert P.roulette(pher, tr, c, 0, 5.0 + life - dt / 2, 0.99, 0) == 1
    assert P.roulette(pher, tr, c, 0, 5.0 + life + dt / 2, 0.5, 0) == -1


@pytest.mark.parametrize("lambda_d", [0.03, 1.0, 7.5])
def test_reference_pheromone_clock_stamps_whole_seconds_and_updates_every_half_second(lambda_d):
    tr, c = _records(lambda_d, clock=1)
    pher = _pher(2)
    laid = 5.3
    _lay(pher, 0, 1.0, 1.0, laid, clock=1)
    assert pher[0, 0]["t"] == 5.0
    times = np.arange(5.3, 5.3 + math.log(1000) / lambda_d + 3.0, 0.05)
    for t in times:
        assert P.weight(pher[0, 0], t, lambda_d, 1) == pytest.approx(_reference_weight(laid, t, lambda_d))
    assert P.weight(pher[0, 0], 5.45, lambda_d, 1) == 1.0  # until the 5.5 s update
    assert P.weight(pher[0, 0], 5.5, lambda_d, 1) == pytest.approx(math.exp(-0.5 * lambda_d))
    # gone at the first update where the weight is <= 0.001
    gone = [t for t in times if P.summary(pher, tr, c, 0, t, 0.0, 0.0, 0)[0] == 0]
    first_gone = min(gone)
    assert _reference_weight(laid, first_gone, lambda_d) <= 0.001
    assert _reference_weight(laid, first_gone - 0.5, lambda_d) > 0.001


def test_roulette_picks_in_proportion_to_current_weight():
    pher = _pher(6)
    laid = {0: 50.0, 2: 40.0, 3: 10.0, 5: -200.0}  # slot 5 is expired at t = 60
    for slot, t0 in laid.items():
        _lay(pher, slot, slot, 0.0, t0)
    tr, c = _records(0.05)
    t = 60.0
    w = {s: math.exp(-0.05 * (t - t0)) for s, t0 in laid.items() if math.exp(-0.05 * (t - t0)) > 0.001}
    assert sorted(w) == [0, 2, 3]
    n = 20_000
    picks = np.array([P.roulette(pher, tr, c, 0, t, (i + 0.5) / n, 0) for i in range(n)])
    total = sum(w.values())
    for slot in range(6):
        assert (picks == slot).mean() == pytest.approx(w.get(slot, 0.0) / total, abs=2 / n)


@pytest.fixture(scope="module", params=["reference", "continuous"])
def pheromone_run(request):
    """Pheromones laid often (lambda_lp = 0.5) and short-lived (lambda_d = 0.1: 69 s), under each
    controller (each with its decay clock)."""
    cfg = merge(
        paper_cell(6, 8.0, "powerlaw", duration=900.0),
        params={"lambda_lp": 0.5, "lambda_d": 0.1},
        controller=request.param,
    )
    rec = Recorder()
    sim, traj = _run([cfg] * 8, list(range(40, 48)), rec)
    return cfg, sim, traj, rec


def _laid_times(traj, b):
    return traj.events_of(b, "pheromone")[:, Col.TIME]


def _expected_weights(traj, laid: np.ndarray, t: float, lambda_d: float) -> np.ndarray:
    if traj.pheromone_clock == 0:
        return np.exp(-lambda_d * (t - laid))
    return np.array([_reference_weight(t0, t, lambda_d) for t0 in laid])


def test_pheromone_count_at_requests_follows_the_lifetime(pheromone_run):
    cfg, sim, traj, rec = pheromone_run
    lam = cfg.params.lambda_d
    life = math.log(1000) / lam
    near_edge = {"alive": 0, "gone": 0}
    for batch in rec.batches:
        for q in range(len(batch)):
            b, t = int(batch.trial[q]), float(batch.time[q])
            laid = _laid_times(traj, b)
            laid = laid[laid <= t + 1e-9]
            w = _expected_weights(traj, laid, t, lam)
            if np.any(np.abs(w - 0.001) < 1e-9):
                continue
            alive = w > 0.001
            assert batch.pheromone_count[q] == int(alive.sum()), (t, laid)
            ages = t - laid
            near_edge["alive"] += int(np.sum((ages > life - 5) & alive))
            near_edge["gone"] += int(np.sum((ages < life + 5) & ~alive))
            if alive.any():
                assert batch.pheromone_strongest[q] == pytest.approx(w[alive].max())
            else:
                assert batch.pheromone_strongest[q] == 0.0 and batch.pheromone_pick[q] == -1
    # Requests did see pheromones within a few seconds of both sides of their lifetime.
    assert near_edge["alive"] > 5 and near_edge["gone"] > 5
    laid = sum(r.pheromones_laid for r in sim.results())
    assert laid > 60 and all(r.pheromones_dropped == 0 for r in sim.results())
    # And the trajectory reconstructs the same list: present a second before the lifetime, gone after.
    for b in range(traj.n_trials):
        for t0 in _laid_times(traj, b)[:10]:
            before = traj.pheromones_at(b, t0 + life - 1.0)
            after = traj.pheromones_at(b, t0 + life + 1.0)
            assert np.any(
                np.isclose(before[:, 2], _expected_weights(traj, np.array([t0]), t0 + life - 1.0, lam))
            )
            gone = _expected_weights(traj, np.array([t0]), t0 + life + 1.0, lam)
            assert not np.any(np.isclose(after[:, 2], gone, rtol=1e-3, atol=0))


def test_pheromones_are_laid_at_the_pickup_site_only_with_fidelity(pheromone_run):
    _cfg, _sim, traj, _rec = pheromone_run
    for b in range(traj.n_trials):
        ev = traj.events[b]
        for i in np.nonzero(ev[:, Col.KIND] == KIND["pheromone"])[0]:
            robot = ev[i, Col.ROBOT]
            prior = ev[:i][ev[:i, Col.ROBOT] == robot]
            # Laid right after that robot's deposit, at its last pickup's item position.
            assert prior[-1, Col.KIND] == KIND["deposit"] and prior[-1, Col.TIME] == ev[i, Col.TIME]
            pick = prior[prior[:, Col.KIND] == KIND["pickup"]][-1]
            laid_at = ev[i, [Col.PHEROMONE_X, Col.PHEROMONE_Y]]
            np.testing.assert_allclose(laid_at, pick[[Col.PICKUP_SITE_X, Col.PICKUP_SITE_Y]], atol=0)
            # The fidelity flag was set: no give-up between that pickup and this deposit.
            since = prior[prior[:, Col.TIME] >= pick[Col.TIME]]
            assert not np.any(since[:, Col.KIND] == KIND["give_up"])


def test_pheromone_capacity_keeps_the_newest():
    cfg = merge(
        paper_cell(6, 8.0, "powerlaw", duration=600.0),
        params={"lambda_lp": 0.5, "lambda_d": 0.1},
        pheromones={"capacity": 2},
    )
    rec = Recorder()
    sim, traj = _run([cfg] * 3, [1, 2, 3], rec)
    threshold = cfg.pheromones.threshold

    def alive(laid_at: np.ndarray, t: float) -> np.ndarray:
        # under the trial's decay clock (the reference's whole-second stamps and 0.5 s updates)
        return _expected_weights(traj, np.atleast_1d(laid_at), t, 0.1) > threshold

    for b, res in enumerate(sim.results()):
        laid = _laid_times(traj, b)
        # A laying drops an active pheromone when the two before it are both still alive.
        dropped = sum(1 for k in range(2, len(laid)) if alive(laid[k - 2], laid[k])[0])
        assert res.pheromones_laid == len(laid) and res.pheromones_dropped == dropped > 0
    count = rec.field("pheromone_count")
    assert count.max() == 2
    for batch in rec.batches:
        for q in range(len(batch)):
            b, t = int(batch.trial[q]), float(batch.time[q])
            recent = _laid_times(traj, b)
            recent = recent[recent <= t + 1e-9][-2:]
            expected = int(alive(recent, t).sum()) if len(recent) else 0
            assert batch.pheromone_count[q] == expected


def test_trajectory_pheromones_respect_capacity():
    cfg = merge(
        paper_cell(6, 8.0, "powerlaw", duration=600.0),
        params={"lambda_lp": 0.5, "lambda_d": 0.1},
        pheromones={"capacity": 2},
    )
    _sim, traj = _run([cfg], [1], Recorder())
    assert max(len(traj.pheromones_at(0, t)) for t in np.arange(0, 600, 5.0)) <= 2


def test_follow_pheromone_goes_to_an_active_pheromone(pheromone_run):
    _cfg, _sim, traj, _rec = pheromone_run
    preset = paper_cell(6, 8.0, "powerlaw").preset
    followed = 0
    for b in range(traj.n_trials):
        ev = traj.events[b]
        acts = ev[:, Col.KIND] == KIND["action"]
        follows = acts & (ev[:, Col.ACTION_TAKEN] == int(Action.FOLLOW_PHEROMONE))
        for i in np.nonzero(follows)[0]:
            nxt = _next_event(ev, i)
            if nxt is None:
                continue
            active = traj.pheromones_at(b, ev[i, Col.TIME])
            assert nxt[Col.KIND] == KIND["search"] and nxt[Col.SEARCH_INFORMED] == 1.0, "informed search next"
            gap = np.hypot(active[:, 0] - nxt[Col.SEARCH_X], active[:, 1] - nxt[Col.SEARCH_Y]).min()
            if gap > 0.05 and traj.pheromone_clock == 1:
                # A pheromone laid at a site beyond the forage range (a robot picks up where it stands,
                # which may be past the range) is an out-of-range target: the robot's own position
                # replaces it and it searches where it is, at once (BaseController::SetTarget).
                beyond = np.abs(active[:, :2]).max(axis=1) > traj.forage_half[b] + 1e-9
                assert beyond.any() and nxt[Col.TIME] - ev[i, Col.TIME] <= 0.1 + 1e-9
                continue
            assert gap <= (0.05 if traj.pheromone_clock == 1 else preset.safety_distance)
            followed += 1
    assert followed > 30


# --- site fidelity, p_r, p_s ----------------------------------------------------------------------------


def test_site_fidelity_returns_to_the_remembered_site():
    cfg = paper_cell(6, 8.0, "clustered", duration=900.0)
    rec = Recorder(Always(Action.USE_SITE_FIDELITY))
    sim, traj = _run([cfg] * 4, [61, 62, 63, 64], rec)
    preset = cfg.preset
    gaps = []
    for batch in rec.batches:
        for q in np.nonzero(batch.has_site)[0]:
            b, r, t = int(batch.trial[q]), int(batch.robot[q]), float(batch.time[q])
            ev = traj.events[b]
            mine = (ev[:, Col.ROBOT] == r) & np.isclose(ev[:, Col.TIME], t)
            acted = (ev[:, Col.KIND] == KIND["action"]) & mine
            i = np.nonzero(acted)[0]
            assert len(i) == 1 and ev[i[0], Col.ACTION_TAKEN] == int(Action.USE_SITE_FIDELITY)
            nxt = _next_event(ev, i[0])
            if nxt is None:
                continue  # the trial ended on the way
            # Informed search begins at the remembered site, with nothing in between ...
            assert nxt[Col.KIND] == KIND["search"] and nxt[Col.SEARCH_INFORMED] == 1.0
            gap = math.hypot(nxt[Col.SEARCH_X] - batch.site_x[q], nxt[Col.SEARCH_Y] - batch.site_y[q])
            forage = traj.forage_half[b]
            if max(abs(batch.site_x[q]), abs(batch.site_y[q])) <= forage:
                gaps.append(gap)
            else:
                # ... unless the site (the robot's position at pickup) lies just outside the forage
                # range: then CPFA-ARGoS's SetTarget puts the target where the robot stands, in the nest.
                assert math.hypot(nxt[Col.SEARCH_X], nxt[Col.SEARCH_Y]) <= preset.nest_radius + 0.2
    gaps = np.array(gaps)
    assert len(gaps) > 50
    # the reference controller starts its search within 0.05 m of its target
    assert gaps.max() < 0.05
    # Site fidelity without a site (a give-up before any pickup) is infeasible and counted.
    no_site = int((~rec.field("has_site")).sum())
    assert sum(r.infeasible for r in sim.results()) == no_site


def test_p_r_one_gives_up_at_the_first_check():
    cfg = merge(paper_cell(6, 8.0, "random", duration=900.0), params={"p_r": 1.0})
    _sim, traj = _run([cfg] * 8, list(range(71, 79)), CPFAPolicy(), record_every=5)
    preset = cfg.preset
    # a robot this far from every other cannot be pushed off its step target within the 0.5 s
    alone = 2 * preset.radius + 2 * (preset.linear_speed + preset.angular_speed * preset.radius) * 0.5
    searches = {0.0: 0, 1.0: 0}
    for b in range(traj.n_trials):
        ev = traj.events[b]
        for i in np.nonzero(ev[:, Col.KIND] == KIND["search"])[0]:
            nxt = _next_event(ev, i)
            if nxt is None:
                continue
            delay = nxt[Col.TIME] - ev[i, Col.TIME]
            assert nxt[Col.KIND] in (KIND["give_up"], KIND["pickup"]), LOG_KINDS[int(nxt[Col.KIND])]
            if nxt[Col.KIND] == KIND["give_up"]:
                assert nxt[Col.GIVE_UP_BY_DECISION] == 0.0  # a p_r give-up, not a RETURN_FOR_INFO
            if ev[i, Col.SEARCH_INFORMED] == 0.0:
                # Uninformed searches start on a check, and the next check, 0.5 s later, finds the robot
                # within 0.224 m of its 0.08 m step: it gives up there, unless another robot has pushed
                # it off its step
                frame = int(round(ev[i, Col.TIME] / (traj.dt * traj.record_every)))
                xy = traj.poses[frame, b, : traj.robots[b], :2].astype(np.float64)
                gap = np.hypot(*(xy - xy[int(ev[i, Col.ROBOT])]).T)
                gap[int(ev[i, Col.ROBOT])] = np.inf
                if gap.min() > alone:
                    assert delay == pytest.approx(0.5, abs=1e-9)
                    searches[0.0] += 1
            else:
                # Informed ones start on arrival, between checks.
                assert -1e-9 <= delay <= 0.5 + traj.dt + 1e-9
                searches[1.0] += 1
    assert searches[0.0] > 100 and searches[1.0] > 2


def test_p_s_zero_never_starts_an_uninformed_search():
    cfg = merge(paper_cell(6, 8.0, "powerlaw", duration=600.0), params={"p_s": 0.0})
    control = merge(cfg, params={"p_s": 0.5})
    sim, traj = _run([cfg] * 3 + [control], [81, 82, 83, 84], CPFAPolicy())
    for b in range(3):
        assert len(traj.events_of(b, "search")) == 0
        assert len(traj.events_of(b, "pickup")) == 0 and sim.results()[b].deposited == 0
        # The robots did travel: DEPARTING the whole time, out to the edges and back out.
        assert np.all(traj.robot_state[:, b, :6] == 0)
        assert np.abs(traj.poses[:, b, :6, :2]).max() > 3.0
    assert len(traj.events_of(3, "search")) > 20 and sim.results()[3].deposited > 0
