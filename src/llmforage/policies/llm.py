"""LLM-Foraging's policy: each robot asks its own LLM at the three decision points (paper Sec. 4).

docs/llm-foraging.md end to end, for a batch of pending decisions:

1. observation of each robot's local state -> versioned prompt (``llmforage.decisions``);
2. every request sent at once through the bounded :class:`~llmforage.llm.dispatch.Dispatcher`, each robot
   through its own client (made on first use by the backend factory, never shared);
3. the answer validated against the event's whitelist; on timeout / transport / parse / not-allowed the
   CPFA choice for that row (:func:`~llmforage.decisions.fallback_actions`), counted by reason;
4. allowed-but-infeasible actions counted (the engine degrades them);
5. the robot waits as the latency model says: ``measured`` (the call's wall-clock seconds), ``fixed:<s>``
   or ``none``; every decision is kept as a :class:`~llmforage.decisions.DecisionRecord`.

With an :class:`~llmforage.llm.cache.AnswerCache` (``cache=``), a question already answered is not sent
again: its stored answer is replayed with its recorded latency, and the record says it came from the cache.

Failing loudly: ``preflight()`` checks the backend with one real request before any trial (and lets the
openai-compatible backend negotiate its structured-output mode); a :class:`~llmforage.llm.breaker.
CircuitBreaker` stops the run (``CircuitOpenError``) when too many calls get no answer.  A policy closes
what it made: its robots' clients always, the backend too when it built it from a name.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from llmforage.decisions import (
    MAX_RATIONALE_CHARS,
    SYSTEM_PROMPT_VERSION,
    SYSTEM_PROMPTS,
    WHITELISTS,
    DecisionCounter,
    DecisionRecord,
    FallbackReason,
    answer_schema,
    build_prompt,
    choice_labels,
    decision_seed,
    fallback_actions,
    infeasible_mask,
    observations_from_batch,
    robot_id,
    schema_name,
)
from llmforage.engine.codes import Action
from llmforage.engine.requests import Actions, DecisionBatch
from llmforage.llm.base import Backend, EndpointError, LLMRequest
from llmforage.llm.breaker import DEFAULT_MAX_FAILURE_RATE, DEFAULT_WINDOW, CircuitBreaker
from llmforage.llm.cache import AnswerCache, answer_fingerprint
from llmforage.llm.dispatch import CallOutcome, Dispatcher
from llmforage.llm.pricing import cost_usd
from llmforage.llm.registry import create_backend


@dataclass(frozen=True)
class LatencyModel:
    """How long (simulated seconds) a robot stands still for its answer (docs/llm-foraging.md,
    "Latency model")."""

    kind: str  # "measured" | "fixed" | "none"
    seconds: float = 0.0

    def wait(self, measured_s: float) -> float:
        if self.kind == "measured":
            return float(measured_s)
        return self.seconds if self.kind == "fixed" else 0.0

    def __str__(self) -> str:
        return f"fixed:{self.seconds:g}" if self.kind == "fixed" else self.kind


def parse_latency(spec: str | float | LatencyModel) -> LatencyModel:
    """``"measured"``, ``"none"``, ``"fixed:<seconds>"`` (or a number, meaning fixed) -> LatencyModel."""
    if isinstance(spec, LatencyModel):
        return spec
    if isinstance(spec, int | float) and not isinstance(spec, bool):
        text = f"fixed:{spec}"
    else:
        text = str(spec).strip().lower()
    if text in ("measured", "none"):
        return LatencyModel(text)
    if text.startswith("fixed:"):
        try:
            seconds = float(text.removeprefix("fixed:"))
        except ValueError:
            seconds = math.nan
        if math.isfinite(seconds) and seconds >= 0:
            return LatencyModel("fixed", seconds)
    raise ValueError(
        f"latency model must be 'measured', 'none' or 'fixed:<seconds >= 0>' (e.g. fixed:6.6), not {spec!r}"
    )


BackendFactory = Backend | Callable[[str], Any] | str


class PendingDecisions:
    """A batch whose questions are in flight (``LLMPolicy.submit``); ``result()`` waits for the answers
    and returns the batch's :class:`~llmforage.engine.requests.Actions`, once."""

    def __init__(self, policy, batch, observations, indices, jobs, known, future, keys) -> None:
        self.policy = policy
        self.batch = batch
        self.observations = observations
        self.indices = indices
        self.jobs = jobs
        self.known = known  # outcomes from the cache (None: asked)
        self.future = future
        self.keys = keys
        self._actions: Actions | None = None

    def done(self) -> bool:
        return self.future is None or self.future.done()

    def result(self) -> Actions:
        if self._actions is None:
            if not self.jobs:
                self._actions = Actions(action=np.zeros(0, dtype=np.int8))
                return self._actions
            asked = iter(self.future.result() if self.future is not None else [])
            outcomes = [known if known is not None else next(asked) for known in self.known]
            self._actions = self.policy._finish(self, outcomes)
        return self._actions


