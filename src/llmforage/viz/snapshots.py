"""A strip of snapshots of one robot's trip: its pickup, its deposit at the nest and the decision it takes
next, after the paper's Fig. 4 (Gazebo snapshots of a pickup, a deposit and a decision).

Each panel is the recorded frame nearest the moment (``viz.animate.TrialScene``) with the robot ringed; the
moments come from the trial's event log and, for the decision's rationale, from its decision log
(``viz.decisions``).  The decision panel shows the robot when the engine carries the action out, after the
latency it stood still, and a little later when there was none, so that it is not the deposit's frame again.
The panels draw every nest where it is in their frame, and each dynamic depot's track so far (docs/mpfa.md,
"Nests" and "Dynamic depots"); the view frames the trip and the nest the robot delivers to.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from llmforage.engine.codes import LogColumn
from llmforage.engine.trajectory import Trajectory
from llmforage.viz.animate import FOCUS_COLOUR, TrialScene, trial_title
from llmforage.viz.decisions import PlacedDecision, action_label, event_label, one_line, recorded_decisions
from llmforage.viz.scene import as_trajectory, check_trial, new_figure, save_png

#: Simulated seconds after an action with no latency at which its panel is drawn.
AFTER_INSTANT_ACTION_S = 2.0
#: The panels show the square around the trip (and the nest) with this margin (m), at least this side.
VIEW_MARGIN_M = 0.5
VIEW_MIN_SIDE_M = 2.5


class NoTripError(ValueError):
    """No robot (or not the one asked for) picked up, delivered and then decided within the recording."""


@dataclass(frozen=True)
class Moment:
    kind: str  # "pickup", "deposit", "decision"
    time: float  # s, when it happened
    shown_at: float  # s, the frame drawn
    caption: str
    decision: PlacedDecision | None = None  # the decision panel's


#: Caption lines are wrapped to the width of a panel (characters of the monospace caption font).
CAPTION_CHARS = 52


def _trip(traj: Trajectory, trial: int, robot: int, decisions: list[PlacedDecision]) -> list[Moment] | None:
    picks = traj.events_of(trial, "pickup")
    drops = traj.events_of(trial, "deposit")
    picks = picks[picks[:, LogColumn.ROBOT] == robot]
    drops = drops[drops[:, LogColumn.ROBOT] == robot]
    mine = [d for d in decisions if d.robot == robot]
    for pick in picks:
        later_drops = drops[drops[:, LogColumn.TIME] >= pick[LogColumn.TIME]]
        if not len(later_drops):
            return None
        drop = later_drops[0]
        after = [d for d in mine if d.time >= drop[LogColumn.TIME] - 1e-9]
        if not after:
            continue
        decision = after[0]
        acted = decision.acted if decision.acted is not None else decision.time
        shown = acted + AFTER_INSTANT_ACTION_S if acted - decision.time < traj.dt else acted
        end = float(traj.frame_times[-1])
        told = f"{event_label(decision.event)} -> {action_label(decision.action)}"
        if decision.infeasible:
            told += " (infeasible: searched uninformed)"
        if decision.fallback:
            told += f" (fallback: {decision.fallback})"
        lines = [f"decision · asked {decision.time:.1f} s, acted {acted:.1f} s"]
        lines += textwrap.wrap(told, CAPTION_CHARS)
        if decision.rationale:
            lines += textwrap.wrap(f'"{one_line(decision.rationale, 2 * CAPTION_CHARS - 6)}"', CAPTION_CHARS)[
                :2
            ]
        picked, item = float(pick[LogColumn.TIME]), int(pick[LogColumn.PICKUP_ITEM])
        dropped, total = float(drop[LogColumn.TIME]), int(drop[LogColumn.DEPOSIT_TOTAL])
        return [
            Moment(
                "pickup",
                picked,
                picked,
                f"pickup · t = {picked:.1f} s\nrobot {robot} picks up resource {item}",
            ),
            Moment(
                "deposit",
                dropped,
                dropped,
                f"deposit · t = {dropped:.1f} s\nrobot {robot} delivers it (trial total {total})",
            ),
            Moment("decision", decision.time, min(shown, end), "\n".join(lines), decision),
        ]
    return None


def trip_moments(
    traj: Trajectory, trial: int, robot: int | None = None, decisions: list[PlacedDecision] | None = None
) -> tuple[int, list[Moment]]:
    """``(robot, [pickup, deposit, decision])`` of the first complete trip of ``robot``, or of the robot
    that completes one first, preferring one whose decision the model answered (no fallback)."""
    b = check_trial(traj, trial)
    n_robots = int(traj.robots[b])
    if robot is not None and not 0 <= robot < n_robots:
        raise ValueError(f"robot = {robot}; trial {b} has robots 0..{n_robots - 1}")
    decisions = recorded_decisions(traj, b) if decisions is None else decisions
    if robot is not None:
        moments = _trip(traj, b, robot, decisions)
        if moments is None:
            able = [r for r in range(n_robots) if _trip(traj, b, r, decisions) is not None]
            raise NoTripError(
                f"robot {robot} never picks up, delivers and then decides in trial {b} of the recording; "
                + (f"robots that do: {', '.join(map(str, able))}" if able else "no robot does")
            )
        return robot, moments
    trips = {r: m for r in range(n_robots) if (m := _trip(traj, b, r, decisions)) is not None}
    if not trips:
        raise NoTripError(f"no robot picks up, delivers and then decides in trial {b} of the recording")

    # A decision the model answered (with its rationale) shows more than a fallback; then the earliest.
    def rank(r: int) -> tuple[bool, float, int]:
        decision = trips[r][-1].decision
        answered = decision is not None and decision.record is not None and decision.fallback is None
        return (not answered, trips[r][-1].time, r)

    first = min(trips, key=rank)
    return first, trips[first]


def frame_at_or_after(traj: Trajectory, t: float) -> int:
    """The first recorded frame at or after ``t``: a pickup's frame shows the resource already carried."""
    frame_dt = traj.dt * traj.record_every
    return int(np.clip(np.ceil(float(t) / frame_dt - 1e-9), 0, traj.poses.shape[0] - 1))


