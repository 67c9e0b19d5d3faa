"""Send every pending decision of a batch at once, bounded, and resolve each one (docs/design.md, "The one
loop").

docs/llm-foraging.md, "Fallback": a call has a 30 s budget; on timeout, transport error, parse error or an
action outside the whitelist the robot falls back, and the controller never stalls. The dispatcher therefore
turns *every* job into a :class:`CallOutcome` -- an action, or a :class:`FallbackReason` -- within its budget:

- asyncio clients (``acomplete``) run concurrently under a semaphore (default 64 in flight);
- blocking clients (``complete``, the CPU-bound embedded model) run on worker threads, at most
  ``concurrency`` calls at once; their budget starts when a worker takes the call, so queueing behind other
  robots' calls (an artefact of running on few cores, not of the robot's own model) is not charged to the
  robot.  A thread cannot be cancelled, so a call that overruns its budget keeps its thread until it
  returns; the pool has spare threads for such calls (``spare_workers``), so the next batch's calls start
  at once.  Should every spare be held too, a call that no worker takes within its budget times out: an
  overrunning call can never stall later batches for longer than their own budgets;
- retries (default none) happen only for transport errors and only inside the remaining budget, so a
  retried call can never take longer than an unretried timeout;
- a client's exception that is neither a timeout nor a transport failure is ``backend_error``;  error text
  is stored with secrets redacted and cut short, and a raw answer longer than
  :data:`MAX_RAW_ANSWER_CHARS` is stored cut (the parser reads all of it).

The event loop lives in one background thread for the dispatcher's lifetime: SDK clients keep pooled
connections bound to the loop that opened them, so every batch must run on the same loop.  ``submit``
returns at once with a future (pipelined decisions: the simulation advances while calls are in flight);
the concurrency bound holds over every batch in flight together.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from llmforage.decisions.answer import AnswerError, parse_answer
from llmforage.decisions.fallback import FallbackReason
from llmforage.engine.codes import Action
from llmforage.llm.base import LLMReply, LLMRequest, LLMTimeoutError, LLMTransportError, redact

logger = logging.getLogger(__name__)

#: A model's answer is stored (decision log, results store, answer cache) cut to this many characters.
MAX_RAW_ANSWER_CHARS = 4000


@dataclass(frozen=True)
class CallOutcome:
    """How one decision's call ended: ``action`` set, or ``reason`` set (then the policy falls back)."""

    action: Action | None
    rationale: str
    raw_answer: str | None
    reason: FallbackReason | None
    error: str | None
    latency_s: float  # wall-clock seconds from the call's start to its answer or failure
    tokens_in: int = 0
    tokens_out: int = 0
    attempts: int = 1
    action_probs: dict[str, float] | None = None


