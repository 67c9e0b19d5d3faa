"""The observation vector (decisions.features) against the prompt of the same decision, field by field."""

from __future__ import annotations

import numpy as np
import pytest

from llmforage.config import SimConfig, paper_training_cell
from llmforage.decisions import observations_from_batch
from llmforage.decisions.features import (
    FEATURES,
    INDEX,
    LAYOUT_ID,
    N_ACTIONS,
    action_masks,
    feature_matrix,
)
from llmforage.engine.codes import Action
from llmforage.engine.sim import Simulation
from llmforage.experiments.runner import prepare_config
from llmforage.policies.rules import RulesPolicy


def recorded_batches(seconds: float = 400.0, cfg: SimConfig | None = None, seeds: tuple[int, ...] = (11, 12)):
    """The decision batches of rules-driven trials of ``cfg`` (the paper's training cell of ``seconds``)."""
    policy = RulesPolicy()
    cfg = prepare_config(cfg or paper_training_cell(duration=seconds), policy)
    sim = Simulation([cfg] * len(seeds), list(seeds))
    batches = []
    while not sim.done:
        batch = sim.advance()
        if len(batch):
            batches.append(batch)
            sim.apply(batch, policy.decide(batch))
    return batches


@pytest.fixture(scope="module")
def batches():
    return recorded_batches()


def _prompt_values(body: dict) -> dict[str, float]:
    event = body["event_type"]
    pher = body["pheromones"]
    site = body["last_pickup_location"]
    strongest = pher["strongest_position"]
    return {
        "robot": int(body["robot_id"].removeprefix("tb0_")),
        "event_post_deposit": event == "POST_DEPOSIT_DECISION",
        "event_central_zone": event == "CENTRAL_ZONE_ARRIVAL_DECISION",
        "event_starvation": event == "SEARCH_STARVATION_DECISION",
        "state_searching": body["current_state"] == "SEARCHING",
        "state_returning": body["current_state"] == "RETURNING",
        "sim_time_sec": body["sim_time_sec"],
        "x": body["position"]["x"],
        "y": body["position"]["y"],
        "resource_density": body["resource_density"],
        "active_pheromone_count": body["active_pheromone_count"],
        "seconds_since_last_pickup": body["seconds_since_last_pickup"],
        "has_elapsed_search": "elapsed_search_sec" in body,
        "elapsed_search_sec": body.get("elapsed_search_sec", 0.0),
        "has_last_pickup": site is not None,
        "last_pickup_x": 0.0 if site is None else site["x"],
        "last_pickup_y": 0.0 if site is None else site["y"],
        "has_pheromone": pher["nearest_distance"] is not None,
        "pheromone_nearest_distance": pher["nearest_distance"] or 0.0,
        "pheromone_strongest_weight": pher["strongest_weight"],
        "pheromone_strongest_x": 0.0 if strongest is None else strongest["x"],
        "pheromone_strongest_y": 0.0 if strongest is None else strongest["y"],
    }


def test_every_feature_equals_its_prompt_field(batches):
    events = set()
    rows = 0
    for batch in batches:
        matrix = feature_matrix(batch)
        masks = action_masks(batch)
        for row, observation in enumerate(observations_from_batch(batch)):
            body = observation.prompt_dict()
            assert body["pheromones"]["count"] == matrix[row, INDEX["active_pheromone_count"]]
            for name, value in _prompt_values(body).items():
                # the prompt rounds to 2 decimals; float32 keeps ~7 significant digits
                assert matrix[row, INDEX[name]] == pytest.approx(float(value), abs=0.0051), (name, body)
            allowed = {Action[a] for a in body["allowed_actions"]}
            assert {Action(i) for i in range(N_ACTIONS) if masks[row, i]} == allowed
            events.add(body["event_type"])
            rows += 1
    assert rows > 50
    assert len(events) == 3


def test_feasible_mask_equals_the_feasible_whitelist(batches):
    for batch in batches:
        masks = action_masks(batch, "feasible")
        for row, observation in enumerate(observations_from_batch(batch, "feasible")):
            allowed = {Action[a] for a in observation.allowed_actions}
            assert {Action(i) for i in range(N_ACTIONS) if masks[row, i]} == allowed


def test_layout_is_named_and_refuses_bad_input(batches):
    assert len(FEATURES) == len(set(FEATURES)) == 22
    assert LAYOUT_ID.startswith("obs-v1-")
    assert feature_matrix(batches[0]).dtype == np.float32
    with pytest.raises(ValueError, match="whitelist"):
        action_masks(batches[0], "everything")
    empty = batches[0].select(np.zeros(len(batches[0]), dtype=bool))
    assert feature_matrix(empty).shape == (0, len(FEATURES))
