"""The prompt: a versioned system instruction plus the robot's observation as JSON (paper Sec. 4.2).

spec/llm-foraging.md, "Query and answer": a short system instruction explains the task and the meaning of
each action; its text is versioned and stored with every result (``SYSTEM_PROMPT_VERSION`` goes into every
:class:`~llmforage.decisions.record.DecisionRecord`; the text of each version stays in ``SYSTEM_PROMPTS``
so an old result can always be read against the exact words its model saw). The user message is the
observation's JSON body and nothing else, so a robot's prompt can only hold its own local state.
"""

from __future__ import annotations

import json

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

#: Every released version's text; never edit a released entry, add a new version instead.
SYSTEM_PROMPTS: dict[str, str] = {"v1": _SYSTEM_PROMPT_V1}

SYSTEM_PROMPT = SYSTEM_PROMPTS[SYSTEM_PROMPT_VERSION]


def user_message(observation: Observation) -> str:
    """The observation's JSON body, the only thing in the user turn."""
    return json.dumps(observation.prompt_dict(), separators=(", ", ": "))


def build_prompt(observation: Observation, version: str = SYSTEM_PROMPT_VERSION) -> tuple[str, str]:
    """``(system, user)`` strings for one decision."""
    try:
        system = SYSTEM_PROMPTS[version]
    except KeyError:
        raise ValueError(
            f"unknown system prompt version {version!r}; known: {sorted(SYSTEM_PROMPTS)}"
        ) from None
    return system, user_message(observation)
