"""LLMPolicy: decentralization, latency models, infeasible counting, records and metrics."""

from __future__ import annotations

import json

import numpy as np
import pytest

from llm_server import FaultPlan, LoopbackLLMServer
from llmforage.decisions import SYSTEM_PROMPT, decision_seed
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import Action, Event
from llmforage.llm.base import LLMRequest
from llmforage.llm.openai_chat import OpenAICompatibleBackend
from llmforage.llm.scripted import ScriptedBackend
from llmforage.policies.llm import LatencyModel, LLMPolicy, parse_latency


def fixed_answer(answer=lambda request: request.allowed[0]) -> ScriptedBackend:
    """In-process backend: every robot answers ``answer(request)``; the clients made are kept."""
    return ScriptedBackend(
        lambda request: (answer(request), "r"),
        name="fixed",
        model="fixed-answer",
        prices=(1.0, 2.0),
        tokens=(100, 10),
        keep_clients=True,
    )


def rows_for(trials: int, robots: int, time: float) -> list[dict]:
    return [
        {"trial": t, "robot": r, "time": time + r, "x": t + r / 10, "y": -r / 10, "seeds": 100 + t}
        for t in range(trials)
        for r in range(robots)
    ]


def test_every_robot_has_its_own_client_and_sees_only_its_own_state():
    with LoopbackLLMServer() as server:
        backend = OpenAICompatibleBackend("loopback-model", base_url=server.base_url)
        with LLMPolicy(backend, timeout=10.0) as policy:
            for step in range(3):
                policy.decide(synthetic_batch(rows_for(trials=2, robots=4, time=50.0 * (step + 1))))
            clients = policy.clients

        assert len(clients) == 8
        objects = list(clients.values())
        assert len({id(c) for c in objects}) == 8
        assert len({id(c.sdk_client) for c in objects}) == 8  # own SDK session ...
        assert len({id(c.sdk_client._client) for c in objects}) == 8  # ... and own HTTP connection pool
        assert len({id(c.history) for c in objects}) == 8
        for (seed, robot), client in clients.items():
            trial = seed - 100
            me = f"tb0_{robot}"  # a robot's name carries no batch position (robot 0 is the paper's tb0_0)
            assert client.robot_id == me and trial in (0, 1)
            assert len(client.history) == 3
            for prompt, _answer in client.history:
                observation = json.loads(prompt)
                assert observation["robot_id"] == me
                assert observation["position"] == {
                    "x": round(trial + robot / 10, 2),
                    "y": round(-robot / 10, 2),
                }
            # What went over the wire under this name: this robot's state in each of the two trials, and
            # no other robot's.
            received = server.received(me)
            assert len(received) == 6
            assert {r["position"]["y"] for r in received} == {round(-robot / 10, 2)}
            others = {f"tb0_{r}" for r in range(4)} - {me}
            for request in (r["body"] for r in server.requests if r["robot_id"] == me):
                text = json.dumps(request)
                assert not any(f'"{other}"' in text for other in others)
        # The system turn is the same for all robots and carries no robot's state.
        systems = {r["body"]["messages"][0]["content"] for r in server.requests}
        assert systems == {SYSTEM_PROMPT}


def test_sampling_seeds_follow_trial_seed_robot_and_decision_index():
    with LoopbackLLMServer() as server:
        with LLMPolicy(OpenAICompatibleBackend("m", base_url=server.base_url), timeout=10.0) as policy:
            policy.decide(synthetic_batch([{"robot": 1, "seeds": 5, "time": 1.0}]))
            policy.decide(synthetic_batch([{"robot": 1, "seeds": 5, "time": 2.0}]))
        assert [r["body"]["seed"] for r in server.requests] == [
            decision_seed(5, 1, 0),
            decision_seed(5, 1, 1),
        ]
        assert [r.decision_index for r in policy.records] == [0, 1]


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("measured", LatencyModel("measured")),
        ("none", LatencyModel("none")),
        ("fixed:6.6", LatencyModel("fixed", 6.6)),
        (" FIXED:0 ", LatencyModel("fixed", 0.0)),
        (2.5, LatencyModel("fixed", 2.5)),
    ],
)
def test_latency_specs_parse(spec, expected):
    assert parse_latency(spec) == expected


@pytest.mark.parametrize(
    "spec", ["fixed:", "fixed:-1", "fixed:abc", "fixed:nan", "fixed:inf", "slow", "", -3]
)
def test_bad_latency_specs_fail_clearly(spec):
    with pytest.raises(ValueError, match="latency model must be"):
        parse_latency(spec)


