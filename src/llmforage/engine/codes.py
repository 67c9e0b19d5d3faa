"""Integer codes the engine owns: robot states, decision events and actions.

The engine must carry out every action, so it owns these codes (docs/design.md, "Layers"). The names follow
the paper's Section 4 (docs/llm-foraging.md, "Three decision points"); ``decisions`` maps them to the
strings shown to a model.
"""

from __future__ import annotations

from enum import IntEnum


class RobotState(IntEnum):
    """CPFA states (docs/cpfa.md, "State machine"); WAITING = a decision is pending or its latency runs;
    SURVEYING = the in-place scan after every pickup (reference controller only)."""

    DEPARTING = 0
    SEARCHING = 1
    RETURNING = 2
    WAITING = 3
    SURVEYING = 4


class TripType(IntEnum):
    """How a trip began (a trip runs from a nest departure to the next nest arrival; the first trip of
    every robot starts at t = 0).  Used by the behaviour profile."""

    SITE_FIDELITY = 0
    PHEROMONE = 1
    UNINFORMED = 2
    INITIAL = 3


class Controller(IntEnum):
    """Which controller moves the robots (config ``controller``)."""

    REFERENCE = 0
    CONTINUOUS = 1


class LogKind(IntEnum):
    """Kinds of rows in the event log (engine.trajectory.LOG_KINDS spells them)."""

    PICKUP = 0
    DEPOSIT = 1
    PHEROMONE = 2
    REQUEST = 3
    ACTION = 4
    GIVE_UP = 5
    SEARCH = 6


class Event(IntEnum):
    """The three decision points of LLM-Foraging (paper Sec. 4, Fig. 2)."""

    POST_DEPOSIT_DECISION = 0
    CENTRAL_ZONE_ARRIVAL_DECISION = 1
    SEARCH_STARVATION_DECISION = 2


class Action(IntEnum):
    """Actions a decision may take; each event allows a subset (``ALLOWED``)."""

    USE_SITE_FIDELITY = 0
    FOLLOW_PHEROMONE = 1
    UNINFORMED_SEARCH = 2
    CONTINUE_SEARCH = 3
    RETURN_FOR_INFO = 4


NEST_ACTIONS = (Action.USE_SITE_FIDELITY, Action.FOLLOW_PHEROMONE, Action.UNINFORMED_SEARCH)
STARVATION_ACTIONS = (Action.CONTINUE_SEARCH, Action.RETURN_FOR_INFO)

#: The whitelist per event (docs/llm-foraging.md, "Three decision points").
ALLOWED: dict[Event, tuple[Action, ...]] = {
    Event.POST_DEPOSIT_DECISION: NEST_ACTIONS,
    Event.CENTRAL_ZONE_ARRIVAL_DECISION: NEST_ACTIONS,
    Event.SEARCH_STARVATION_DECISION: STARVATION_ACTIONS,
}
