"""The demo's pictures: the comparison box plot, the initial layout, and for the watched trial (one
LLM-Foraging trial with its decisions) an animation, the HTML viewer and a snapshot strip."""

from __future__ import annotations

import contextlib
from pathlib import Path

from llmforage.experiments.demo import Demo, comparison_rows, layout_configs
from llmforage.experiments.runner import RunResult


def watch_trial(watched: RunResult, records: list, out_dir: Path, trial: int = 0) -> dict[str, str]:
    """The recording of the watched policy, and of its trial ``trial`` an animation, the HTML viewer and a
    snapshot strip (pickup -> deposit -> decision), each with the trial's decisions from ``records``."""
    from llmforage.viz.animate import animate
    from llmforage.viz.decisions import trial_decisions
    from llmforage.viz.html import write_viewer
    from llmforage.viz.snapshots import NoTripError, snapshot_strip

    traj = watched.trajectory
    stem = f"{watched.policy}_trial{trial}"
    files = {"trajectory": str(traj.save(out_dir / f"{watched.policy}_trajectory.npz"))}
    decisions = trial_decisions(traj, trial, records or None)
    files["animation"] = str(animate(traj, trial, out_dir / f"{stem}.gif", decisions=decisions))
    files["viewer"] = str(write_viewer(traj, trial, out_dir / f"{stem}.html", decisions=decisions))
    # A trial too short for one whole trip has no strip.
    with contextlib.suppress(NoTripError):
        strip = snapshot_strip(traj, trial, out_dir / f"{stem}_snapshots.png", None, decisions)
        files["snapshots"] = str(strip)
    return files


def demo_pictures(demo: Demo, out_dir: Path) -> dict[str, str]:
    """Every picture of the demo, by name."""
    from llmforage.viz.layout import plot_layouts
    from llmforage.viz.plots import boxplot_comparison

    out_dir = Path(out_dir)
    files = {"boxplot": str(boxplot_comparison(comparison_rows(demo), out_dir / "comparison.png"))}
    files["layout"] = str(plot_layouts(layout_configs(), demo.seeds[0], out_dir / "layout.png"))
    if demo.watched.trajectory is not None:
        files.update(watch_trial(demo.watched, demo.llm_records, out_dir))
    return files