class Dispatcher:
    def __init__(
        self,
        concurrency: int = 64,
        timeout: float = 30.0,
        retries: int = 0,
        retry_backoff: float = 0.05,
        spare_workers: int | None = None,
    ) -> None:
        if concurrency < 1:
            raise ValueError(f"concurrency must be >= 1, not {concurrency}")
        if not 0 < timeout < float("inf"):
            raise ValueError(f"timeout must be > 0 s and finite, not {timeout}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, not {retries}")
        self.concurrency = int(concurrency)
        self.timeout = float(timeout)
        self.retries = int(retries)
        self.retry_backoff = float(retry_backoff)
        # threads for blocking calls that overran their budget and still run (default: as many again)
        self.spare_workers = max(1, int(concurrency if spare_workers is None else spare_workers))
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._executor: concurrent.futures.ThreadPoolExecutor | None = None
        self._semaphore: asyncio.Semaphore | None = None  # made on the loop, shared by all batches
        self._start_lock = threading.Lock()

    # -- lifecycle -------------------------------------------------------------------------------------
    def _ensure_loop(self) -> asyncio.AbstractEventLoop:
        with self._start_lock:
            if self._loop is None:
                loop = asyncio.new_event_loop()
                thread = threading.Thread(target=loop.run_forever, name="llmforage-dispatch", daemon=True)
                thread.start()
                self._loop, self._thread = loop, thread
            return self._loop

    def _pool(self) -> concurrent.futures.ThreadPoolExecutor:
        if self._executor is None:
            # The semaphore admits `concurrency` calls; the spare threads serve calls admitted while
            # overrunning ones still hold theirs (the pool only starts a thread when none is idle).
            self._executor = concurrent.futures.ThreadPoolExecutor(
                max_workers=self.concurrency + self.spare_workers, thread_name_prefix="llmforage-llm"
            )
        return self._executor

    def close(self, clients: Sequence[Any] = ()) -> None:
        """Close async clients on the loop that used them, then stop the loop and the worker pool."""
        if self._loop is not None:
            closers = [client.aclose() for client in clients if hasattr(client, "aclose")]
            if closers:
                future = asyncio.run_coroutine_threadsafe(_gather_quietly(closers), self._loop)
                future.result(timeout=10)
            self._loop.call_soon_threadsafe(self._loop.stop)
            if self._thread is not None:
                self._thread.join(timeout=10)
            self._loop.close()
            self._loop, self._thread, self._semaphore = None, None, None
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None

    # -- dispatch --------------------------------------------------------------------------------------
    def run(self, jobs: Sequence[tuple[Any, LLMRequest]]) -> list[CallOutcome]:
        """Outcomes of ``(client, request)`` jobs, in order; blocks until every job has resolved."""
        return self.submit(jobs).result() if jobs else []

    def submit(self, jobs: Sequence[tuple[Any, LLMRequest]]) -> concurrent.futures.Future:
        """Start every job and return at once; the future's result is the outcomes, in order."""
        if not jobs:
            done: concurrent.futures.Future = concurrent.futures.Future()
            done.set_result([])
            return done
        loop = self._ensure_loop()
        return asyncio.run_coroutine_threadsafe(self._run_all(list(jobs)), loop)

    async def _run_all(self, jobs: Sequence[tuple[Any, LLMRequest]]) -> list[CallOutcome]:
        if self._semaphore is None:
            self._semaphore = asyncio.Semaphore(self.concurrency)
        semaphore = self._semaphore
        return list(await asyncio.gather(*(self._resolve(semaphore, c, r) for c, r in jobs)))

    async def _resolve(self, semaphore: asyncio.Semaphore, client: Any, request: LLMRequest) -> CallOutcome:
        async with semaphore:
            if hasattr(client, "acomplete"):
                return await self._call(client, request, self._attempt_async)
            return await self._call(client, request, self._attempt_blocking)

    async def _call(self, client: Any, request: LLMRequest, attempt: Any) -> CallOutcome:
        clock: dict[str, float] = {}
        attempts = 0
        while True:
            attempts += 1
            remaining = self.timeout if not clock else self.timeout - (time.perf_counter() - clock["start"])
            try:
                reply = await attempt(client, replace(request, timeout=remaining), remaining, clock)
            except (TimeoutError, LLMTimeoutError) as error:
                return _failed(FallbackReason.TIMEOUT, error, clock, attempts)
            except LLMTransportError as error:
                left = self.timeout - (time.perf_counter() - clock["start"])
                if attempts <= self.retries and left > self.retry_backoff:
                    await asyncio.sleep(self.retry_backoff)
                    continue
                return _failed(FallbackReason.TRANSPORT, error, clock, attempts)
            except Exception as error:
                # A backend bug must not stall the swarm: it is a fallback of its own reason, and logged.
                logger.warning(
                    "LLM client %s raised %r; falling back", getattr(client, "robot_id", "?"), error
                )
                clock.setdefault("start", time.perf_counter())
                return _failed(FallbackReason.BACKEND_ERROR, error, clock, attempts)
            return _answered(reply, request, clock, attempts)

    async def _attempt_async(
        self, client: Any, request: LLMRequest, budget: float, clock: dict[str, float]
    ) -> LLMReply:
        clock.setdefault("start", time.perf_counter())
        return await asyncio.wait_for(client.acomplete(request), timeout=budget)

    async def _attempt_blocking(
        self, client: Any, request: LLMRequest, budget: float, clock: dict[str, float]
    ) -> LLMReply:
        loop = asyncio.get_running_loop()
        started = asyncio.Event()

        def work() -> LLMReply:
            loop.call_soon_threadsafe(started.set)
            clock.setdefault("start", time.perf_counter())
            return client.complete(replace(request, timeout=budget))

        queued = time.perf_counter()
        work_future = self._pool().submit(work)
        future = asyncio.wrap_future(work_future, loop=loop)
        # A call that outlives its budget still finishes on its thread; its late error is nobody's to raise.
        future.add_done_callback(lambda done: done.cancelled() or done.exception())
        try:
            await asyncio.wait_for(started.wait(), timeout=budget)
        except TimeoutError:
            if work_future.cancel():  # never started: every thread is held by calls past their budget
                clock.setdefault("start", queued)
                raise LLMTimeoutError(
                    f"no worker free within the call's budget ({budget:.3g} s): earlier calls overran theirs"
                ) from None
            await started.wait()  # it started just now
        # The thread cannot be cancelled; the client honours request.timeout itself, this bounds the wait.
        return await asyncio.wait_for(asyncio.shield(future), timeout=budget)


def _failed(
    reason: FallbackReason, error: BaseException, clock: dict[str, float], attempts: int
) -> CallOutcome:
    latency = time.perf_counter() - clock.get("start", time.perf_counter())
    message = str(error) or type(error).__name__
    if reason is FallbackReason.BACKEND_ERROR:
        message = f"{type(error).__name__}: {message}"
    return CallOutcome(None, "", None, reason, redact(message), latency, attempts=attempts)


def _stored(text: str) -> str:
    if len(text) <= MAX_RAW_ANSWER_CHARS:
        return text
    return f"{text[:MAX_RAW_ANSWER_CHARS]}… [cut: {len(text)} characters in all]"


def _answered(reply: LLMReply, request: LLMRequest, clock: dict[str, float], attempts: int) -> CallOutcome:
    latency = time.perf_counter() - clock["start"]
    try:
        action, rationale = parse_answer(reply.text, request.allowed)
    except AnswerError as error:
        return CallOutcome(
            None,
            "",
            _stored(reply.text),
            error.reason,
            redact(str(error)),
            latency,
            reply.tokens_in,
            reply.tokens_out,
            attempts,
        )
    return CallOutcome(
        action,
        rationale,
        _stored(reply.text),
        None,
        None,
        latency,
        reply.tokens_in,
        reply.tokens_out,
        attempts,
        reply.action_probs,
    )


async def _gather_quietly(coroutines: list[Any]) -> None:
    results = await asyncio.gather(*coroutines, return_exceptions=True)
    for result in results:
        if isinstance(result, Exception):
            logger.debug("closing an LLM client failed: %r", result)
