"""What every picture of the arena shares: colours, off-screen figures, the static scene (walls, floor) in
the look of the paper's ``fig:gazebo-distribution`` (red collection zone, black resources, a walled square)
and the nests.

The nests are docs/mpfa.md, "Nests": every nest of the trial at its position, a red disk of the preset's
nest radius, with a faint ring at the arrival radius (``nests.arrival_factor`` x the radius) where that is
larger, numbered by its index when there are several; for docs/mpfa.md, "Dynamic depots", each depot also
draws the track it has moved along so far.  ``NestView`` is what is drawn at one moment (``config_nests``
for a configuration's start, ``RecordedNests.at`` for a recorded frame; a trajectory saved before several
nests existed is one nest at the origin), ``NestArtists`` draws it and moves it frame to frame.

Figures are made with ``matplotlib.figure.Figure`` on an Agg canvas, never through pyplot, so drawing works
without a display and leaves matplotlib's global backend alone for whoever imports us.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from llmforage.config.models import SimConfig
from llmforage.engine.codes import RobotState
from llmforage.engine.trajectory import Trajectory
from llmforage.experiments.summary import policy_family

NEST_COLOUR = "#d62020"
DEPOT_TRACK_COLOUR = "#8b1a1a"
#: Opacity of the arrival ring, a hint around the nest rather than a second nest.
ARRIVAL_ALPHA = 0.35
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


def setup_arena_axes(ax, size: float, walls: bool = True) -> None:
    """Floor and walls (the square of side ``size`` centred on the origin); no axis frame, so the only dark
    square in the picture is the wall.  The nests are ``NestArtists``."""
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


@dataclass(frozen=True)
class NestView:
    """What a picture draws of a trial's nests at one moment: ``positions`` (N, 2) m in nest order, the
    disks' ``radius``, the ``arrival`` ring's radius (0: none, arrival_factor <= 1) and, for dynamic
    depots, each depot's ``tracks`` so far ((k, 2) positions up to the moment; empty for static nests)."""

    positions: np.ndarray
    radius: float
    arrival: float = 0.0
    tracks: tuple[np.ndarray, ...] = ()

    @property
    def numbered(self) -> bool:
        return len(self.positions) > 1

    @property
    def labels(self) -> list[str]:
        """The number drawn beside each nest: its index (nest 0 first, as in the configuration)."""
        return [str(k) for k in range(len(self.positions))] if self.numbered else []


def arrival_radius(factor: float, radius: float) -> float:
    """The arrival ring's radius: ``factor`` x ``radius`` when that is larger than the nest, else 0 (none)."""
    return float(factor) * float(radius) if factor > 1.0 else 0.0


def config_nests(cfg: SimConfig) -> NestView:
    """The nests a trial of ``cfg`` starts with (docs/mpfa.md, "Nests"): ``cfg.nests.centres``."""
    radius = float(cfg.preset.nest_radius)
    positions = np.asarray(cfg.nests.centres(cfg.arena.size), dtype=float).reshape(-1, 2)
    return NestView(positions, radius, arrival_radius(cfg.nests.arrival_factor, radius))


@dataclass(frozen=True)
class RecordedNests:
    """A recorded trial's nests in every frame: ``track`` (F, N, 2) from ``Trajectory.nest_positions``;
    ``dynamic`` depots draw their tracks (docs/mpfa.md, "Dynamic depots")."""

    track: np.ndarray
    radius: float
    arrival: float
    dynamic: bool

    @classmethod
    def of(cls, traj: Trajectory, trial: int) -> RecordedNests:
        track = np.asarray(traj.nest_positions(trial), dtype=float)
        radius = float(traj.nest_radius)
        cfg = trial_config(traj, trial)
        if cfg is None:  # no configuration to read: dynamic when the recorded nests moved
            return cls(track, radius, 0.0, bool(len(track) and np.ptp(track, axis=0).any()))
        return cls(track, radius, arrival_radius(cfg.nests.arrival_factor, radius), bool(cfg.nests.dynamic))

    def at(self, frame: int) -> NestView:
        positions = self.track[frame]
        tracks = tuple(self.track[: frame + 1, k] for k in range(positions.shape[0])) if self.dynamic else ()
        return NestView(positions, self.radius, self.arrival, tracks)


class NestArtists:
    """The artists of a ``NestView``: per nest a red disk, the arrival ring and its number (several nests),
    and the depots' tracks as thin lines under them; ``update`` moves them to another view of the same
    nests.  Labels are clipped to the axes, so a zoomed panel does not draw them beyond its frame."""

    def __init__(self, ax, view: NestView, zorder: float = 2.0) -> None:
        self.ax = ax
        self.track_art = LineCollection(
            [], colors=DEPOT_TRACK_COLOUR, linewidths=1.0, alpha=0.8, zorder=zorder - 0.2
        )
        ax.add_collection(self.track_art)
        self.disks, self.rings, self.labels = [], [], []
        reach = max(view.radius, view.arrival)
        self._label_offset = np.full(2, 0.72 * reach + 0.03)
        for xy, label in itertools.zip_longest(view.positions, view.labels):
            centre = (float(xy[0]), float(xy[1]))
            if view.arrival > 0:
                ring = Circle(centre, view.arrival, fill=False, edgecolor=NEST_COLOUR, linewidth=1.2)
                ring.set(alpha=ARRIVAL_ALPHA, zorder=zorder - 0.1)
                self.rings.append(ax.add_patch(ring))
            disk = Circle(centre, view.radius, facecolor=NEST_COLOUR, edgecolor="none", zorder=zorder)
            self.disks.append(ax.add_patch(disk))
            if label is not None:
                x, y = np.asarray(centre) + self._label_offset
                text = ax.text(x, y, label, ha="left", va="bottom", fontsize=8, fontweight="bold")
                text.set(color=DEPOT_TRACK_COLOUR, zorder=zorder + 0.1, clip_on=True)
                self.labels.append(text)
        self.view = view
        self.update(view)

    def update(self, view: NestView) -> list:
        for k, xy in enumerate(view.positions):
            centre = (float(xy[0]), float(xy[1]))
            self.disks[k].set_center(centre)
            if self.rings:
                self.rings[k].set_center(centre)
            if self.labels:
                self.labels[k].set_position(tuple(np.asarray(centre) + self._label_offset))
        self.track_art.set_segments([t for t in view.tracks if len(t) > 1])
        self.view = view
        return self.artists()

    def centres(self) -> np.ndarray:
        """(N, 2) where the disks are drawn now."""
        return np.array([d.center for d in self.disks], dtype=float).reshape(-1, 2)

    def artists(self) -> list:
        """Everything ``update`` changes, in drawing order (tracks under rings under disks under labels)."""
        return [self.track_art, *self.rings, *self.disks, *self.labels]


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


def trial_config(traj: Trajectory, trial: int) -> SimConfig | None:
    """The trial's configuration as recorded, or None when it does not parse (an older recording)."""
    try:
        return SimConfig.model_validate_json(traj.configs[trial])
    except (ValueError, IndexError):
        return None


def has_walls(traj: Trajectory, trial: int) -> bool:
    """Whether the trial's robot preset has walls; a config that does not parse is drawn walled."""
    cfg = trial_config(traj, trial)
    return True if cfg is None else cfg.preset.walls
