"""Fail loudly before the first trial: check a model's endpoint with one real decision request.

docs/llm-foraging.md, "Fallback": a call that gets no answer falls back to the CPFA choice, so a
run against a dead server would quietly be a CPFA run reported as LLM-Foraging.  The preflight therefore
asks the endpoint one decision (a synthetic POST_DEPOSIT_DECISION, the run's own prompt and answer schema)
before anything else happens, and turns what goes wrong into one clear :class:`EndpointError`: nothing
listening, a server that is not OpenAI-compatible (404, an HTML page), a refused key, no answer in the
call's budget.  The openai-compatible backend also negotiates its structured-output mode here
(:mod:`llmforage.llm.openai_chat`).  A base URL that is not an http(s) URL with a valid host is refused
when the backend is built (:func:`check_base_url`), so it never reaches a socket.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import ipaddress
import re
import time
import urllib.parse
from collections.abc import Coroutine
from typing import Any

from llmforage.llm.base import (
    BackendConfigError,
    EndpointError,
    LLMReply,
    LLMRequest,
    LLMTimeoutError,
    LLMTransportError,
)

_HOST_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")
#: The preflight's budget is the per-call timeout, but at least this: a server's first answer is its
#: slowest (a cold prompt cache, lazily loaded weights), and a dead endpoint fails fast anyway.
PREFLIGHT_MIN_BUDGET_S = 60.0
#: A robot no trial has (robots are tb0_0 .. tb0_9999): the preflight's question and client are nobody's.
PREFLIGHT_ROBOT_INDEX = 10_000
PREFLIGHT_ROBOT = f"tb0_{PREFLIGHT_ROBOT_INDEX}"


def check_base_url(url: str, name: str = "base_url") -> str:
    """``url`` if it is an http(s) URL with a valid host and port, else a :class:`BackendConfigError`."""
    example = "e.g. http://127.0.0.1:8000/v1"
    text = str(url).strip()
    parts = urllib.parse.urlsplit(text)
    if parts.scheme.lower() not in ("http", "https") or not parts.netloc:
        raise BackendConfigError(f"{name} = {url!r}: not an http:// or https:// URL ({example})")
    try:
        host, port = parts.hostname, parts.port
    except ValueError as exc:  # a port that is not a number in [0, 65535]
        raise BackendConfigError(f"{name} = {url!r}: {exc} (ports are 1 to 65535; {example})") from None
    if port == 0:
        raise BackendConfigError(f"{name} = {url!r}: port 0 (ports are 1 to 65535; {example})")
    if not host or not _valid_host(host):
        raise BackendConfigError(
            f"{name} = {url!r}: {host!r} is not a valid IP address or host name ({example})"
        )
    return text


def _valid_host(host: str) -> bool:
    if ":" in host or re.fullmatch(r"[0-9.]+", host):  # IPv6, or what can only be meant as IPv4
        try:
            ipaddress.ip_address(host)
        except ValueError:
            return False
        return True
    labels = host.rstrip(".").split(".")
    return len(host) <= 253 and all(_HOST_LABEL.match(label) for label in labels)


def preflight_request(timeout: float) -> LLMRequest:
    """One real decision: a robot that just deposited, with the run's system prompt and answer schema;
    its budget is ``timeout`` but at least :data:`PREFLIGHT_MIN_BUDGET_S`."""
    from llmforage.decisions import answer_schema, build_prompt, observations_from_batch, schema_name
    from llmforage.decisions.synthetic import synthetic_batch
    from llmforage.engine.codes import Event

    # robot 10000 is nobody's: a trial has at most 10000 robots, numbered from 0
    rows = [{"event": Event.POST_DEPOSIT_DECISION, "robot": PREFLIGHT_ROBOT_INDEX}]
    (observation,) = observations_from_batch(synthetic_batch(rows))
    system, user = build_prompt(observation)
    return LLMRequest(
        system=system,
        user=user,
        allowed=observation.allowed_actions,
        schema=answer_schema(Event.POST_DEPOSIT_DECISION),
        schema_name=schema_name(Event.POST_DEPOSIT_DECISION),
        seed=0,
        timeout=max(float(timeout), PREFLIGHT_MIN_BUDGET_S),
    )


def run_coroutine(coroutine: Coroutine[Any, Any, Any], timeout: float) -> Any:
    """Run ``coroutine`` to the end on a loop of its own (in a thread: the caller may have a loop)."""
    with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="llmforage-preflight") as pool:
        return pool.submit(asyncio.run, coroutine).result(timeout=timeout + 10.0)


def what_failed(error: BaseException, base_url: str | None, timeout: float) -> str:
    """The cause of a failed preflight call in words a user can act on."""
    where = base_url or "the API"
    if isinstance(error, LLMTimeoutError | TimeoutError):
        return f"{where} sent no answer within {timeout:g} s"
    if isinstance(error, LLMTransportError):
        status = error.status
        if status is None and "connection" in str(error).lower():
            return f"cannot connect to {where} ({error}); is the server running, on this host and port?"
        if status == 404:
            return (
                f"{where} answered HTTP 404: not an OpenAI-compatible endpoint, or no such model "
                f"(a base URL usually ends in /v1): {error}"
            )
        if status in (401, 403):
            return f"{where} refused the API key (HTTP {status}): {error}"
        if status in (405, 501) or (status is None and "not an OpenAI" in str(error)):
            return f"{where} is not an OpenAI-compatible API: {error}"
        return f"{where} failed the request: {error}"
    return f"{where} gave an unusable answer ({type(error).__name__}: {error})"


def ask_once(backend: Any, request: LLMRequest) -> tuple[LLMReply, float]:
    """One call through a throwaway client of ``backend``; ``(reply, seconds)`` or the call's LLMError."""

    async def call() -> LLMReply:
        client = backend(PREFLIGHT_ROBOT)
        try:
            return await asyncio.wait_for(client.acomplete(request), timeout=request.timeout)
        finally:
            # closing a dead connection may fail; the answer is what counts
            with contextlib.suppress(Exception):
                if hasattr(client, "aclose"):
                    await client.aclose()

    started = time.perf_counter()
    reply = run_coroutine(call(), request.timeout)
    return reply, time.perf_counter() - started


def answer_summary(reply: LLMReply, request: LLMRequest) -> dict[str, Any]:
    """Whether the preflight's answer was a valid decision (said in the report, never an error: a small
    model may well answer badly once)."""
    from llmforage.decisions import AnswerError, parse_answer

    try:
        action, _ = parse_answer(reply.text, request.allowed)
    except AnswerError as error:
        return {"answer_valid": False, "answer_problem": error.reason.value}
    return {"answer_valid": True, "answer_action": action.name}


def check_endpoint(backend: Any, timeout: float) -> dict[str, Any]:
    """The preflight of a backend with one request shape: one call, or an :class:`EndpointError`."""
    request = preflight_request(timeout)
    try:
        reply, seconds = ask_once(backend, request)
    except Exception as error:
        where = getattr(backend, "base_url", None)
        raise EndpointError(what_failed(error, where, request.timeout)) from None
    return {"checked": True, "latency_s": round(seconds, 3), **answer_summary(reply, request)}
