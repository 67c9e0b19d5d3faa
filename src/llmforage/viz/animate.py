"""Animations (GIF, MP4) and single-frame snapshots of a recorded trial: the moving version of the
paper's arena figures (``fig:gazebo-distribution``, ``fig:cluster-example``) and of its video, with walls,
every red nest where it is in that frame (``Trajectory.nest_positions``; numbered when several, with the
arrival ring, docs/mpfa.md, "Nests") and each dynamic depot's track so far (docs/mpfa.md, "Dynamic
depots"), the resources still in the arena, pheromone waypoints fading with their weight, robots
coloured by CPFA state (SURVEYING included) with their heading and a black dot when carrying, a short trail,
the clock with the deposited count, and every decision point as it happens: a ring on the robot while it
waits for its answer and a panel with the event, the action carried out and the model's clipped rationale
(docs/llm-foraging.md, "Three decision points").

Everything is read from a ``Trajectory`` and a decision log (docs/design.md, "The one loop": pictures
never drive the simulation).  One set of artists is built per animation and only their offsets, colours,
segments and texts change frame to frame; the static scene is drawn once and blitted back, and so is the
decision panel between decisions, so a picture costs about 10 to 30 ms (``benchmarks/watch_pictures.py``).
"""

from __future__ import annotations

import math
import shutil
import subprocess
import textwrap
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.colors import to_rgba
from matplotlib.lines import Line2D

