"""GA tuning of the 7 CPFA parameters (paper Sec. 5.1; docs/cpfa.md, "GA") and its cost model (eq. 1).

The evaluation is injected: :func:`run_ga` takes an :data:`Evaluator` and never imports the engine;
``llmforage.tuning.engine_eval.make_evaluator(sim_config)`` is the bridge to the engine.  Tuning draws
nothing: the fitness picture is ``llmforage.viz.fitness.plot_fitness``.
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
from llmforage.tuning.many import FitnessPlot, paper_cells, tune_cell, tune_many
from llmforage.tuning.output import write_params_file
from llmforage.tuning.settings import GASettings

__all__ = [
    "PAPER_GAZEBO_HOURS",
    "CheckpointError",
    "ChunkEvaluator",
    "CostComparison",
    "Evaluator",
    "ExecutorEvaluator",
    "FitnessPlot",
    "GAResult",
    "GASettings",
    "GenerationStats",
    "cost_comparison",
    "format_cost_comparison",
    "gazebo_hours",
    "generation_seeds",
    "paper_cells",
    "run_ga",
    "settings_gazebo_hours",
    "tune_cell",
    "tune_many",
    "write_params_file",
]
