"""GA tuning of the 7 CPFA parameters (paper Sec. 5.1; spec/cpfa.md "GA").

The evaluation is injected: :func:`run_ga` takes an :data:`Evaluator` and never imports the engine;
``llmforage.tuning.engine_eval.make_evaluator(sim_config)`` is the bridge to the engine.
"""

from llmforage.tuning.ga import (
    CheckpointError,
    ChunkEvaluator,
    Evaluator,
    ExecutorEvaluator,
    GAResult,
    GenerationStats,
    generation_seeds,
    run_ga,
)
from llmforage.tuning.settings import GASettings

__all__ = [
    "CheckpointError",
    "ChunkEvaluator",
    "Evaluator",
    "ExecutorEvaluator",
    "GAResult",
    "GASettings",
    "GenerationStats",
    "generation_seeds",
    "run_ga",
]