from llmforage.engine.codes import RobotState
from llmforage.engine.trajectory import Trajectory
from llmforage.viz.decisions import PlacedDecision, action_label, event_label, one_line
from llmforage.viz.scene import (
    DEPOT_TRACK_COLOUR,
    NEST_COLOUR,
    PHEROMONE_COLOUR,
    RESOURCE_COLOUR,
    RESOURCE_RADIUS,
    ROBOT_EDGE,
    STATE_COLOURS,
    TRAIL_COLOUR,
    NestArtists,
    RecordedNests,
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


DECISION_COLOUR = "#ffb300"
FOCUS_COLOUR = "#00bcd4"
#: Simulated seconds a decision's ring stays on after the engine carried the action out.
DECISION_LINGER_S = 4.0
#: Decisions listed in the panel, newest first, and the width of its lines (characters).
DECISION_ROWS = 3
DECISION_LINE = 38


def decision_lines(decision: PlacedDecision, width: int = DECISION_LINE) -> list[str]:
    """The panel's lines for one decision: when, who, the event, the action carried out (and the fallback
    reason when the model's answer was not used), then the model's rationale clipped to two lines."""
    head = f"{decision.time:6.1f} s  robot {decision.robot}  {event_label(decision.event)}"
    action = f"-> {action_label(decision.action)}" + (" (infeasible)" if decision.infeasible else "")
    lines = [one_line(head, width), "  " + one_line(action, width - 2)]
    if decision.fallback:
        lines.append("  " + one_line(f"fallback: {decision.fallback}", width - 2))
    if decision.rationale:
        quoted = one_line(decision.rationale, 2 * (width - 4))
        lines += ["    " + part for part in textwrap.wrap(f'"{quoted}"', width - 4)[:2]]
    return lines


class TrialScene:
    """The artists of one trial's picture; ``update(frame)`` moves them to a recorded frame.

    ``decisions`` (``viz.decisions.trial_decisions``) adds the decision rings and, with ``panel``, the list
    of the latest decisions; ``focus`` rings one robot (the snapshot strip); ``clock`` is the text box of
    time and deposits right of the arena."""

    def __init__(
        self,
        traj: Trajectory,
        trial: int,
        ax,
        trail: float = 20.0,
        decisions: list[PlacedDecision] | None = None,
        focus: int | None = None,
        clock: bool = True,
        panel: bool = True,
    ) -> None:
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
        setup_arena_axes(ax, size, walls=has_walls(traj, trial))
        # Static nests are part of the background; dynamic depots move with the frame.
        self.nest_source = RecordedNests.of(traj, trial)
        self.nest_art = NestArtists(ax, self.nest_source.at(0))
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
        self.decisions = list(decisions or [])
        self._asked = np.array([d.time for d in self.decisions])
        self._until = np.array([d.shown_until + DECISION_LINGER_S for d in self.decisions])
        self._who = np.array([d.robot for d in self.decisions], dtype=int)
        self._decision_rgba = np.array(to_rgba(DECISION_COLOUR))
        self.ring_art = circles(
            ax, start[:, :2], 1.9 * rr, "none", np.zeros((self.n_robots, 4)), linewidth=2.0, zorder=9
        )
        self.focus = focus
        self.focus_art = None
        if focus is not None:
            if not 0 <= focus < self.n_robots:
                raise ValueError(f"robot = {focus}; trial {trial} has robots 0..{self.n_robots - 1}")
            self.focus_art = circles(
                ax, start[focus : focus + 1, :2], 2.8 * rr, "none", FOCUS_COLOUR, linewidth=2.0, zorder=9
            )
        box = {"boxstyle": "round,pad=0.3", "facecolor": "white", "alpha": 0.85, "edgecolor": "#9e9e9e"}
        # The clock and the decision panel sit right of the arena, where they never hide a robot.
        self.text = ax.text(
            1.02, 0.98, "", transform=ax.transAxes, ha="left", va="top", fontsize=9, family="monospace",
            zorder=9, bbox=box, visible=clock,
        )  # fmt: skip
        self.panel = ax.text(
            1.02, 0.40, "", transform=ax.transAxes, ha="left", va="top", fontsize=7, family="monospace",
            zorder=9, bbox=box, visible=panel and bool(self.decisions),
        )  # fmt: skip
        self._panel_shown: int | None = None
        self.panel_changed = True  # whether the last update changed the panel's text
        self.total = int(self.n_items)

    def legend(self, fig, **placement) -> None:
        """The key of colours and symbols; ``placement`` overrides where (``Figure.legend`` keywords)."""

        def dot(colour, label, marker="o", size=8, edge="none"):
            return Line2D([], [], ls="", marker=marker, ms=size, mfc=colour, mec=edge, label=label)

        handles = [dot(STATE_COLOURS[s], s.name.lower(), edge=ROBOT_EDGE) for s in RobotState]
        handles += [
            dot(RESOURCE_COLOUR, "resource / carried", size=4),
            dot(PHEROMONE_COLOUR, "pheromone", marker="D", size=5),
            dot(NEST_COLOUR, "nest" if len(self.nest_art.disks) == 1 else "nest (its number)", size=9),
        ]
        if self.nest_art.rings:
            handles.append(dot("none", "arrival zone", size=10, edge=NEST_COLOUR))
        if self.nest_source.dynamic:
            handles.append(Line2D([], [], color=DEPOT_TRACK_COLOUR, alpha=0.8, label="depot track"))
        handles.append(Line2D([], [], color=TRAIL_COLOUR, alpha=0.6, label="trail"))
        if self.decisions:
            handles.append(dot("none", "decision", size=10, edge=DECISION_COLOUR))
        where = {"loc": "upper left", "bbox_to_anchor": (0.7, 0.74), "fontsize": 8, "frameon": False}
        fig.legend(handles=handles, **{**where, **placement})

    def artists(self) -> list:
        """Everything ``update`` changes, in drawing order (dynamic depots first, under everything)."""
        nests = self.nest_art.artists() if self.nest_source.dynamic else []
        moving = [
            *nests,
            self.item_art,
            self.pher_art,
            self.trail_art,
            self.robot_art,
            self.head_art,
            self.cargo_art,
        ]
        moving.append(self.ring_art)
        if self.focus_art is not None:
            moving.append(self.focus_art)
        return [*moving, self.text, self.panel]

    def latest_decision(self, t: float) -> int:
        """Index of the last decision asked at or before ``t`` (-1: none yet)."""
        return int(np.searchsorted(self._asked, t + 1e-9, side="right")) - 1

    def update(self, frame: int) -> list:
        traj, b, r = self.traj, self.trial, self.n_robots
        t = float(traj.frame_times[frame])
        if self.nest_source.dynamic:
            self.nest_art.update(self.nest_source.at(frame))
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
        deciding = np.zeros(r, dtype=bool)
        live = (self._asked <= t + 1e-9) & (self._until >= t)
        deciding[self._who[live]] = True
        self.ring_art.set_offsets(poses[:, :2])
        self.ring_art.set_edgecolor(np.where(deciding[:, None], self._decision_rgba, self._clear))
        if self.focus_art is not None:
            self.focus_art.set_offsets(poses[self.focus : self.focus + 1, :2])
        self.text.set_text(
            f"t = {t:7.1f} s\n"
            f"deposited {int(traj.deposited[frame, b]):4d}\n"
            f"in arena  {int(traj.remaining[frame, b]):4d} / {self.total}"
        )
        self._update_panel(t)
        return self.artists()

    def _update_panel(self, t: float) -> None:
        newest = self.latest_decision(t)
        self.panel_changed = newest != self._panel_shown
        if not self.panel_changed:
            return
        self._panel_shown = newest
        if newest < 0:
            self.panel.set_text("decisions\n(none yet)")
            return
        lines = [f"decisions ({newest + 1} so far)"]
        for index in range(newest, max(-1, newest - DECISION_ROWS), -1):
            lines += decision_lines(self.decisions[index])
        self.panel.set_text("\n".join(lines))


def frames_for_speed(n_frames: int, frame_dt: float, fps: float, speed: float) -> np.ndarray:
    """Recorded frames shown at ``speed`` simulated seconds per second of video and ``fps`` pictures per
    second: every k-th, k = speed / (fps * frame_dt) rounded, which must be at least 1 (a recording cannot
    be played slower than one recorded frame per picture)."""
    if not (fps > 0 and speed > 0):
        raise ValueError(f"fps = {fps:g} and speed = {speed:g}; both must be > 0")
    stride = int(round(speed / (fps * frame_dt)))
    if stride < 1:
        raise ValueError(
            f"speed = {speed:g}x at {fps:g} fps is slower than this recording allows (a frame every "
            f"{frame_dt:g} s): the slowest is {fps * frame_dt:g}x; lower the fps or raise the speed"
        )
    return np.arange(0, n_frames, stride)


def _scene_figure(
    traj: Trajectory, trial: int, trail: float, dpi: float, decisions: list[PlacedDecision] | None = None
):
    # Fixed axes rectangles (no tight/constrained layout): the layout is not recomputed on every frame.
    fig = new_figure(7.6, 5.6, dpi)
    ax = fig.add_axes((0.01, 0.01, 0.68, 0.9))
    scene = TrialScene(traj, trial, ax, trail=trail, decisions=decisions)
    scene.legend(fig)
    fig.suptitle(trial_title(traj, trial), x=0.35, y=0.97, fontsize=10)
    return fig, scene


def trial_title(traj: Trajectory, trial: int) -> str:
    return (
        f"trial {trial} · seed {int(traj.seeds[trial])} · {int(traj.robots[trial])} robots · "
        f"{len(traj.items[trial])} resources · {arena_label(float(traj.arena_size[trial]))}"
    )


def _ffmpeg() -> str:
    """The ffmpeg binary imageio-ffmpeg ships (a known build), else one on PATH."""
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        pass
    found = shutil.which("ffmpeg")
    if found:
        return found
    raise MissingFFmpegError(
        "writing .mp4 needs ffmpeg: install the imageio-ffmpeg package (pip install imageio-ffmpeg) or an "
        "ffmpeg on PATH (apt-get install ffmpeg), or write a .gif instead"
    )


def _render_frames(
    fig, scene: TrialScene, frames: np.ndarray, progress: Callable[[int, int], None] | None = None
) -> Iterator[np.ndarray]:
    """(H, W, 3) uint8 pictures of the frames: the static scene (walls, nest, legend, title: most of the text
    rendering cost) is drawn once and blitted back under the moving artists.  The decision panel, many lines
    of text that change only when a decision comes, is drawn over that background only when it changes, and
    the result is blitted back until the next change.  It lies right of the arena, clear of the artists
    drawn over it."""
    canvas = fig.canvas
    moving = scene.update(int(frames[0]))
    for artist in moving:
        artist.set_animated(True)
    try:
        canvas.draw()
        static = canvas.copy_from_bbox(fig.bbox)
        with_panel = None
        for done, frame in enumerate(frames, start=1):
            artists = scene.update(int(frame))
            if with_panel is None or scene.panel_changed:
                canvas.restore_region(static)
                fig.draw_artist(scene.panel)
                with_panel = canvas.copy_from_bbox(fig.bbox)
            else:
                canvas.restore_region(with_panel)
            for artist in artists:
                if artist is not scene.panel:
                    fig.draw_artist(artist)
            yield np.asarray(canvas.buffer_rgba())[..., :3].copy()
            if progress is not None:
                progress(done, len(frames))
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
    frames[0].save(
        path, format="GIF", save_all=True, append_images=frames[1:], duration=delay, loop=0, optimize=False
    )


def _write_mp4(pictures: Iterator[np.ndarray], path: Path, fps: float) -> None:
    first = next(pictures)
    h, w = first.shape[:2]
    # yuv420p plays everywhere but needs even sides; the pad filter makes them so at any dpi.
    cmd = [
        _ffmpeg(), "-y", "-loglevel", "error",
        "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-",
        "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p",
        "-f", "mp4", str(path),
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        proc.stdin.write(first.tobytes())
        for picture in pictures:
            proc.stdin.write(picture.tobytes())
        proc.stdin.close()
    except BrokenPipeError:
        pass
    finally:
        if proc.poll() is None and not proc.stdin.closed:
            proc.kill()  # an exception while rendering: no half-written video
    err = proc.stderr.read().decode(errors="replace")
    if proc.wait() != 0:
        raise RuntimeError(f"ffmpeg failed writing {path}: {err.strip()}")


ANIMATION_SUFFIXES = (".gif", ".mp4")


def animation_frames(
    traj: Trajectory,
    fps: float = 10.0,
    every: int = 1,
    max_frames: int | None = 300,
    speed: float | None = None,
) -> np.ndarray:
    """The recorded frames an animation shows: at ``speed`` (``frames_for_speed``) when given, else every
    ``every``-th capped at ``max_frames`` (``frame_indices``)."""
    if not fps > 0:
        raise ValueError(f"fps = {fps}; must be > 0")
    n_frames = traj.poses.shape[0]
    if speed is not None:
        return frames_for_speed(n_frames, traj.dt * traj.record_every, fps, speed)
    return frame_indices(n_frames, every, max_frames)


def animate(
    traj: Trajectory | str | Path,
    trial: int,
    path: str | Path,
    fps: float = 10.0,
    every: int = 1,
    max_frames: int | None = 300,
    trail: float = 20.0,
    dpi: float = 80.0,
    speed: float | None = None,
    decisions: list[PlacedDecision] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write an animation of one trial: GIF (pillow) or MP4 (ffmpeg) by the path's suffix.

    The frames are ``animation_frames(traj, fps, every, max_frames, speed)``; ``trail`` is the length of the
    drawn trail in simulated seconds; ``decisions`` (``viz.decisions.trial_decisions``) are drawn as they
    happen; ``progress(done, total)`` is called after every picture.  The file appears whole or not at
    all (it is written under a temporary name first).  matplotlib's own movie writers are not used because
    each of their frames redraws the whole figure, text included, at several times the cost of a blitted
    frame.
    """
    traj = as_trajectory(traj)
    check_trial(traj, trial)
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in ANIMATION_SUFFIXES:
        raise ValueError(f"{path}: animation format {suffix or '(none)'!r} not supported; use .gif or .mp4")
    frames = animation_frames(traj, fps, every, max_frames, speed)
    if suffix == ".mp4":
        _ffmpeg()  # fail before rendering anything
    fig, scene = _scene_figure(traj, trial, trail, dpi, decisions)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.stem}.partial{suffix}")
    pictures = _render_frames(fig, scene, frames, progress)
    try:
        (_write_gif if suffix == ".gif" else _write_mp4)(pictures, partial, fps)
        partial.replace(path)
    finally:
        partial.unlink(missing_ok=True)
    return path


def snapshot(
    traj: Trajectory | str | Path,
    trial: int,
    t: float,
    path: str | Path,
    trail: float = 20.0,
    dpi: float = 100.0,
    decisions: list[PlacedDecision] | None = None,
) -> Path:
    """One PNG of the recorded frame nearest to time ``t`` (s)."""
    traj = as_trajectory(traj)
    fig, scene = _scene_figure(traj, trial, trail, dpi, decisions)
    scene.update(nearest_frame(traj, t))
    return save_png(fig, path)


def nearest_frame(traj: Trajectory, t: float) -> int:
    frame_dt = traj.dt * traj.record_every
    return int(np.clip(round(float(t) / frame_dt), 0, traj.poses.shape[0] - 1))
