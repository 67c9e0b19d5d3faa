"""The decisions layer: observations, prompt, answer schema and parser, fallback, records, logs."""

from __future__ import annotations

import contextlib
import hashlib
import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from llmforage.decisions import (
    ALLOWED_NAMES,
    MAX_RATIONALE_CHARS,
    SYSTEM_PROMPT,
    SYSTEM_PROMPT_VERSION,
    SYSTEM_PROMPTS,
    ActionNotAllowedError,
    AnswerError,
    AnswerParseError,
    DecisionCounter,
    DecisionRecord,
    FallbackReason,
    answer_schema,
    build_prompt,
    decision_seed,
    fallback_actions,
    infeasible_mask,
    load_decision_log,
    observations_from_batch,
    parse_answer,
    save_decision_log,
)
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import ALLOWED, Action, Event, RobotState

NEST = ALLOWED_NAMES[Event.POST_DEPOSIT_DECISION]
STARVING = ALLOWED_NAMES[Event.SEARCH_STARVATION_DECISION]


# -- observations -------------------------------------------------------------------------------------
def test_observation_has_every_paper_field_from_its_own_row():
    batch = synthetic_batch(
        [
            {"trial": 0, "robot": 0, "x": 1.23456, "y": -0.5, "density": 5, "time": 12.345},
            {
                "trial": 3,
                "robot": 4,
                "event": Event.SEARCH_STARVATION_DECISION,
                "search_elapsed": 61.239,
                "has_site": False,
                "pheromone_count": 0,
                "since_pickup": 400.0,
                "seeds": 99,
            },
        ]
    )
    first, second = observations_from_batch(batch)

    body = first.prompt_dict()
    assert list(body)[:8] == [
        "robot_id",
        "event_type",
        "current_state",
        "sim_time_sec",
        "position",
        "resource_density",
        "active_pheromone_count",
        "allowed_actions",
    ]
    assert body["robot_id"] == "tb0_0"
    assert body["event_type"] == "POST_DEPOSIT_DECISION"
    assert body["current_state"] == "RETURNING"
    assert body["sim_time_sec"] == 12.35  # rounded to 2 decimals
    assert body["position"] == {"x": 1.23, "y": -0.5}
    assert body["resource_density"] == 5.0
    assert body["active_pheromone_count"] == 2
    assert body["allowed_actions"] == ["USE_SITE_FIDELITY", "FOLLOW_PHEROMONE", "UNINFORMED_SEARCH"]
    assert body["seconds_since_last_pickup"] == 25.0
    assert "elapsed_search_sec" not in body  # only at starvation
    assert body["last_pickup_location"] == {"x": 2.0, "y": 1.5}
    assert body["pheromones"] == {
        "count": 2,
        "nearest_distance": 1.8,
        "strongest_weight": 0.8,
        "strongest_position": {"x": -1.5, "y": 2.0},
    }
    assert first.position.x == 1.23456  # the observation keeps exact values; only the prompt rounds

    assert second.robot_id == "tb0_4" and second.seed == 99  # its trial's place in the batch is not in it
    assert second.current_state is RobotState.SEARCHING
    body = second.prompt_dict()
    assert body["allowed_actions"] == ["CONTINUE_SEARCH", "RETURN_FOR_INFO"]
    assert body["elapsed_search_sec"] == 61.24
    assert body["last_pickup_location"] is None
    assert body["pheromones"] == {
        "count": 0,
        "nearest_distance": None,
        "strongest_weight": 0.0,
        "strongest_position": None,
    }


def test_observation_json_has_no_nan():
    batch = synthetic_batch([{"has_site": False, "pheromone_count": 0}])
    text = build_prompt(observations_from_batch(batch)[0])[1]
    assert "NaN" not in text
    json.loads(text)  # strict JSON


def test_allowed_actions_follow_the_engine_whitelist():
    for event, actions in ALLOWED.items():
        assert ALLOWED_NAMES[event] == tuple(a.name for a in actions)


