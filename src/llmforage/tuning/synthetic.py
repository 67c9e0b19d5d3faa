"""A synthetic stand-in for the engine, to exercise the GA without simulating (tests, demos, benchmarks).

:class:`NoisyQuadratic` honours the :data:`~llmforage.tuning.ga.Evaluator` contract: a deposits-like score,
``peak`` at a known optimum, falling quadratically in the bound-normalised distance, plus Gaussian noise
drawn from (trial seed, genome) alone - like an engine trial, a score never depends on the other genomes in
the batch, so serial, chunked and parallel evaluation agree exactly.  Picklable, for process pools.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from llmforage.tuning.operators import UPPER

#: A point inside the box, away from every bound (PARAM_NAMES order).
DEFAULT_OPTIMUM = (0.3, 0.05, 2.0, 1.5, 6.0, 12.0, 0.5)


class NoisyQuadratic:
    def __init__(
        self, optimum: Sequence[float] = DEFAULT_OPTIMUM, noise: float = 2.0, peak: float = 100.0
    ) -> None:
        self.optimum = np.asarray(optimum, dtype=np.float64)
        self.noise = float(noise)
        self.peak = float(peak)

    def distance(self, genomes: np.ndarray) -> np.ndarray:
        """Squared distance to the optimum, each gene scaled by its upper bound."""
        return (((np.asarray(genomes, dtype=np.float64) - self.optimum) / UPPER) ** 2).sum(axis=-1)

    def __call__(self, genomes: np.ndarray, seeds: Sequence[int]) -> np.ndarray:
        genomes = np.asarray(genomes, dtype=np.float64)
        mean = self.peak * (1.0 - self.distance(genomes))
        deposits = np.empty((len(genomes), len(seeds)))
        for i, genome in enumerate(genomes):
            words = np.frombuffer(np.ascontiguousarray(genome).tobytes(), dtype=np.uint32).tolist()
            for j, seed in enumerate(seeds):
                deposits[i, j] = mean[i] + self.noise * np.random.default_rng([int(seed), *words]).normal()
        return deposits
