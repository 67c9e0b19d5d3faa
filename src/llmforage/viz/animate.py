"""Animations (GIF, MP4) and single-frame snapshots of a recorded trial: the moving version of the
paper's arena figures (``fig:gazebo-distribution``, ``fig:cluster-example``), with walls, the red nest, the
resources still in the arena, pheromone waypoints fading with their weight, robots coloured by CPFA state
with a black dot when carrying, a short trail, and the clock with the deposited count.

Everything is read from a ``Trajectory`` (design.md: pictures never drive the simulation).  One set of
artists is built per animation and only their offsets, colours and segments change frame to frame; the
static scene is drawn once and blitted back, so a frame costs about 20 ms.
"""

from __future__ import annotations

import math
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.colors import to_rgba
from matplotlib.lines import Line2D

from llmforage.engine.codes import RobotState
from llmforage.engine.trajectory import Trajectory
from llmforage.viz.scene import (
    NEST_COLOUR,
    PHEROMONE_COLOUR,
    RESOURCE_COLOUR,
    RESOURCE_RADIUS,
    ROBOT_EDGE,
    STATE_COLOURS,
    TRAIL_COLOUR,
    arena_label,
    as_trajectory,
    check_trial,
    circles,
    has_walls,
    heading_segments,
    new_figure,
    save_png,
    setup_arena_axes,
)


class MissingFFmpegError(RuntimeError):
    """An MP4 was asked for but neither an ``ffmpeg`` on PATH nor the imageio-ffmpeg package is there."""


def frame_indices(n_frames: int, every: int = 1, max_frames: int | None = None) -> np.ndarray:
    """Recorded frames shown: every ``every``-th from the first; when that is more than ``max_frames``, the
    stride grows until it is not, so the whole trial is still covered (never truncated)."""
    if every < 1:
        raise ValueError(f"every = {every}; must be >= 1")
    if max_frames is not None and max_frames < 1:
        raise ValueError(f"max_frames = {max_frames}; must be >= 1 or None")
    stride = int(every)
    if max_frames is not None and math.ceil(n_frames / stride) > max_frames:
        stride = math.ceil(n_frames / max_frames)
    return np.arange(0, n_frames, stride)