# -- prompt --------------------------------------------------------------------------------------------
#: sha256 of every released system prompt's text. A result records only the version name, so a released
#: text must never change: edit a text and this fails; add a version and it fails until its hash is here.
RELEASED_PROMPTS = {
    "v1": "4bafe938beb12db7dcdf9ff0953d7f9c653f651e6ca8f8e93b5e4a06409b2c60",
    "v2-compact": "3cd413167e50bdb1b6bbd569df5fdef703e2d04fa81882dfd2b87a3caf04d789",
}


@pytest.mark.parametrize("version", sorted(SYSTEM_PROMPTS))
def test_every_released_prompt_text_is_pinned_by_its_hash(version):
    assert version in RELEASED_PROMPTS, f"prompt {version!r} is released without its sha256 pinned here"
    assert hashlib.sha256(SYSTEM_PROMPTS[version].encode()).hexdigest() == RELEASED_PROMPTS[version]


def test_system_prompt_explains_every_event_and_action():
    assert SYSTEM_PROMPT_VERSION in RELEASED_PROMPTS
    for name in [*Event.__members__, *Action.__members__]:
        assert name in SYSTEM_PROMPT
    assert '"action"' in SYSTEM_PROMPT and '"rationale"' in SYSTEM_PROMPT
    assert str(MAX_RATIONALE_CHARS) in SYSTEM_PROMPT


def test_user_message_is_exactly_the_observation_json():
    observation = observations_from_batch(synthetic_batch([{"robot": 2}]))[0]
    system, user = build_prompt(observation)
    assert system == SYSTEM_PROMPT
    assert json.loads(user) == observation.prompt_dict()
    with pytest.raises(ValueError, match="unknown system prompt version"):
        build_prompt(observation, "v0")


# -- answer schema and parser --------------------------------------------------------------------------
def test_schema_lists_the_action_first_with_the_event_whitelist():
    schema = answer_schema(Event.SEARCH_STARVATION_DECISION)
    assert list(schema["properties"]) == ["action", "rationale"]
    assert schema["properties"]["action"]["enum"] == ["CONTINUE_SEARCH", "RETURN_FOR_INFO"]
    assert schema["properties"]["rationale"]["maxLength"] == MAX_RATIONALE_CHARS
    assert schema["required"] == ["action", "rationale"] and schema["additionalProperties"] is False
    assert "maxLength" not in answer_schema(Event.POST_DEPOSIT_DECISION, None)["properties"]["rationale"]


@pytest.mark.parametrize(
    "text",
    [
        '{"action": "FOLLOW_PHEROMONE", "rationale": "two strong trails"}',
        '```json\n{"action": "FOLLOW_PHEROMONE", "rationale": "two strong trails"}\n```',
        'Sure! Answer: {"action": "follow_pheromone", "rationale": "two strong trails"} Hope it helps',
        '  {"rationale": "two strong trails", "action": " Follow_Pheromone "}',
    ],
)
def test_parser_is_lenient_about_wrapping(text):
    assert parse_answer(text, NEST) == (Action.FOLLOW_PHEROMONE, "two strong trails")


@pytest.mark.parametrize(
    "text",
    ["", "no json here", "{not json}", '["FOLLOW_PHEROMONE"]', '{"rationale": "x"}', '{"action": 2}', "{"],
)
def test_unreadable_answers_are_parse_errors(text):
    with pytest.raises(AnswerParseError) as caught:
        parse_answer(text, NEST)
    assert caught.value.reason is FallbackReason.PARSE


@pytest.mark.parametrize("action", ["RETURN_FOR_INFO", "CONTINUE_SEARCH", "DANCE", "FOLLOW", "USE_SITE"])
def test_actions_outside_the_whitelist_are_not_allowed(action):
    with pytest.raises(ActionNotAllowedError) as caught:
        parse_answer(json.dumps({"action": action, "rationale": "x"}), Event.POST_DEPOSIT_DECISION)
    assert caught.value.reason is FallbackReason.NOT_ALLOWED
    assert caught.value.action == action


def test_rationale_is_capped_and_optional():
    action, rationale = parse_answer(
        json.dumps({"action": "RETURN_FOR_INFO", "rationale": "x" * 500}), STARVING
    )
    assert action is Action.RETURN_FOR_INFO and len(rationale) == MAX_RATIONALE_CHARS
    assert parse_answer('{"action": "CONTINUE_SEARCH"}', STARVING) == (Action.CONTINUE_SEARCH, "")


