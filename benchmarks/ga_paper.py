"""The paper's GA run (Sec. 5.1) on our engine, against its eq. 1 cost of 600 Gazebo hours.

Population 10 x 30 generations x 10 trials of 720 s on the training cell (6 robots, 8 x 8 m, 128 powerlaw);
each generation is one batched engine call through ``llmforage.tuning.engine_eval.make_evaluator``.
Prints one JSON object: wall time, evaluations, best fitness, the paper's 600 h and the speed-up.

    .venv/bin/python benchmarks/ga_paper.py [--seed N] [--generations G] [--out DIR] [--checkpoint FILE]

``--generations`` shortens the run for a smoke test (the cost model then uses the shortened run too,
and the JSON says so).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from llmforage.config import paper_training_cell
from llmforage.tuning import (
    PAPER_GAZEBO_HOURS,
    GASettings,
    cost_comparison,
    run_ga,
    write_params_file,
)
from llmforage.viz.fitness import plot_fitness


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--generations", type=int, default=None, help="override the paper's 30")
    parser.add_argument("--out", type=Path, default=None, help="write params TOML and fitness PNG here")
    parser.add_argument("--checkpoint", type=Path, default=None, help="checkpoint file; resumes if present")
    parser.add_argument("--quiet", action="store_true", help="no per-generation lines on stderr")
    args = parser.parse_args(argv)

    # imported here so that --help works before the engine bridge exists
    from llmforage.tuning.engine_eval import make_evaluator

    overrides = {"seed": args.seed}
    if args.generations is not None:
        overrides["generations"] = args.generations
    settings = GASettings.paper(**overrides)
    training = paper_training_cell(duration=settings.duration)

    def report(stats) -> None:
        if not args.quiet:
            print(
                f"generation {stats.generation}/{stats.generations}: best {stats.best_fitness:.2f}, "
                f"mean {stats.mean_fitness:.2f}, {stats.wall_time_s:.1f} s",
                file=sys.stderr,
            )

    started = time.perf_counter()
    evaluator = make_evaluator(training)
    setup_s = time.perf_counter() - started
    result = run_ga(
        settings, evaluator, checkpoint=args.checkpoint, resume=args.checkpoint is not None, progress=report
    )
    # result.wall_time_s sums the generations (across resumes); setup (e.g. JIT compilation) is separate
    comparison = cost_comparison(settings, result.wall_time_s)
    output = {
        "benchmark": "ga_paper",
        "settings": settings.model_dump(mode="json"),
        "paper_preset": args.generations is None,
        "training_config": training.label(),
        "wall_time_s": result.wall_time_s,
        "evaluator_setup_s": setup_s,
        "evaluations": result.evaluations,
        "best_fitness": result.best_fitness,
        "best_fitness_by_generation": result.best_fitness_by_generation,
        "mean_fitness_by_generation": result.mean_fitness_by_generation,
        "best_params": result.best_params.model_dump(),
        "paper_gazebo_hours": PAPER_GAZEBO_HOURS,
        "gazebo_hours_this_run": comparison.gazebo_hours,
        "speedup": comparison.speedup,
        "summary": comparison.format(),
    }
    if args.out is not None:
        params = write_params_file(
            args.out / "ga_paper_params.toml",
            result,
            settings,
            training,
            extra={"benchmark": "benchmarks/ga_paper.py", "evaluator_setup_s": setup_s},
        )
        output["params_file"] = str(params)
        output["fitness_plot"] = str(plot_fitness(result, args.out / "ga_paper_fitness.png"))
    print(json.dumps(output, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
