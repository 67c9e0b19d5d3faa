"""The GA's evaluator backed by the batched engine: one generation (population x trials) = one batch.

The GA never imports the engine (docs/design.md, "Style": evosax); this adapter is what the CLI and the
benchmark inject.  Row i, column j of the result is genome i's trial with seed j: a trial's result depends
only on (genome, seed), never on the rest of the batch (engine determinism).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from llmforage import policies
from llmforage.config.models import CPFAParams, SimConfig
from llmforage.engine.sim import Simulation

Evaluator = Callable[[np.ndarray, list[int]], np.ndarray]


def evaluate(sim_config: SimConfig, genomes: np.ndarray, seeds: list[int]) -> np.ndarray:
    genomes = np.asarray(genomes, dtype=np.float64)
    configs = []
    run_seeds = []
    for genome in genomes:
        cfg = sim_config.model_copy(update={"params": CPFAParams.from_array(genome)})
        for seed in seeds:
            configs.append(cfg)
            run_seeds.append(int(seed))
    sim = Simulation(configs, run_seeds)
    results = sim.run(policies.build({"kind": "cpfa"}))
    return np.array([r.deposited for r in results], dtype=np.float64).reshape(len(genomes), len(seeds))


class EngineEvaluator:
    """A picklable evaluator for one training configuration (usable in process pools)."""

    def __init__(self, sim_config: SimConfig) -> None:
        self.sim_config = sim_config

    def __call__(self, genomes: np.ndarray, seeds: list[int]) -> np.ndarray:
        return evaluate(self.sim_config, genomes, seeds)


def make_evaluator(sim_config: SimConfig) -> Evaluator:
    return EngineEvaluator(sim_config)
