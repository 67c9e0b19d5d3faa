"""Decision batches made by hand: for probing a model's sensitivity, for tests and for benchmarks.

:func:`synthetic_batch` fills every :class:`~llmforage.engine.requests.DecisionBatch` column from a plain
dict per row, with defaults describing an ordinary robot (a resource just deposited, a remembered site of
density 3, two pheromones), so a caller names only what it varies.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from llmforage.engine.codes import Event
from llmforage.engine.requests import DecisionBatch

#: Column -> (dtype, default). Coordinates are metres from the arena centre; the robot serves nest 0 of 1 at
#: the centre unless ``nest``, ``nest_x``, ``nest_y`` and ``n_nests`` say otherwise (docs/mpfa.md, "Which
#: nest a robot serves").
ROW_DEFAULTS: dict[str, tuple[Any, Any]] = {
    "trial": (np.int64, 0),
    "robot": (np.int64, 0),
    "event": (np.int8, int(Event.POST_DEPOSIT_DECISION)),
    "time": (np.float64, 300.0),
    "x": (np.float64, 0.3),
    "y": (np.float64, -0.2),
    "heading": (np.float64, 0.0),
    "carrying": (np.bool_, False),
    "fidelity": (np.bool_, True),
    "has_site": (np.bool_, True),
    "site_x": (np.float64, 2.0),
    "site_y": (np.float64, 1.5),
    "density": (np.int64, 3),
    "since_pickup": (np.float64, 25.0),
    "search_elapsed": (np.float64, 0.0),
    "starvation_count": (np.int64, 0),
    "deposited_by_robot": (np.int64, 1),
    "pheromone_count": (np.int64, 2),
    "pheromone_nearest": (np.float64, 1.8),
    "pheromone_strongest": (np.float64, 0.8),
    "pheromone_strongest_x": (np.float64, -1.5),
    "pheromone_strongest_y": (np.float64, 2.0),
    "pheromone_pick": (np.int64, 0),
    "p_r": (np.float64, 0.001),
    "lambda_sf": (np.float64, 4.27),
    "seeds": (np.int64, 7),
    "nest": (np.int64, 0),
    "nest_x": (np.float64, 0.0),
    "nest_y": (np.float64, 0.0),
    "n_nests": (np.int64, 1),
}


def synthetic_batch(
    rows: Sequence[Mapping[str, Any]], uniforms: Any = 0.5, **scalars: float
) -> DecisionBatch:
    """A DecisionBatch with one row per mapping (unknown keys fail; ``event`` may be an Event).

    Rows without a site get nan site coordinates, rows without pheromones nan pheromone positions and slot
    -1, as the engine fills them. ``uniforms`` is a scalar or a K x 3 array.
    """
    columns: dict[str, list[Any]] = {name: [] for name in ROW_DEFAULTS}
    for row in rows:
        unknown = set(row) - set(ROW_DEFAULTS)
        if unknown:
            raise ValueError(f"unknown decision batch columns {sorted(unknown)}")
        values = {name: row.get(name, default) for name, (_, default) in ROW_DEFAULTS.items()}
        values["event"] = int(values["event"])
        if not values["has_site"]:
            values.update(site_x=math.nan, site_y=math.nan, fidelity=False, density=row.get("density", 0))
        if values["pheromone_count"] == 0:
            values.update(
                pheromone_nearest=math.nan,
                pheromone_strongest=0.0,
                pheromone_strongest_x=math.nan,
                pheromone_strongest_y=math.nan,
                pheromone_pick=-1,
            )
        for name in ROW_DEFAULTS:
            columns[name].append(values[name])
    arrays = {name: np.asarray(columns[name], dtype=dtype) for name, (dtype, _) in ROW_DEFAULTS.items()}
    k = len(rows)
    arrays["uniforms"] = np.broadcast_to(np.asarray(uniforms, dtype=np.float64), (k, 3)).copy()
    return DecisionBatch(**arrays, **scalars)
