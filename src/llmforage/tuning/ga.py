"""The GA that tunes the 7 CPFA parameters (paper Sec. 5.1; docs/cpfa.md, "GA"), on pymoo's ask/tell.

The evaluation is injected (docs/design.md, "Style": evosax): :func:`run_ga` never imports the engine.  Each
generation it asks pymoo for the population, hands the whole generation - a (P, 7) genome array in
``PARAM_NAMES`` order and the generation's T trial seeds - to the evaluator in ONE call, and gets back a
(P, T) array of deposits.  Fitness = mean deposits over the generation's trials (maximized; pymoo minimizes
``-fitness``).  Every genome of a generation, the elites included, is scored on the same fresh seeds.

Randomness: one GA seed -> ``SeedSequence(seed, spawn_key=(0,))`` drives the pymoo operators (the
algorithm's own ``Generator``); trial seeds of generation g come from
``SeedSequence(seed, spawn_key=(1, g))``, so they depend only on (seed, g) and a resumed run draws exactly
what an uninterrupted one would.

Checkpoint (after every generation): a pickle of the pymoo algorithm (its population and its
``Generator``'s state included) plus our per-generation history, written atomically.  Only load
checkpoints you wrote yourself: unpickling runs code.
"""

from __future__ import annotations

import math
import os
import pickle
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pymoo
from pymoo.core.evaluator import Evaluator as PymooEvaluator
from pymoo.core.termination import NoTermination
from pymoo.problems.static import StaticProblem

import llmforage
from llmforage.config.models import PARAM_NAMES, CPFAParams
from llmforage.tuning.operators import CPFAProblem, ElitistGA
from llmforage.tuning.settings import GASettings

#: (P, 7) genomes in PARAM_NAMES order, T trial seeds -> (P, T) deposits per genome per trial.
Evaluator = Callable[[np.ndarray, list[int]], np.ndarray]
#: One chunk of a generation: (k, 7) genomes, T seeds -> (k, T) deposits; see :class:`ExecutorEvaluator`.
ChunkEvaluator = Callable[[np.ndarray, list[int]], np.ndarray]