@pytest.mark.parametrize("latency", ["measured", "fixed:6.6", "none"])
def test_the_robot_waits_as_the_latency_model_says(latency):
    batch = synthetic_batch([{"robot": i} for i in range(5)])
    with LLMPolicy(fixed_answer(), latency=latency) as policy:
        actions = policy.decide(batch)
        records = policy.records
    if latency == "fixed:6.6":
        assert actions.latency.tolist() == [6.6] * 5
    elif latency == "none":
        assert actions.latency.tolist() == [0.0] * 5
    else:
        assert actions.latency.tolist() == [r.latency_s for r in records]
        assert all(w > 0 for w in actions.latency)
    assert [r.wait_s for r in records] == actions.latency.tolist()


def test_fallbacks_wait_too_and_fixed_latency_applies_to_them():
    with LoopbackLLMServer(FaultPlan(by_robot={"tb0_0": "http500"})) as server:
        backend = OpenAICompatibleBackend("m", base_url=server.base_url)
        with LLMPolicy(backend, latency="fixed:6.6", timeout=10.0) as policy:
            actions = policy.decide(synthetic_batch([{"robot": 0}, {"robot": 1}]))
            assert policy.records[0].fallback == "transport"
    assert actions.latency.tolist() == [6.6, 6.6]


def test_infeasible_answers_are_counted_and_passed_to_the_engine_unchanged():
    def answer(request: LLMRequest) -> str:
        return "FOLLOW_PHEROMONE" if "FOLLOW_PHEROMONE" in request.allowed else "CONTINUE_SEARCH"

    batch = synthetic_batch(
        [
            {"robot": 0, "pheromone_count": 0},
            {"robot": 1, "pheromone_count": 3},
            {"robot": 2, "pheromone_count": 0, "event": Event.SEARCH_STARVATION_DECISION},
        ]
    )
    with LLMPolicy(fixed_answer(answer)) as policy:
        actions = policy.decide(batch)
        assert policy.metrics()["infeasible"] == 1
        assert [r.infeasible for r in policy.records] == [True, False, False]
    assert [Action(a) for a in actions.action] == [
        Action.FOLLOW_PHEROMONE,
        Action.FOLLOW_PHEROMONE,
        Action.CONTINUE_SEARCH,
    ]

    no_site = synthetic_batch([{"has_site": False}])
    with LLMPolicy(fixed_answer(lambda r: "USE_SITE_FIDELITY")) as policy:
        policy.decide(no_site)
        assert policy.metrics()["infeasible"] == 1


def test_records_and_metrics():
    backend = fixed_answer()
    with LLMPolicy(backend) as policy:
        policy.decide(synthetic_batch([{"robot": 0, "seeds": 3, "time": 10.0}, {"robot": 1, "seeds": 3}]))
        record = policy.records[0]
        metrics = policy.metrics()
    assert record.robot_id == "tb0_0" and record.seed == 3 and record.sim_time == 10.0
    assert record.prompt_version == "v1" and json.loads(record.prompt)["robot_id"] == "tb0_0"
    assert record.event == "POST_DEPOSIT_DECISION" and record.action == "USE_SITE_FIDELITY"
    assert record.fallback is None and record.rationale == "r"
    assert (record.tokens_in, record.tokens_out, record.backend, record.model) == (
        100,
        10,
        "fixed",
        "fixed-answer",
    )
    assert record.pheromone == 0  # the engine's roulette slot, passed through
    assert metrics["calls"] == 2 and metrics["fallbacks_total"] == 0
    assert metrics["tokens_in"] == 200 and metrics["tokens_out"] == 20
    assert metrics["cost_usd"] == pytest.approx((200 * 1.0 + 20 * 2.0) / 1e6)
    assert metrics["latency_p50_s"] <= metrics["latency_p95_s"]
    assert LLMPolicy(fixed_answer(), record=False).decide(synthetic_batch([{}])).action.shape == (1,)


def test_reset_starts_a_new_run():
    backend = fixed_answer()
    with LLMPolicy(backend) as policy:
        policy.decide(synthetic_batch([{"time": 5.0}]))
        first = policy.clients[(7, 0)]
        policy.reset()
        policy.decide(synthetic_batch([{"time": 5.0}]))
        assert policy.clients[(7, 0)] is not first
        assert [r.decision_index for r in policy.records] == [0, 0]


def test_empty_batch_and_bad_arguments():
    with LLMPolicy(fixed_answer()) as policy:
        empty = synthetic_batch([])
        assert policy.decide(empty).action.shape == (0,)
        assert policy.metrics()["decisions"] == 0
    with pytest.raises(ValueError, match="backend_options"):
        LLMPolicy(fixed_answer(), backend_options={"model": "x"})
    assert np.all(LLMPolicy(fixed_answer(), concurrency=3).dispatcher.concurrency == 3)
