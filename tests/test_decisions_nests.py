"""The decision layer with several nests (docs/mpfa.md, "Which nest a robot serves"): the observation names
the served nest and measures from it, the prompt says what serving a nest means, the features read the
served nest's frame; with the one nest at the origin everything is what it was before, to the bit."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from llmforage.config import SimConfig
from llmforage.decisions import (
    NEST_SYSTEM_PROMPTS,
    SYSTEM_PROMPTS,
    DecisionRecord,
    answer_schema,
    build_prompt,
    choice_labels,
    decision_seed,
    load_decision_log,
    observations_from_batch,
    save_decision_log,
    schema_name,
)
from llmforage.decisions.features import INDEX, feature_matrix
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import Action, Event
from llmforage.llm.base import LLMRequest
from llmforage.llm.cache import AnswerCache, answer_fingerprint
from test_features import recorded_batches

#: The quadrant layout of a 10 m arena, in nest order (docs/mpfa.md, "Nests").
QUADRANTS = [(2.5, 2.5), (2.5, -2.5), (-2.5, 2.5), (-2.5, -2.5)]
NEST_FIELDS = ("nest", "nest_x", "nest_y", "n_nests")


def four_nest_rows() -> list[dict]:
    """One robot per nest: three just back at their nest (0.5 m off it), one searching far from its own."""
    rows = []
    for i, (nx, ny) in enumerate(QUADRANTS):
        rows.append(
            dict(
                robot=i, nest=i, nest_x=nx, nest_y=ny, n_nests=4, x=nx + 0.3, y=ny - 0.4, site_x=nx + 1.0,
                site_y=ny + 0.5, pheromone_strongest_x=nx - 1.5, pheromone_strongest_y=ny + 2.0,
            )
        )  # fmt: skip
    rows[1]["event"] = Event.CENTRAL_ZONE_ARRIVAL_DECISION
    # serves nest 3 at (-2.5, -2.5) from (-4, -0.5): 2.5 m away, 4.03 m from the origin
    rows[3].update(event=Event.SEARCH_STARVATION_DECISION, search_elapsed=90.0, x=-4.0, y=-0.5)
    return rows


def without_nest(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in NEST_FIELDS}


# -- observation ----------------------------------------------------------------------------------------
def test_a_four_nest_observation_names_the_served_nest_and_measures_from_it():
    rows = four_nest_rows()
    observations = observations_from_batch(synthetic_batch(rows))
    singles = observations_from_batch(synthetic_batch([without_nest(r) for r in rows]))
    for i, (observation, single) in enumerate(zip(observations, singles, strict=True)):
        nx, ny = QUADRANTS[i]
        body = observation.prompt_dict()
        expected_distance = 2.5 if i == 3 else 0.5
        assert body["nest"] == {
            "index": i,
            "count": 4,
            "position": {"x": nx, "y": ny},
            "distance": expected_distance,
        }
        assert observation.nest.distance == pytest.approx(expected_distance)
        # the rest of the state is what the robot sees with one nest, field for field
        assert {k: v for k, v in body.items() if k != "nest"} == single.prompt_dict()
        assert single.nest is None and "nest" not in single.prompt_dict()
    starving = observations[3]
    assert math.hypot(starving.position.x, starving.position.y) == pytest.approx(4.03, abs=0.01)


def test_the_one_nest_at_the_origin_is_not_named_and_a_nest_away_from_it_is():
    at_origin, moved = observations_from_batch(
        synthetic_batch(
            [
                {"nest": 0, "nest_x": 0.0, "nest_y": 0.0, "n_nests": 1},
                {"nest": 0, "nest_x": 1.5, "nest_y": -0.5, "n_nests": 1, "x": 1.5, "y": 0.5},
            ]
        )
    )
    assert at_origin.nest is None
    assert build_prompt(at_origin) == build_prompt(observations_from_batch(synthetic_batch([{}]))[0])
    # a custom single nest, or a dynamic depot that moved: "the nest is at (0, 0)" would be false
    assert moved.prompt_dict()["nest"] == {
        "index": 0,
        "count": 1,
        "position": {"x": 1.5, "y": -0.5},
        "distance": 1.0,
    }
    assert build_prompt(moved)[0] == NEST_SYSTEM_PROMPTS["v1"]


# -- prompt ----------------------------------------------------------------------------------------------
#: sha256 of each released version's several-nest text (a released text never changes, as in
#: tests/test_decisions.py).
RELEASED_NEST_PROMPTS = {
    "v1": "e65df09ed37e861ab14e844d821dfe1cdc119945d5579011c08e8afa13c728dc",
    "v2-compact": "39257502667669d20a224f64766ded4b63540813a87acce2427461d7997c816c",
}


@pytest.mark.parametrize("version", sorted(SYSTEM_PROMPTS))
def test_every_version_has_a_pinned_several_nest_form(version):
    assert set(NEST_SYSTEM_PROMPTS) == set(SYSTEM_PROMPTS)
    text = NEST_SYSTEM_PROMPTS[version]
    assert hashlib.sha256(text.encode()).hexdigest() == RELEASED_NEST_PROMPTS[version]
    assert text != SYSTEM_PROMPTS[version]
    assert "nearest" in text and "last pickup or give-up" in text


def test_the_v1_nest_form_says_what_serving_a_nest_means_and_keeps_the_answer_format():
    text = NEST_SYSTEM_PROMPTS["v1"]
    assert "the nest is at (0, 0)" not in text and "central nest" not in text
    assert "CENTRAL_ZONE_ARRIVAL_DECISION is its arrival there" in text
    assert "the pheromone waypoints and the remembered pickup location you see are that nest's" in text
    for name in ("nest.index", "nest.count", "nest.position", "nest.distance"):
        assert name in text
    for name in [*Event.__members__, *Action.__members__]:
        assert name in text
    # the answer paragraph is the one-nest text's, word for word
    answer = SYSTEM_PROMPTS["v1"][SYSTEM_PROMPTS["v1"].index("Answer with one JSON object") :]
    assert text.endswith(answer)
    assert NEST_SYSTEM_PROMPTS["v2-compact"].startswith(SYSTEM_PROMPTS["v2-compact"])


@pytest.mark.parametrize("version", sorted(SYSTEM_PROMPTS))
@pytest.mark.parametrize("whitelist", ["paper", "feasible"])
def test_a_four_nest_prompt_is_the_nest_form_with_the_same_options(version, whitelist):
    rows = four_nest_rows()
    observations = observations_from_batch(synthetic_batch(rows), whitelist)
    singles = observations_from_batch(synthetic_batch([without_nest(r) for r in rows]), whitelist)
    for observation, single in zip(observations, singles, strict=True):
        system, user = build_prompt(observation, version)
        assert system == NEST_SYSTEM_PROMPTS[version]
        assert observation.allowed_actions == single.allowed_actions
        assert choice_labels(version, observation.allowed_actions) == choice_labels(
            version, single.allowed_actions
        )
        if version == "v1":
            assert json.loads(user) == observation.prompt_dict()
        else:
            one_nest = build_prompt(single, version)[1]
            n = observation.nest
            lead = f"You serve nest {n.index} of 4, at ({n.position.x:.1f}, {n.position.y:.1f}), "
            assert user.startswith(lead + f"{n.distance:.1f} m away. ")
            assert user.endswith(one_nest)  # then the one-nest sentences, options and "Answer:" unchanged


#: Digests of the one-nest prompts and answer-cache keys of PIN_ROWS, computed with the code before several
#: nests existed: one nest at the origin asks the very same questions, so cached answers stay valid.
PIN_ROWS = [
    {"robot": 0, "event": Event.POST_DEPOSIT_DECISION, "density": 6, "x": 0.31, "y": -0.27},
    {"robot": 1, "event": Event.CENTRAL_ZONE_ARRIVAL_DECISION, "has_site": False, "pheromone_count": 0},
    {"robot": 2, "event": Event.SEARCH_STARVATION_DECISION, "search_elapsed": 241.6, "x": 3.2, "y": -1.1},
]
PROMPTS_SHA256 = "6222bc2a34c74dd29771f176c2c4e2ffa8bae1d128958b85b77e19514e35d079"
CACHE_KEYS_SHA256 = "c50b39c9358c21712c4a2d7183abb2d9305bd13222dafc61471e0e58063f463a"


@pytest.mark.parametrize("nest_columns", [{}, {"nest": 0, "nest_x": 0.0, "nest_y": 0.0, "n_nests": 1}])
def test_one_nest_prompts_and_cache_keys_are_those_of_before(nest_columns):
    prompts = hashlib.sha256()
    cache = AnswerCache(answer_fingerprint({"backend": "x"}, "v1", 200))
    keys = []
    rows = [{**row, **nest_columns} for row in PIN_ROWS]
    for version in sorted(SYSTEM_PROMPTS):
        for whitelist in ("paper", "feasible"):
            for o in observations_from_batch(synthetic_batch(rows), whitelist):
                system, user = build_prompt(o, version)
                prompts.update(system.encode())
                prompts.update(user.encode())
                actions = [Action[a] for a in o.allowed_actions]
                request = LLMRequest(
                    system, user, o.allowed_actions, answer_schema(actions), schema_name(actions),
                    seed=decision_seed(o.seed, o.robot, 0), timeout=30.0,
                )  # fmt: skip
                keys.append(cache.key(request))
    assert prompts.hexdigest() == PROMPTS_SHA256
    assert hashlib.sha256("".join(keys).encode()).hexdigest() == CACHE_KEYS_SHA256


# -- records ---------------------------------------------------------------------------------------------
def _record(**changes) -> DecisionRecord:
    row = dict(
        trial=0, robot=1, seed=7, decision_index=0, sim_time=12.5, event="POST_DEPOSIT_DECISION",
        robot_id="tb0_1", prompt_version="v1", prompt="{}", raw_answer=None, action="FOLLOW_PHEROMONE",
        rationale="", fallback="timeout", infeasible=False, latency_s=30.0, wait_s=30.0, pheromone=-1,
        tokens_in=0, tokens_out=0, backend="openai", model="gpt-5-mini", error="timeout",
    )  # fmt: skip
    return DecisionRecord(**{**row, **changes})


def test_a_record_keeps_the_served_nest_and_a_one_nest_record_its_old_form(tmp_path):
    served, single = _record(nest=3), _record()
    assert served.to_dict()["nest"] == 3
    assert "nest" not in single.to_dict()  # a one-nest log line is the line of before
    path = tmp_path / "d.jsonl"
    save_decision_log([served, single], path)
    assert load_decision_log(path) == [served, single]
    for bad in (-1, 1.5, "3", True):
        with pytest.raises(ValueError, match=r"nest = .*; allowed null or an integer >= 0"):
            DecisionRecord.from_dict({**served.to_dict(), "nest": bad})


# -- features --------------------------------------------------------------------------------------------
def test_features_read_positions_in_the_served_nests_frame():
    rows = four_nest_rows()
    matrix = feature_matrix(synthetic_batch(rows))
    # the same robots with their nest moved to the origin and everything shifted with it: the same vector
    shifted = []
    for row in rows:
        nx, ny = row["nest_x"], row["nest_y"]
        moved = without_nest(row)
        for key, origin in (("x", nx), ("y", ny), ("site_x", nx), ("site_y", ny)):
            moved[key] = row[key] - origin
        moved["pheromone_strongest_x"] = row["pheromone_strongest_x"] - nx
        moved["pheromone_strongest_y"] = row["pheromone_strongest_y"] - ny
        shifted.append(moved)
    assert matrix.tobytes() == feature_matrix(synthetic_batch(shifted)).tobytes()
    assert matrix[3, INDEX["x"]] == pytest.approx(-1.5) and matrix[3, INDEX["y"]] == pytest.approx(2.0)
    assert matrix[0, INDEX["last_pickup_x"]] == pytest.approx(1.0)
    assert matrix[0, INDEX["pheromone_strongest_y"]] == pytest.approx(2.0)


def test_one_nest_features_are_the_arena_coordinates_bit_for_bit():
    rows = [
        {"x": -0.0, "y": 0.1 + 0.2, "site_x": -3.7, "site_y": 1e-17, "pheromone_strongest_x": -0.0},
        {"x": 4.123456789, "y": -2.0, "has_site": False, "pheromone_count": 0},
    ]
    for batch in (synthetic_batch(rows), synthetic_batch([{**r, "n_nests": 1} for r in rows])):
        matrix = feature_matrix(batch)
        for name, column in (("x", batch.x), ("y", batch.y), ("last_pickup_x", batch.site_x)):
            expected = np.where(np.isnan(column), 0.0, column).astype(np.float32)
            assert matrix[:, INDEX[name]].tobytes() == expected.tobytes(), name
        assert np.signbit(matrix[0, INDEX["x"]]) and np.signbit(matrix[0, INDEX["pheromone_strongest_x"]])


# -- the engine's batches ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def four_nest_batches():
    cfg = SimConfig(
        arena={"size": 10.0},
        resources={"count": 256},
        trial={"robots": 8, "duration": 240.0},
        nests={"count": 4, "layout": "quadrants"},
    )
    return recorded_batches(cfg=cfg, seeds=(5,))


def test_engine_requests_name_the_nest_the_robot_serves(four_nest_batches):
    served = set()
    at_nest = 0
    for batch in four_nest_batches:
        for row, o in enumerate(observations_from_batch(batch)):
            n = o.nest
            assert n is not None and n.count == 4 and n.index == batch.nest[row]
            assert (n.position.x, n.position.y) == QUADRANTS[n.index]  # static nests stay where they are
            assert n.distance == math.hypot(o.position.x - n.position.x, o.position.y - n.position.y)
            served.add(n.index)
            if o.event_type is not Event.SEARCH_STARVATION_DECISION:
                # a nest event fires on arrival at the served nest, 3.5 m from the origin
                assert n.distance < 1.0 < 2.0 < math.hypot(o.position.x, o.position.y), o
                at_nest += 1
    assert at_nest > 10 and len(served) >= 2, served


def test_engine_four_nest_features_equal_the_prompt_in_the_nests_frame(four_nest_batches):
    for batch in four_nest_batches:
        matrix = feature_matrix(batch)
        for row, o in enumerate(observations_from_batch(batch)):
            nx, ny = o.nest.position.x, o.nest.position.y
            assert matrix[row, INDEX["x"]] == pytest.approx(o.position.x - nx, abs=1e-5)
            assert matrix[row, INDEX["y"]] == pytest.approx(o.position.y - ny, abs=1e-5)
            if o.last_pickup_location is not None:
                site = o.last_pickup_location
                assert matrix[row, INDEX["last_pickup_x"]] == pytest.approx(site.x - nx, abs=1e-5)
                assert matrix[row, INDEX["last_pickup_y"]] == pytest.approx(site.y - ny, abs=1e-5)
