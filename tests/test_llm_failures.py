"""Failing loudly and losing nothing in the LLM layer: the fault bar over whole trials, the circuit breaker,
backend_error, redacted and capped stored text, overrunning blocking calls, and who closes a backend."""

from __future__ import annotations

import json
import threading
from collections import Counter
from typing import ClassVar

import pytest

from llm_server import FaultPlan, LoopbackLLMServer
from llmforage.config import paper_cell
from llmforage.decisions import FallbackReason, answer_schema
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import Event
from llmforage.experiments.runner import RunInterrupted, run_trials
from llmforage.llm import CircuitOpenError, EndpointError
from llmforage.llm.base import LLMReply, LLMRequest
from llmforage.llm.breaker import CircuitBreaker
from llmforage.llm.dispatch import MAX_RAW_ANSWER_CHARS, Dispatcher
from llmforage.llm.openai_chat import OpenAICompatibleBackend
from llmforage.llm.openai_responses import OpenAIResponsesBackend
from llmforage.llm.registry import BACKENDS
from llmforage.llm.scripted import ScriptedBackend
from llmforage.policies.llm import LLMPolicy

CELL = paper_cell(4, 6.0, "powerlaw", duration=600.0)
TRANSPORT, TIMEOUT, PARSE = FallbackReason.TRANSPORT, FallbackReason.TIMEOUT, FallbackReason.PARSE


# -- the circuit breaker --------------------------------------------------------------------------------
def test_the_breaker_opens_only_when_more_than_its_share_of_a_full_window_got_no_answer():
    breaker = CircuitBreaker(max_failure_rate=0.5, window=10)
    breaker.record([TRANSPORT] * 9)
    assert breaker.opened is None  # 9 failures, but not yet 10 calls to judge by
    with pytest.raises(CircuitOpenError, match="9 of the last 10"):
        breaker.record([None])
    exactly_half = CircuitBreaker(max_failure_rate=0.5, window=10)
    exactly_half.record([TRANSPORT, None] * 20)  # 5 of every 10: not more than half
    assert exactly_half.opened is None


def test_the_breaker_counts_no_answers_and_not_the_models_own_bad_answers():
    breaker = CircuitBreaker(max_failure_rate=0.5, window=10)
    breaker.record([PARSE, FallbackReason.NOT_ALLOWED] * 5)  # the model answered: never a reason to stop
    breaker.record([TRANSPORT, TIMEOUT, FallbackReason.BACKEND_ERROR, None, None])
    assert breaker.opened is None  # 3 of the last 10 got no answer
    with pytest.raises(CircuitOpenError, match=r"6 of the last 10 LLM calls got no answer"):
        breaker.record([TRANSPORT, TRANSPORT, TIMEOUT])
    assert "backend_error 1" in breaker.opened and "timeout 2" in breaker.opened


def test_a_breaker_at_rate_one_never_opens_and_rates_are_checked():
    breaker = CircuitBreaker(max_failure_rate=1.0, window=3)
    breaker.record([TRANSPORT] * 100)
    assert breaker.opened is None and "off" in breaker.describe()
    with pytest.raises(CircuitOpenError):
        CircuitBreaker(max_failure_rate=0.0, window=3).record([None, None, TIMEOUT])
    for rate in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="allowed"):
            CircuitBreaker(max_failure_rate=rate)


# -- the fault bar: whole trials through the real SDK ---------------------------------------------------
def faulty_plan() -> FaultPlan:
    faults = [
        "good",
        "slow",
        "http429",
        "good",
        "http500",
        "malformed",
        "good",
        "not_allowed",
        "drop",
        "good",
    ]
    return FaultPlan(sequence=faults * 6)


