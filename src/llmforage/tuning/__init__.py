"""GA tuning of the 7 CPFA parameters (paper Sec. 5.1; spec/cpfa.md "GA") and its cost model (eq. 1).

The evaluation is injected: :func:`run_ga` takes an :data:`Evaluator` and never imports the engine;
``llmforage.tuning.engine_eval.make_evaluator(sim_config)`` is the bridge to the engine.
"""

from llmforage.tuning.cost import (
    PAPER_GAZEBO_HOURS,
    CostComparison,
    cost_comparison,
    format_cost_comparison,
    gazebo_hours,
    settings_gazebo_hours,
)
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
from llmforage.tuning.many import paper_cells, tune_cell, tune_many
from llmforage.tuning.output import plot_fitness, write_params_file
from llmforage.tuning.settings import GASettings

__all__ = [
    "PAPER_GAZEBO_HOURS",
    "CheckpointError",
    "ChunkEvaluator",
    "CostComparison",
    "Evaluator",
    "ExecutorEvaluator",
    "GAResult",
    "GASettings",
    "GenerationStats",
    "cost_comparison",
    "format_cost_comparison",
    "gazebo_hours",
    "generation_seeds",
    "paper_cells",
    "plot_fitness",
    "run_ga",
    "settings_gazebo_hours",
    "tune_cell",
    "tune_many",
    "write_params_file",
]
