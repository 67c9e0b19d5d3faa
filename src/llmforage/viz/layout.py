"""Initial arena pictures, the simulator's counterpart of the paper's figure ``fig:gazebo-distribution``
("Initial configuration of the Gazebo arena under each of the three resource distributions"): walls, the
red central collection zone, robots at their start poses with a heading tick, and the resources as black
dots.  With several nests (docs/mpfa.md, "Nests") every nest is drawn where ``cfg.nests.centres`` puts it,
numbered, with its arrival ring when ``nests.arrival_factor`` > 1 (``viz.scene.NestArtists``).

The layout is computed by the world layer with the very seed streams a trial gets
(``TrialSeeds.from_seed(seed).layout``, and ``.start`` for the start boxes of several nests, as
``engine.sim.Simulation`` does), so a picture for seed s shows exactly what trial s starts from; nothing is
simulated.  The one central nest's start grid is drawn without its start jitter.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection

from llmforage.config.models import DISTRIBUTIONS, SimConfig
from llmforage.engine.sim import TrialSeeds
from llmforage.viz.scene import (
    RESOURCE_COLOUR,
    RESOURCE_RADIUS,
    ROBOT_EDGE,
    NestArtists,
    NestView,
    arena_label,
    circles,
    config_nests,
    heading_segments,
    new_figure,
    save_png,
    setup_arena_axes,
)
from llmforage.world.layout import Arena, nest_start_poses, place_resources, start_poses

ROBOT_FILL = "#ffffff"


@dataclass(frozen=True)
class InitialLayout:
    """What a trial starts from: the arena, the (N, 2) resources, the (R, 3) start poses and the nests."""

    config: SimConfig
    seed: int
    arena: Arena
    items: np.ndarray
    poses: np.ndarray
    nests: NestView


def initial_layout(cfg: SimConfig, seed: int) -> InitialLayout:
    arena = Arena.from_config(cfg)
    seeds = TrialSeeds.from_seed(seed)
    items = place_resources(cfg, np.random.default_rng(seeds.layout), arena)
    nests = config_nests(cfg)
    centres = nests.positions
    central = len(centres) == 1 and not centres[0].any() and cfg.nests.start == "grid"
    if central:
        poses = start_poses(cfg.preset, cfg.trial.robots, arena)
    else:
        rng = np.random.default_rng(seeds.start)
        poses = nest_start_poses(
            cfg.preset, cfg.trial.robots, arena, cfg.nests, centres, rng, cfg.trial.start_jitter
        )
    return InitialLayout(config=cfg, seed=int(seed), arena=arena, items=items, poses=poses, nests=nests)


def _title(layout: InitialLayout) -> str:
    cfg = layout.config
    count = len(layout.nests.positions)
    nests = f" · {count} {'dynamic depots' if cfg.nests.dynamic else 'nests'}" if count > 1 else ""
    return (
        f"{cfg.resources.distribution} · N = {cfg.resources.count} · {arena_label(cfg.arena.size)}\n"
        f"{cfg.trial.robots} robots{nests} · seed {layout.seed}"
    )


def draw_layout(ax, layout: InitialLayout) -> NestArtists:
    """Draw ``layout`` on ``ax``; returns the nests' artists (where each nest is drawn)."""
    cfg = layout.config
    preset = cfg.preset
    setup_arena_axes(ax, cfg.arena.size, walls=preset.walls)
    nests = NestArtists(ax, layout.nests)
    circles(ax, layout.poses[:, :2], preset.radius, ROBOT_FILL, edgecolor=ROBOT_EDGE, linewidth=1.0, zorder=3)
    ax.add_collection(
        LineCollection(
            heading_segments(layout.poses, 1.6 * preset.radius), colors=ROBOT_EDGE, linewidths=1.2, zorder=4
        )
    )
    # Resources on top: a robot that starts over one must not hide it.
    circles(ax, layout.items, RESOURCE_RADIUS, RESOURCE_COLOUR, zorder=5)
    ax.set_title(_title(layout), fontsize=10)
    return nests


def plot_layout(cfg: SimConfig, seed: int, path: str | Path, dpi: float = 100.0) -> Path:
    """One PNG of the initial arena of trial ``seed`` under ``cfg``."""
    fig = new_figure(5.2, 5.6, dpi)
    ax = fig.add_axes((0.03, 0.02, 0.94, 0.84))
    draw_layout(ax, initial_layout(cfg, seed))
    return save_png(fig, path)


def plot_layouts(
    cfgs_by_distribution: dict[str, SimConfig], seed: int, path: str | Path, dpi: float = 100.0
) -> Path:
    """One PNG, one panel per distribution in the order clustered, powerlaw, random (the figure's a-c)."""
    if not cfgs_by_distribution:
        raise ValueError("plot_layouts needs at least one configuration")
    for name, cfg in cfgs_by_distribution.items():
        if cfg.resources.distribution != name:
            raise ValueError(
                f"panel {name!r} got a configuration with resources.distribution = "
                f"{cfg.resources.distribution!r}"
            )
    names = sorted(
        cfgs_by_distribution,
        key=lambda d: (DISTRIBUTIONS.index(d) if d in DISTRIBUTIONS else len(DISTRIBUTIONS), d),
    )
    k = len(names)
    fig = new_figure(4.6 * k, 5.2, dpi)
    for i, name in enumerate(names):
        ax = fig.add_axes((i / k + 0.01, 0.02, 1.0 / k - 0.02, 0.84))
        draw_layout(ax, initial_layout(cfgs_by_distribution[name], seed))
        ax.set_title(f"({chr(ord('a') + i)}) " + ax.get_title(), fontsize=10)
    return save_png(fig, path)
