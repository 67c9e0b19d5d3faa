"""A learned policy's learning curve as a picture (docs/llm-foraging.md, "Learned policy"): the mean
deposits of the training trials that finished in each rollout, against the decisions trained on.

The rows are those ``tuning.rl.train`` writes to ``learning_curve.csv``; ``train(..., plot=...)`` draws it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from llmforage.viz.scene import new_figure, save_png


def plot_learning_curve(
    rows: Sequence[Mapping[str, Any]], path: str | Path, title: str | None = None, window: int = 10
) -> Path:
    """Mean deposits per finished training trial by rollout, and its running mean over ``window``
    rollouts, as a PNG; returns the path."""
    kept = [r for r in rows if r.get("mean_deposited") not in ("", None)]
    steps = np.array([float(r["timesteps"]) for r in kept])
    means = np.array([float(r["mean_deposited"]) for r in kept])
    figure = new_figure(6.0, 3.8)
    figure.set_layout_engine("constrained")
    axes = figure.add_subplot()
    axes.plot(steps, means, lw=0.8, alpha=0.5, label="trials finished in the rollout")
    if len(means) >= window:
        smooth = np.convolve(means, np.ones(window) / window, mode="valid")
        axes.plot(steps[window - 1 :], smooth, lw=1.8, label=f"running mean of {window} rollouts")
    axes.set_xlabel("decisions trained on (timesteps)")
    axes.set_ylabel("resources deposited per trial")
    axes.set_title(title or "learned policy: training trials")
    axes.grid(alpha=0.3)
    axes.legend(loc="lower right")
    return save_png(figure, path, dpi=120)


__all__ = ["plot_learning_curve"]