@pytest.mark.parametrize("kind", ["openai", "openai-compatible"])
def test_the_fault_bar_every_decision_resolves_with_fallbacks_counted_by_reason(kind):
    """Slow answers, 429, 500, garbage, wrong actions, dropped connections, then the server killed
    mid-run (it stops itself after 40 requests): every decision of every trial still resolves."""
    with LoopbackLLMServer(faulty_plan(), slow_seconds=3.0, max_requests=40) as server:
        if kind == "openai":
            backend = OpenAIResponsesBackend(base_url=server.base_url, api_key="k")
        else:
            backend = OpenAICompatibleBackend("m", base_url=server.base_url)
        # 2 s: a good answer on a loaded machine (all cores busy) still beats it; a slow one (3 s) does not
        with LLMPolicy(backend, timeout=2.0, max_failure_rate=1.0) as policy:
            result = run_trials(CELL, policy, 2, base_seed=11)
            records = policy.records
        served = len(server.requests)
        injected = Counter(server.injected)
    metrics = result.llm
    assert served >= 40 and metrics["decisions"] > served + 10  # the run went on past the kill
    assert metrics["decisions"] == len(records) == sum(t.requests for t in result.trials)
    by_reason = Counter(r.fallback for r in records if r.fallback)
    assert metrics["fallbacks"] == {reason.value: by_reason[reason.value] for reason in FallbackReason}
    # the model's own answers arrived before the kill, each as its fault said
    assert by_reason["parse"] == injected["malformed"] and by_reason["not_allowed"] == injected["not_allowed"]
    assert sum(r.fallback is None for r in records) == injected["good"]
    no_answer = injected["slow"] + injected["http429"] + injected["http500"] + injected["drop"]
    after_kill = metrics["decisions"] - served
    assert by_reason["timeout"] + by_reason["transport"] == no_answer + after_kill
    assert by_reason["transport"] >= injected["http429"] + injected["http500"] + after_kill
    assert by_reason["backend_error"] == 0
    for record in records[-5:]:  # after the kill: nothing listens
        assert record.fallback == "transport" and "connection" in record.error.lower()


def test_a_dead_server_trips_the_breaker_and_the_partial_run_keeps_its_records():
    with LoopbackLLMServer(max_requests=12) as server:
        backend = OpenAICompatibleBackend("m", base_url=server.base_url)
        with LLMPolicy(backend, timeout=1.0) as policy, pytest.raises(RunInterrupted) as stopped:
            run_trials(CELL, policy, 2, base_seed=11)
        records = policy.records
    assert isinstance(stopped.value.cause, CircuitOpenError)
    partial = stopped.value.partial
    interrupted = partial.extra["interrupted"]
    assert interrupted["reason"] == "CircuitOpenError" and 0 < interrupted["sim_time_reached_s"] < 600
    assert [t.seed for t in partial.trials] == [11, 12]
    assert partial.llm["decisions"] == len(records)
    # 12 answered, then more than 10 of the last 20 failed: it stopped at once, not after the trial
    failed = [r for r in records if r.fallback]
    assert sum(r.fallback is None for r in records) >= 12 and 11 <= len(failed) <= 20
    assert all(r.fallback == "transport" for r in failed)


def test_cached_answers_do_not_count_for_the_breaker():
    from llmforage.llm.cache import AnswerCache

    with LoopbackLLMServer() as server:
        backend = OpenAICompatibleBackend("m", base_url=server.base_url)
        with LLMPolicy(backend, timeout=1.0) as first:
            first.cache = AnswerCache(first.fingerprint())
            run_trials(CELL, first, 1, base_seed=3)
        cache = first.cache
    # the server is gone: a replay of the same trial is all cache hits and must not stop
    with LLMPolicy(OpenAICompatibleBackend("m", base_url=server.base_url), timeout=1.0) as again:
        again.cache = AnswerCache(cache.fingerprint, {k: row for k, _seed, row in cache.new})
        result = run_trials(CELL, again, 1, base_seed=3)
    assert result.llm["cached_answers"] == result.llm["decisions"] > 0 and result.llm["calls"] == 0


# -- what is stored -------------------------------------------------------------------------------------
def test_an_api_key_a_server_echoes_is_redacted_from_the_stored_error():
    key = "sk-proj-0123456789abcdefSECRET"
    with LoopbackLLMServer(FaultPlan(default="http500"), echo_key=True) as server:
        with LLMPolicy(OpenAIResponsesBackend(base_url=server.base_url, api_key=key), timeout=5.0) as policy:
            policy.decide(synthetic_batch([{}]))
        (record,) = policy.records
    assert record.fallback == "transport" and "Authorization: Bearer [redacted]" in record.error
    assert key not in record.error and "SECRET" not in json.dumps(record.to_dict())


def answers(text: str = "", error: BaseException | None = None) -> ScriptedBackend:
    """Every robot answers ``text`` (a blocking client), or raises ``error``."""

    def script(_request: LLMRequest) -> str:
        if error is not None:
            raise error
        return text

    return ScriptedBackend(script, name="answers", blocking=True, tokens=(1, 1))


