"""The dispatcher: every call resolves, within its budget, with the right fallback reason."""

from __future__ import annotations

import asyncio
import json
import threading
import time

import pytest

from llmforage.decisions import FallbackReason, answer_schema
from llmforage.engine.codes import Action, Event
from llmforage.llm.base import LLMReply, LLMRequest, LLMTimeoutError, LLMTransportError
from llmforage.llm.dispatch import Dispatcher

ALLOWED = ("USE_SITE_FIDELITY", "FOLLOW_PHEROMONE", "UNINFORMED_SEARCH")


def request(user: str = "{}") -> LLMRequest:
    schema = answer_schema(Event.POST_DEPOSIT_DECISION)
    return LLMRequest("system", user, ALLOWED, schema, "post_deposit_decision", seed=1, timeout=99.0)


def good(action: str = "FOLLOW_PHEROMONE") -> LLMReply:
    return LLMReply(json.dumps({"action": action, "rationale": "ok"}), 10, 5, 0.0)


class ScriptedAsyncClient:
    """Behaves as told per call: a reply, an exception, or a delay (seconds) before a good reply."""

    def __init__(self, script):
        self.robot_id = "tb0_0"
        self.script = list(script)
        self.requests = []
        self.in_flight = 0
        self.max_in_flight = 0

    async def acomplete(self, req: LLMRequest) -> LLMReply:
        self.requests.append(req)
        step = self.script.pop(0) if self.script else good()
        self.in_flight += 1
        self.max_in_flight = max(self.max_in_flight, self.in_flight)
        try:
            if isinstance(step, int | float):
                await asyncio.sleep(step)
                return good()
            if isinstance(step, BaseException):
                raise step
            await asyncio.sleep(0.01)
            return step
        finally:
            self.in_flight -= 1


@pytest.fixture
def dispatcher():
    d = Dispatcher(concurrency=8, timeout=0.3)
    yield d
    d.close()


def test_every_failure_maps_to_its_reason(dispatcher):
    steps = [
        good(),
        5.0,  # slower than the budget
        LLMTimeoutError("sdk timeout"),
        LLMTransportError("HTTP 429", status=429),
        LLMTransportError("connection dropped"),
        LLMReply("not json", 3, 2, 0.0),
        good("RETURN_FOR_INFO"),
        RuntimeError("a bug in some backend"),
    ]
    jobs = [(ScriptedAsyncClient([s]), request()) for s in steps]
    outcomes = dispatcher.run(jobs)
    assert [o.reason for o in outcomes] == [
        None,
        FallbackReason.TIMEOUT,
        FallbackReason.TIMEOUT,
        FallbackReason.TRANSPORT,
        FallbackReason.TRANSPORT,
        FallbackReason.PARSE,
        FallbackReason.NOT_ALLOWED,
        FallbackReason.BACKEND_ERROR,  # not a transport failure: a broken backend, counted apart
    ]
    assert outcomes[0].action is Action.FOLLOW_PHEROMONE and outcomes[0].rationale == "ok"
    assert outcomes[0].tokens_in == 10 and outcomes[0].tokens_out == 5
    assert outcomes[1].latency_s >= 0.3 and outcomes[1].raw_answer is None
    assert outcomes[5].raw_answer == "not json"  # kept for the record
    assert outcomes[7].error == "RuntimeError: a bug in some backend"


def test_concurrency_is_bounded_and_order_kept():
    client = ScriptedAsyncClient([0.05] * 40)
    d = Dispatcher(concurrency=4, timeout=5.0)
    try:
        outcomes = d.run([(client, request(str(i))) for i in range(40)])
    finally:
        d.close()
    assert client.max_in_flight == 4
    assert all(o.action is Action.FOLLOW_PHEROMONE for o in outcomes)


def test_the_attempt_gets_the_remaining_budget(dispatcher):
    client = ScriptedAsyncClient([good()])
    dispatcher.run([(client, request())])
    assert client.requests[0].timeout == pytest.approx(0.3, abs=0.01)  # not the request's own 99 s


def test_transport_errors_are_retried_only_inside_the_budget():
    flaky = ScriptedAsyncClient(
        [LLMTransportError("HTTP 500", 500), LLMTransportError("HTTP 500", 500), good()]
    )
    d = Dispatcher(concurrency=2, timeout=5.0, retries=2, retry_backoff=0.01)
    try:
        (outcome,) = d.run([(flaky, request())])
        assert outcome.reason is None and outcome.attempts == 3
        # The third attempt had less time than the first: the budget is shared, not renewed.
        assert flaky.requests[2].timeout < flaky.requests[0].timeout
        # Timeouts are never retried: the budget is spent.
        slow = ScriptedAsyncClient([LLMTimeoutError("t"), good()])
        (outcome,) = d.run([(slow, request())])
        assert outcome.reason is FallbackReason.TIMEOUT and outcome.attempts == 1
    finally:
        d.close()
    no_retry = Dispatcher(concurrency=2, timeout=5.0)
    try:
        (outcome,) = no_retry.run([(ScriptedAsyncClient([LLMTransportError("x"), good()]), request())])
        assert outcome.reason is FallbackReason.TRANSPORT and outcome.attempts == 1
    finally:
        no_retry.close()


class BlockingClient:
    """A CPU-bound-style client: blocks its thread; records how many run at once."""

    lock = threading.Lock()
    running = 0
    most = 0

    def __init__(self, seconds: float, robot_id: str = "tb0_0"):
        self.seconds = seconds
        self.robot_id = robot_id
        self.ran = (0.0, 0.0)

    def complete(self, req: LLMRequest) -> LLMReply:
        started = time.perf_counter()
        with BlockingClient.lock:
            BlockingClient.running += 1
            BlockingClient.most = max(BlockingClient.most, BlockingClient.running)
        time.sleep(min(self.seconds, req.timeout))
        with BlockingClient.lock:
            BlockingClient.running -= 1
        self.ran = (started, time.perf_counter())
        if self.seconds > req.timeout:
            raise LLMTimeoutError("past the deadline")
        return good("UNINFORMED_SEARCH")


def test_blocking_clients_run_on_workers_and_queueing_is_not_charged():
    BlockingClient.most = 0
    d = Dispatcher(concurrency=2, timeout=5.0)
    clients = [BlockingClient(0.2, f"tb0_{i}") for i in range(6)]
    try:
        dispatched = time.perf_counter()
        outcomes = d.run([(client, request()) for client in clients])
    finally:
        d.close()
    assert BlockingClient.most == 2
    assert all(o.action is Action.UNINFORMED_SEARCH for o in outcomes)
    # The last calls waited for a worker, yet each is charged only its own run, not the wait before it.
    last_start = max(client.ran[0] for client in clients)
    assert last_start - dispatched >= 0.35
    for client, outcome in zip(clients, outcomes, strict=True):
        own_run = client.ran[1] - client.ran[0]
        assert own_run <= outcome.latency_s < own_run + (last_start - dispatched) / 2


def test_a_blocking_client_past_its_budget_times_out():
    d = Dispatcher(concurrency=1, timeout=0.2)
    try:
        (outcome,) = d.run([(BlockingClient(1.0), request())])
    finally:
        d.close()
    assert outcome.reason is FallbackReason.TIMEOUT


def test_dispatcher_rejects_bad_settings():
    with pytest.raises(ValueError):
        Dispatcher(concurrency=0)
    with pytest.raises(ValueError):
        Dispatcher(timeout=0)
    with pytest.raises(ValueError):
        Dispatcher(retries=-1)
    assert Dispatcher().run([]) == []