def nearest_nest(traj: Trajectory, trial: int, robot: int, frame: int) -> np.ndarray:
    """(2,) the nest nearest ``robot`` in ``frame``, ties to the lower index (at a deposit: the nest it
    delivers to, docs/mpfa.md, "Which nest a robot serves")."""
    nests = np.asarray(traj.nest_positions(trial, frame), dtype=float)
    where = traj.poses[frame, trial, robot, :2].astype(float)
    return nests[int(np.argmin(((nests - where) ** 2).sum(axis=1)))]


def trip_view(
    traj: Trajectory, trial: int, robot: int, frames: list[int], nest: tuple[float, float] = (0.0, 0.0)
) -> tuple[float, float, float]:
    """``(x centre, y centre, side)`` of the square the panels show: the robot's path over the frames, the
    nest at ``nest``, a margin; never beyond the arena's own margin."""
    lo, hi = min(frames), max(frames)
    path = traj.poses[lo : hi + 1, trial, robot, :2].astype(float)
    radius = float(traj.nest_radius)
    nx, ny = float(nest[0]), float(nest[1])
    xmin = min(path[:, 0].min(), nx - radius) - VIEW_MARGIN_M
    xmax = max(path[:, 0].max(), nx + radius) + VIEW_MARGIN_M
    ymin = min(path[:, 1].min(), ny - radius) - VIEW_MARGIN_M
    ymax = max(path[:, 1].max(), ny + radius) + VIEW_MARGIN_M
    arena = float(traj.arena_size[trial]) * 1.06
    side = min(arena, max(xmax - xmin, ymax - ymin, VIEW_MIN_SIDE_M))
    limit = (arena - side) / 2.0
    cx = float(np.clip((xmin + xmax) / 2.0, -limit, limit))
    cy = float(np.clip((ymin + ymax) / 2.0, -limit, limit))
    return cx, cy, side


def snapshot_strip(
    traj: Trajectory | str | Path,
    trial: int,
    path: str | Path,
    robot: int | None = None,
    decisions: list[PlacedDecision] | None = None,
    trail: float = 30.0,
    dpi: float = 100.0,
) -> Path:
    """Write one PNG: pickup, deposit and decision of one robot's trip side by side (paper Fig. 4)."""
    traj = as_trajectory(traj)
    robot, moments = trip_moments(traj, trial, robot, decisions)
    fig = new_figure(4.0 * len(moments), 5.2, dpi)
    width = 1.0 / len(moments)
    frames = [frame_at_or_after(traj, m.shown_at) for m in moments]
    delivered = next(f for m, f in zip(moments, frames, strict=True) if m.kind == "deposit")
    cx, cy, side = trip_view(traj, trial, robot, frames, tuple(nearest_nest(traj, trial, robot, delivered)))
    scene = None
    for k, (moment, frame) in enumerate(zip(moments, frames, strict=True)):
        ax = fig.add_axes((k * width + 0.01, 0.12, width - 0.02, 0.64))
        scene = TrialScene(traj, trial, ax, trail, decisions, focus=robot, clock=False, panel=False)
        scene.update(frame)
        ax.set_xlim(cx - side / 2, cx + side / 2)
        ax.set_ylim(cy - side / 2, cy + side / 2)
        ax.set_title(moment.caption, fontsize=8.5, family="monospace", loc="left")
    assert scene is not None
    scene.legend(fig, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncol=6, fontsize=8)
    shown = ", ".join(f"{traj.frame_times[f]:g}" for f in frames)
    fig.suptitle(
        f"{trial_title(traj, trial)}\nrobot {robot} (ringed in {FOCUS_COLOUR}): pickup -> deposit -> "
        f"decision; frames at {shown} s; a {side:.1f} m square around the trip",
        fontsize=9.5,
        y=0.985,
    )
    return save_png(fig, path)
