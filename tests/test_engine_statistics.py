"""Whole-run statistics: results do not depend materially on the tick (spec/cpfa.md "Tick"), and the
CPFA-ARGoS CPFAExample foot-bot setup forages (config.footbot_example).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from llmforage.config import ArenaConfig, ResourceConfig, SimConfig, TrialConfig, footbot_example, merge
from llmforage.engine.sim import Simulation
from llmforage.policies.cpfa import CPFAPolicy

# Not saturating: 4 robots collect about a third of 256 random items in 600 s.
TICK_CELL = SimConfig(
    arena=ArenaConfig(size=10.0),
    resources=ResourceConfig(count=256, distribution="random"),
    trial=TrialConfig(robots=4, duration=600.0),
)
TRIALS = 40


def _deposits(cfg: SimConfig, seeds: list[int]) -> np.ndarray:
    results = Simulation([cfg] * len(seeds), seeds).run(CPFAPolicy())
    return np.array([r.deposited for r in results], dtype=float)


@pytest.mark.slow
def test_mean_deposits_do_not_depend_on_the_tick():
    seeds = list(range(9000, 9000 + TRIALS))
    coarse = _deposits(merge(TICK_CELL, trial={"tick": 0.1}), seeds)
    fine = _deposits(merge(TICK_CELL, trial={"tick": 1 / 32}), [s + 1000 for s in seeds])
    assert 0.1 * 256 < coarse.mean() < 0.8 * 256, "the comparison needs a non-saturating cell"
    se = math.sqrt(coarse.var(ddof=1) / TRIALS + fine.var(ddof=1) / TRIALS)
    assert abs(coarse.mean() - fine.mean()) < 4 * se, (coarse.mean(), fine.mean(), se)
    # The spread agrees too (within a factor that 40 trials cannot tell apart from 1).
    assert 0.5 < coarse.std(ddof=1) / fine.std(ddof=1) < 2.0


@pytest.mark.slow
@pytest.mark.parametrize("duration", [1800.0, 3600.0])
def test_footbot_cpfa_example_forages(duration):
    cfg = footbot_example(duration=duration)
    deposits = _deposits(cfg, list(range(10)))
    assert np.all(deposits > 0), deposits
    assert np.all(deposits <= 256)
    # More time, more food: a 3600 s trial beats what any 1800 s trial needs to be non-trivial.
    assert deposits.mean() > (100 if duration == 3600.0 else 50)
