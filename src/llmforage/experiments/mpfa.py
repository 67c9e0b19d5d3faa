"""Agreement with the MPFA reference (docs/mpfa.md, "Agreement with the reference"): its experiment, 24
foot-bots on 10 x 10 m with 384 targets, run in the engine for the CPFA, the static MPFA and the dynamic
MPFA, with each variant's own GA-tuned parameters for each distribution, next to the minutes to 338 of 384
recorded in the reference's repository (data/mpfa_reference.json, docs/data.md).

``config.presets.mpfa_config`` builds a case as the reference's experiment files set it up (docs/mpfa.md,
"The MPFA controller"); ``reference_comparison`` runs fresh seeds of every case and lays the minutes to 338
next to the recorded ones, with a pass at a mean within +-15 %.
"""

from __future__ import annotations

import math
import time
from typing import Any

from llmforage.config.presets import MPFA_VARIANTS, mpfa_config, mpfa_reference
from llmforage.engine.sim import Simulation
from llmforage.experiments.analysis import mean_sd
from llmforage.policies.cpfa import CPFAPolicy

VARIANTS = MPFA_VARIANTS
DISTRIBUTIONS = ("random", "clustered", "powerlaw")
#: A case's mean passes within this relative distance of the recorded mean.
TOLERANCE = 0.15


def run_case(variant: str, distribution: str, seeds: list[int], duration: float = 2400.0) -> dict[str, Any]:
    """The engine's minutes to 338 of 384 for ``seeds`` (None where a trial did not get there)."""
    cfg = mpfa_config(variant, distribution, duration)
    sim = Simulation([cfg] * len(seeds), list(seeds))
    started = time.perf_counter()
    results = sim.run(CPFAPolicy())
    wall = time.perf_counter() - started
    minutes = [None if r.goal_time is None else r.goal_time / 60.0 for r in results]
    return {
        "seeds": list(seeds),
        "minutes": minutes,
        "deposits": [r.deposited for r in results],
        "deposits_by_nest": [r.nest["deposits_by_nest"] for r in results],
        "pheromones_dropped": sum(r.pheromones_dropped for r in results),
        "wall_s": wall,
    }


def reference_comparison(
    seeds: list[int], variants: tuple[str, ...] = VARIANTS, distributions: tuple[str, ...] = DISTRIBUTIONS,
    duration: float = 2400.0,
) -> list[dict[str, Any]]:  # fmt: skip
    """Every case: ours (per seed, mean, sd) next to the recorded minutes (n, mean, sd), the ratio of the
    means and whether it is within +-15 %."""
    data = mpfa_reference()["variants"]
    rows = []
    for variant in variants:
        for distribution in distributions:
            ours = run_case(variant, distribution, seeds, duration)
            reached = [m for m in ours["minutes"] if m is not None]
            recorded = data[variant][distribution]["minutes"]
            mean, sd = mean_sd(reached)
            rec_mean, rec_sd = mean_sd(recorded)
            ratio = mean / rec_mean if reached else math.nan
            rows.append(
                {
                    "variant": variant,
                    "distribution": distribution,
                    "ours": ours,
                    "ours_mean": mean,
                    "ours_sd": sd,
                    "ours_not_reached": len(ours["minutes"]) - len(reached),
                    "recorded_n": len(recorded),
                    "recorded_mean": rec_mean,
                    "recorded_sd": rec_sd,
                    "ratio": ratio,
                    "passed": bool(reached)
                    and len(reached) == len(ours["minutes"])
                    and abs(ratio - 1.0) <= TOLERANCE,
                }
            )
    return rows


__all__ = ["DISTRIBUTIONS", "VARIANTS", "reference_comparison", "run_case"]
