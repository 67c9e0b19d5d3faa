"""Does a model's choice react to its inputs? A sensitivity probe for ``llmforage probe``.

LLM-Foraging only helps if the model's decisions depend on what the robot observes (paper Sec. 4: the gain
comes from context-aware site fidelity, pheromone following and give-up timing). A model that answers the
same whatever the state -- common for very small models -- is a fixed-probability policy with extra latency.
The probe asks the model about pairs of synthetic observations that differ in one factor only:

- ``resource_density``: site density 1 vs 8 at POST_DEPOSIT_DECISION (site-fidelity pressure);
- ``pheromone_count``: 0 vs 6 pheromones at CENTRAL_ZONE_ARRIVAL_DECISION (recruitment information);
- ``search_time``: 60 s vs 600 s of fruitless search at SEARCH_STARVATION_DECISION (give-up pressure);

and measures the total-variation distance TV(p, q) = 1/2 sum_a |p(a) - q(a)| between the two action
distributions. The distributions come from the model's token probabilities where the backend reports them
(embedded logits mode: exact, so one call per robot suffices) and from ``samples`` sampled answers
otherwise. For sampled answers the TV between the two halves of one variant's samples -- same inputs, so
pure sampling noise -- is reported too, and a factor only counts as reacting when its TV beats both the
threshold and that noise. A model none of whose factors reacts is flagged ``insensitive``.  A probe
whose calls all failed measured nothing: it raises :class:`~llmforage.llm.base.EndpointError` rather than
report a dead server as an insensitive model.

The probe always offers the event's full (``paper``) action list, so both variants of a factor have the same
options and a difference can only come from the model; it asks in the backend's own prompt form (the compact
option prompt for the embedded model) unless ``prompt_version`` says otherwise.  :func:`quick_verdict` is the
cheap form every LLM run stores: one call per variant where the backend reports probabilities, else
``QUICK_SAMPLES`` sampled answers per variant.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

from llmforage.decisions import (
    SYSTEM_PROMPT_VERSION,
    answer_schema,
    build_prompt,
    choice_labels,
    decision_seed,
    observations_from_batch,
    schema_name,
)
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import ALLOWED, Event
from llmforage.llm.base import Backend, EndpointError, LLMRequest
from llmforage.llm.dispatch import CallOutcome, Dispatcher
from llmforage.llm.registry import create_backend

DEFAULT_THRESHOLD = 0.05
#: Sampled answers per variant in :func:`quick_verdict` when the backend reports no probabilities.
QUICK_SAMPLES = 8


@dataclass(frozen=True)
class Factor:
    name: str
    event: Event
    low: dict[str, Any]
    high: dict[str, Any]


FACTORS: tuple[Factor, ...] = (
    Factor("resource_density", Event.POST_DEPOSIT_DECISION, {"density": 1}, {"density": 8}),
    Factor(
        "pheromone_count",
        Event.CENTRAL_ZONE_ARRIVAL_DECISION,
        {"pheromone_count": 0, "has_site": False},
        {"pheromone_count": 6, "has_site": False, "pheromone_strongest": 0.9},
    ),
    Factor(
        "search_time",
        Event.SEARCH_STARVATION_DECISION,
        {"search_elapsed": 60.0, "time": 400.0},
        {"search_elapsed": 600.0, "time": 940.0},
    ),
)


def total_variation(p: dict[str, float], q: dict[str, float]) -> float:
    return 0.5 * sum(abs(p.get(a, 0.0) - q.get(a, 0.0)) for a in set(p) | set(q))


def _distribution(outcomes: list[CallOutcome], allowed: tuple[str, ...]) -> tuple[dict[str, float], str]:
    """The action distribution of answered calls: mean reported probabilities, else sample frequencies."""
    answered = [o for o in outcomes if o.action is not None]
    if not answered:
        return {a: 0.0 for a in allowed}, "none"
    if all(o.action_probs for o in answered):
        return (
            {a: sum(o.action_probs.get(a, 0.0) for o in answered) / len(answered) for a in allowed},
            "logits",
        )
    counts = Counter(o.action.name for o in answered)
    return {a: counts[a] / len(answered) for a in allowed}, "sampling"


def probe(
    backend_factory: Backend | str = "embedded",
    samples: int = 20,
    *,
    threshold: float = DEFAULT_THRESHOLD,
    timeout: float = 30.0,
    concurrency: int | None = None,
    backend_options: dict[str, Any] | None = None,
    seed: int = 0,
    prompt_version: str | None = None,
) -> dict[str, Any]:
    """Probe how much the backend's decisions move with resource density, pheromones and search time.

    ``samples`` answers per variant (robots ``tb0_0``, ``tb0_1``, ..., each with its own client). Returns a
    JSON-ready dict: per factor the two distributions, their TV distance and whether it reacts; overall
    ``max_tv``, ``mean_tv``, ``insensitive`` (no factor reacts) and the failed-call count.
    """
    if samples < 1:
        raise ValueError(f"probe needs samples >= 1 answers per variant, not {samples}")
    owned = isinstance(backend_factory, str)  # built here, so closed here
    backend = create_backend(backend_factory, **(backend_options or {})) if owned else backend_factory
    version = prompt_version or getattr(backend, "default_prompt_version", SYSTEM_PROMPT_VERSION)
    dispatcher = Dispatcher(
        concurrency=concurrency or getattr(backend, "default_concurrency", 64), timeout=timeout
    )
    clients: list[Any] = []
    factors: dict[str, Any] = {}
    methods: set[str] = set()
    failures = 0
    first_error: str | None = None
    try:
        for factor_index, factor in enumerate(FACTORS):
            allowed = tuple(a.name for a in ALLOWED[factor.event])
            schema, name = answer_schema(factor.event), schema_name(factor.event)
            variants = {}
            for variant_index, (label, overrides) in enumerate((("low", factor.low), ("high", factor.high))):
                rows = [
                    {"event": factor.event, "robot": i, "seeds": seed, **overrides} for i in range(samples)
                ]
                jobs = []
                for observation in observations_from_batch(synthetic_batch(rows)):
                    system, user = build_prompt(observation, version)
                    client = backend(observation.robot_id)
                    clients.append(client)
                    request = LLMRequest(
                        system=system,
                        user=user,
                        allowed=allowed,
                        schema=schema,
                        schema_name=name,
                        seed=decision_seed(seed, observation.robot, 2 * factor_index + variant_index),
                        timeout=timeout,
                        choices=choice_labels(version, allowed),
                    )
                    jobs.append((client, request))
                outcomes = dispatcher.run(jobs)
                failures += sum(o.reason is not None for o in outcomes)
                first_error = first_error or next((o.error for o in outcomes if o.error), None)
                variants[label] = outcomes
            p_low, method_low = _distribution(variants["low"], allowed)
            p_high, method_high = _distribution(variants["high"], allowed)
            methods |= {method_low, method_high}
            tv = total_variation(p_low, p_high)
            noise = 0.0
            if "sampling" in (method_low, method_high) and samples >= 4:
                half = samples // 2
                noise = total_variation(
                    _distribution(variants["low"][:half], allowed)[0],
                    _distribution(variants["low"][half : 2 * half], allowed)[0],
                )
            factors[factor.name] = {
                "event": factor.event.name,
                "low": factor.low,
                "high": factor.high,
                "p_low": p_low,
                "p_high": p_high,
                "tv": tv,
                "noise_tv": noise,
                "reacts": tv >= threshold and tv > noise,
            }
    finally:
        dispatcher.close(clients)
        if owned:
            backend.close()
    if failures == 2 * samples * len(FACTORS):
        raise EndpointError(
            f"every one of the probe's {failures} calls failed (first: {first_error}); nothing was measured"
        )
    tvs = [f["tv"] for f in factors.values()]
    return {
        **(backend.describe() if hasattr(backend, "describe") else {"backend": str(backend)}),
        "samples": samples,
        "prompt_version": version,
        "threshold": threshold,
        "method": "+".join(sorted(methods - {"none"})) or "none",
        "factors": factors,
        "max_tv": max(tvs),
        "mean_tv": sum(tvs) / len(tvs),
        "insensitive": not any(f["reacts"] for f in factors.values()),
        "unresponsive_factors": [name for name, f in factors.items() if not f["reacts"]],
        "calls": 2 * samples * len(FACTORS),
        "failures": failures,
    }


def quick_verdict(
    backend: Backend, *, prompt_version: str | None = None, timeout: float = 30.0, seed: int = 0
) -> dict[str, Any]:
    """The probe's verdict at the least cost: 6 calls where the backend reports its probabilities,
    ``6 * QUICK_SAMPLES`` otherwise.  A short JSON-ready summary (no per-factor distributions)."""
    report = probe(backend, samples=1, timeout=timeout, seed=seed, prompt_version=prompt_version)
    if report["method"] != "logits":
        report = probe(
            backend, samples=QUICK_SAMPLES, timeout=timeout, seed=seed, prompt_version=prompt_version
        )
    return {
        "insensitive": report["insensitive"],
        "verdict": "insensitive" if report["insensitive"] else "reacts",
        "max_tv": round(report["max_tv"], 4),
        "tv": {name: round(f["tv"], 4) for name, f in report["factors"].items()},
        "unresponsive_factors": report["unresponsive_factors"],
        "method": report["method"],
        "samples": report["samples"],
        "calls": report["calls"],
        "failures": report["failures"],
        "prompt_version": report["prompt_version"],
        "threshold": report["threshold"],
    }
