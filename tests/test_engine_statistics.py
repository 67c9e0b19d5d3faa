"""Whole-run statistics: results do not depend materially on the tick (spec/cpfa.md "Tick"), for either
controller, and the foot-bot preset forages like CPFA-ARGoS (llmforage.experiments.fidelity: the published
CPFAExample deposit counts and the reference controller's measured behaviour profile).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from llmforage.config import ArenaConfig, ResourceConfig, SimConfig, TrialConfig, merge
from llmforage.engine.sim import Simulation
from llmforage.experiments.fidelity import fidelity_report
from llmforage.policies.cpfa import CPFAPolicy

# Not saturating: 4 robots collect a fraction of 256 random items in 600 s.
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
@pytest.mark.parametrize(("controller", "fine"), [("reference", 1 / 16), ("continuous", 1 / 32)])
def test_mean_deposits_do_not_depend_on_the_tick(controller, fine):
    cell = merge(TICK_CELL, controller=controller)
    seeds = list(range(9000, 9000 + TRIALS))
    coarse = _deposits(merge(cell, trial={"tick": 0.1}), seeds)
    fine_run = _deposits(merge(cell, trial={"tick": fine}), [s + 1000 for s in seeds])
    assert 0.05 * 256 < coarse.mean() < 0.8 * 256, "the comparison needs a non-saturating cell"
    se = math.sqrt(coarse.var(ddof=1) / TRIALS + fine_run.var(ddof=1) / TRIALS)
    assert abs(coarse.mean() - fine_run.mean()) < 4 * se, (coarse.mean(), fine_run.mean(), se)
    # The spread agrees too (within a factor that 40 trials cannot tell apart from 1).
    assert 0.5 < coarse.std(ddof=1) / fine_run.std(ddof=1) < 2.0


@pytest.mark.slow
def test_footbot_forages_like_cpfa_argos():
    # Fresh seeds (the benchmark uses 1-10): deposits at 30 and 60 min within 15 % of the published
    # CPFA-ARGoS means, and the behaviour profile within the fidelity tolerances of the measured one.
    report = fidelity_report(list(range(201, 211)))
    failed = {
        **{k: v for k, v in report["deposits"].items() if not v["within_15pct"]},
        **{
            f"{dist}.{k}": v
            for dist, rows in report["profile"].items()
            for k, v in rows.items()
            if v.get("ok") is False
        },
    }
    assert report["all_within_tolerance"], failed