CHECKPOINT_FORMAT = "llmforage-ga-checkpoint"
CHECKPOINT_VERSION = 1
_GA_STREAM = 0
_TRIAL_STREAM = 1
_MAX_SEED = 2**63 - 1


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used for this run (other settings, another format, or in the way)."""


@dataclass(frozen=True)
class GenerationStats:
    """What the progress callback gets after each generation (1-based ``generation``)."""

    generation: int
    generations: int
    best_fitness: float
    mean_fitness: float
    evaluations: int
    wall_time_s: float


@dataclass(frozen=True)
class GAResult:
    """A finished (or, with ``stop_after``, partial) GA run; every list has one entry per generation."""

    settings: GASettings  # seed resolved: an unseeded run records the seed it drew
    best_params: CPFAParams  # the best genome of the last generation (see run_ga)
    best_fitness: float
    best_fitness_by_generation: list[float]
    mean_fitness_by_generation: list[float]
    best_genome_by_generation: list[list[float]]
    seeds_by_generation: list[list[int]]
    wall_time_s: float
    evaluations: int  # trials simulated: population x trials per generation done
    complete: bool

    @property
    def seed(self) -> int:
        assert self.settings.seed is not None
        return self.settings.seed

    @property
    def generations_done(self) -> int:
        return len(self.best_fitness_by_generation)


@dataclass
class _History:
    best: list[float] = field(default_factory=list)
    mean: list[float] = field(default_factory=list)
    best_genome: list[list[float]] = field(default_factory=list)
    seeds: list[list[int]] = field(default_factory=list)
    wall_time_s: float = 0.0
    evaluations: int = 0


def draw_seed() -> int:
    """A fresh GA seed from OS entropy, in the range every seed field accepts."""
    return int(np.random.SeedSequence().generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def generation_seeds(seed: int, generation: int, trials: int) -> list[int]:
    """The trial seeds of 0-based ``generation``: shared by every genome of it, fresh per generation."""
    sequence = np.random.SeedSequence(entropy=seed, spawn_key=(_TRIAL_STREAM, generation))
    # >> 1 keeps them inside the signed 64-bit range TrialConfig.seed and TOML accept
    return [int(s) for s in sequence.generate_state(trials, dtype=np.uint64) >> np.uint64(1)]


def make_algorithm(settings: GASettings) -> ElitistGA:
    """The pymoo algorithm for ``settings`` (seed resolved), set up for ask/tell and never terminating."""
    if settings.seed is None:
        raise ValueError("make_algorithm needs a resolved seed")
    algorithm = ElitistGA(
        pop_size=settings.population,
        elites=settings.elites,
        tournament_size=settings.tournament_size,
        crossover_prob=settings.crossover_prob,
        swap_prob=settings.swap_prob,
        mutation_sigma=settings.mutation_sigma,
        mutation_prob=settings.mutation_prob,
        first_genomes=CPFAParams().as_array() if settings.warm_start else None,
    )
    # we count generations ourselves; pymoo's default single-objective termination could stop early
    algorithm.setup(CPFAProblem(), termination=NoTermination())
    algorithm.random_state = np.random.default_rng(
        np.random.SeedSequence(entropy=settings.seed, spawn_key=(_GA_STREAM,))
    )
    return algorithm


def _check_deposits(deposits: Any, population: int, trials: int) -> np.ndarray:
    array = np.asarray(deposits, dtype=np.float64)
    if array.shape != (population, trials):
        raise ValueError(
            f"evaluator returned shape {array.shape}; "
            f"expected (population, trials) = ({population}, {trials})"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError("evaluator returned non-finite deposits")
    return array


def _settings_diff(stored: dict[str, Any], requested: GASettings) -> list[str]:
    wanted = requested.model_dump(mode="json")
    if requested.seed is None:
        # an unseeded resume accepts the seed the checkpointed run drew
        wanted["seed"] = stored.get("seed")
    return [
        f"{key}: checkpoint {stored.get(key)!r}, requested {wanted.get(key)!r}"
        for key in sorted(set(stored) | set(wanted))
        if stored.get(key) != wanted.get(key)
    ]


def save_checkpoint(path: str | Path, settings: GASettings, algorithm: ElitistGA, history: _History) -> None:
    path = Path(path)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "llmforage_version": llmforage.__version__,
        "pymoo_version": pymoo.__version__,
        "settings": settings.model_dump(mode="json"),
        "history": history,
        "algorithm": algorithm,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as handle:
        pickle.dump(payload, handle, protocol=pickle.HIGHEST_PROTOCOL)
        handle.flush()
        os.fsync(handle.fileno())
    # a kill mid-write leaves the previous generation's checkpoint intact
    os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        with path.open("rb") as handle:
            payload = pickle.load(handle)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
        raise CheckpointError(f"{path}: not a readable GA checkpoint: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not an llmforage GA checkpoint")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint version {payload.get('version')}, this llmforage reads {CHECKPOINT_VERSION}"
        )
    return payload


def _result(settings: GASettings, history: _History) -> GAResult:
    best_genome = history.best_genome[-1] if history.best_genome else CPFAParams().as_array().tolist()
    return GAResult(
        settings=settings,
        best_params=CPFAParams.from_array(best_genome),
        best_fitness=history.best[-1] if history.best else math.nan,
        best_fitness_by_generation=list(history.best),
        mean_fitness_by_generation=list(history.mean),
        best_genome_by_generation=[list(g) for g in history.best_genome],
        seeds_by_generation=[list(s) for s in history.seeds],
        wall_time_s=history.wall_time_s,
        evaluations=history.evaluations,
        complete=len(history.best) >= settings.generations,
    )


def run_ga(
    settings: GASettings,
    evaluator: Evaluator,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    progress: Callable[[GenerationStats], None] | None = None,
    *,
    stop_after: int | None = None,
) -> GAResult:
    """Run (or continue) the GA; one evaluator call per generation.

    ``checkpoint``: a file rewritten after every generation.  ``resume=True`` continues from it (or starts
    fresh if it does not exist yet) and ends with exactly the result of an uninterrupted run; a checkpoint of
    other settings is refused with :class:`CheckpointError`, as is an existing checkpoint without ``resume``
    (so a forgotten flag never discards a long run).  ``stop_after``: stop once this many generations are
    done (the result has ``complete=False``); a later ``resume`` carries on.

    The reported best is the best genome of the LAST generation: with the elite re-evaluated every
    generation it is the genome that kept winning on fresh seeds, whereas the best score ever seen favours
    one lucky draw of seeds.  Per-generation bests are in the result too.
    """
    if resume and checkpoint is None:
        raise ValueError("resume=True needs a checkpoint path")
    if stop_after is not None and stop_after < 0:
        raise ValueError(f"stop_after = {stop_after} must be >= 0")

    payload = None
    if checkpoint is not None and Path(checkpoint).exists():
        if not resume:
            raise CheckpointError(
                f"{checkpoint} exists; pass resume=True to continue that run, or delete it to start afresh"
            )
        payload = load_checkpoint(checkpoint)
        differences = _settings_diff(payload["settings"], settings)
        if differences:
            raise CheckpointError(
                f"{checkpoint}: settings differ from the checkpointed run, refusing to resume:\n  "
                + "\n  ".join(differences)
            )

    if payload is not None:
        settings = GASettings.model_validate(payload["settings"])
        algorithm: ElitistGA = payload["algorithm"]
        history: _History = payload["history"]
    else:
        if settings.seed is None:
            settings = settings.model_copy(update={"seed": draw_seed()})
        algorithm = make_algorithm(settings)
        history = _History()
    assert settings.seed is not None

    population, trials = settings.population, settings.trials
    last = settings.generations if stop_after is None else min(settings.generations, stop_after)
    static_evaluator = PymooEvaluator(skip_already_evaluated=False)
    while len(history.best) < last:
        started = time.perf_counter()
        generation = len(history.best)
        offspring = algorithm.ask()
        genomes = np.array(offspring.get("X"), dtype=np.float64)
        seeds = generation_seeds(settings.seed, generation, trials)
        # a copy: an evaluator that writes into its input must not reach the population
        deposits = _check_deposits(evaluator(genomes.copy(), list(seeds)), population, trials)
        fitness = deposits.mean(axis=1)
        static_evaluator.eval(StaticProblem(algorithm.problem, F=-fitness[:, None]), offspring)
        algorithm.tell(infills=offspring)

        best = int(np.argmax(fitness))
        history.best.append(float(fitness[best]))
        history.mean.append(float(fitness.mean()))
        history.best_genome.append([float(v) for v in genomes[best]])
        history.seeds.append(seeds)
        history.evaluations += population * trials
        history.wall_time_s += time.perf_counter() - started
        if checkpoint is not None:
            save_checkpoint(checkpoint, settings, algorithm, history)
        if progress is not None:
            progress(
                GenerationStats(
                    generation=generation + 1,
                    generations=settings.generations,
                    best_fitness=history.best[-1],
                    mean_fitness=history.mean[-1],
                    evaluations=history.evaluations,
                    wall_time_s=history.wall_time_s,
                )
            )
    return _result(settings, history)


class ExecutorEvaluator:
    """An :data:`Evaluator` that splits a generation into genome chunks run on a ``concurrent.futures``
    executor; ``chunk`` (k, 7) genomes + the seeds -> (k, T) deposits, and must be picklable for a
    process pool.  Results are reassembled in genome order, so the GA sees the same array as serially."""

    def __init__(self, executor: Executor, chunk: ChunkEvaluator, chunk_size: int = 1) -> None:
        if chunk_size < 1:
            raise ValueError(f"chunk_size = {chunk_size} must be >= 1")
        self.executor = executor
        self.chunk = chunk
        self.chunk_size = chunk_size

    def __call__(self, genomes: np.ndarray, seeds: Sequence[int]) -> np.ndarray:
        genomes = np.asarray(genomes, dtype=np.float64)
        seeds = [int(s) for s in seeds]
        starts = range(0, len(genomes), self.chunk_size)
        futures = [self.executor.submit(self.chunk, genomes[i : i + self.chunk_size], seeds) for i in starts]
        parts = []
        try:
            for start, future in zip(starts, futures, strict=True):
                rows = len(genomes[start : start + self.chunk_size])
                parts.append(_check_deposits(future.result(), rows, len(seeds)))
        finally:
            for future in futures:
                future.cancel()
        return np.concatenate(parts, axis=0) if parts else np.empty((0, len(seeds)))


__all__ = [
    "PARAM_NAMES",
    "CheckpointError",
    "ChunkEvaluator",
    "Evaluator",
    "ExecutorEvaluator",
    "GAResult",
    "GASettings",
    "GenerationStats",
    "draw_seed",
    "generation_seeds",
    "load_checkpoint",
    "make_algorithm",
    "run_ga",
    "save_checkpoint",
]