#: Probe verdicts by policy fingerprint (model settings + prompt form), shared by a process's policies.
_VERDICTS: dict[str, dict[str, Any]] = {}


class LLMPolicy:
    """Answers decision batches by asking one LLM client per robot.

    ``backend_factory`` is a backend name from :data:`llmforage.llm.registry.BACKENDS` (built with
    ``backend_options``), a :class:`~llmforage.llm.base.Backend`, or any callable ``robot_id -> client``.
    ``latency`` defaults to ``fixed:6.6`` (the paper's mean), so results do not depend on the machine's load;
    with a fixed latency the simulation keeps going while calls are in flight (``submit``).
    ``concurrency`` defaults to the backend's ``default_concurrency`` (64 for APIs, 1 per embedded model
    instance). ``timeout`` is the per-call budget in seconds, ``retries`` the transport retries inside it.
    """

    name = "llm"
    #: LLM-Foraging's starvation event replaces the per-check p_r give-up
    #: (docs/llm-foraging.md, "Three decision points").
    uses_starvation = True

    def __init__(
        self,
        backend_factory: BackendFactory = "embedded",
        *,
        latency: str | float | LatencyModel = "fixed:6.6",
        concurrency: int | None = None,
        timeout: float = 30.0,
        retries: int = 0,
        backend_options: dict[str, Any] | None = None,
        record: bool = True,
        prompt_version: str | None = None,
        max_rationale_chars: int = MAX_RATIONALE_CHARS,
        cache: AnswerCache | None = None,
        whitelist: str = "paper",
        probe: bool = True,
        max_failure_rate: float = DEFAULT_MAX_FAILURE_RATE,
        failure_window: int = DEFAULT_WINDOW,
    ) -> None:
        self.latency = parse_latency(latency)
        self.breaker = CircuitBreaker(max_failure_rate, failure_window)
        self._owns_backend = isinstance(backend_factory, str)  # built here, so closed here
        if isinstance(backend_factory, str):
            backend_factory = create_backend(backend_factory, **(backend_options or {}))
        elif backend_options:
            raise ValueError("backend_options only apply when backend_factory is a backend name")
        self.backend = backend_factory
        self.backend_name = str(getattr(backend_factory, "name", type(backend_factory).__name__))
        self.model = str(getattr(backend_factory, "model", ""))
        self.prices = getattr(backend_factory, "prices", None)
        self.concurrency = int(concurrency or getattr(backend_factory, "default_concurrency", 64))
        self.timeout = float(timeout)
        self.dispatcher = Dispatcher(concurrency=self.concurrency, timeout=self.timeout, retries=retries)
        self.record = record
        # The backend's own prompt form where it has one (the embedded model scores compact options).
        self.prompt_version = prompt_version or getattr(
            backend_factory, "default_prompt_version", SYSTEM_PROMPT_VERSION
        )
        if self.prompt_version not in SYSTEM_PROMPTS:
            raise ValueError(f"prompt_version = {self.prompt_version!r}; known: {sorted(SYSTEM_PROMPTS)}")
        if whitelist not in WHITELISTS:
            raise ValueError(f"whitelist = {whitelist!r}; allowed: {', '.join(WHITELISTS)}")
        self.whitelist = whitelist
        self.probe = bool(probe)
        self.max_rationale_chars = int(max_rationale_chars)
        self.records: list[DecisionRecord] = []
        #: called with each resolved batch's new records (the CLI streams them to the decision log)
        self.record_sink: Callable[[list[DecisionRecord]], None] | None = None
        self.preflight_report: dict[str, Any] | None = None
        self.cache = cache
        self._clients: dict[tuple[int, int], Any] = {}
        self._counter = DecisionCounter()
        self._schemas: dict[tuple[str, ...], tuple[dict[str, Any], str]] = {}
        self._reset_metrics()

    # -- the policy interface --------------------------------------------------------------------------
    def decide(self, batch: DecisionBatch) -> Actions:
        return self.submit(batch).result()

    def submit(self, batch: DecisionBatch) -> PendingDecisions:
        """Send the batch's questions and return at once; ``result()`` waits for the answers."""
        if len(batch) == 0:
            return PendingDecisions(self, batch, [], [], [], [], None, [])
        observations = observations_from_batch(batch, self.whitelist)
        indices = self._counter.assign(batch)
        jobs = []
        for observation, index in zip(observations, indices, strict=True):
            system, user = build_prompt(observation, self.prompt_version)
            schema, name = self._schema(observation.allowed_actions)
            request = LLMRequest(
                system=system,
                user=user,
                allowed=observation.allowed_actions,
                schema=schema,
                schema_name=name,
                seed=decision_seed(observation.seed, observation.robot, index),
                timeout=self.timeout,
                choices=choice_labels(self.prompt_version, observation.allowed_actions),
            )
            jobs.append((self.client_for(observation.robot, observation.seed), request))
        keys: list[str | None] = [None] * len(jobs)
        known: list[CallOutcome | None] = [None] * len(jobs)
        if self.cache is not None:
            keys = [self.cache.key(request) for _client, request in jobs]
            known = [self.cache.get(k) for k in keys]
        ask = [i for i, outcome in enumerate(known) if outcome is None]
        future = self.dispatcher.submit([jobs[i] for i in ask]) if ask else None
        return PendingDecisions(self, batch, observations, indices, jobs, known, future, keys)

    def planned_latency(self, batch: DecisionBatch) -> np.ndarray | None:
        """How long each robot of the batch will wait, known before the answers (fixed or none), else
        None (``measured``: the wait is the call itself, so the simulation must wait for the answers)."""
        if self.latency.kind == "measured":
            return None
        return np.full(len(batch), self.latency.wait(0.0), dtype=np.float64)

    def _finish(self, pending: PendingDecisions, outcomes: list[CallOutcome]) -> Actions:
        batch, observations, indices, jobs = (
            pending.batch,
            pending.observations,
            pending.indices,
            pending.jobs,
        )
        cached = [o is not None for o in pending.known]
        if self.cache is not None:
            for i, outcome in enumerate(outcomes):
                if not cached[i]:
                    self.cache.put(pending.keys[i], observations[i].seed, outcome)
            self._cached += sum(cached)
        fallback = fallback_actions(batch)
        action = fallback.action.copy()
        for row, outcome in enumerate(outcomes):
            if outcome.action is not None:
                action[row] = int(outcome.action)
        wait = np.array([self.latency.wait(o.latency_s) for o in outcomes], dtype=np.float64)
        infeasible = infeasible_mask(batch, action)
        self._count(outcomes, infeasible, cached)
        first_new = len(self.records)
        if self.record:
            for row, (observation, index, (_, request), outcome) in enumerate(
                zip(observations, indices, jobs, outcomes, strict=True)
            ):
                self.records.append(
                    self._record(
                        observation,
                        index,
                        request,
                        outcome,
                        action[row],
                        bool(infeasible[row]),
                        float(wait[row]),
                        int(fallback.pheromone[row]),
                        cached[row],
                    )
                )
        if self.record_sink is not None and len(self.records) > first_new:
            self.record_sink(self.records[first_new:])
        # a cached answer was no call: only calls made now tell whether the endpoint still answers
        self.breaker.record(o.reason for o, hit in zip(outcomes, cached, strict=True) if not hit)
        return Actions(action=action, pheromone=fallback.pheromone.copy(), latency=wait)

    # -- robots' clients -------------------------------------------------------------------------------
    def client_for(self, robot: int, seed: int) -> Any:
        """Robot ``robot``'s client in the trial of seed ``seed``: made on first use, never shared (and
        never depending on where the trial sits in its batch)."""
        key = (seed, robot)
        client = self._clients.get(key)
        if client is None:
            client = self._clients[key] = self.backend(robot_id(robot))
        return client

    @property
    def clients(self) -> dict[tuple[int, int], Any]:
        """Every robot's client, keyed ``(seed, robot)`` (read-only view for inspection and tests)."""
        return dict(self._clients)

    def reset(self) -> None:
        """A new run: decision numbering restarts, robots get new clients; records and metrics stay."""
        self._counter.reset()
        self.dispatcher.close(list(self._clients.values()))
        self._clients.clear()

    def close(self) -> None:
        """Close the robots' clients and the dispatcher, and the backend when this policy built it."""
        self.dispatcher.close(list(self._clients.values()))
        self._clients.clear()
        if self._owns_backend and hasattr(self.backend, "close"):
            self._owns_backend = False  # once
            self.backend.close()

    def preflight(self) -> dict[str, Any]:
        """Check the backend with one real request before any trial (``EndpointError`` if it cannot serve
        the run); the openai-compatible backend settles its structured-output mode here."""
        check = getattr(self.backend, "preflight", None)
        report = check(self.timeout) if check is not None else {"checked": False}
        self.preflight_report = report
        return report

    def __enter__(self) -> LLMPolicy:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- metrics ---------------------------------------------------------------------------------------
    def _reset_metrics(self) -> None:
        self._calls = 0
        self._fallbacks = {reason.value: 0 for reason in FallbackReason}
        self._infeasible = 0
        self._latencies: list[float] = []
        self._tokens_in = 0
        self._tokens_out = 0
        self._cached = 0

    def fingerprint(self) -> str:
        """What determines this policy's answers (the key prefix of its cached answers)."""
        describe = (
            self.backend.describe() if hasattr(self.backend, "describe") else {"backend": self.backend_name}
        )
        return answer_fingerprint(describe, self.prompt_version, self.max_rationale_chars)

    def _count(self, outcomes: list[CallOutcome], infeasible: np.ndarray, cached: list[bool]) -> None:
        for outcome, hit in zip(outcomes, cached, strict=True):
            if outcome.reason is not None:
                self._fallbacks[outcome.reason.value] += 1
            self._latencies.append(outcome.latency_s)
            if not hit:  # a cached answer cost nothing this time
                self._calls += outcome.attempts
                self._tokens_in += outcome.tokens_in
                self._tokens_out += outcome.tokens_out
        self._infeasible += int(infeasible.sum())

    def metrics(self) -> dict[str, Any]:
        """Operational metrics (paper Sec. 5): calls, fallbacks by reason, infeasible, latency, tokens."""
        latencies = np.asarray(self._latencies, dtype=np.float64)
        has = latencies.size > 0
        return {
            "backend": self.backend_name,
            "model": self.model,
            "decisions": int(latencies.size),
            "calls": self._calls,
            "fallbacks": dict(self._fallbacks),
            "fallbacks_total": sum(self._fallbacks.values()),
            "infeasible": self._infeasible,
            "latency_mean_s": float(latencies.mean()) if has else 0.0,
            "latency_p50_s": float(np.percentile(latencies, 50)) if has else 0.0,
            "latency_p95_s": float(np.percentile(latencies, 95)) if has else 0.0,
            "tokens_in": self._tokens_in,
            "tokens_out": self._tokens_out,
            "cost_usd": cost_usd(self.prices, self._tokens_in, self._tokens_out),
            "latency_model": str(self.latency),
            "prompt_version": self.prompt_version,
            "whitelist": self.whitelist,
            "cached_answers": self._cached,
            "response_format": getattr(self.backend, "response_format", None),
            "preflight": self.preflight_report,
            "circuit_breaker": self.breaker.describe(),
        }

    def run_metrics(self) -> dict[str, Any]:
        """:meth:`metrics` plus, unless ``probe=False``, the probe's verdict (what a run stores)."""
        return {**self.metrics(), **({"probe": self.verdict()} if self.probe else {})}

    def verdict(self) -> dict[str, Any]:
        """The cheap probe's verdict for this policy's model and prompt (llm.probe.quick_verdict): does its
        choice react to density, pheromones and search time at all?  Asked once per model and prompt form
        in a process, so a sweep's many tasks pay for it once.  A probe whose every call failed (the server
        went away after the run) measured nothing: the verdict is ``unavailable`` with the error, the run's
        results stand, and a later run asks again."""
        key = self.fingerprint()
        if key not in _VERDICTS:
            from llmforage.llm.probe import quick_verdict

            try:
                _VERDICTS[key] = quick_verdict(
                    self.backend, prompt_version=self.prompt_version, timeout=self.timeout
                )
            except EndpointError as exc:
                return {"verdict": "unavailable", "error": str(exc)}
        return _VERDICTS[key]

    # -- helpers ---------------------------------------------------------------------------------------
    def _schema(self, allowed: tuple[str, ...]) -> tuple[dict[str, Any], str]:
        if allowed not in self._schemas:
            actions = [Action[name] for name in allowed]
            self._schemas[allowed] = (answer_schema(actions, self.max_rationale_chars), schema_name(actions))
        return self._schemas[allowed]

    def _record(
        self,
        observation: Any,
        index: int,
        request: LLMRequest,
        outcome: CallOutcome,
        action: int,
        infeasible: bool,
        wait: float,
        pheromone: int,
        cached: bool,
    ) -> DecisionRecord:
        return DecisionRecord(
            trial=observation.trial,
            robot=observation.robot,
            seed=observation.seed,
            decision_index=index,
            sim_time=observation.sim_time_sec,
            event=observation.event_type.name,
            robot_id=observation.robot_id,
            prompt_version=self.prompt_version,
            prompt=request.user,
            raw_answer=outcome.raw_answer,
            action=Action(action).name,
            rationale=outcome.rationale,
            fallback=None if outcome.reason is None else outcome.reason.value,
            infeasible=infeasible,
            latency_s=outcome.latency_s,
            wait_s=wait,
            pheromone=pheromone,
            tokens_in=outcome.tokens_in,
            tokens_out=outcome.tokens_out,
            backend=self.backend_name,
            model=self.model,
            error=outcome.error,
            cached=cached,
            nest=None if observation.nest is None else observation.nest.index,
        )