class TrialScene:
    """The artists of one trial's picture; ``update(frame)`` moves them to a recorded frame."""

    def __init__(self, traj: Trajectory, trial: int, ax, trail: float = 20.0) -> None:
        self.traj = traj
        self.trial = check_trial(traj, trial)
        self.ax = ax
        self.n_robots = int(traj.robots[trial])
        frame_dt = traj.dt * traj.record_every
        self.trail_frames = max(0, int(round(trail / frame_dt)))
        self.items = np.asarray(traj.items[trial], dtype=float)
        self.n_items = len(self.items)
        size = float(traj.arena_size[trial])
        rr = float(traj.robot_radius)
        setup_arena_axes(ax, size, traj.nest_radius, walls=has_walls(traj, trial))
        self._black = np.array(to_rgba(RESOURCE_COLOUR))
        self._clear = np.zeros(4)
        self._state_rgba = np.array([to_rgba(STATE_COLOURS[s]) for s in RobotState])
        self._pher_rgb = np.array(to_rgba(PHEROMONE_COLOUR))[:3]
        self.item_art = circles(ax, self.items, RESOURCE_RADIUS, RESOURCE_COLOUR, zorder=3)
        # Marker size in points^2 ~ a resource's size at the default figure scale; pheromones are symbols.
        self.pher_art = ax.scatter(
            np.zeros(0), np.zeros(0), s=28, marker="D", linewidths=0, zorder=4, facecolors=PHEROMONE_COLOUR
        )
        self.trail_art = LineCollection([], colors=TRAIL_COLOUR, linewidths=1.0, alpha=0.6, zorder=5)
        ax.add_collection(self.trail_art)
        start = traj.poses[0, trial, : self.n_robots]
        self.robot_art = circles(
            ax, start[:, :2], rr, STATE_COLOURS[RobotState.DEPARTING], ROBOT_EDGE, linewidth=0.8, zorder=6
        )
        self.head_art = LineCollection(
            heading_segments(start, 1.6 * rr), colors=ROBOT_EDGE, linewidths=1.2, zorder=7
        )
        ax.add_collection(self.head_art)
        self.cargo_art = circles(ax, start[:, :2], 0.45 * rr, RESOURCE_COLOUR, zorder=8)
        # The clock sits just right of the arena, where it never hides a robot.
        self.text = ax.text(
            1.02,
            0.98,
            "",
            transform=ax.transAxes,
            ha="left",
            va="top",
            fontsize=9,
            family="monospace",
            zorder=9,
            bbox={"boxstyle": "round,pad=0.3", "facecolor": "white", "alpha": 0.85, "edgecolor": "#9e9e9e"},
        )
        self.total = int(self.n_items)

    def legend(self, fig) -> None:
        def dot(colour, label, marker="o", size=8, edge="none"):
            return Line2D([], [], ls="", marker=marker, ms=size, mfc=colour, mec=edge, label=label)

        handles = [dot(STATE_COLOURS[s], s.name.lower(), edge=ROBOT_EDGE) for s in RobotState]
        handles += [
            dot(RESOURCE_COLOUR, "resource / carried", size=4),
            dot(PHEROMONE_COLOUR, "pheromone", marker="D", size=5),
            dot(NEST_COLOUR, "nest", size=9),
            Line2D([], [], color=TRAIL_COLOUR, alpha=0.6, label="trail"),
        ]
        fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.7, 0.74), fontsize=8, frameon=False)

    def update(self, frame: int) -> list:
        traj, b, r = self.traj, self.trial, self.n_robots
        t = float(traj.frame_times[frame])
        alive = traj.items_alive_at(b, t)
        item_fc = np.where(alive[:, None], self._black, self._clear)
        self.item_art.set_facecolor(item_fc if len(item_fc) else self._clear[None])
        pher = traj.pheromones_at(b, t)
        self.pher_art.set_offsets(pher[:, :2])
        rgba = np.empty((len(pher), 4))
        rgba[:, :3] = self._pher_rgb
        rgba[:, 3] = np.clip(pher[:, 2], 0.0, 1.0)
        self.pher_art.set_facecolor(rgba)
        poses = traj.poses[frame, b, :r].astype(float)
        state = np.clip(traj.robot_state[frame, b, :r].astype(int), 0, len(RobotState) - 1)
        self.robot_art.set_offsets(poses[:, :2])
        self.robot_art.set_facecolor(self._state_rgba[state])
        self.head_art.set_segments(heading_segments(poses, 1.6 * traj.robot_radius))
        carrying = traj.carrying[frame, b, :r] > 0
        self.cargo_art.set_offsets(poses[:, :2])
        self.cargo_art.set_facecolor(np.where(carrying[:, None], self._black, self._clear))
        if self.trail_frames:
            lo = max(0, frame - self.trail_frames)
            path = traj.poses[lo : frame + 1, b, :r, :2].astype(float)
            self.trail_art.set_segments([path[:, i] for i in range(r)] if len(path) > 1 else [])
        self.text.set_text(
            f"t = {t:7.1f} s\n"
            f"deposited {int(traj.deposited[frame, b]):4d}\n"
            f"in arena  {int(traj.remaining[frame, b]):4d} / {self.total}"
        )
        return [self.item_art, self.pher_art, self.trail_art, self.robot_art, self.head_art, self.cargo_art]


def _scene_figure(traj: Trajectory, trial: int, trail: float, dpi: float):
    # Fixed axes rectangles (no tight/constrained layout): the layout is not recomputed on every frame.
    fig = new_figure(7.6, 5.6, dpi)
    ax = fig.add_axes((0.01, 0.01, 0.68, 0.9))
    scene = TrialScene(traj, trial, ax, trail=trail)
    scene.legend(fig)
    size = float(traj.arena_size[trial])
    fig.suptitle(
        f"trial {trial} · seed {int(traj.seeds[trial])} · {scene.n_robots} robots · "
        f"{scene.n_items} resources · {arena_label(size)}",
        x=0.35,
        y=0.97,
        fontsize=10,
    )
    return fig, scene


