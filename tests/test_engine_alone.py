"""A robot that nobody can reach in a tick takes the whole tick in one go (engine.bodies, "alone"); the
others go through it span by span, from one controller instant to the next.  That is only the same tick
if the movement layer (engine.motion_reference.integrate) gives the same robot whether a tick is cut into
spans or not: checked here on robots of a real trial, in every state they reach."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from llmforage.config import TrialConfig, paper_cell
from llmforage.engine.motion_reference import integrate
from llmforage.engine.sim import Simulation
from llmforage.policies.cpfa import CPFAPolicy


@numba.njit
def _integrate(rb, trials, consts, pcs, npc, spans):
    for i in range(rb.shape[0]):
        for s in spans:
            integrate(rb[i], trials[0], consts[0], s, pcs, npc, i)


#: fields that say where a robot is and what its movement layer is doing
FIELDS = ("x", "y", "th", "state", "phase", "phase_left", "phase_el", "stack", "cmd_kind", "lag_left",
          "survey_n", "idle", "tx", "ty", "t_state", "path")  # fmt: skip


@pytest.mark.parametrize("tick", [0.1, 0.25])
def test_a_tick_in_one_go_is_the_tick_in_spans(tick):
    cfg = paper_cell(6, 8.0, "powerlaw").model_copy(
        update={"trial": TrialConfig(robots=6, duration=240.0, tick=tick)}
    )
    sim = Simulation(cfg, [3])
    policy = CPFAPolicy()
    q = float(sim.consts[0]["q"])
    seen_states = set()
    compared = 0
    for until in np.arange(2.0, 240.0, 2.3):
        while True:  # the trial up to `until`, answering its decision requests
            batch = sim.advance(until=float(until))
            if not len(batch):
                break
            sim.apply(batch, policy.decide(batch))
        t0 = float(sim.tick[0]) * sim.dt
        # the tick's controller instants cut it into spans
        cuts = [t0] + [k * q for k in range(int(np.ceil(t0 / q - 1e-6)), int(t0 / q + tick / q) + 2)
                       if t0 < k * q < t0 + tick - 1e-9] + [t0 + tick]  # fmt: skip
        spans = np.diff(np.array(cuts))
        assert len(spans) >= 2
        whole = sim.robots[0].copy()
        split = sim.robots[0].copy()
        room = 2 * int(np.ceil(tick / q)) + 8
        for rb, pieces in ((whole, np.array([tick])), (split, spans)):
            _integrate(rb, sim.trials[:1], sim.consts, np.zeros((6, room, 4)), np.zeros(6, np.int64), pieces)
        for f in FIELDS:
            np.testing.assert_allclose(split[f], whole[f], rtol=0, atol=1e-9, err_msg=f"{f} at t = {t0}")
        seen_states |= set(whole["state"].tolist())
        compared += 1
    assert compared > 100
    assert len(seen_states) >= 4, seen_states  # departing/searching/returning/surveying and the like
