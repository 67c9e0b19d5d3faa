"""The team-size curve's picture (deposits vs robots for a fixed arena, with the nest
jam), drawn from the data of experiments.teamsize.team_size_curve and never re-running anything.

Two panels over the team size: (a) deposits per trial, mean +- sd, and deposits per robot on a second
axis; (b) the queue near the nest (robots within 1 m of its centre: mean over time and the most at once)
and, on a second axis, the fraction of the robot-time spent within 1 m of the nest that collision
avoidance was active.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from llmforage.viz.scene import new_figure, save_png

DEPOSIT_COLOUR = "#ff7f0e"
PER_ROBOT_COLOUR = "#1f77b4"
QUEUE_COLOUR = "#d62020"
AVOID_COLOUR = "#6a3d9a"
NEAR_BAND = "0-1m"


def _value(measure: dict[str, Any]) -> tuple[float, float]:
    mean, sd = measure["mean"], measure["sd"]
    return (float("nan") if mean is None else mean), (0.0 if sd is None else sd)


def team_size_figure(curve: dict[str, Any], path: str | Path, dpi: float = 120.0) -> Path:
    sizes = curve["sizes"]
    robots = [s["robots"] for s in sizes]
    setup = curve["setup"]
    fig = new_figure(7.0, 7.2, dpi=dpi)
    top = fig.add_subplot(2, 1, 1)
    top.errorbar(
        robots, [s["deposits_mean"] for s in sizes], yerr=[s["deposits_sd"] for s in sizes],
        color=DEPOSIT_COLOUR, marker="o", capsize=3, lw=1.6, label="deposits per trial (mean ± sd)",
    )  # fmt: skip
    top.set_ylabel("deposits per trial", color=DEPOSIT_COLOUR)
    top.set_ylim(bottom=0)
    right = top.twinx()
    per_robot = [s["deposits_per_robot_mean"] for s in sizes]
    right.errorbar(
        robots, per_robot, yerr=[s["deposits_per_robot_sd"] for s in sizes], color=PER_ROBOT_COLOUR,
        marker="s", ms=4, capsize=2, lw=1.0, ls="--", label="deposits per robot",
    )  # fmt: skip
    right.set_ylabel("deposits per robot", color=PER_ROBOT_COLOUR)
    right.set_ylim(bottom=0)
    handles = top.get_legend_handles_labels()[0] + right.get_legend_handles_labels()[0]
    top.legend(handles, [h.get_label() for h in handles], fontsize=8, loc="upper right")
    top.set_title(
        f"{setup['robot']}, {setup['arena_m']:g} x {setup['arena_m']:g} m, {setup['resources']} "
        f"{setup['distribution']}, {setup['duration_s']:g} s, {curve['trials']} trials per size",
        fontsize=9,
    )
    bottom = fig.add_subplot(2, 1, 2, sharex=top)
    queue = [_value(s["nest"]["queue_within_1m_mean"]) for s in sizes]
    most = [_value(s["nest"]["queue_within_1m_max"])[0] for s in sizes]
    bottom.errorbar(
        robots, [q[0] for q in queue], yerr=[q[1] for q in queue], color=QUEUE_COLOUR, marker="o", capsize=3,
        lw=1.6, label="robots within 1 m of the nest (mean over time)",
    )  # fmt: skip
    bottom.plot(robots, most, color=QUEUE_COLOUR, ls=":", marker=".", lw=1.0, label="most at once (mean)")
    bottom.plot(robots, robots, color="#999999", lw=0.8, ls="--", label="the whole team")
    bottom.set_ylabel("robots near the nest", color=QUEUE_COLOUR)
    bottom.set_xlabel("robots")
    bottom.set_xticks(robots)
    bottom.tick_params(axis="x", labelsize=7)
    bottom.set_ylim(bottom=0)
    share = bottom.twinx()
    avoid = [_value(s["nest"]["avoidance_active_frac_by_distance"][NEAR_BAND]) for s in sizes]
    share.plot(
        robots, [a[0] for a in avoid], color=AVOID_COLOUR, marker="^", lw=1.0,
        label="avoidance active, fraction of the time within 1 m",
    )  # fmt: skip
    share.set_ylim(0, 1)
    share.set_ylabel("avoidance active within 1 m", color=AVOID_COLOUR)
    handles = bottom.get_legend_handles_labels()[0] + share.get_legend_handles_labels()[0]
    bottom.legend(handles, [h.get_label() for h in handles], fontsize=7, loc="upper left")
    fig.tight_layout()
    return save_png(fig, path)


__all__ = ["team_size_figure"]
