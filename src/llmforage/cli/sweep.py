"""``sweep`` (an experiment's grid under its policies into a results store), ``report`` and ``export``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from llmforage.cli.checks import check_choice, check_folder, check_output, check_range, check_ticks
from llmforage.cli.common import UsageError, guarded
from llmforage.cli.kernels import ensure_kernels
from llmforage.cli.progress import track
from llmforage.cli.render import emit, print_files, print_report, print_sweep

StoreArg = Annotated[Path, typer.Argument(help="a results store (llmforage sweep)")]


def sweep(
    experiment: Annotated[
        str, typer.Argument(help="experiment TOML file, or a preset: paper, transfer, quick")
    ],
    store: Annotated[Path | None, typer.Option(help="results store (default: runs/<name>.sqlite)")] = None,
    executor: Annotated[str, typer.Option(help="process (default), inline or ray")] = "process",
    workers: Annotated[
        int | None, typer.Option(help="worker processes / Ray CPUs, 1 to 4096 (default: all cores)")
    ] = None,
    ray_address: Annotated[
        str | None, typer.Option(help="Ray cluster address (ray://host:10001 or auto); default: local")
    ] = None,
    new: Annotated[
        bool, typer.Option("--new", help="start a new store (the old one is kept beside it)")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as one JSON object")] = False,
) -> None:
    """Run an experiment's grid under all its policies into a results store; run again to resume."""
    guarded(lambda: run_experiment(experiment, store, executor, workers, ray_address, new, as_json))


def planned_store(experiment: str, store: Path | None, executor: str, workers: int | None):
    """The experiment, checked as far as it can be before any trial, and the store it goes to."""
    from llmforage.config.experiment import load_experiment
    from llmforage.experiments.executors import EXECUTORS
    from llmforage.experiments.sweep import experiment_cells, plan_check

    check_choice("--executor", executor, EXECUTORS)
    if workers is not None:
        check_range("--workers", workers, 1, 4096)
    loaded = load_experiment(experiment)
    plan_check(loaded)
    cells = experiment_cells(loaded)
    check_ticks(cells[0].config, "experiment.duration", "experiment.tick")
    path = store or Path("runs") / f"{loaded.spec.experiment.name}.sqlite"
    check_output(path, None, "a results store", "--store")
    return loaded, cells, path


def run_experiment(
    experiment: str,
    store: Path | None,
    executor: str,
    workers: int | None,
    ray_address: str | None,
    new: bool,
    as_json: bool,
) -> None:
    from dataclasses import asdict

    from llmforage.experiments.executors import make_executor
    from llmforage.experiments.sweep import run_sweep

    loaded, cells, path = planned_store(experiment, store, executor, workers)
    ensure_kernels(
        cells[0].config, trials=loaded.spec.experiment.trials
    )  # once here, not in every worker at the same time
    runner = make_executor(executor, workers, ray_address)
    try:
        with track("sweep", None, enabled=not as_json, unit="trials") as update:

            def show_trials(done: int, total: int, failed: int) -> None:
                update(completed=done, total=total, failed=failed)

            summary = run_sweep(loaded, path, runner, new=new, progress=show_trials)
    finally:
        runner.close()
    emit(summary, as_json, print_sweep, default=asdict)


def report(
    store: StoreArg,
    out_dir: Annotated[Path, typer.Option("--out", help="folder for report.md, PNG and CSV")] = Path(
        "report"
    ),
    baseline: Annotated[
        str | None, typer.Option(help="policy to compare with (default: the experiment's)")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the headline numbers as JSON")] = False,
) -> None:
    """The paper's figure and tables from a results store, with tests and saturation measures."""
    guarded(lambda: write_report(store, out_dir, baseline, as_json))


def existing_store(store: Path) -> Path:
    if not store.is_file():
        raise UsageError(f"{store}: no such results store")
    return store


def write_report(store: Path, out_dir: Path, baseline: str | None, as_json: bool) -> None:
    from llmforage.viz.report import write_report as write

    existing_store(store)
    check_folder(out_dir)
    try:
        result = write(store, out_dir, baseline=baseline)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    emit(result, as_json, print_report, default=str)


def export(
    store: StoreArg,
    out_dir: Annotated[Path, typer.Option("--out", help="folder for one Parquet file per table")] = Path(
        "export"
    ),
) -> None:
    """Write every table of a results store as Parquet."""

    def export_tables() -> None:
        from llmforage.experiments.export import export_parquet

        existing_store(store)
        check_folder(out_dir)
        print_files(export_parquet(store, out_dir))

    guarded(export_tables)
