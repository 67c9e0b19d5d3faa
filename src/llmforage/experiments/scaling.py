"""The scaling curve of the MPFA (docs/mpfa.md, "Swarms"): deposits per robot per minute against team size
at the MPFA experiment's density (0.24 robots and 3.84 items per m^2, a depot per 6 robots), for the CPFA
with its one nest, static nests and dynamic depots, each with its reference parameters
(config.presets.mpfa_swarm).  A bigger team gets a bigger arena: with one nest its robots travel ever
farther; with a depot per few robots each depot's neighbourhood stays the same.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from llmforage.config.models import draw_seed
from llmforage.config.presets import MPFA_VARIANTS, mpfa_swarm
from llmforage.engine.sim import Simulation
from llmforage.experiments.analysis import mean_sd
from llmforage.policies.cpfa import CPFAPolicy

DEFAULT_SIZES = (6, 24, 96, 384, 1536, 10_000)
DEFAULT_DURATION = 600.0
#: The team size the curve is read against: the reference's own experiment.
REFERENCE_SIZE = 24


def trials_for(robots: int, trials: int) -> int:
    """Trials of a team size: ``trials`` up to 1,000 robots, one above (a trial of thousands of robots
    averages over thousands of them)."""
    return trials if robots <= 1_000 else 1


def scaling_curve(
    sizes: list[int] | tuple[int, ...] = DEFAULT_SIZES,
    variants: tuple[str, ...] = MPFA_VARIANTS,
    trials: int = 3,
    base_seed: int | None = None,
    duration: float = DEFAULT_DURATION,
    distribution: str = "random",
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Per variant and team size: deposits (every trial) and deposits per robot per minute (mean, sd); per
    variant the ratio of the largest team's rate to the 24-robot rate.  Trial i of every point has seed
    base_seed + i."""
    sizes = [int(n) for n in sizes]
    if not sizes or len(set(sizes)) != len(sizes):
        raise ValueError(f"team sizes must be distinct and at least one: {sizes}")
    for v in variants:
        if v not in MPFA_VARIANTS:
            raise ValueError(f"variant = {v!r}; allowed: {', '.join(MPFA_VARIANTS)}")
    base_seed = draw_seed() if base_seed is None else int(base_seed)
    curves: dict[str, list[dict[str, Any]]] = {}
    started = time.perf_counter()
    for variant in variants:
        points = []
        for n in sizes:
            cfg = mpfa_swarm(n, variant, distribution, duration)
            k = trials_for(n, trials)
            seeds = [base_seed + i for i in range(k)]
            t0 = time.perf_counter()
            sim = Simulation([cfg] * k, seeds)
            t1 = time.perf_counter()
            results = sim.run(CPFAPolicy())
            wall = time.perf_counter() - t1
            rates = [r.deposited / n / (duration / 60.0) for r in results]
            mean, sd = mean_sd(rates)
            points.append(
                {
                    "robots": n,
                    "arena_m": cfg.arena.size,
                    "items": cfg.resources.count,
                    "nests": cfg.nests.count,
                    "seeds": seeds,
                    "deposits": [r.deposited for r in results],
                    "per_robot_per_min_mean": mean,
                    "per_robot_per_min_sd": sd,
                    "nests_used": [sum(1 for d in r.nest["deposits_by_nest"] if d) for r in results],
                    "build_s": t1 - t0,
                    "wall_s": wall,
                    "robot_s_per_wall_s": n * k * duration / wall if wall > 0 else None,
                }
            )
            if progress is not None:
                progress(f"{variant} {n} robots: {mean:.3f} deposits per robot per minute")
        curves[variant] = points
    ratios = {}
    if REFERENCE_SIZE in sizes and len(sizes) > 1:
        largest = max(sizes)
        for variant, points in curves.items():
            at = {p["robots"]: p["per_robot_per_min_mean"] for p in points}
            ratios[variant] = at[largest] / at[REFERENCE_SIZE] if at[REFERENCE_SIZE] > 0 else None
    probe = mpfa_swarm(sizes[0], variants[0], distribution, duration)
    return {
        "what": "scaling curve: deposits per robot per minute vs team size at constant density",
        "setup": {
            "robot": probe.robot,
            "robots_per_m2": 0.24,
            "items_per_robot": 16,
            "robots_per_depot": 6,
            "distribution": distribution,
            "duration_s": duration,
            "tick_s": probe.trial.tick,
            "mechanics": probe.mechanics.model_dump(mode="json"),
        },
        "base_seed": base_seed,
        "trials": trials,
        "sizes": sizes,
        "curves": curves,
        "largest_vs_24": ratios,
        "wall_s": time.perf_counter() - started,
    }


__all__ = ["DEFAULT_DURATION", "DEFAULT_SIZES", "scaling_curve", "trials_for"]
