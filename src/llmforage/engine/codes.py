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


class LogColumn(IntEnum):
    """Columns of an event-log row (``Simulation.ev[b, n]``, ``Trajectory.events[b]``): when, which robot,
    what kind (LogKind), then four payload columns A-D whose meaning depends on the kind.  The names after D
    are those payload columns by kind (aliases of A-D): ``picks[:, LogColumn.PICKUP_ITEM]``."""

    TIME = 0
    ROBOT = 1
    KIND = 2
    A = 3
    B = 4
    C = 5
    D = 6
    # pickup: the item's index, the density c it counted (itself included), the site it remembers
    PICKUP_ITEM = 3
    PICKUP_DENSITY = 4
    PICKUP_SITE_X = 5
    PICKUP_SITE_Y = 6
    # deposit: the trial's deposits so far (this one included), where the robot was
    DEPOSIT_TOTAL = 3
    DEPOSIT_X = 4
    DEPOSIT_Y = 5
    # pheromone: where it lies (the robot's remembered site), the time its decay counts from
    PHEROMONE_X = 3
    PHEROMONE_Y = 4
    PHEROMONE_STAMP = 5
    PHEROMONE_NEST = 6  # the nest whose list it is on (docs/mpfa.md)
    # request: the decision point (Event), where the robot was
    REQUEST_EVENT = 3
    REQUEST_X = 4
    REQUEST_Y = 5
    # action: the action carried out (Action), the event it answered, the pheromone slot it named
    ACTION_TAKEN = 3
    ACTION_EVENT = 4
    ACTION_SLOT = 5
    # give_up: 1 when a decision chose it (RETURN_FOR_INFO), 0 when p_r did; where the robot was
    GIVE_UP_BY_DECISION = 3
    GIVE_UP_X = 4
    GIVE_UP_Y = 5
    # search: 1 an informed search, 0 uninformed; where it began
    SEARCH_INFORMED = 3
    SEARCH_X = 4
    SEARCH_Y = 5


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
