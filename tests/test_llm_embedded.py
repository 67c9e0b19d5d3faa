"""The embedded backend: the real SmolLM2 GGUF through llama.cpp, in both answer modes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from llmforage.decisions import (
    ALLOWED_NAMES,
    FallbackReason,
    answer_schema,
    build_prompt,
    decision_seed,
    observations_from_batch,
    parse_answer,
    schema_name,
)
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import Action, Event
from llmforage.llm import BackendConfigError, LLMRequest, create_backend
from llmforage.llm.embedded import EmbeddedBackend, EmbeddedModelNotFound, find_smollm2_gguf
from llmforage.policies.llm import LLMPolicy
from needs import need_module

# the dev set-up has it: skipped without it, a failure under CI (tests/needs.py)
need_module("llama_cpp", "llama-cpp-python is not installed (make test builds it; see the Makefile)")

pytestmark = pytest.mark.embedded

ONE_OF_EACH = [
    {"robot": 0, "event": Event.POST_DEPOSIT_DECISION, "density": 6},
    {"robot": 1, "event": Event.CENTRAL_ZONE_ARRIVAL_DECISION, "has_site": False},
    {"robot": 2, "event": Event.SEARCH_STARVATION_DECISION, "search_elapsed": 240.0},
]


@pytest.fixture(scope="module")
def logits_backend():
    backend = EmbeddedBackend(mode="logits")
    yield backend
    backend.close()


@pytest.fixture(scope="module")
def grammar_backend():
    backend = EmbeddedBackend(mode="grammar")
    yield backend
    backend.close()


def requests_for(rows, seed_index: int = 0) -> list[tuple[str, LLMRequest]]:
    out = []
    for observation in observations_from_batch(synthetic_batch(rows)):
        system, user = build_prompt(observation)
        event = observation.event_type
        request = LLMRequest(
            system,
            user,
            ALLOWED_NAMES[event],
            answer_schema(event),
            schema_name(event),
            seed=decision_seed(observation.seed, observation.robot, seed_index),
            timeout=600.0,  # generous: a loaded CI machine must not turn a test into a timeout
        )
        out.append((observation.robot_id, request))
    return out


def test_the_default_model_ships_as_a_gguf_found_without_importing_its_package():
    path = find_smollm2_gguf()
    assert path.suffix == ".gguf" and path.stat().st_size > 50e6
    with pytest.raises(EmbeddedModelNotFound, match="not found"):
        EmbeddedBackend(model="/nonexistent/model.gguf")
    with pytest.raises(BackendConfigError, match="mode"):
        create_backend("embedded", mode="beam")


def test_logits_mode_reads_a_whitelisted_action_and_its_probabilities(logits_backend):
    for robot_id, request in requests_for(ONE_OF_EACH):
        reply = logits_backend(robot_id).complete(request)
        assert reply.action in request.allowed
        assert set(reply.action_probs) == set(request.allowed)
        assert sum(reply.action_probs.values()) == pytest.approx(1.0)
        assert parse_answer(reply.text, request.allowed)[0] is Action[reply.action]
        assert reply.tokens_in > 100 and reply.tokens_out > 0


def test_grammar_mode_generates_valid_json_answers(grammar_backend):
    for robot_id, request in requests_for(ONE_OF_EACH):
        reply = grammar_backend(robot_id).complete(request)
        answer = json.loads(reply.text)
        assert list(answer) == ["action", "rationale"]
        assert answer["action"] in request.allowed
        assert len(answer["rationale"]) <= grammar_backend.rationale_max_chars
        assert reply.tokens_out > 3


def test_same_seed_same_answer_and_no_state_leaks_between_robots(logits_backend, grammar_backend):
    (_, asked), (_, other) = requests_for([ONE_OF_EACH[0], ONE_OF_EACH[2]])
    fresh = EmbeddedBackend(mode="logits")
    try:
        alone = fresh("tb0_0").complete(asked)
    finally:
        fresh.close()
    # On the shared model: first another robot, then ours. Its KV cache holds only the system prefix.
    logits_backend("tb0_2").complete(other)
    after_other = logits_backend("tb0_0").complete(asked)
    assert after_other.action == alone.action
    for action, p in alone.action_probs.items():
        assert after_other.action_probs[action] == pytest.approx(p, abs=1e-4)

    first = grammar_backend("tb0_0").complete(asked)
    grammar_backend("tb0_2").complete(other)
    again = grammar_backend("tb0_0").complete(asked)
    assert again.text == first.text


def test_robots_get_their_own_clients_over_shared_weights(logits_backend):
    clients = [logits_backend(f"tb0_{i}") for i in range(3)]
    assert len({id(c) for c in clients}) == 3 and len({id(c.history) for c in clients}) == 3
    for (robot_id, request), client in zip(requests_for(ONE_OF_EACH), clients, strict=True):
        client.complete(request)
        ((prompt, _answer),) = client.history
        assert json.loads(prompt)["robot_id"] == robot_id


def test_llm_policy_on_the_embedded_model_answers_all_three_events(logits_backend):
    batch = synthetic_batch(ONE_OF_EACH)
    with LLMPolicy(logits_backend, timeout=60.0) as policy:
        actions = policy.decide(batch)
        metrics = policy.metrics()
    assert policy.concurrency == 1  # CPU bound: one call per model instance
    assert metrics["fallbacks_total"] == 0 and metrics["cost_usd"] == 0.0
    for action, event in zip(actions.action, batch.events, strict=True):
        assert Action(action).name in ALLOWED_NAMES[event]
    assert np.all(actions.latency > 0)  # measured wall-clock seconds


def test_a_call_past_its_budget_falls_back_as_timeout(logits_backend):
    with LLMPolicy(logits_backend, timeout=0.01) as policy:
        policy.decide(synthetic_batch([ONE_OF_EACH[0]]))
        assert policy.records[0].fallback == FallbackReason.TIMEOUT.value


@pytest.mark.slow
def test_probe_uses_the_embedded_models_probabilities(logits_backend):
    from llmforage.llm.probe import FACTORS, probe, total_variation

    # asked in the v1 prompt form, as requests_for builds them (the embedded default is v2-compact)
    report = probe(logits_backend, samples=1, prompt_version="v1")
    assert report["method"] == "logits" and report["failures"] == 0 and report["prompt_version"] == "v1"
    # each distribution is the model's own over the whitelist for that input, asked directly here
    for factor in FACTORS:
        found = report["factors"][factor.name]
        for side, overrides in (("low", factor.low), ("high", factor.high)):
            row = {"event": factor.event, "robot": 0, "seeds": 0, **overrides}
            ((robot_id, request),) = requests_for([row])
            direct = logits_backend(robot_id).complete(request).action_probs
            assert found[f"p_{side}"] == pytest.approx(direct, abs=1e-4), (factor.name, side)
        assert found["tv"] == pytest.approx(total_variation(found["p_low"], found["p_high"]))
    # the shipped model's measured sensitivities in the v1 form (README): only pheromones move it
    assert {name: f["tv"] for name, f in report["factors"].items()} == pytest.approx(
        {"resource_density": 0.021, "pheromone_count": 0.135, "search_time": 0.044}, abs=0.01
    )
    assert report["insensitive"] is False
    assert report["unresponsive_factors"] == ["resource_density", "search_time"]


def test_logits_mode_can_add_a_generated_rationale():
    backend = EmbeddedBackend(mode="logits", rationale_tokens=12, pick="argmax")
    try:
        ((robot_id, request),) = requests_for([ONE_OF_EACH[2]])
        reply = backend(robot_id).complete(request)
        action_tokens = len(backend._instances[0].candidate_tokens(reply.action))
    finally:
        backend.close()
    action, rationale = parse_answer(reply.text, request.allowed)
    assert action.name == reply.action == max(reply.action_probs, key=reply.action_probs.get)
    assert not rationale.startswith("logits mode")  # generated, not the placeholder
    assert action_tokens < reply.tokens_out <= action_tokens + 12
