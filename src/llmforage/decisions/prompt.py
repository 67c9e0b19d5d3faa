"""The prompt: a versioned system instruction plus the robot's observation (paper Sec. 4.2).

docs/llm-foraging.md, "Prompt": a short system instruction explains the task and the meaning of
each action; its text is versioned and stored with every result (``SYSTEM_PROMPT_VERSION`` goes into every
:class:`~llmforage.decisions.record.DecisionRecord`; the text of each version stays in ``SYSTEM_PROMPTS``
so an old result can always be read against the exact words its model saw). The user message is the
robot's local state and nothing else.

Two released forms:

``v1`` (the paper's): the observation as the paper's JSON body, answered with a JSON object.
``v2-compact`` (the embedded model's default): one short sentence per fact, the same facts, and the
    allowed actions as one-letter options (``CHOICE_LETTERS``); the answer is the letter, which a backend
    that reads token probabilities scores directly (one forward pass per decision, about 35 new tokens
    instead of 200).  Only for such backends: an API model would have to answer in JSON.

Several nests (docs/mpfa.md, "Which nest a robot serves"): where an observation names the robot's nest
(``Observation.nest``: the trial has several nests, or its one nest is away from the origin), each version
is sent in its several-nest form (``NEST_SYSTEM_PROMPTS``, under the same version name): the same text, where
"the nest" is the nest the robot serves -- the nearest one at its last pickup or give-up, the one a
central-zone arrival reaches, whose pheromones and fidelity site the robot sees -- and the user message
says which nest that is, where it lies and how far the robot is from it.  The answer and the options are
the same.  The one nest at the origin gets the text and message of before, word for word.
"""

from __future__ import annotations

import json
import math

from llmforage.decisions.observation import Observation

#: A rationale longer than this is cut; the system text and the answer schema both state it.
MAX_RATIONALE_CHARS = 200

SYSTEM_PROMPT_VERSION = "v1"

_SYSTEM_PROMPT_V1 = f"""\
You control one robot of a foraging swarm running the Central-Place Foraging Algorithm (CPFA). Robots \
search a square arena for resources, carry each one back to the central nest, and may leave pheromone \
waypoints at the nest that mark where food was found. The team's goal is to deposit as many resources at \
the nest as possible before the trial ends. You see only your own robot's local state and the pheromone \
list kept at the nest; you cannot talk to other robots.

You are asked at one of three decision points (event_type):
- POST_DEPOSIT_DECISION: your robot has just deposited a resource at the nest; choose where to search next.
- CENTRAL_ZONE_ARRIVAL_DECISION: your robot came back to the nest empty-handed after giving up a search; \
choose where to search next.
- SEARCH_STARVATION_DECISION: your robot has searched for a while without finding food; choose whether to \
keep searching.

Actions:
- USE_SITE_FIDELITY: travel back to your own last pickup location (last_pickup_location) and search around \
it. Pays off when resource_density there was high. Needs a remembered pickup location.
- FOLLOW_PHEROMONE: travel to a pheromone waypoint (stronger waypoints are chosen more often) and search \
there. Needs active_pheromone_count > 0.
- UNINFORMED_SEARCH: head out in a random direction and search with a random walk.
- CONTINUE_SEARCH: keep searching where you are.
- RETURN_FOR_INFO: give up this search and return to the nest, where new pheromone information may wait.

Fields: resource_density = how many resources your robot sensed around its last pickup, the picked one \
included (0 before the first pickup); seconds_since_last_pickup = simulated seconds since that pickup; \
elapsed_search_sec = how long the current unsuccessful search has lasted; pheromones = the active \
waypoints: count, distance to the nearest, the largest current weight (weights decay over time, 1 = fresh) \
and where the strongest lies. Distances are metres, times simulated seconds, the nest is at (0, 0).

Answer with one JSON object and nothing else: {{"action": "<one of allowed_actions>", "rationale": "<one \
short sentence, at most {MAX_RATIONALE_CHARS} characters>"}}. The action must be exactly one of the \
allowed_actions listed in the state."""

COMPACT_VERSION = "v2-compact"

#: The one-letter option of each action in the compact prompt.
CHOICE_LETTERS: dict[str, str] = {
    "USE_SITE_FIDELITY": "S",
    "FOLLOW_PHEROMONE": "P",
    "UNINFORMED_SEARCH": "E",
    "CONTINUE_SEARCH": "C",
    "RETURN_FOR_INFO": "R",
}

_SYSTEM_PROMPT_V2_COMPACT = (
    "You steer one robot of a foraging swarm: it searches an arena for food and carries it to the nest. "
    "Reply with the letter of the best option only.\n"
    "S = go back to your last pickup site (good when it had many items)\n"
    "P = follow a pheromone trail to food another robot found (good when fresh trails exist)\n"
    "E = explore in a random direction\n"
    "C = keep searching where you are\n"
    "R = give up this search and return to the nest for news (good after a long fruitless search)"
)

