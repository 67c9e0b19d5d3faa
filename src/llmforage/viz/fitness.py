"""A GA run's fitness by generation as a picture (paper Sec. 5.1): best and mean fitness per generation.

The numbers are ``tuning.GAResult``'s; the params file beside the picture is ``tuning.write_params_file``'s.
``tuning.tune_many(..., plot=plot_fitness)`` draws one per tuned cell.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from llmforage.tuning.ga import GAResult
from llmforage.viz.scene import new_figure, save_png


def plot_fitness(result: GAResult, path: str | Path, title: str | None = None) -> Path:
    """Best and mean fitness per generation as a PNG; returns the path (its folder is made if missing)."""
    # an Agg figure, never pyplot: no global state, so this is safe from worker threads
    figure = new_figure(6.0, 3.8)
    figure.set_layout_engine("constrained")
    generations = np.arange(1, result.generations_done + 1)
    axes = figure.add_subplot()
    axes.plot(generations, result.best_fitness_by_generation, marker="o", markersize=3, label="best")
    axes.plot(generations, result.mean_fitness_by_generation, marker="s", markersize=3, label="mean")
    axes.set_xlabel("generation")
    axes.set_ylabel("fitness (mean resources deposited)")
    axes.set_title(title or f"GA fitness (P={result.settings.population}, T={result.settings.trials})")
    if result.generations_done:
        axes.set_xlim(0.5, result.generations_done + 0.5)
    axes.grid(alpha=0.3)
    axes.legend()
    return save_png(figure, path, dpi=120)


__all__ = ["plot_fitness"]
