"""One robot's local state at a decision point, as the paper's prompt shows it (paper Sec. 4.2).

docs/llm-foraging.md, "Prompt": the prompt is a JSON object of the robot's *local* state only --
``robot_id``, ``event_type``, ``current_state``, ``sim_time_sec``, ``position``, ``resource_density``,
``active_pheromone_count``, ``allowed_actions`` -- plus the elapsed time since the last pickup (the elapsed
search time for starvation), the last pickup location and a summary of the active pheromone waypoints.
With several nests (docs/mpfa.md, "Which nest a robot serves") it also says which nest the robot serves,
where that nest is now and how far the robot is from it (``nest``); with the one nest at the origin the
observation is the paper's, unchanged.
Everything here is read from one row of a :class:`~llmforage.engine.requests.DecisionBatch`, which the
engine already restricts to what a robot may know, so an observation can never carry another robot's state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from llmforage.engine.codes import ALLOWED, Action, Event, RobotState
from llmforage.engine.requests import DecisionBatch

#: Digits kept for every real number shown to a model: centimetres and centiseconds are finer than the
#: robot's sensing, and fewer digits mean fewer prompt tokens.
PROMPT_DECIMALS = 2


def robot_id(robot: int) -> str:
    """The paper's robot name, ``tb0_{robot}`` (its prompt example is robot ``tb0_0``).  A trial's place in
    its batch never enters a prompt, so a trial asks the same questions alone or among others."""
    return f"tb0_{robot}"


def _finite_or_none(value: float) -> float | None:
    return None if math.isnan(value) else value


@dataclass(frozen=True)
class Point:
    x: float
    y: float

    def rounded(self) -> dict[str, float]:
        return {"x": round(self.x, PROMPT_DECIMALS), "y": round(self.y, PROMPT_DECIMALS)}


@dataclass(frozen=True)
class PheromoneSummary:
    """What the nest's pheromone list tells a robot: how many waypoints, how near, how strong."""

    count: int
    nearest_distance: float | None  # metres from the robot to the nearest waypoint; None without any
    strongest_weight: float  # the largest current (decayed) weight; 0 without any
    strongest_position: Point | None


@dataclass(frozen=True)
class NestInfo:
    """The nest a robot serves (docs/mpfa.md, "Which nest a robot serves"): the nest nearest it at its
    last pickup or give-up, where it deposits and whose pheromone list and fidelity table it uses."""

    index: int  # the nest's index in its trial, 0 .. count - 1
    count: int  # nests in the robot's trial
    position: Point  # where the nest is now (a dynamic depot moves)
    distance: float  # metres from the robot to that nest

    def rounded(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "count": self.count,
            "position": self.position.rounded(),
            "distance": round(self.distance, PROMPT_DECIMALS),
        }


def shows_nest(n_nests: int, nest_x: float, nest_y: float) -> bool:
    """Whether an observation names the robot's nest: when its trial has several, or its one nest is not
    at the origin (a custom position, a dynamic depot that moved), where the paper's "the nest is at (0, 0)"
    would be false.  The one nest at the origin keeps the paper's observation, field for field."""
    return n_nests > 1 or nest_x != 0.0 or nest_y != 0.0


@dataclass(frozen=True)
class Observation:
    """A robot's local state at one decision point; exact values (rounding happens in ``prompt_dict``)."""

    robot_id: str
    trial: int
    robot: int
    seed: int
    event_type: Event
    current_state: RobotState
    sim_time_sec: float
    position: Point
    resource_density: float  # the CPFA count c near the last pickup (0 before the first pickup)
    active_pheromone_count: int
    allowed_actions: tuple[str, ...]
    seconds_since_last_pickup: float
    elapsed_search_sec: float | None  # only for SEARCH_STARVATION_DECISION
    last_pickup_location: Point | None
    pheromones: PheromoneSummary
    nest: NestInfo | None = None  # the nest it serves (``shows_nest``); None: the one nest at the origin

    def prompt_dict(self) -> dict[str, Any]:
        """The JSON body a model sees: paper field names first, numbers rounded to 2 decimals."""
        strongest = self.pheromones.strongest_position
        nearest = self.pheromones.nearest_distance
        body: dict[str, Any] = {
            "robot_id": self.robot_id,
            "event_type": self.event_type.name,
            "current_state": self.current_state.name,
            "sim_time_sec": round(self.sim_time_sec, PROMPT_DECIMALS),
            "position": self.position.rounded(),
            "resource_density": round(self.resource_density, PROMPT_DECIMALS),
            "active_pheromone_count": self.active_pheromone_count,
            "allowed_actions": list(self.allowed_actions),
            "seconds_since_last_pickup": round(self.seconds_since_last_pickup, PROMPT_DECIMALS),
        }
        if self.elapsed_search_sec is not None:
            body["elapsed_search_sec"] = round(self.elapsed_search_sec, PROMPT_DECIMALS)
        body["last_pickup_location"] = (
            None if self.last_pickup_location is None else self.last_pickup_location.rounded()
        )
        body["pheromones"] = {
            "count": self.pheromones.count,
            "nearest_distance": None if nearest is None else round(nearest, PROMPT_DECIMALS),
            "strongest_weight": round(self.pheromones.strongest_weight, PROMPT_DECIMALS),
            "strongest_position": None if strongest is None else strongest.rounded(),
        }
        if self.nest is not None:
            body["nest"] = self.nest.rounded()
        return body


