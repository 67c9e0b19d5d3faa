"""Per-configuration tuning (paper Sec. 6: re-tuning each of the 36 cells would cost 21,600 Gazebo hours).

:func:`tune_many` runs the same GA settings on every cell - the same seed too, so the cells see common
random numbers and differ only by their configuration - and writes ``<label>.toml`` (plus a checkpoint
and, given a ``plot`` function such as ``viz.fitness.plot_fitness``, ``<label>.png``) per cell under
``out_dir``.  Cells run one after another, or concurrently through a
``concurrent.futures`` executor; for a process pool the evaluator factory must be picklable (a module-level
function such as ``llmforage.tuning.engine_eval.make_evaluator``).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from llmforage.config.loading import merge
from llmforage.config.models import SimConfig
from llmforage.tuning.ga import Evaluator, run_ga
from llmforage.tuning.output import write_params_file
from llmforage.tuning.settings import GASettings

TrainingConfig = SimConfig | BaseModel | Mapping[str, Any]
EvaluatorFactory = Callable[[Any], Evaluator]
#: Draws a GA run's fitness: ``plot(result, path, title=...)`` writes a picture at ``path`` and returns it
#: (``viz.fitness.plot_fitness``; tuning itself draws nothing).
FitnessPlot = Callable[..., Path]

_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


def with_duration(training_config: Any, settings: GASettings) -> Any:
    """A SimConfig whose trial duration is the GA's (the GA setting wins); other configs pass unchanged."""
    if isinstance(training_config, SimConfig) and training_config.trial.duration != settings.duration:
        return merge(training_config, trial={"duration": settings.duration})
    return training_config


def tune_cell(
    label: str,
    training_config: Any,
    settings: GASettings,
    evaluator_factory: EvaluatorFactory,
    out_dir: str | Path,
    resume: bool = False,
    plot: FitnessPlot | None = None,
) -> Path:
    """Tune one cell; writes ``out_dir/<label>.toml`` (and, with ``plot``, ``<label>.png``), checkpointing to
    ``<label>.ckpt``."""
    out_dir = Path(out_dir)
    config = with_duration(training_config, settings)
    result = run_ga(settings, evaluator_factory(config), checkpoint=out_dir / f"{label}.ckpt", resume=resume)
    path = write_params_file(out_dir / f"{label}.toml", result, settings, config, extra={"label": label})
    if plot is not None:
        plot(result, out_dir / f"{label}.png", title=f"GA fitness, {label}")
    return path


def tune_many(
    cells: Sequence[tuple[str, TrainingConfig]],
    settings: GASettings,
    evaluator_factory: EvaluatorFactory,
    executor: Executor | None = None,
    out_dir: str | Path = "tuned",
    resume: bool = False,
    plot: FitnessPlot | None = None,
) -> dict[str, Path]:
    """Tune every ``(label, training_config)`` cell with ``settings``; returns label -> params file.

    ``evaluator_factory(training_config)`` builds each cell's evaluator (a SimConfig cell first gets the GA's
    trial duration).  ``resume=True`` continues cells from their checkpoints and re-runs none that finished.
    A GA setting without a seed gets one drawn here, so every cell still shares it.  ``plot`` draws each
    cell's fitness (``viz.fitness.plot_fitness``; picklable for a process pool); None draws nothing.
    """
    labels = [label for label, _ in cells]
    for label in labels:
        if not _LABEL.match(label):
            raise ValueError(f"cell label {label!r}: use letters, digits, '.', '_' and '-' (it names files)")
    duplicates = sorted({label for label in labels if labels.count(label) > 1})
    if duplicates:
        raise ValueError(f"duplicate cell labels: {', '.join(duplicates)}")
    if settings.seed is None:
        from llmforage.tuning.ga import draw_seed

        settings = settings.model_copy(update={"seed": draw_seed()})

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    args = [(label, config, settings, evaluator_factory, out_dir, resume, plot) for label, config in cells]
    if executor is None:
        return {a[0]: tune_cell(*a) for a in args}
    futures = {a[0]: executor.submit(tune_cell, *a) for a in args}
    try:
        return {label: future.result() for label, future in futures.items()}
    finally:
        for future in futures.values():
            future.cancel()


def paper_cells(**trial: object) -> list[tuple[str, SimConfig]]:
    """The paper's 36 configurations as ``(label, SimConfig)`` cells, labelled by ``SimConfig.label()``."""
    from llmforage.config.presets import paper_grid

    return [(config.label(), config) for config in paper_grid(**trial)]
