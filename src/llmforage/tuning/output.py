"""What a GA run leaves behind (paper Sec. 5.1): a params TOML (its fitness-by-generation picture is
``viz.fitness.plot_fitness``'s).

The TOML has a ``[params]`` table with exactly the 7 keys :func:`llmforage.config.load_params` reads, and a
``[provenance]`` table saying how they were obtained: training configuration, GA settings, seeds, best and
mean fitness per generation, wall time, the eq. 1 Gazebo cost, llmforage and pymoo versions, date.
TOML has no null, so ``None`` values (e.g. an unset trial seed) are left out of the provenance.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pymoo
import tomli_w
from pydantic import BaseModel

import llmforage
from llmforage.config.models import PARAM_NAMES
from llmforage.tuning.cost import settings_gazebo_hours
from llmforage.tuning.ga import GAResult
from llmforage.tuning.settings import GASettings


def toml_ready(value: Any) -> Any:
    """``value`` as plain TOML types: models dumped, tuples and arrays as lists, ``None`` dropped."""
    if isinstance(value, BaseModel):
        return toml_ready(value.model_dump(mode="json"))
    if isinstance(value, Mapping):
        return {str(k): toml_ready(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple | np.ndarray):
        return [toml_ready(v) for v in value if v is not None]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        # TOML can write nan/inf, but most readers of a provenance table choke on them
        return str(value)
    return value


def params_document(
    result: GAResult,
    settings: GASettings,
    training_config: Mapping[str, Any] | BaseModel,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    ga = settings.model_dump(mode="json")
    if ga.get("seed") is None:
        ga["seed"] = result.seed
    provenance: dict[str, Any] = {
        "tool": "llmforage.tuning.ga",
        "llmforage_version": llmforage.__version__,
        "pymoo_version": pymoo.__version__,
        "created": dt.datetime.now(dt.UTC).replace(microsecond=0),
        "seed": result.seed,
        "complete": result.complete,
        "generations_done": result.generations_done,
        "evaluations": result.evaluations,
        "wall_time_s": result.wall_time_s,
        "gazebo_hours_eq1": settings_gazebo_hours(settings),
        "best_fitness": result.best_fitness,
        "best_fitness_by_generation": result.best_fitness_by_generation,
        "mean_fitness_by_generation": result.mean_fitness_by_generation,
        "trial_seeds_by_generation": result.seeds_by_generation,
        "best_genome_by_generation": result.best_genome_by_generation,
        "genome_order": list(PARAM_NAMES),
        "ga": ga,
        "training": training_config,
    }
    if extra:
        provenance["extra"] = extra
    params = result.best_params.model_dump()
    return {
        "params": {name: float(params[name]) for name in PARAM_NAMES},
        "provenance": toml_ready(provenance),
    }


def write_params_file(
    path: str | Path,
    result: GAResult,
    settings: GASettings,
    training_config: Mapping[str, Any] | BaseModel,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write the tuned parameters and their provenance as TOML; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    document = params_document(result, settings, training_config, extra)
    header = (
        "# CPFA parameters tuned by llmforage's GA (paper Sec. 5.1); read with llmforage.config.load_params\n"
    )
    path.write_text(header + tomli_w.dumps(document))
    return path
