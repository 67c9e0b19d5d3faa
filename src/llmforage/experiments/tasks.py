"""A sweep's unit of work: a batch of trials of one cell and one policy, run in one engine batch.

``execute(task)`` is what every executor runs (inline, in a worker process, or as a Ray task): it builds
the policy from its spec, runs the trials as one :class:`~llmforage.engine.sim.Simulation` batch, and
returns a :class:`TaskResult` holding everything the results store keeps for them.  It never raises: a
failure becomes a failed result carrying its traceback, so a sweep records it and goes on -- except that
an LLM policy whose circuit breaker opened (its endpoint stopped answering) marks its result ``stop``, and
the sweep stops rather than fill the store with CPFA fallbacks.  A task holds plain data only (JSON-ready),
so it pickles to any process or machine.
"""

from __future__ import annotations

import contextlib
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from llmforage import policies
from llmforage.config import SimConfig
from llmforage.engine.codes import LogColumn, LogKind
from llmforage.engine.profile import trial_profile
from llmforage.engine.sim import Simulation
from llmforage.experiments.runner import prepare_config

#: Deposit times are stored to this resolution (s): the report's curves and times-to-x % need no finer.
TIME_RESOLUTION = 0.1


@dataclass(frozen=True)
class Task:
    task: str  # "<cell>:<policy>:<first seed>"
    cell: int
    policy: str
    policy_spec: dict[str, Any]  # config.experiment policy model, dumped
    config_json: str  # the cell's SimConfig with this policy's CPFA parameters
    seeds: tuple[int, ...]
    cached_answers: dict[str, dict[str, Any]] = field(default_factory=dict)
    journal: str | None = None  # where an LLM policy appends its new answers as they arrive
    numba_threads: int | None = None  # set in worker processes: one thread each, the workers fill the cores


@dataclass
class TaskResult:
    task: str
    cell: int
    policy: str
    seeds: tuple[int, ...]
    status: str  # "ok" | "failed"
    wall_s: float
    trials: list[dict[str, Any]] = field(default_factory=list)
    error: str | None = None
    llm_metrics: dict[str, Any] | None = None
    new_answers: list[tuple[str, str, int, dict[str, Any]]] = field(default_factory=list)
    stop: str | None = None  # why the whole sweep must stop (an LLM endpoint that stopped answering)


def build_policy(spec: dict[str, Any], task: Task):
    """The policy a spec describes (the one registry, llmforage.policies); a policy that caches its
    answers (LLM-Foraging) gets the task's answer cache."""
    policy = policies.build(spec, threads=task.numba_threads)
    if hasattr(policy, "fingerprint") and hasattr(policy, "cache"):
        from llmforage.llm.cache import AnswerCache

        policy.cache = AnswerCache(policy.fingerprint(), task.cached_answers, task.journal)
    return policy


def _trial_row(sim: Simulation, b: int, seconds: float) -> dict[str, Any]:
    cfg = sim.configs[b]
    result = sim.results()[b]
    events = sim.ev[b, : min(int(sim.ev_n[b]), sim.ev.shape[1])]
    times = events[events[:, LogColumn.KIND] == LogKind.DEPOSIT, LogColumn.TIME]
    n = cfg.trial.robots
    return {
        "seed": result.seed,
        "status": "ok",
        "config_hash": result.config_hash,
        "deposited": result.deposited,
        "remaining": result.remaining,
        "carried": result.carried,
        "items": cfg.resources.count,
        "duration": cfg.trial.duration,
        "pheromones_laid": result.pheromones_laid,
        "infeasible": result.infeasible,
        "requests": result.requests,
        "deposit_times": [round(float(t), 1) for t in np.sort(times)],
        "goal_time": result.goal_time,
        "deposits_by_nest": result.nest["deposits_by_nest"],
        "profile": trial_profile(sim.robots[b, :n], sim.trials[b], seconds, result.nest),
        "decisions": [],
    }


def execute(task: Task) -> TaskResult:
    """Run one task; never raises (a failure is a failed result with its traceback)."""
    started = time.perf_counter()
    policy = None
    try:
        if task.numba_threads:
            import numba

            numba.set_num_threads(min(task.numba_threads, numba.config.NUMBA_NUM_THREADS))
        cfg = SimConfig.model_validate_json(task.config_json)
        policy = build_policy(task.policy_spec, task)
        cfg = prepare_config(cfg, policy)
        sim = Simulation([cfg] * len(task.seeds), list(task.seeds), log_events=True)
        sim.run(policy)
        wall = time.perf_counter() - started
        trials = [_trial_row(sim, b, float(sim.tick[b]) * sim.dt) for b in range(sim.n_trials)]
        for row in trials:
            row["wall_s"] = wall / len(trials)
        result = TaskResult(task.task, task.cell, task.policy, task.seeds, "ok", wall, trials)
        records = getattr(policy, "records", None)
        if records is not None:
            by_seed = {row["seed"]: row for row in trials}
            for record in records:
                by_seed[record.seed]["decisions"].append(record.to_dict())
        if hasattr(policy, "run_metrics"):
            result.llm_metrics = policy.run_metrics()
    except Exception as exc:  # a failed task is recorded with its error and the sweep goes on
        from llmforage.llm.base import CircuitOpenError

        wall = time.perf_counter() - started
        error = traceback.format_exc(limit=20)
        rows = [{"seed": s, "status": "failed", "error": error} for s in task.seeds]
        result = TaskResult(task.task, task.cell, task.policy, task.seeds, "failed", wall, rows, error)
        if isinstance(exc, CircuitOpenError):
            result.stop = str(exc)
    finally:
        if policy is not None and hasattr(policy, "close"):
            with contextlib.suppress(Exception):  # closing must not turn a result into a failure
                policy.close()
    cache = getattr(policy, "cache", None)
    if cache is not None:
        result.new_answers = [(key, cache.fingerprint, seed, answer) for key, seed, answer in cache.new]
    return result
