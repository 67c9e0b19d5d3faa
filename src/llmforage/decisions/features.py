"""A robot's local state at a decision point as a numeric vector, with the action mask of its whitelist.

docs/llm-foraging.md, "Observation vector": the same local state the LLM prompt is built from
(:class:`~llmforage.decisions.observation.Observation`, paper Sec. 4.2), field by field, as one float32
row per decision -- the input of learned policies and of the multi-agent environment
(:mod:`llmforage.envs`).  Nothing else enters: no other robot's state, no trial index, no seed.

Layout (``FEATURES``, index: name):

==  ==========================  ========================================================================
 0  robot                       the robot's index in its trial (the number in ``robot_id`` ``tb0_<n>``)
 1  event_post_deposit          1 at POST_DEPOSIT_DECISION, else 0 (``event_type``, one-hot)
 2  event_central_zone          1 at CENTRAL_ZONE_ARRIVAL_DECISION
 3  event_starvation            1 at SEARCH_STARVATION_DECISION
 4  state_searching             1 when ``current_state`` is SEARCHING (starvation), else 0
 5  state_returning             1 when ``current_state`` is RETURNING (the nest events)
 6  sim_time_sec                simulated seconds
 7  x                           ``position`` (m), from the nest the robot serves (below)
 8  y
 9  resource_density            the CPFA count c near the last pickup (0 before the first pickup)
10  active_pheromone_count      active waypoints at the nest (also the prompt's ``pheromones.count``)
11  seconds_since_last_pickup
12  has_elapsed_search          1 at starvation (the prompt then has ``elapsed_search_sec``)
13  elapsed_search_sec          0 when absent
14  has_last_pickup             1 when ``last_pickup_location`` is not null
15  last_pickup_x               0 when absent
16  last_pickup_y
17  has_pheromone               1 when the prompt's pheromone fields are not null
18  pheromone_nearest_distance  0 when absent
19  pheromone_strongest_weight  0 without pheromones (as in the prompt)
20  pheromone_strongest_x       0 when absent
21  pheromone_strongest_y
==  ==========================  ========================================================================

Positions (x, y, the last pickup, the strongest waypoint) are measured from the nest the robot serves
(``DecisionBatch.nest_x``, ``nest_y``; docs/mpfa.md, "Which nest a robot serves"): the shipped weights were
trained with one nest at the origin, where the nest's frame is the arena's, so with several nests a robot
sees its own nest where it learned the nest to be, and the sites and trails it can use (its nest's) at
their offsets from it.  With the one nest at the origin every value is the arena coordinate of before, bit
for bit (x - 0.0 is x); distances (the nearest waypoint) do not depend on the frame.  The layout, and so
``LAYOUT_ID``, is unchanged.

The mask has one entry per :class:`~llmforage.engine.codes.Action` (its code is the index): 1 for the
actions the prompt's ``allowed_actions`` lists under the same whitelist.  Values are exact (the prompt
rounds them to 2 decimals).  ``LAYOUT_ID`` names this layout; a file of learned weights carries it, and a
policy refuses weights made for another layout.
"""

from __future__ import annotations

import hashlib

import numpy as np

from llmforage.decisions.observation import WHITELISTS, check_batch
from llmforage.engine.codes import Action, Event
from llmforage.engine.requests import ALLOWED_TABLE, DecisionBatch

FEATURES: tuple[str, ...] = (
    "robot",
    "event_post_deposit",
    "event_central_zone",
    "event_starvation",
    "state_searching",
    "state_returning",
    "sim_time_sec",
    "x",
    "y",
    "resource_density",
    "active_pheromone_count",
    "seconds_since_last_pickup",
    "has_elapsed_search",
    "elapsed_search_sec",
    "has_last_pickup",
    "last_pickup_x",
    "last_pickup_y",
    "has_pheromone",
    "pheromone_nearest_distance",
    "pheromone_strongest_weight",
    "pheromone_strongest_x",
    "pheromone_strongest_y",
)
#: Column of each feature.
INDEX: dict[str, int] = {name: i for i, name in enumerate(FEATURES)}
N_FEATURES = len(FEATURES)
N_ACTIONS = len(Action)
#: The layout's name: a version and a digest of the feature names and the action codes.
LAYOUT_ID = (
    "obs-v1-"
    + hashlib.sha256((",".join(FEATURES) + "|" + ",".join(a.name for a in Action)).encode()).hexdigest()[:8]
)