#: The state a robot is in when each event fires (paper Fig. 2): nest events end a return trip.
EVENT_STATE: dict[Event, RobotState] = {
    Event.POST_DEPOSIT_DECISION: RobotState.RETURNING,
    Event.CENTRAL_ZONE_ARRIVAL_DECISION: RobotState.RETURNING,
    Event.SEARCH_STARVATION_DECISION: RobotState.SEARCHING,
}

ALLOWED_NAMES: dict[Event, tuple[str, ...]] = {
    event: tuple(action.name for action in actions) for event, actions in ALLOWED.items()
}

#: Which actions a decision offers (CHOICE ``whitelist``, docs/llm-foraging.md, "Three decision points"):
#: ``paper`` the event's whole list, as the paper does; ``feasible`` only those the robot can carry out from
#: its local state (USE_SITE_FIDELITY needs a remembered site, FOLLOW_PHEROMONE an active pheromone), a
#: documented deviation that keeps small models from wasting decisions on actions the engine must degrade.
WHITELISTS = ("paper", "feasible")


def allowed_for(event: Event, has_site: bool, pheromones: int, whitelist: str = "paper") -> tuple[str, ...]:
    names = ALLOWED_NAMES[event]
    if whitelist == "paper":
        return names
    if whitelist != "feasible":
        raise ValueError(f"whitelist = {whitelist!r}; allowed: {', '.join(WHITELISTS)}")
    infeasible = set()
    if not has_site:
        infeasible.add(Action.USE_SITE_FIDELITY.name)
    if pheromones <= 0:
        infeasible.add(Action.FOLLOW_PHEROMONE.name)
    return tuple(n for n in names if n not in infeasible)


#: Decision event codes, as a table indexed by code (a batch's events are checked in one lookup).
_DECISION_EVENT = np.zeros(max(int(e) for e in Event) + 1, dtype=bool)
_DECISION_EVENT[[int(e) for e in Event]] = True


def check_batch(batch: DecisionBatch) -> None:
    """Refuse a batch no engine makes: columns of different lengths, or a row whose event is no decision
    point. A policy calls it before answering, so bad input fails with a message, not a silent answer.
    A few microseconds: the CPFA policy runs it on every batch of every GA trial."""
    rows = len(batch)
    for name, value in vars(batch).items():
        if isinstance(value, np.ndarray) and value.shape[0] != rows:
            raise ValueError(f"decision batch column {name!r} has {value.shape[0]} rows, 'trial' has {rows}")
    event = batch.event
    if rows == 0:
        return
    inside = (event >= 0) & (event < _DECISION_EVENT.shape[0])
    known = inside & _DECISION_EVENT[np.where(inside, event, 0)]
    if not known.all():
        row = int(np.flatnonzero(~known)[0])
        raise ValueError(
            f"decision batch row {row}: event code {int(event[row])} is no decision event "
            f"(known: {', '.join(f'{int(e)} {e.name}' for e in Event)})"
        )


def observations_from_batch(batch: DecisionBatch, whitelist: str = "paper") -> list[Observation]:
    """One :class:`Observation` per row of ``batch``, in row order, offering the ``whitelist``'s actions.

    Columns are converted to Python lists once (``tolist``) so building K observations costs K small
    object constructions, not K x 25 numpy scalar look-ups.
    """
    check_batch(batch)
    columns = {
        name: getattr(batch, name).tolist()
        for name in (
            "trial",
            "robot",
            "seeds",
            "event",
            "time",
            "x",
            "y",
            "density",
            "pheromone_count",
            "since_pickup",
            "search_elapsed",
            "has_site",
            "site_x",
            "site_y",
            "pheromone_nearest",
            "pheromone_strongest",
            "pheromone_strongest_x",
            "pheromone_strongest_y",
            "nest",
            "nest_x",
            "nest_y",
            "n_nests",
        )
    }
    observations = []
    for row in range(len(batch)):
        c = {name: values[row] for name, values in columns.items()}
        event = Event(c["event"])
        count = int(c["pheromone_count"])
        strongest_x = _finite_or_none(c["pheromone_strongest_x"])
        has_strongest = count > 0 and strongest_x is not None
        nest = None
        if shows_nest(c["n_nests"], c["nest_x"], c["nest_y"]):
            nest = NestInfo(
                index=c["nest"],
                count=c["n_nests"],
                position=Point(c["nest_x"], c["nest_y"]),
                distance=math.hypot(c["x"] - c["nest_x"], c["y"] - c["nest_y"]),
            )
        observations.append(
            Observation(
                robot_id=robot_id(c["robot"]),
                trial=c["trial"],
                robot=c["robot"],
                seed=c["seeds"],
                event_type=event,
                current_state=EVENT_STATE[event],
                sim_time_sec=c["time"],
                position=Point(c["x"], c["y"]),
                resource_density=float(c["density"]),
                active_pheromone_count=count,
                allowed_actions=allowed_for(event, bool(c["has_site"]), count, whitelist),
                seconds_since_last_pickup=c["since_pickup"],
                elapsed_search_sec=(
                    c["search_elapsed"] if event is Event.SEARCH_STARVATION_DECISION else None
                ),
                last_pickup_location=Point(c["site_x"], c["site_y"]) if c["has_site"] else None,
                pheromones=PheromoneSummary(
                    count=count,
                    nearest_distance=_finite_or_none(c["pheromone_nearest"]) if count > 0 else None,
                    strongest_weight=c["pheromone_strongest"] if count > 0 else 0.0,
                    strongest_position=(
                        Point(strongest_x, c["pheromone_strongest_y"]) if has_strongest else None
                    ),
                ),
                nest=nest,
            )
        )
    return observations
