"""What every picture of the arena shares: colours, off-screen figures and the static scene (walls, floor,
nest) in the look of the paper's ``fig:gazebo-distribution``: red central collection zone, black
resources, a walled square.

Figures are made with ``matplotlib.figure.Figure`` on an Agg canvas, never through pyplot, so drawing works
without a display and leaves matplotlib's global backend alone for whoever imports us.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from llmforage.config.models import SimConfig
from llmforage.engine.codes import RobotState
from llmforage.engine.trajectory import Trajectory
from llmforage.experiments.summary import policy_family

NEST_COLOUR = "#d62020"
RESOURCE_COLOUR = "#000000"
WALL_COLOUR = "#222222"
FLOOR_COLOUR = "#eeeeee"
ROBOT_EDGE = "#1a1a1a"
PHEROMONE_COLOUR = "#8e24aa"
TRAIL_COLOUR = "#607d8b"
# Drawn resource radius (m): below half the 0.10 m minimum separation, so neighbours never touch.
RESOURCE_RADIUS = 0.04

STATE_COLOURS: dict[RobotState, str] = {
    RobotState.DEPARTING: "#1f77b4",
    RobotState.SEARCHING: "#ff9800",
    RobotState.RETURNING: "#2ca02c",
    RobotState.WAITING: "#9e9e9e",
    RobotState.SURVEYING: "#e91e63",
}

# The paper's box plot: LLM-Foraging blue, GA-CPFA orange; then rules green (one colour per family of
# experiments.summary.POLICY_FAMILIES), others from the rest of tab10.
_FAMILY_COLOURS: tuple[str, ...] = ("#1f77b4", "#ff7f0e", "#2ca02c")
_OTHER_COLOURS = ("#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def policy_colours(names: list[str], overrides: dict[str, str] | None = None) -> dict[str, str]:
    """A distinct colour per policy: the paper's for known families, unused tab10 colours for the others
    (and for a second member of a family already drawn, e.g. both ``cpfa`` and ``ga-cpfa``)."""
    out: dict[str, str] = dict(overrides or {})
    used = set(out.values())
    for name in names:
        if name in out:
            continue
        rank = policy_family(name)
        if rank < len(_FAMILY_COLOURS) and _FAMILY_COLOURS[rank] not in used:
            out[name] = _FAMILY_COLOURS[rank]
        else:
            spare = [c for c in _OTHER_COLOURS if c not in used] or list(_OTHER_COLOURS)
            out[name] = spare[0]
        used.add(out[name])
    return out


def new_figure(width: float, height: float, dpi: float = 100.0) -> Figure:
    fig = Figure(figsize=(width, height), dpi=dpi, facecolor="white")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: str | Path, dpi: float | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=dpi or fig.dpi, facecolor="white")
    return path


def setup_arena_axes(ax, size: float, nest_radius: float, walls: bool = True) -> None:
    """Floor, walls (the square of side ``size`` centred on the nest) and the nest disk; no axis frame,
    so the only dark square in the picture is the wall."""
    half = size / 2.0
    margin = 0.03 * size
    ax.set_xlim(-half - margin, half + margin)
    ax.set_ylim(-half - margin, half + margin)
    ax.set_aspect("equal")
    ax.set_axis_off()
    ax.add_patch(Rectangle((-half, -half), size, size, facecolor=FLOOR_COLOUR, edgecolor="none", zorder=0))
    ax.add_patch(
        Rectangle(
            (-half, -half),
            size,
            size,
            fill=False,
            edgecolor=WALL_COLOUR if walls else "#9e9e9e",
            linewidth=3.0 if walls else 1.0,
            linestyle="-" if walls else "--",
            zorder=1,
        )
    )
    ax.add_patch(Circle((0.0, 0.0), nest_radius, facecolor=NEST_COLOUR, edgecolor="none", zorder=2))


def circles(ax, xy: np.ndarray, radius: float, facecolor, edgecolor="none", linewidth=0.0, zorder=3):
    """Disks of a true radius in metres (EllipseCollection, units='xy'), whose offsets and colours can be
    updated frame to frame without new artists."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    n = max(len(xy), 1)
    coll = EllipseCollection(
        widths=np.full(n, 2 * radius),
        heights=np.full(n, 2 * radius),
        angles=np.zeros(n),
        units="xy",
        offsets=xy if len(xy) else np.zeros((0, 2)),
        offset_transform=ax.transData,
        facecolors=facecolor,
        edgecolors=edgecolor,
        linewidths=linewidth,
        zorder=zorder,
    )
    ax.add_collection(coll)
    return coll


def heading_segments(poses: np.ndarray, length: float) -> np.ndarray:
    """(R, 2, 2) segments from each robot's centre along its heading."""
    x, y, th = poses[:, 0], poses[:, 1], poses[:, 2]
    tip = np.stack([x + length * np.cos(th), y + length * np.sin(th)], axis=1)
    return np.stack([np.stack([x, y], axis=1), tip], axis=1)


def arena_label(size: float) -> str:
    return f"{size:g}×{size:g} m"


def as_trajectory(traj: Trajectory | str | Path) -> Trajectory:
    """A trajectory, or the path of one saved with ``Trajectory.save``."""
    return traj if isinstance(traj, Trajectory) else Trajectory.load(traj)


def check_trial(traj: Trajectory, trial: int) -> int:
    if not 0 <= trial < traj.n_trials:
        raise ValueError(f"trial = {trial}; this trajectory holds trials 0..{traj.n_trials - 1}")
    return int(trial)


def has_walls(traj: Trajectory, trial: int) -> bool:
    """Whether the trial's robot preset has walls; a config that does not parse is drawn walled."""
    try:
        return SimConfig.model_validate_json(traj.configs[trial]).preset.walls
    except (ValueError, IndexError):
        return True