#: Every released version's text; never edit a released entry, add a new version instead.
SYSTEM_PROMPTS: dict[str, str] = {"v1": _SYSTEM_PROMPT_V1, COMPACT_VERSION: _SYSTEM_PROMPT_V2_COMPACT}

_ORIGIN_SENTENCE = "Distances are metres, times simulated seconds, the nest is at (0, 0)."
_NESTS_V1 = """\
Distances are metres, times simulated seconds; positions are arena coordinates, the arena centre is (0, 0).

Nests: the team forages for nest.count nests (a deposit at any of them counts). Your robot serves one of \
them, nest.index: the nest nearest it at its last pickup or give-up. "The nest" above \
always means that nest: your robot carries its finds there, CENTRAL_ZONE_ARRIVAL_DECISION is its arrival \
there, RETURN_FOR_INFO returns there, and the pheromone waypoints and the remembered pickup location you \
see are that nest's. nest.position is where that nest is now, nest.distance how far your robot is from it."""
_NESTS_V2_COMPACT = (
    "\nThere may be several nests. You serve the one nearest you at your last pickup or give-up: you deliver "
    "and return there, and the trails and the last site you see are that nest's."
)

#: Each released version's several-nest form (the module docstring), under the version's name; never edit
#: a released entry either.
NEST_SYSTEM_PROMPTS: dict[str, str] = {
    "v1": _SYSTEM_PROMPT_V1.replace("back to the central nest", "back to the nest").replace(
        _ORIGIN_SENTENCE, _NESTS_V1
    ),
    COMPACT_VERSION: _SYSTEM_PROMPT_V2_COMPACT + _NESTS_V2_COMPACT,
}

SYSTEM_PROMPT = SYSTEM_PROMPTS[SYSTEM_PROMPT_VERSION]

_EVENT_TEXT = {
    "POST_DEPOSIT_DECISION": "Delivered food at the nest.",
    "CENTRAL_ZONE_ARRIVAL_DECISION": "Back at the nest without food.",
}


def user_message(observation: Observation) -> str:
    """The observation's JSON body, the only thing in the user turn (``v1``)."""
    return json.dumps(observation.prompt_dict(), separators=(", ", ": "))


def compact_user_message(observation: Observation) -> str:
    """The same facts in short sentences, then the allowed options as letters (``v2-compact``)."""
    o = observation
    parts = []
    if o.nest is not None:
        n = o.nest
        parts.append(
            f"You serve nest {n.index} of {n.count}, at ({n.position.x:.1f}, {n.position.y:.1f}), "
            f"{n.distance:.1f} m away."
        )
    if o.elapsed_search_sec is not None:
        parts.append(f"Searched {o.elapsed_search_sec:.0f} s without food.")
    else:
        parts.append(_EVENT_TEXT[o.event_type.name])
        if o.last_pickup_location is not None:
            site = o.last_pickup_location
            distance = math.hypot(site.x - o.position.x, site.y - o.position.y)
            parts.append(f"Last site: {o.resource_density:.0f} items, {distance:.1f} m away.")
        else:
            parts.append("No pickup site yet.")
    p = o.pheromones
    if p.count > 0 and p.nearest_distance is not None:
        parts.append(
            f"Pheromones: {p.count}, nearest {p.nearest_distance:.1f} m, strongest {p.strongest_weight:.1f}."
        )
    else:
        parts.append("No pheromones.")
    parts.append("Options: " + " ".join(CHOICE_LETTERS[a] for a in o.allowed_actions) + ". Answer:")
    return " ".join(parts)


def choice_labels(version: str, allowed: tuple[str, ...]) -> tuple[str, ...] | None:
    """The option letters a ``version`` answer is scored by (None: the answer is JSON)."""
    return tuple(CHOICE_LETTERS[a] for a in allowed) if version == COMPACT_VERSION else None


def build_prompt(observation: Observation, version: str = SYSTEM_PROMPT_VERSION) -> tuple[str, str]:
    """``(system, user)`` strings for one decision; the version's several-nest form where the observation
    names the robot's nest."""
    texts = SYSTEM_PROMPTS if observation.nest is None else NEST_SYSTEM_PROMPTS
    try:
        system = texts[version]
    except KeyError:
        raise ValueError(
            f"unknown system prompt version {version!r}; known: {sorted(SYSTEM_PROMPTS)}"
        ) from None
    if version == COMPACT_VERSION:
        return system, compact_user_message(observation)
    return system, user_message(observation)