#: The keys of an LLM policy spec that are its backend's options (the rest are the policy's).
BACKEND_KEYS = ("model", "base_url", "response_format")


def llm_backend_options(spec: dict[str, Any]) -> dict[str, Any]:
    """The backend options an LLM policy spec names (the sweep's preflight and its tasks build the same)."""
    options = {k: spec[k] for k in ("model", "base_url") if spec.get(k)}
    if spec.get("response_format", "auto") != "auto":
        options["response_format"] = spec["response_format"]
    return options


def from_spec(settings: dict[str, Any], threads: int | None = None) -> LLMPolicy:
    """LLM-Foraging from a spec's settings (an experiment's ``[[policies]]`` table, ``run``'s options):
    ``backend`` and its ``model``, ``base_url``, ``response_format``, and the policy's own keyword arguments
    (``latency``, ``timeout``, ``concurrency``, ``whitelist``, ``prompt_version``, ``max_failure_rate``...).
    ``threads``: the cores a worker process gives an embedded model (more threads than cores make llama.cpp
    crawl)."""
    settings = dict(settings)
    backend = settings.pop("backend", "embedded")
    options = llm_backend_options(settings)
    for key in BACKEND_KEYS:
        settings.pop(key, None)
    if backend == "embedded" and threads:
        options["n_threads"] = threads
    return LLMPolicy(backend, backend_options=options, **settings)