def test_a_huge_answer_is_used_but_stored_cut():
    text = json.dumps({"action": "UNINFORMED_SEARCH", "rationale": "x" * 1_000_000})
    with LLMPolicy(answers(text)) as policy:
        policy.decide(synthetic_batch([{}]))
        (record,) = policy.records
    assert record.fallback is None and record.action == "UNINFORMED_SEARCH"
    assert len(record.raw_answer) < MAX_RAW_ANSWER_CHARS + 100 and record.raw_answer.startswith(text[:100])
    assert record.raw_answer.endswith(f"[cut: {len(text)} characters in all]")


def test_an_exception_that_is_no_transport_failure_is_a_backend_error():
    with LLMPolicy(answers(error=AttributeError("'NoneType' object has no attribute 'choices'"))) as policy:
        policy.decide(synthetic_batch([{}, {"robot": 1}]))
        metrics = policy.metrics()
    assert metrics["fallbacks"]["backend_error"] == 2 and metrics["fallbacks"]["transport"] == 0
    assert policy.records[0].error == "AttributeError: 'NoneType' object has no attribute 'choices'"


# -- a blocking call past its budget --------------------------------------------------------------------
class Stuck:
    """A blocking client whose first call ignores its budget until ``release`` is set."""

    robot_id = "tb0_0"

    def __init__(self) -> None:
        self.release = threading.Event()
        self.calls = 0

    def complete(self, request: LLMRequest) -> LLMReply:
        self.calls += 1
        if self.calls == 1:
            self.release.wait(60)
        return LLMReply(json.dumps({"action": "UNINFORMED_SEARCH", "rationale": ""}), 1, 1, 0.0)


def request_() -> LLMRequest:
    allowed = ("USE_SITE_FIDELITY", "FOLLOW_PHEROMONE", "UNINFORMED_SEARCH")
    return LLMRequest("s", "{}", allowed, answer_schema(Event.POST_DEPOSIT_DECISION), "p", timeout=0.2)


@pytest.mark.parametrize("spare", [1, 3])
def test_a_call_that_overruns_its_budget_does_not_stall_the_next_batch(spare):
    client = Stuck()
    dispatcher = Dispatcher(concurrency=1, timeout=0.2, spare_workers=spare)
    try:
        (first,) = dispatcher.run([(client, request_())])
        assert first.reason is FallbackReason.TIMEOUT
        # the first call still holds its thread; the next batch must not wait for it (a stall would be
        # caught by the generous result() timeout below, never by timing the call)
        nxt = dispatcher.submit([(client, request_())]).result(timeout=30)
        assert nxt[0].reason is None and nxt[0].action is not None
    finally:
        client.release.set()
        dispatcher.close()


def test_when_every_spare_thread_is_held_a_call_times_out_instead_of_waiting():
    clients = [Stuck(), Stuck()]
    dispatcher = Dispatcher(concurrency=1, timeout=0.2, spare_workers=1)
    try:
        for client in clients:  # two overrunning calls hold both threads
            assert dispatcher.run([(client, request_())])[0].reason is FallbackReason.TIMEOUT
        (blocked,) = dispatcher.submit([(clients[0], request_())]).result(timeout=30)
        assert blocked.reason is FallbackReason.TIMEOUT and "no worker free" in blocked.error
    finally:
        for client in clients:
            client.release.set()
        dispatcher.close()


# -- the policy owns what it built ----------------------------------------------------------------------
class Closable(ScriptedBackend):
    built: ClassVar[list[Closable]] = []

    def __init__(self) -> None:
        super().__init__(lambda _request: ("UNINFORMED_SEARCH", ""), name="closable", blocking=True)
        self.closed = 0
        Closable.built.append(self)

    def close(self) -> None:
        self.closed += 1


def test_a_policy_closes_the_backend_it_built_and_only_that(monkeypatch):
    monkeypatch.setitem(BACKENDS, "closable", Closable)
    with LLMPolicy("closable") as built:
        built.decide(synthetic_batch([{}]))
    assert Closable.built[-1].closed == 1
    built.close()
    assert Closable.built[-1].closed == 1  # once
    given = Closable()
    with LLMPolicy(given) as lent:
        lent.decide(synthetic_batch([{}]))
    assert given.closed == 0  # lent to the policy: its owner closes it


def test_probe_closes_a_backend_it_built_and_refuses_to_judge_a_dead_one(monkeypatch):
    from llmforage.llm.probe import probe

    monkeypatch.setitem(BACKENDS, "closable", Closable)
    probe("closable", samples=2)
    assert Closable.built[-1].closed == 1
    with pytest.raises(
        EndpointError, match=r"every one of the probe's 12 calls failed \(first: RuntimeError"
    ):
        probe(answers(error=RuntimeError("dead")), samples=2)
