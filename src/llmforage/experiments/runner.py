"""Run a set of trials of one configuration under one policy: the one loop plus seeds and bookkeeping.

Trial i of a run with base seed s has seed s + i, so two policies run with the same base seed face the
same layouts and robot streams (paper Sec. 5: "trials draw from seed lists").  An unseeded run draws its
base seed from fresh entropy and records it.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from llmforage.config.models import DecisionConfig, SimConfig
from llmforage.engine.sim import Simulation, TrialResult
from llmforage.engine.trajectory import Trajectory
from llmforage.policies import uses_starvation


def draw_seed() -> int:
    return int(np.random.SeedSequence().entropy % (2**62))


def trial_seeds(base_seed: int, trials: int) -> list[int]:
    return [int(base_seed) + i for i in range(trials)]


@dataclass
class RunResult:
    config: SimConfig
    policy: str
    base_seed: int
    trials: list[TrialResult]
    wall_time_s: float
    llm: dict[str, Any] | None = None
    trajectory: Trajectory | None = None
    profile: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def deposited(self) -> list[int]:
        return [t.deposited for t in self.trials]

    def summary(self) -> dict[str, float]:
        d = self.deposited
        return {
            "n": len(d),
            "mean": float(statistics.fmean(d)),
            "sd": float(statistics.stdev(d)) if len(d) > 1 else 0.0,
            "min": int(min(d)),
            "max": int(max(d)),
        }

    def as_dict(self) -> dict[str, Any]:
        out = {
            "policy": self.policy,
            "config": self.config.model_dump(mode="json"),
            "config_hash": self.config.config_hash(),
            "label": self.config.label(),
            "base_seed": self.base_seed,
            "trials": [t.as_dict() for t in self.trials],
            "summary": self.summary(),
            "wall_time_s": self.wall_time_s,
        }
        if self.llm is not None:
            out["llm"] = self.llm
        if self.profile is not None:
            out["profile"] = self.profile
        out.update(self.extra)
        return out


def prepare_config(cfg: SimConfig, policy: object) -> SimConfig:
    """LLM-Foraging's starvation event replaces p_r; the CPFA keeps p_r (spec/llm-foraging.md)."""
    starvation = uses_starvation(policy)
    if cfg.decisions.starvation == starvation:
        return cfg
    dec = DecisionConfig(**{**cfg.decisions.model_dump(), "starvation": starvation})
    return cfg.model_copy(update={"decisions": dec})


def run_trials(
    cfg: SimConfig,
    policy: object,
    trials: int,
    base_seed: int | None = None,
    record_every: int = 0,
    progress: Callable[[float], None] | None = None,
    profile: bool = False,
) -> RunResult:
    """All trials as one batch: trials run in parallel over cores; LLM calls of all trials go out together.
    With ``profile``, the result carries the behaviour profile (engine.profile) of the batch."""
    if base_seed is None:
        base_seed = draw_seed()
    cfg = prepare_config(cfg, policy)
    seeds = trial_seeds(base_seed, trials)
    started = time.perf_counter()
    sim = Simulation([cfg] * trials, seeds, record_every=record_every)
    results = sim.run(policy, progress=progress)
    wall = time.perf_counter() - started
    metrics = policy.run_metrics() if hasattr(policy, "run_metrics") else None
    return RunResult(
        config=cfg,
        policy=getattr(policy, "name", type(policy).__name__),
        base_seed=int(base_seed),
        trials=results,
        wall_time_s=wall,
        llm=metrics,
        trajectory=sim.trajectory() if record_every > 0 else None,
        profile=sim.profile() if profile else None,
    )
