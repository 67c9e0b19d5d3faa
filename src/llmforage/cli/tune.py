"""``tune``: the 7 CPFA parameters by the GA (paper Sec. 5.1), for one configuration or every grid cell."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Annotated, Any

import typer

from llmforage.cli.checks import (
    check_choice,
    check_folder,
    check_output,
    check_range,
    check_seed,
    check_ticks,
)
from llmforage.cli.common import UsageError, err, guarded, out
from llmforage.cli.config import (
    ArenaOpt,
    ConfigOpt,
    ConfigOptions,
    DistOpt,
    ResourcesOpt,
    RobotOpt,
    RobotsOpt,
    build_config,
)
from llmforage.cli.kernels import ensure_kernels
from llmforage.cli.progress import track
from llmforage.cli.render import print_files, print_ga

#: What one GA run writes in --out.
TUNE_FILES = ("ga_cpfa.toml", "ga_cpfa_fitness.png")
#: The options that set the one configuration a single GA run trains on (ConfigOptions' names).
TRAINING_OPTIONS = ("config", "robot", "robots", "arena", "resources", "distribution")
#: The GA settings the command line may change (None: the preset's).
SETTING_NAMES = (
    "population", "generations", "trials", "duration", "seed", "elites", "mutation_sigma", "mutation_prob",
    "swap_prob", "tournament_size", "warm_start",
)  # fmt: skip


@dataclass(frozen=True)
class TuneRequest:
    preset: str = "paper"
    population: int | None = None
    generations: int | None = None
    trials: int | None = None
    duration: float | None = None
    seed: int | None = None
    elites: int | None = None
    mutation_sigma: float | None = None
    mutation_prob: float | None = None
    swap_prob: float | None = None
    tournament_size: int | None = None
    warm_start: bool = False
    training: ConfigOptions = field(default_factory=ConfigOptions)
    per_config: bool = False
    grid: str = "paper"
    workers: int = 2
    checkpoint: Path | None = None
    resume: bool = False
    out_dir: Path = Path("tuned")


def tune(
    preset: Annotated[str, typer.Option(help="GA settings preset: paper")] = "paper",
    population: Annotated[int | None, typer.Option(help="genomes per generation")] = None,
    generations: Annotated[int | None, typer.Option(help="generations")] = None,
    ga_trials: Annotated[int | None, typer.Option("--trials", help="trials per genome")] = None,
    duration: Annotated[float | None, typer.Option(help="trial duration, s")] = None,
    seed: Annotated[int | None, typer.Option(help="GA seed (default: drawn and recorded)")] = None,
    elites: Annotated[int | None, typer.Option(help="elites kept per generation")] = None,
    mutation_sigma: Annotated[float | None, typer.Option(help="σ as a fraction of each upper bound")] = None,
    mutation_prob: Annotated[float | None, typer.Option(help="per-gene mutation probability")] = None,
    swap_prob: Annotated[float | None, typer.Option(help="uniform-crossover swap probability")] = None,
    tournament_size: Annotated[int | None, typer.Option(help="tournament size")] = None,
    warm_start: Annotated[
        bool, typer.Option(help="seed the initial population with the CPFAExample reference set")
    ] = False,
    config: ConfigOpt = None,
    robot: RobotOpt = None,
    robots: RobotsOpt = None,
    arena: ArenaOpt = None,
    resources: ResourcesOpt = None,
    distribution: DistOpt = None,
    per_config: Annotated[bool, typer.Option("--per-config", help="tune every cell of --grid")] = False,
    grid: Annotated[str, typer.Option(help="grid for --per-config: paper")] = "paper",
    workers: Annotated[int, typer.Option(help="processes for --per-config, 1 to 4096")] = 2,
    checkpoint: Annotated[Path | None, typer.Option(help="checkpoint file (single configuration)")] = None,
    resume: Annotated[bool, typer.Option(help="continue from the checkpoint(s)")] = False,
    out_dir: Annotated[Path, typer.Option("--out", help="output folder")] = Path("tuned"),
) -> None:
    """Tune the 7 CPFA parameters with the GA (paper Sec. 5.1) and write a parameters TOML."""
    given = {name: value for name, value in locals().items()}
    values = dict(zip(TRAINING_OPTIONS, (config, robot, robots, arena, resources, distribution), strict=True))
    training = ConfigOptions(**values, default_params=False)
    own = {f.name: given[f.name] for f in fields(TuneRequest) if f.name in given}
    request = TuneRequest(**own, trials=ga_trials, training=training)
    guarded(lambda: tune_and_report(request))


def check_tune(request: TuneRequest) -> None:
    check_choice("--preset", request.preset, ("paper",))
    check_range("--workers", request.workers, 1, 4096)
    check_folder(request.out_dir, files=() if request.per_config else TUNE_FILES)
    if request.seed is not None:
        check_seed("--seed", request.seed)
    if request.per_config:
        check_choice("--grid", request.grid, ("paper",))
        training = request.training
        options = [f"--{name}" for name in TRAINING_OPTIONS if getattr(training, name) is not None]
        if options:
            raise UsageError(
                f"{options[0]}: --per-config tunes every cell of --grid {request.grid}; it takes no "
                f"{', '.join(options)} (those set the one configuration a single GA run trains on)"
            )
        return
    if request.resume and request.checkpoint is None:
        raise UsageError("--resume needs --checkpoint FILE (the checkpoint of the run to continue)")
    if request.checkpoint is not None:
        check_output(request.checkpoint, None, "a checkpoint", "--checkpoint")
        if request.resume and request.checkpoint.exists():
            from llmforage.tuning.ga import load_checkpoint

            load_checkpoint(request.checkpoint)  # a file that is no checkpoint fails now, not after a GA


def ga_settings(request: TuneRequest):
    """The preset's GA settings with the options over them, validated; a seed drawn where none is given
    (except when one GA run resumes: it goes on with the seed its checkpoint holds)."""
    from llmforage.config import validate
    from llmforage.tuning import GASettings

    changed = {name: getattr(request, name) for name in SETTING_NAMES}
    changed["warm_start"] = request.warm_start or None
    overrides = {k: v for k, v in changed.items() if v is not None}
    settings = validate(GASettings, {**GASettings.paper().model_dump(), **overrides})
    if settings.seed is None and not (request.resume and not request.per_config):
        from llmforage.experiments.runner import draw_seed

        settings = settings.model_copy(update={"seed": draw_seed()})
    return settings


def tune_and_report(request: TuneRequest) -> None:
    check_tune(request)
    settings = ga_settings(request)
    if request.per_config:
        tune_every_cell(request, settings)
    else:
        tune_one(request, settings)


def tune_every_cell(request: TuneRequest, settings) -> None:
    """Every cell of the grid tuned on its own, the cells spread over a process pool."""
    from llmforage.experiments.executors import process_pool
    from llmforage.tuning import cost_comparison, paper_cells, tune_many
    from llmforage.tuning.engine_eval import make_evaluator
    from llmforage.viz.fitness import plot_fitness

    cells = paper_cells()
    # once here, not in every worker at the same time
    ensure_kernels(cells[0][1], trials=settings.population * settings.trials)
    err.print(f"tuning {len(cells)} configurations with {request.workers} workers …")
    with process_pool(request.workers) as pool:
        files = tune_many(
            cells,
            settings,
            make_evaluator,
            executor=pool,
            out_dir=request.out_dir,
            resume=request.resume,
            plot=plot_fitness,
        )
    print_files(files)
    comparison = cost_comparison(settings, 0.0, cells=len(cells))
    out.print(f"paper cost model for {len(cells)} cells: {comparison.gazebo_hours:,.0f} Gazebo hours")


def training_config(request: TuneRequest, duration: float):
    """The configuration the GA trains on: the options' (or a file's), else the paper's training cell."""
    from dataclasses import replace

    from llmforage.config import paper_training_cell

    if not request.training.any_given():
        return paper_training_cell(duration=duration)
    training = build_config(replace(request.training, duration=duration))
    check_ticks(training, "--duration", "[trial] tick")
    return training


def tune_one(request: TuneRequest, settings) -> None:
    """One GA run on the training configuration, under a bar of generations; its files and tables."""
    from llmforage.tuning import run_ga, write_params_file
    from llmforage.tuning.engine_eval import make_evaluator
    from llmforage.viz.fitness import plot_fitness

    training = training_config(request, settings.duration)
    evaluator = make_evaluator(training)
    ensure_kernels(training, trials=settings.population * settings.trials)  # a generation is one batch
    with track("GA generations", settings.generations) as update:

        def show_generation(stats: Any) -> None:
            best = f"GA {stats.generation}/{stats.generations} best {stats.best_fitness:.1f}"
            update(completed=stats.generation, description=best)

        result = run_ga(
            settings,
            evaluator,
            checkpoint=request.checkpoint,
            resume=request.resume,
            progress=show_generation,
        )
    request.out_dir.mkdir(parents=True, exist_ok=True)
    dumped = training.model_dump(mode="json")
    files = {
        "parameters": write_params_file(request.out_dir / TUNE_FILES[0], result, settings, dumped),
        "fitness plot": plot_fitness(result, request.out_dir / TUNE_FILES[1]),
    }
    print_ga(result, settings, training, files)
