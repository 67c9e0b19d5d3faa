"""Decisions placed where and when they happened in a recorded trial (docs/llm-foraging.md, "Three decision
points"; the paper's Fig. 4 shows one such decision next to a pickup and a deposit).

The recording itself logs every decision point: a ``request`` row (time, robot, event, x, y) when the robot
stops and an ``action`` row when the engine carries the answer out (after the latency the robot stood
still).  A decision log (``run --decisions``) adds what the model was asked and said.  Its records name
their trial by the trial *seed*, which the recording stores too (``Trajectory.seeds``), so a log is matched
to trials by seed, never by position in a batch, and each record must meet the request row of its robot,
time and event: a log of another run is refused instead of being drawn in the wrong places.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from llmforage.decisions.record import DecisionRecord
from llmforage.engine.codes import Action, Event, LogColumn
from llmforage.engine.trajectory import Trajectory

EVENT_LABELS: dict[str, str] = {
    Event.POST_DEPOSIT_DECISION.name: "post-deposit",
    Event.CENTRAL_ZONE_ARRIVAL_DECISION.name: "central-zone arrival",
    Event.SEARCH_STARVATION_DECISION.name: "search starvation",
}


class DecisionLogMismatch(ValueError):
    """A decision log that was not written by the run that made the recording."""


@dataclass(frozen=True)
class PlacedDecision:
    """One decision point of one robot: where it stopped, what the engine did, and the model's record."""

    time: float  # s, when the robot stopped and asked
    robot: int
    event: str  # Event name
    x: float
    y: float
    acted: float | None  # s, when the engine carried the action out; None when the trial ended first
    action: str | None  # Action name the engine carried out
    record: DecisionRecord | None = None

    @property
    def rationale(self) -> str:
        return self.record.rationale if self.record is not None else ""

    @property
    def fallback(self) -> str | None:
        return self.record.fallback if self.record is not None else None

    @property
    def infeasible(self) -> bool:
        """Allowed but not executable here (e.g. no pheromone to follow): the engine searched uninformed."""
        return self.record is not None and self.record.infeasible

    @property
    def shown_until(self) -> float:
        return self.time if self.acted is None else self.acted


def event_label(event: str) -> str:
    return EVENT_LABELS.get(event, event.lower().replace("_", " "))


def action_label(action: str | None) -> str:
    return "(no action yet)" if action is None else action.lower().replace("_", " ")


_CONTROL = re.compile(r"[\x00-\x1f\x7f\u2028\u2029]+")


def one_line(text: str | None, limit: int) -> str:
    """``text`` on one line (control characters and runs of blanks become one space), clipped to ``limit``
    characters with an ellipsis: model text is untrusted and may be long or multi-line."""
    flat = " ".join(_CONTROL.sub(" ", text or "").split())
    return flat if len(flat) <= limit else flat[: max(0, limit - 1)].rstrip() + "…"


def recorded_decisions(traj: Trajectory, trial: int) -> list[PlacedDecision]:
    """Every decision point of ``trial`` from its event log, in time order (robot order within a tick).

    A robot's requests and actions alternate, so its i-th action carries out its i-th request."""
    requests = traj.events_of(trial, "request")
    actions = traj.events_of(trial, "action")
    placed = []
    for robot in np.unique(requests[:, LogColumn.ROBOT]).astype(int).tolist():
        asked = requests[requests[:, LogColumn.ROBOT] == robot]
        done = actions[actions[:, LogColumn.ROBOT] == robot]
        for i, row in enumerate(asked):
            act = done[i] if i < len(done) else None
            placed.append(
                PlacedDecision(
                    time=float(row[LogColumn.TIME]),
                    robot=robot,
                    event=Event(int(row[LogColumn.REQUEST_EVENT])).name,
                    x=float(row[LogColumn.REQUEST_X]),
                    y=float(row[LogColumn.REQUEST_Y]),
                    acted=None if act is None else float(act[LogColumn.TIME]),
                    action=None if act is None else Action(int(act[LogColumn.ACTION_TAKEN])).name,
                )
            )
    placed.sort(key=lambda d: (d.time, d.robot))
    return placed


def check_log_matches(traj: Trajectory, records: Sequence[DecisionRecord]) -> None:
    """Refuse a log holding a trial seed the recording lacks (a log of another run or base seed)."""
    recorded = {int(s) for s in np.asarray(traj.seeds).tolist()}
    logged = {int(r.seed) for r in records}
    foreign = sorted(logged - recorded)
    if foreign:
        shown = ", ".join(map(str, foreign[:5])) + (" …" if len(foreign) > 5 else "")
        raise DecisionLogMismatch(
            f"the decision log holds trial seeds {shown} that the recording (seeds "
            f"{', '.join(map(str, sorted(recorded)))}) does not; was it written by the same run?"
        )


def trial_decisions(
    traj: Trajectory, trial: int, records: Iterable[DecisionRecord] | None = None
) -> list[PlacedDecision]:
    """The decision points of ``trial``, each with its decision record when ``records`` are given.

    Records belong to the trial whose seed they carry; every one of them must match a recorded request of
    the same robot and event within half a tick, else :class:`DecisionLogMismatch`."""
    placed = recorded_decisions(traj, trial)
    if records is None:
        return placed
    records = list(records)
    check_log_matches(traj, records)
    seed = int(traj.seeds[trial])
    tolerance = 0.5 * float(traj.dt)
    by_robot: dict[int, list[int]] = {}
    for index, decision in enumerate(placed):
        by_robot.setdefault(decision.robot, []).append(index)
    attached: dict[int, DecisionRecord] = {}
    for record in records:
        if int(record.seed) != seed:
            continue
        candidates = [
            i
            for i in by_robot.get(int(record.robot), [])
            if abs(placed[i].time - record.sim_time) <= tolerance and placed[i].event == record.event
        ]
        free = [i for i in candidates if i not in attached]
        if not free:
            raise DecisionLogMismatch(
                f"decision {record.decision_index} of robot {record.robot} (seed {seed}, "
                f"{record.event} at {record.sim_time:.1f} s) has no matching decision point in trial {trial} "
                "of the recording; was the log written by the same run?"
            )
        attached[free[0]] = record
    return [replace(d, record=attached[i]) if i in attached else d for i, d in enumerate(placed)]