def _ffmpeg() -> str:
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        raise MissingFFmpegError(
            "writing .mp4 needs ffmpeg: install it (apt-get install ffmpeg) or the imageio-ffmpeg package "
            "(pip install imageio-ffmpeg), or write a .gif instead"
        ) from None
    return imageio_ffmpeg.get_ffmpeg_exe()


def _render_frames(fig, scene: TrialScene, frames: np.ndarray) -> Iterator[np.ndarray]:
    """(H, W, 3) uint8 pictures of the frames: the static scene (walls, nest, legend, title: most of the text
    rendering cost) is drawn once and blitted back under the moving artists."""
    canvas = fig.canvas
    moving = [*scene.update(int(frames[0])), scene.text]
    for artist in moving:
        artist.set_animated(True)
    try:
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        for frame in frames:
            canvas.restore_region(background)
            for artist in [*scene.update(int(frame)), scene.text]:
                fig.draw_artist(artist)
            yield np.asarray(canvas.buffer_rgba())[..., :3].copy()
    finally:
        for artist in moving:
            artist.set_animated(False)


def _write_gif(pictures: Iterator[np.ndarray], path: Path, fps: float) -> None:
    from PIL import Image

    # Quantized as they come (a palette image is a quarter of the RGB one); fast octree, no dithering, so
    # flat scene colours stay flat.  GIF delays are in 10 ms units, and
    # browsers slow anything under 20 ms down to 100 ms.
    frames = [
        Image.fromarray(p).quantize(colors=255, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
        for p in pictures
    ]
    delay = max(20, int(round(100.0 / fps)) * 10)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=delay, loop=0, optimize=False)


def _write_mp4(pictures: Iterator[np.ndarray], path: Path, fps: float) -> None:
    first = next(pictures)
    h, w = first.shape[:2]
    # yuv420p plays everywhere but needs even sides; the pad filter makes them so at any dpi.
    cmd = [
        _ffmpeg(), "-y", "-loglevel", "error",
        "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-",
        "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p", str(path),
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        proc.stdin.write(first.tobytes())
        for picture in pictures:
            proc.stdin.write(picture.tobytes())
        proc.stdin.close()
    except BrokenPipeError:
        pass
    err = proc.stderr.read().decode(errors="replace")
    if proc.wait() != 0:
        raise RuntimeError(f"ffmpeg failed writing {path}: {err.strip()}")


def animate(
    traj: Trajectory | str | Path,
    trial: int,
    path: str | Path,
    fps: float = 10.0,
    every: int = 1,
    max_frames: int | None = 300,
    trail: float = 20.0,
    dpi: float = 80.0,
) -> Path:
    """Write an animation of one trial: GIF (pillow) or MP4 (ffmpeg) by the path's suffix.

    ``every`` keeps every k-th recorded frame and ``max_frames`` caps the count (see ``frame_indices``);
    ``trail`` is the length of the drawn trail in simulated seconds.  matplotlib's own movie writers are
    not used because each of their frames redraws the whole figure, text included, at several times the
    cost of a blitted frame.
    """
    traj = as_trajectory(traj)
    check_trial(traj, trial)
    path = Path(path)
    if fps <= 0:
        raise ValueError(f"fps = {fps}; must be > 0")
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"{path}: animation format {suffix or '(none)'!r} not supported; use .gif or .mp4")
    if suffix == ".mp4":
        _ffmpeg()  # fail before rendering anything
    frames = frame_indices(traj.poses.shape[0], every, max_frames)
    fig, scene = _scene_figure(traj, trial, trail, dpi)
    path.parent.mkdir(parents=True, exist_ok=True)
    pictures = _render_frames(fig, scene, frames)
    (_write_gif if suffix == ".gif" else _write_mp4)(pictures, path, fps)
    return path


def snapshot(
    traj: Trajectory | str | Path,
    trial: int,
    t: float,
    path: str | Path,
    trail: float = 20.0,
    dpi: float = 100.0,
) -> Path:
    """One PNG of the recorded frame nearest to time ``t`` (s)."""
    traj = as_trajectory(traj)
    frame_dt = traj.dt * traj.record_every
    frame = int(np.clip(round(float(t) / frame_dt), 0, traj.poses.shape[0] - 1))
    fig, scene = _scene_figure(traj, trial, trail, dpi)
    scene.update(frame)
    return save_png(fig, path)
