"""Run a set of trials of one configuration under one policy: the one loop plus seeds and bookkeeping.

Trial i of a run with base seed s has seed s + i, so two policies run with the same base seed face the
same layouts and robot streams (paper Sec. 5: "trials draw from seed lists").  An unseeded run draws its
base seed from fresh entropy and records it.

A run that is stopped -- Ctrl-C, SIGTERM (:func:`terminate_on_sigterm`), or an LLM policy's circuit
breaker -- raises :class:`RunInterrupted` carrying the partial result: every trial's counts at the
simulated time reached, marked ``interrupted``, so what was paid for is not lost.
"""

from __future__ import annotations

import contextlib
import signal
import statistics
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from llmforage.config.models import SimConfig, draw_seed
from llmforage.engine.sim import Simulation, TrialResult
from llmforage.engine.trajectory import Trajectory
from llmforage.policies import uses_starvation


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C's KeyboardInterrupt."""


@contextlib.contextmanager
def terminate_on_sigterm() -> Iterator[None]:
    """While inside, SIGTERM raises :class:`Terminated` (so a run can save what it has), then the old
    handler is back.  Outside the main thread, where signals cannot be handled, it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def raise_terminated(signum: int, _frame: object) -> None:
        raise Terminated(f"signal {signal.Signals(signum).name}")

    previous = signal.signal(signal.SIGTERM, raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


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

    def summary(self) -> dict[str, Any]:
        """Deposits per trial: n, mean, sd, min, max; with several nests ``deposits_by_nest_mean`` (per nest,
        in nest order); with ``trial.goal_fraction``, ``goal``: the deposits that make it, in how many trials
        they were reached, and when (mean, min, max over those trials; None where none reached it)."""
        d = self.deposited
        out: dict[str, Any] = {
            "n": len(d),
            "mean": float(statistics.fmean(d)),
            "sd": float(statistics.stdev(d)) if len(d) > 1 else 0.0,
            "min": int(min(d)),
            "max": int(max(d)),
        }
        if self.config.nests.count > 1:
            by_nest = [t.nest["deposits_by_nest"] for t in self.trials]
            out["deposits_by_nest_mean"] = [float(statistics.fmean(n)) for n in zip(*by_nest, strict=True)]
        fraction = self.config.trial.goal_fraction
        if fraction is not None:
            items = max(t.deposited + t.remaining + t.carried for t in self.trials)
            times = [t.goal_time for t in self.trials if t.goal_time is not None]
            out["goal"] = {
                "fraction": fraction,
                "deposits": self.config.trial.goal_deposits(items),
                "reached": len(times),
                "time_mean": float(statistics.fmean(times)) if times else None,
                "time_min": min(times) if times else None,
                "time_max": max(times) if times else None,
            }
        return out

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


class RunInterrupted(BaseException):
    """A run stopped before its end; ``partial`` holds every trial's counts so far, ``cause`` why.

    A BaseException, like the KeyboardInterrupt it often stands for, so no ``except Exception`` on the
    way up swallows a user's Ctrl-C."""

    def __init__(self, cause: BaseException, partial: RunResult) -> None:
        super().__init__(str(cause) or type(cause).__name__)
        self.cause = cause
        self.partial = partial

    @property
    def reason(self) -> str:
        return interruption_reason(self.cause)


def interruption_reason(cause: BaseException) -> str:
    """``SIGTERM``, ``SIGINT`` or the exception's name (``CircuitOpenError``)."""
    if isinstance(cause, Terminated):
        return "SIGTERM"
    if isinstance(cause, KeyboardInterrupt):
        return "SIGINT"
    return type(cause).__name__


def prepare_config(cfg: SimConfig, policy: object) -> SimConfig:
    """LLM-Foraging's starvation event replaces p_r; the CPFA keeps p_r (docs/llm-foraging.md, "Three
    decision points")."""
    return cfg.with_starvation(uses_starvation(policy))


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
    try:
        results = sim.run(policy, progress=progress)
    except Exception as error:
        from llmforage.llm.base import CircuitOpenError

        if not isinstance(error, CircuitOpenError):
            raise
        raise RunInterrupted(error, _partial(sim, cfg, policy, base_seed, started, error)) from error
    except KeyboardInterrupt as interrupt:
        raise RunInterrupted(interrupt, _partial(sim, cfg, policy, base_seed, started, interrupt)) from None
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


def _partial(
    sim: Simulation, cfg: SimConfig, policy: object, base_seed: int, started: float, cause: BaseException
) -> RunResult:
    """The counts every trial had when the run stopped (no trajectory or profile: they would be cut)."""
    reached = float(sim.tick.min()) * sim.dt
    return RunResult(
        config=cfg,
        policy=getattr(policy, "name", type(policy).__name__),
        base_seed=int(base_seed),
        trials=sim.results(),
        wall_time_s=time.perf_counter() - started,
        llm=policy.metrics() if hasattr(policy, "metrics") else None,
        extra={
            "interrupted": {
                "reason": interruption_reason(cause),
                "message": str(cause) or type(cause).__name__,
                "sim_time_reached_s": reached,
                "duration_s": cfg.trial.duration,
            }
        },
    )