@given(st.text(max_size=300))
def test_parser_only_ever_raises_answer_errors(text):
    # any other exception here would crash a run instead of falling back
    with contextlib.suppress(AnswerError):
        parse_answer(text, NEST)


@given(
    lead=st.text(max_size=40).filter(lambda t: "{" not in t and not t.lstrip().startswith("```")),
    action=st.sampled_from([*NEST, *STARVING]),
    rationale=st.text(max_size=400),
    trail=st.text(max_size=40),
)
def test_parser_reads_the_action_whatever_wraps_it(lead, action, rationale, trail):
    text = lead + json.dumps({"action": action.lower(), "rationale": rationale}) + trail
    if action in NEST:
        assert parse_answer(text, NEST) == (Action[action], rationale.strip()[:MAX_RATIONALE_CHARS])
    else:
        with pytest.raises(ActionNotAllowedError):
            parse_answer(text, NEST)


# -- fallback and infeasible ----------------------------------------------------------------------------
# The fallback's rules (decisions/fallback.py, engine/cascade.py docstrings), computed here by hand:
# at the nest, site fidelity when f and a site are set and CDF_Pois(c; lambda_sf) > U0, else a pheromone when
# any exists, else an uninformed search; at starvation, return when 1 - (1 - p_r)^(T_q / 0.5 s) > U1.
# CDF_Pois(3; 4.27) = e^-4.27 (1 + 4.27 + 4.27^2/2 + 4.27^3/6) = 0.38287...; 1 - 0.999^60 = 0.05824...
NEST_P = math.exp(-4.27) * (1 + 4.27 + 4.27**2 / 2 + 4.27**3 / 6)
GIVE_UP_P = 1 - (1 - 0.001) ** (30.0 / 0.5)
STARVING = Event.SEARCH_STARVATION_DECISION
ARRIVAL = Event.CENTRAL_ZONE_ARRIVAL_DECISION
FALLBACK_CASES = [
    # (row, U0, U1, expected action)
    ({"density": 3}, NEST_P - 0.01, 0.5, Action.USE_SITE_FIDELITY),
    ({"density": 3}, NEST_P + 0.01, 0.5, Action.FOLLOW_PHEROMONE),
    ({"density": 3, "pheromone_count": 0}, NEST_P + 0.01, 0.5, Action.UNINFORMED_SEARCH),
    ({"density": 3, "fidelity": False}, 0.0, 0.5, Action.FOLLOW_PHEROMONE),  # f cleared by a give-up
    ({"has_site": False, "pheromone_count": 0}, 0.0, 0.5, Action.UNINFORMED_SEARCH),
    (
        {"density": 3, "event": ARRIVAL},
        NEST_P - 0.01,
        0.5,
        Action.USE_SITE_FIDELITY,
    ),
    ({"event": STARVING}, 0.0, GIVE_UP_P - 0.001, Action.RETURN_FOR_INFO),
    ({"event": STARVING}, 0.0, GIVE_UP_P + 0.001, Action.CONTINUE_SEARCH),
    ({"event": STARVING, "p_r": 0.0}, 0.0, 0.0, Action.CONTINUE_SEARCH),  # p_r = 0 never gives up
    ({"event": STARVING, "p_r": 1.0}, 0.0, 0.999, Action.RETURN_FOR_INFO),
]


def test_fallback_follows_its_rules_on_hand_built_states():
    rows = [dict(row, robot=i) for i, (row, *_rest) in enumerate(FALLBACK_CASES)]
    uniforms = np.array([[u0, u1, 0.5] for _row, u0, u1, _action in FALLBACK_CASES])
    fallback = fallback_actions(synthetic_batch(rows, uniforms=uniforms))
    expected = [action.name for *_rest, action in FALLBACK_CASES]
    assert [Action(a).name for a in fallback.action] == expected
    # a pheromone answer follows the engine's roulette pick; none when there is no pheromone
    assert fallback.pheromone.tolist() == [-1 if r.get("pheromone_count") == 0 else 0 for r in rows]


