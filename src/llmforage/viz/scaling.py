"""The scaling curve's picture (docs/mpfa.md, "Swarms"): deposits per robot per minute against team size at
constant density, one line per variant (CPFA, static MPFA, dynamic MPFA), drawn from the data of
experiments.scaling.scaling_curve and never re-running anything."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from llmforage.viz.scene import new_figure, save_png

COLOURS = {"CPFA": "#d62020", "static_MPFA": "#1f77b4", "dynamic_MPFA": "#2ca02c"}
LABELS = {"CPFA": "CPFA (one nest)", "static_MPFA": "static MPFA (a nest per 6 robots)",
          "dynamic_MPFA": "dynamic MPFA (a depot per 6 robots)"}  # fmt: skip


def scaling_figure(curve: dict[str, Any], path: str | Path, dpi: float = 120.0) -> Path:
    fig = new_figure(7.0, 4.6, dpi=dpi)
    ax = fig.add_subplot(1, 1, 1)
    for variant, points in curve["curves"].items():
        robots = [p["robots"] for p in points]
        rates = [p["per_robot_per_min_mean"] for p in points]
        ax.errorbar(
            robots, rates, yerr=[p["per_robot_per_min_sd"] for p in points],
            color=COLOURS.get(variant), marker="o", capsize=3, lw=1.6, label=LABELS.get(variant, variant),
        )  # fmt: skip
    ax.set_xscale("log")
    ax.set_xticks(curve["sizes"])
    ax.set_xticklabels([f"{n:,}" for n in curve["sizes"]], fontsize=7)
    ax.set_xlabel("robots (arena grows with the team: 0.24 robots per m²)")
    ax.set_ylabel("deposits per robot per minute")
    ax.set_ylim(bottom=0)
    setup = curve["setup"]
    ax.set_title(
        f"{setup['robot']}, {setup['items_per_robot']} {setup['distribution']} items per robot, "
        f"{setup['duration_s']:g} s",
        fontsize=9,
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_png(fig, path)


__all__ = ["scaling_figure"]
