"""Pictures of a recording (``run --record``): ``animate``, ``snapshots`` and ``view``."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from llmforage.cli.checks import check_output, check_range
from llmforage.cli.common import UsageError, err, guarded, out
from llmforage.cli.progress import track

#: Above this many pictures an animation takes minutes; a faster --speed covers the trial in fewer.
MAX_ANIMATION_FRAMES = 5000
#: Without --speed an animation shows the whole trial in at most this many pictures.
DEFAULT_ANIMATION_FRAMES = 300


def load_recording(path: Path):
    """The trajectory saved by ``run --record``; a missing or unreadable file is a usage error."""
    from llmforage.engine.trajectory import Trajectory

    if not path.is_file():
        raise UsageError(f"{path}: no such recording (write one with: llmforage run --record FILE)")
    if not zipfile.is_zipfile(path):
        raise UsageError(f"{path}: not a readable llmforage recording (not an .npz archive)")
    try:
        return Trajectory.load(path)
    except (OSError, EOFError, KeyError, TypeError, ValueError, zipfile.BadZipFile) as exc:
        raise UsageError(
            f"{path}: not a readable llmforage recording ({type(exc).__name__}: {exc})"
        ) from None


def recorded_trial(traj, trial: int) -> int:
    if not 0 <= trial < traj.n_trials:
        raise UsageError(f"--trial = {trial}; the recording holds trials 0..{traj.n_trials - 1}")
    return trial


def decisions_of_trial(traj, trial: int, log: Path | None):
    """The trial's decision points, with the decision log's records (matched by trial seed) when given."""
    from llmforage.decisions.log import load_decision_log
    from llmforage.viz.decisions import DecisionLogMismatch, trial_decisions

    if log is None:
        return trial_decisions(traj, trial)
    if not log.is_file():
        raise UsageError(f"--decisions {log}: no such file (write one with: llmforage run --decisions FILE)")
    try:
        records = load_decision_log(log)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UsageError(f"--decisions {log}: {exc}") from None
    try:
        placed = trial_decisions(traj, trial, records)
    except DecisionLogMismatch as exc:
        raise UsageError(f"--decisions {log}: {exc}") from None
    if not any(d.record is not None for d in placed):
        err.print(
            f"note: {escape(str(log))} holds no decision of trial {trial} (seed {int(traj.seeds[trial])})",
            highlight=False,
        )
    return placed


def size_label(path: Path) -> str:
    size = path.stat().st_size
    return f"{size / 1e6:.2f} MB" if size >= 1e6 else f"{size / 1e3:.0f} kB"


RecordingArg = Annotated[Path, typer.Argument(help="trajectory written by: llmforage run --record FILE")]
DecisionsOpt = Annotated[
    Path | None,
    typer.Option("--decisions", help="decision log of the same run (llmforage run --decisions FILE)"),
]
TrialOpt = Annotated[int, typer.Option("--trial", help="trial of the recording (0 = the first)")]


def said(text: str) -> None:
    out.print(text, highlight=False, soft_wrap=True)


def animate(
    recording: RecordingArg,
    out_path: Annotated[Path, typer.Option("--out", help="trial.gif (Pillow) or trial.mp4 (ffmpeg)")],
    decisions: DecisionsOpt = None,
    trial: TrialOpt = 0,
    fps: Annotated[float, typer.Option(help="pictures per second of video, 1 to 60")] = 10.0,
    speed: Annotated[
        float | None,
        typer.Option(
            help="simulated seconds per second of video, (0, 100000] (default: the trial in 300 pictures)"
        ),
    ] = None,
) -> None:
    """Animate one recorded trial: robots by state, cargo, pheromones, trails, clock and decisions."""
    guarded(lambda: render_animation(recording, out_path, decisions, trial, fps, speed))


def animation_frames(traj, fps: float, speed: float | None):
    """The recorded frames the animation shows, refused when they are too many."""
    from llmforage.viz.animate import animation_frames as frames_of

    try:
        frames = frames_of(traj, fps, max_frames=DEFAULT_ANIMATION_FRAMES, speed=speed)
    except ValueError as exc:
        raise UsageError(f"--speed: {exc}") from None
    if len(frames) > MAX_ANIMATION_FRAMES:
        raise UsageError(
            f"--speed = {speed:g} makes {len(frames)} pictures (at most {MAX_ANIMATION_FRAMES}); "
            "raise --speed"
        )
    return frames


def render_animation(
    recording: Path, out_path: Path, decisions: Path | None, trial: int, fps: float, speed: float | None
) -> None:
    from llmforage.viz.animate import ANIMATION_SUFFIXES, MissingFFmpegError
    from llmforage.viz.animate import animate as draw

    check_output(out_path, ANIMATION_SUFFIXES, "an animation")
    check_range("--fps", fps, 1, 60)
    if speed is not None:
        check_range("--speed", speed, 0, 100_000, low_open=True)
    traj = load_recording(recording)
    recorded_trial(traj, trial)
    placed = decisions_of_trial(traj, trial, decisions)
    frames = animation_frames(traj, fps, speed)
    stride = int(frames[1] - frames[0]) if len(frames) > 1 else 1
    shown_speed = stride * traj.dt * traj.record_every * fps
    with track(f"rendering {len(frames)} pictures", len(frames)) as update:
        try:
            path = draw(
                traj, trial, out_path, fps=fps, speed=speed, max_frames=DEFAULT_ANIMATION_FRAMES,
                decisions=placed, progress=lambda done, _total: update(completed=done),
            )  # fmt: skip
        except MissingFFmpegError as exc:  # raised before anything is rendered or written
            raise UsageError(str(exc)) from None
    said(
        f"animation: {escape(str(path))} ({len(frames)} pictures at {fps:g} fps, {shown_speed:g}x, "
        f"{len(placed)} decisions, {size_label(path)})"
    )


def snapshots(
    recording: RecordingArg,
    robot: Annotated[
        int | None,
        typer.Option("--robot", help="robot whose trip is shown (default: the first to finish one)"),
    ] = None,
    decisions: DecisionsOpt = None,
    trial: TrialOpt = 0,
    out_path: Annotated[
        Path | None,
        typer.Option("--out", help="PNG file (default: RECORDING_trialK_robotR_snapshots.png beside it)"),
    ] = None,
) -> None:
    """A strip of one robot's pickup -> deposit -> decision (the paper's Fig. 4), as one PNG."""
    guarded(lambda: draw_snapshots(recording, robot, decisions, trial, out_path))


def draw_snapshots(
    recording: Path, robot: int | None, decisions: Path | None, trial: int, out_path: Path | None
) -> None:
    from llmforage.viz.snapshots import snapshot_strip, trip_moments

    if out_path is not None:
        check_output(out_path, (".png",), "a snapshot strip")
    traj = load_recording(recording)
    recorded_trial(traj, trial)
    placed = decisions_of_trial(traj, trial, decisions)
    try:
        shown_robot, moments = trip_moments(traj, trial, robot, placed)
    except ValueError as exc:
        raise UsageError(f"--robot: {exc}" if robot is not None else str(exc)) from None
    path = out_path or recording.with_name(f"{recording.stem}_trial{trial}_robot{shown_robot}_snapshots.png")
    check_output(path, (".png",), "a snapshot strip")
    snapshot_strip(traj, trial, path, robot=shown_robot, decisions=placed)
    told = ", ".join(f"{m.kind} {m.time:.1f} s" for m in moments)
    said(f"snapshots: {escape(str(path))} (robot {shown_robot}: {told})")


def view(
    recording: RecordingArg,
    out_path: Annotated[Path, typer.Option("--out", help="HTML file (self-contained, opens offline)")],
    decisions: DecisionsOpt = None,
    trial: TrialOpt = 0,
) -> None:
    """One self-contained HTML replay of a recorded trial with play, scrub, follow and every decision."""
    guarded(lambda: write_view(recording, out_path, decisions, trial))


def write_view(recording: Path, out_path: Path, decisions: Path | None, trial: int) -> None:
    from llmforage.viz.html import write_viewer

    check_output(out_path, (".html", ".htm"), "a viewer")
    traj = load_recording(recording)
    recorded_trial(traj, trial)
    placed = decisions_of_trial(traj, trial, decisions)
    path = write_viewer(traj, trial, out_path, decisions=placed)
    logged = sum(d.record is not None for d in placed)
    said(
        f"viewer: {escape(str(path))} ({size_label(path)}, {len(placed)} decisions, {logged} with the "
        "model's text)"
    )