def test_infeasible_mask_flags_pheromone_without_pheromones_and_fidelity_without_site():
    batch = synthetic_batch(
        [
            {"pheromone_count": 0},
            {"pheromone_count": 3},
            {"has_site": False},
            {"has_site": True},
            {"pheromone_count": 0, "has_site": False},
        ]
    )
    action = np.array(
        [
            Action.FOLLOW_PHEROMONE,
            Action.FOLLOW_PHEROMONE,
            Action.USE_SITE_FIDELITY,
            Action.USE_SITE_FIDELITY,
            Action.UNINFORMED_SEARCH,
        ],
        dtype=np.int8,
    )
    assert infeasible_mask(batch, action).tolist() == [True, False, True, False, False]


def test_fallback_reasons_have_the_metric_names():
    assert [r.value for r in FallbackReason] == [
        "timeout",
        "transport",
        "parse",
        "not_allowed",
        "backend_error",
    ]


# -- numbering, seeds, records, logs --------------------------------------------------------------------
def test_decision_counter_numbers_per_robot_and_restarts_with_a_new_run():
    counter = DecisionCounter()
    assert counter.assign(synthetic_batch([{"robot": 0, "time": 1.0}, {"robot": 1, "time": 1.0}])) == [0, 0]
    assert counter.assign(synthetic_batch([{"robot": 0, "time": 5.0}, {"robot": 0, "time": 5.0}])) == [1, 2]
    assert counter.assign(synthetic_batch([{"robot": 0, "time": 5.0, "trial": 1}])) == [0]
    # Simulated time ran backwards for robot 0: a new run began.
    assert counter.assign(synthetic_batch([{"robot": 0, "time": 0.5}, {"robot": 1, "time": 9.0}])) == [0, 1]
    counter.reset()
    assert counter.assign(synthetic_batch([{"robot": 1, "time": 9.5}])) == [0]


def test_decision_seeds_are_deterministic_and_distinct():
    seeds = {decision_seed(s, r, i) for s in range(3) for r in range(5) for i in range(20)}
    assert len(seeds) == 300
    assert decision_seed(7, 2, 3) == decision_seed(7, 2, 3)
    assert all(0 <= s < 2**31 for s in seeds)


def _record(**changes):
    row = dict(
        trial=0,
        robot=1,
        seed=7,
        decision_index=0,
        sim_time=12.5,
        event="POST_DEPOSIT_DECISION",
        robot_id="tb0_1",
        prompt_version="v1",
        prompt='{"robot_id": "tb0_1"}',
        raw_answer=None,
        action="FOLLOW_PHEROMONE",
        rationale="",
        fallback="timeout",
        infeasible=False,
        latency_s=30.0,
        wait_s=30.0,
        pheromone=-1,
        tokens_in=0,
        tokens_out=0,
        backend="openai",
        model="gpt-5-mini",
        error="timeout",
    )
    row.update(changes)
    return DecisionRecord(**row)


def test_decision_log_round_trips(tmp_path):
    records = [_record(), _record(decision_index=1, raw_answer='{"action": "é"}', fallback=None, wait_s=6.6)]
    path = tmp_path / "decisions.jsonl"
    assert save_decision_log(records, path) == 2
    save_decision_log([_record(robot=2)], path, append=True)
    loaded = load_decision_log(path)
    assert loaded[:2] == records and loaded[2].robot == 2
    assert loaded[1].key == (7, 1, 1)


def test_decision_log_rejects_foreign_lines(tmp_path):
    path = tmp_path / "bad.jsonl"
    path.write_text(json.dumps(_record().to_dict()) + "\n" + json.dumps({"robot": 1, "colour": "red"}) + "\n")
    with pytest.raises(ValueError, match=r"bad.jsonl:2"):
        load_decision_log(path)


def test_synthetic_batch_marks_missing_sites_and_pheromones_like_the_engine():
    batch = synthetic_batch([{"has_site": False, "pheromone_count": 0}])
    assert math.isnan(batch.site_x[0]) and batch.pheromone_pick[0] == -1 and not batch.fidelity[0]
    with pytest.raises(ValueError, match="unknown decision batch columns"):
        synthetic_batch([{"colour": 1}])
