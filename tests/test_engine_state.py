"""The named engine state: a batch's arrays as one state.Batch, and the event log read by column name.

The log's columns by name (codes.LogColumn) must read what its rows have always held, the layout that saved
trajectories keep (engine.trajectory): this pins the positions, and checks the named columns of logged rows
against what the engine hands a policy at the same instant."""

from __future__ import annotations

import numpy as np

from llmforage.config import paper_cell
from llmforage.engine import state as S
from llmforage.engine.codes import Event, LogColumn, LogKind
from llmforage.engine.sim import Simulation
from llmforage.policies.cpfa import CPFAPolicy


def test_log_columns_keep_the_saved_layout():
    assert [(c.name, int(c)) for c in LogColumn] == [
        ("TIME", 0), ("ROBOT", 1), ("KIND", 2), ("A", 3), ("B", 4), ("C", 5), ("D", 6),
    ]  # fmt: skip
    assert S.LOG_FIELDS == 7
    assert tuple(range(7)) == (S.COL_TIME, S.COL_ROBOT, S.COL_KIND, S.COL_A, S.COL_B, S.COL_C, S.COL_D)
    by_kind = {
        (LogColumn.PICKUP_ITEM, LogColumn.PICKUP_DENSITY, LogColumn.PICKUP_SITE_X, LogColumn.PICKUP_SITE_Y),
        (LogColumn.DEPOSIT_TOTAL, LogColumn.DEPOSIT_X, LogColumn.DEPOSIT_Y),
        (LogColumn.PHEROMONE_X, LogColumn.PHEROMONE_Y, LogColumn.PHEROMONE_STAMP),
        (LogColumn.REQUEST_EVENT, LogColumn.REQUEST_X, LogColumn.REQUEST_Y),
        (LogColumn.ACTION_TAKEN, LogColumn.ACTION_EVENT, LogColumn.ACTION_SLOT),
        (LogColumn.GIVE_UP_BY_DECISION, LogColumn.GIVE_UP_X, LogColumn.GIVE_UP_Y),
        (LogColumn.SEARCH_INFORMED, LogColumn.SEARCH_X, LogColumn.SEARCH_Y),
    }
    # every kind's payload starts at column 3 (A) and runs on in order
    assert all(cols == tuple(range(3, 3 + len(cols))) for cols in by_kind)


def test_the_simulation_attributes_are_the_batch_fields():
    cfg = paper_cell(6, 8.0, "powerlaw", duration=5.0)
    sim = Simulation([cfg] * 2, [1, 2], log_events=True)
    assert isinstance(sim.batch, S.Batch)
    for name in S.Batch._fields:
        if name not in ("record_every", "log"):
            assert getattr(sim, name) is getattr(sim.batch, name), name
    assert (sim.batch.record_every, sim.batch.log) == (0, True)
    grown = np.zeros((2, 2 * sim.ev.shape[1], S.LOG_FIELDS))
    sim.ev = grown
    assert sim.batch.ev is grown and sim.ev is grown


def test_a_deposit_read_by_name_is_the_request_it_raised():
    """A post-deposit request is raised by the deposit of the same robot at the same instant, where the
    robot stands: the deposit row's TIME, ROBOT, DEPOSIT_X/Y are the request's, DEPOSIT_TOTAL counts the
    trial's deposits, and the request row's REQUEST_EVENT is its event; a PICKUP_ITEM is an item gone."""
    cfg = paper_cell(6, 8.0, "powerlaw", duration=400.0)
    sim = Simulation([cfg] * 2, [5, 6], log_events=True)
    policy = CPFAPolicy()
    checked = 0
    while not sim.done:
        batch = sim.advance()
        for q in np.nonzero(batch.event == int(Event.POST_DEPOSIT_DECISION))[0]:
            b, r, t = int(batch.trial[q]), int(batch.robot[q]), float(batch.time[q])
            ev = sim.ev[b, : sim.ev_n[b]]
            deposits = ev[ev[:, LogColumn.KIND] == LogKind.DEPOSIT]
            (i,) = np.flatnonzero((deposits[:, LogColumn.ROBOT] == r) & (deposits[:, LogColumn.TIME] == t))
            row = deposits[i]
            assert (row[LogColumn.DEPOSIT_X], row[LogColumn.DEPOSIT_Y]) == (batch.x[q], batch.y[q])
            assert row[LogColumn.DEPOSIT_TOTAL] == i + 1  # the trial's deposits so far, in log order
            mine = deposits[deposits[:, LogColumn.ROBOT] == r]
            assert len(mine) == batch.deposited_by_robot[q]
            asked = ev[(ev[:, LogColumn.KIND] == LogKind.REQUEST) & (ev[:, LogColumn.ROBOT] == r)]
            assert asked[-1, LogColumn.TIME] == t
            assert asked[-1, LogColumn.REQUEST_EVENT] == int(Event.POST_DEPOSIT_DECISION)
            checked += 1
        if len(batch):
            sim.apply(batch, policy.decide(batch))
    assert checked >= 10
    for b, result in enumerate(sim.results()):
        ev = sim.ev[b, : sim.ev_n[b]]
        deposits = ev[ev[:, LogColumn.KIND] == LogKind.DEPOSIT]
        assert len(deposits) == result.deposited == int(deposits[-1, LogColumn.DEPOSIT_TOTAL])
        picked = ev[ev[:, LogColumn.KIND] == LogKind.PICKUP, LogColumn.PICKUP_ITEM].astype(np.int64)
        assert np.all(sim.ialive[b, picked] == 0) and len(np.unique(picked)) == len(picked)
