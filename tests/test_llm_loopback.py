"""The real ``openai`` SDK backends against a real loopback HTTP server with scripted faults.

Every injected fault must become exactly one fallback of the right reason (the SDK's own retries are off,
so faults map 1:1), every decision must resolve, and the wire format must be what OpenAI and
OpenAI-compatible servers expect.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter

import numpy as np
import pytest

from llm_server import EXPECTED_REASON, FAULTS, FaultPlan, LoopbackLLMServer, default_answer
from llmforage.decisions import decision_seed, observations_from_batch
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.cascade import cascade_actions
from llmforage.engine.codes import Action, Event
from llmforage.llm import BackendConfigError, MissingAPIKeyError, backend_names, create_backend
from llmforage.llm.openai_chat import OpenAICompatibleBackend
from llmforage.llm.openai_responses import OpenAIResponsesBackend
from llmforage.llm.pricing import PRICES_PER_MILLION
from llmforage.policies.llm import LLMPolicy

TIMEOUT = 1.0  # the per-call budget in these tests; 'slow' answers come after 3 s
KINDS = ("openai", "openai-compatible")


def make_backend(kind: str, server: LoopbackLLMServer, **options):
    if kind == "openai":
        return OpenAIResponsesBackend(base_url=server.base_url, api_key="test-key", **options)
    return OpenAICompatibleBackend("loopback-model", base_url=server.base_url, **options)


@pytest.fixture(scope="module", autouse=True)
def warm_sdk():
    """Import the SDK's lazily loaded parts once, so a first call's import time is not a 'timeout'."""
    with LoopbackLLMServer() as server:
        for kind in KINDS:
            with LLMPolicy(make_backend(kind, server), timeout=30.0) as policy:
                policy.decide(synthetic_batch([{}]))


@pytest.fixture
def server():
    with LoopbackLLMServer(slow_seconds=3.0, max_seconds=60.0) as running:
        yield running


def mixed_rows(n: int) -> list[dict]:
    """n decisions from n robots over all three events, with and without sites and pheromones."""
    events = list(Event)
    return [
        {
            "robot": i,
            "trial": i % 2,
            "event": events[i % 3],
            "has_site": i % 4 != 0,
            "pheromone_count": i % 5,
            "search_elapsed": 60.0 + 30 * i,
            "density": i % 6,
        }
        for i in range(n)
    ]


@pytest.mark.parametrize("kind", KINDS)
def test_each_injected_fault_is_one_fallback_of_its_reason(kind, server):
    rows = mixed_rows(14)
    faults = [FAULTS[i % len(FAULTS)] for i in range(len(rows))]  # every fault twice
    server.plan = FaultPlan(by_robot={f"tb0_{r['robot']}": f for r, f in zip(rows, faults, strict=True)})
    batch = synthetic_batch(rows, uniforms=np.random.default_rng(0).uniform(size=(len(rows), 3)))
    with LLMPolicy(make_backend(kind, server), timeout=TIMEOUT) as policy:
        actions = policy.decide(batch)
        metrics = policy.metrics()
        records = policy.records

    assert len(actions.action) == len(rows) and len(records) == len(rows)
    assert server.injected == Counter(faults)
    expected = Counter(EXPECTED_REASON[f] for f in faults if EXPECTED_REASON[f])
    assert metrics["fallbacks"] == {reason: expected.get(reason, 0) for reason in metrics["fallbacks"]}
    assert metrics["calls"] == len(rows) and metrics["decisions"] == len(rows)

    cascade = cascade_actions(batch).action
    for row, (record, fault, observation) in enumerate(
        zip(records, faults, observations_from_batch(batch), strict=True)
    ):
        assert record.fallback == EXPECTED_REASON[fault], (record.robot_id, fault, record.error)
        if record.fallback is None:
            assert record.action == default_answer(observation.prompt_dict())
            assert record.rationale == "scripted good answer"
        else:
            assert actions.action[row] == cascade[row]  # the CPFA choice for that row
        assert Action(actions.action[row]).name in observation.allowed_actions


@pytest.mark.parametrize("kind", KINDS)
def test_fault_counts_match_over_many_batches(kind, server):
    rng = np.random.default_rng(11)
    faults = list(rng.choice(FAULTS, size=48, p=[0.4, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]))
    server.plan = FaultPlan(sequence=faults)
    # 60 % faults on purpose: the circuit breaker is off, every fault must still resolve to its fallback
    policy = LLMPolicy(make_backend(kind, server), timeout=TIMEOUT, concurrency=8, max_failure_rate=1.0)
    with policy:
        for step in range(3):
            rows = [dict(r, time=100.0 * (step + 1)) for r in mixed_rows(16)]
            actions = policy.decide(synthetic_batch(rows))
            assert len(actions.action) == 16
        metrics = policy.metrics()
    expected = Counter(EXPECTED_REASON[f] for f in faults if EXPECTED_REASON[f])
    assert metrics["fallbacks"] == {reason: expected.get(reason, 0) for reason in metrics["fallbacks"]}
    assert metrics["decisions"] == 48 and metrics["fallbacks_total"] == sum(expected.values())


def test_responses_wire_format(server):
    batch = synthetic_batch([{"event": Event.SEARCH_STARVATION_DECISION, "search_elapsed": 95.0}])
    with LLMPolicy(make_backend("openai", server), timeout=TIMEOUT) as policy:
        policy.decide(batch)
        metrics = policy.metrics()
    (sent,) = server.requests
    body = sent["body"]
    assert sent["path"] == "/v1/responses"
    assert body["model"] == "gpt-5-mini"
    assert body["reasoning"] == {"effort": "low"}
    assert body["max_output_tokens"] == 1024
    assert [m["role"] for m in body["input"]] == ["system", "user"]
    assert json.loads(body["input"][1]["content"])["event_type"] == "SEARCH_STARVATION_DECISION"
    fmt = body["text"]["format"]
    assert fmt["type"] == "json_schema" and fmt["strict"] is True and fmt["name"]
    assert fmt["schema"]["properties"]["action"]["enum"] == ["CONTINUE_SEARCH", "RETURN_FOR_INFO"]
    assert "maxLength" not in fmt["schema"]["properties"]["rationale"]  # OpenAI strict mode rejects it
    # Usage from the response body is what the metrics count and price.
    assert metrics["tokens_in"] > 0 and metrics["tokens_out"] > 0
    price_in, price_out = PRICES_PER_MILLION["gpt-5-mini"]
    assert metrics["cost_usd"] == pytest.approx(
        (metrics["tokens_in"] * price_in + metrics["tokens_out"] * price_out) / 1e6
    )


@pytest.mark.parametrize("response_format", ["json_schema", "json_object", None])
def test_chat_wire_format(server, response_format):
    batch = synthetic_batch([{"robot": 3, "seeds": 42}])
    backend = make_backend("openai-compatible", server, response_format=response_format, temperature=0.2)
    with LLMPolicy(backend, timeout=TIMEOUT) as policy:
        actions = policy.decide(batch)
        assert policy.metrics()["cost_usd"] == 0.0  # a self-hosted model
    (sent,) = server.requests
    body = sent["body"]
    assert sent["path"] == "/v1/chat/completions"
    assert body["model"] == "loopback-model" and body["temperature"] == 0.2
    assert body["seed"] == decision_seed(42, 3, 0)
    assert [m["role"] for m in body["messages"]] == ["system", "user"]
    if response_format == "json_schema":
        schema = body["response_format"]["json_schema"]["schema"]
        assert body["response_format"]["type"] == "json_schema"
        assert schema["properties"]["action"]["enum"][0] == "USE_SITE_FIDELITY"
        assert schema["properties"]["rationale"]["maxLength"] == 200
    elif response_format == "json_object":
        assert body["response_format"] == {"type": "json_object"}
    else:
        assert "response_format" not in body
    assert Action(actions.action[0]) is Action.USE_SITE_FIDELITY


def test_missing_api_key_fails_before_any_trial(monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(MissingAPIKeyError, match="OPENAI_API_KEY"):
        OpenAIResponsesBackend()
    with pytest.raises(MissingAPIKeyError):
        LLMPolicy("openai")
    monkeypatch.setenv("OPENAI_API_KEY", "sk-from-env")
    assert OpenAIResponsesBackend().model == "gpt-5-mini"
    # OpenAI-compatible servers usually need no key.
    assert OpenAICompatibleBackend("m")._api_key == "EMPTY"


def test_registry_names_and_errors():
    assert backend_names() == ["embedded", "openai", "openai-compatible"]
    with pytest.raises(BackendConfigError, match="unknown LLM backend"):
        create_backend("gpt-9")
    with pytest.raises(BackendConfigError, match="bad options"):
        create_backend("openai-compatible", model="m", colour="blue")
    with pytest.raises(BackendConfigError, match="needs model="):
        create_backend("openai-compatible")
    with pytest.raises(BackendConfigError, match="response_format"):
        create_backend("openai-compatible", model="m", response_format="yaml")
    backend = create_backend("openai-compatible", model="m", base_url="http://127.0.0.1:9/v1")
    assert backend.describe()["backend"] == "openai-compatible"


def test_importing_the_llm_layer_imports_no_sdk():
    code = (
        "import sys, llmforage.llm, llmforage.decisions, llmforage.llm.registry, llmforage.policies.llm, "
        "llmforage.policies.rules, llmforage.policies.replay, llmforage.llm.probe; "
        "print([m for m in ('openai', 'llama_cpp', 'httpx') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