def _zero_nan(values: np.ndarray) -> np.ndarray:
    return np.where(np.isnan(values), 0.0, values)


def feature_matrix(batch: DecisionBatch) -> np.ndarray:
    """(K, N_FEATURES) float32: one row per decision of ``batch``, in row order (layout above)."""
    check_batch(batch)
    k = len(batch)
    out = np.zeros((k, N_FEATURES), dtype=np.float64)
    if k == 0:
        return out.astype(np.float32)
    event = batch.event.astype(np.int64)
    starving = event == int(Event.SEARCH_STARVATION_DECISION)
    has_site = batch.has_site.astype(bool)
    count = batch.pheromone_count.astype(np.int64)
    has_pher = count > 0
    strongest_known = has_pher & ~np.isnan(batch.pheromone_strongest_x)
    nest_x, nest_y = batch.nest_x, batch.nest_y  # the served nest: positions are measured from it
    out[:, INDEX["robot"]] = batch.robot
    out[:, INDEX["event_post_deposit"]] = event == int(Event.POST_DEPOSIT_DECISION)
    out[:, INDEX["event_central_zone"]] = event == int(Event.CENTRAL_ZONE_ARRIVAL_DECISION)
    out[:, INDEX["event_starvation"]] = starving
    out[:, INDEX["state_searching"]] = starving
    out[:, INDEX["state_returning"]] = ~starving
    out[:, INDEX["sim_time_sec"]] = batch.time
    out[:, INDEX["x"]] = batch.x - nest_x
    out[:, INDEX["y"]] = batch.y - nest_y
    out[:, INDEX["resource_density"]] = batch.density
    out[:, INDEX["active_pheromone_count"]] = count
    out[:, INDEX["seconds_since_last_pickup"]] = batch.since_pickup
    out[:, INDEX["has_elapsed_search"]] = starving
    out[:, INDEX["elapsed_search_sec"]] = np.where(starving, batch.search_elapsed, 0.0)
    out[:, INDEX["has_last_pickup"]] = has_site
    out[:, INDEX["last_pickup_x"]] = np.where(has_site, _zero_nan(batch.site_x - nest_x), 0.0)
    out[:, INDEX["last_pickup_y"]] = np.where(has_site, _zero_nan(batch.site_y - nest_y), 0.0)
    nearest = _zero_nan(batch.pheromone_nearest)
    out[:, INDEX["has_pheromone"]] = has_pher
    out[:, INDEX["pheromone_nearest_distance"]] = np.where(has_pher, nearest, 0.0)
    out[:, INDEX["pheromone_strongest_weight"]] = np.where(has_pher, batch.pheromone_strongest, 0.0)
    out[:, INDEX["pheromone_strongest_x"]] = np.where(
        strongest_known, _zero_nan(batch.pheromone_strongest_x - nest_x), 0.0
    )
    out[:, INDEX["pheromone_strongest_y"]] = np.where(
        strongest_known, _zero_nan(batch.pheromone_strongest_y - nest_y), 0.0
    )
    return out.astype(np.float32)


def action_masks(batch: DecisionBatch, whitelist: str = "paper") -> np.ndarray:
    """(K, N_ACTIONS) int8: 1 where the action is on the row's whitelist (``allowed_actions`` of its
    prompt); ``feasible`` also drops USE_SITE_FIDELITY without a remembered site and FOLLOW_PHEROMONE
    without an active pheromone."""
    if whitelist not in WHITELISTS:
        raise ValueError(f"whitelist = {whitelist!r}; allowed: {', '.join(WHITELISTS)}")
    check_batch(batch)
    mask = ALLOWED_TABLE[batch.event.astype(np.int64)]  # fancy indexing: a new array
    if whitelist == "feasible":
        mask[~batch.has_site.astype(bool), int(Action.USE_SITE_FIDELITY)] = False
        mask[batch.pheromone_count <= 0, int(Action.FOLLOW_PHEROMONE)] = False
    return mask.astype(np.int8)


__all__ = ["FEATURES", "INDEX", "LAYOUT_ID", "N_ACTIONS", "N_FEATURES", "action_masks", "feature_matrix"]
