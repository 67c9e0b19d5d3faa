"""Checks for one's own policies, LLM backends and presets (in the spirit of PettingZoo's ``api_test``).

    from llmforage.testing import check_backend, check_policy, check_preset

    check_policy(MyPolicy)          # a class or factory (a fresh policy per run), or one policy object
    check_backend(MyBackend())      # a Backend, run through LLMPolicy; or a registered name
    check_preset("cpfa-example")    # a name of llmforage.config.SIM_PRESETS

Each check runs a few short trials of a few robots (seconds, once the engine's kernels are compiled) and
raises :class:`CheckFailed` (an ``AssertionError``) naming the first property that does not hold:

* **determinism** -- the same seeds give the same trial results and the same decisions, row for row;
* **every decision answered** -- each row of each batch gets an action its event allows, a pheromone slot
  and a finite wait >= 0; a policy that keeps decision records (the LLM policy) says for each one that it
  took the model's answer or names the fallback reason, and counts them so;
* **bad input refused** -- a batch no engine makes (an unknown event code, columns of different lengths), an
  unknown backend option, a preset asked for a negative duration fail with an error, not a silent answer;
* **batch independence** -- a trial's results and decisions do not depend on the trials batched with it, or
  on its position in the batch.

The checks return a report (a dict: decisions seen, fallbacks by reason, what was skipped).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from llmforage.config.models import SimConfig
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import ALLOWED, Event
from llmforage.engine.requests import Actions, DecisionBatch

#: The trial every check runs unless given another: 4 robots, 6 x 6 m, 64 powerlaw items, 300 s.
CHECK_DURATION = 300.0
CHECK_SEEDS = (11, 12, 13)


class CheckFailed(AssertionError):
    """A policy, backend or preset does not have a property the checks require."""


def check_config(duration: float = CHECK_DURATION, robots: int = 4) -> SimConfig:
    """The small cell the checks run (paper grid: 6 x 6 m, 64 powerlaw items)."""
    from llmforage.config.presets import paper_cell

    return paper_cell(robots, 6.0, "powerlaw", duration=duration)


# -- running and recording -----------------------------------------------------------------------------
Row = tuple[int, float, int, int, int, float]  # robot, time, event, action, pheromone slot, wait


def _validate(batch: DecisionBatch, actions: Actions, where: str) -> None:
    if not isinstance(actions, Actions):
        raise CheckFailed(f"{where}: decide() returned {type(actions).__name__}, not Actions")
    if len(actions.action) != len(batch):
        raise CheckFailed(f"{where}: {len(batch)} decisions asked, {len(actions.action)} answered")
    for row, (event, action) in enumerate(zip(batch.event.tolist(), actions.action.tolist(), strict=True)):
        allowed = [int(a) for a in ALLOWED[Event(event)]]
        if action not in allowed:
            raise CheckFailed(
                f"{where}: row {row} ({Event(event).name}) answered action code {action}; "
                f"allowed: {[a.name for a in ALLOWED[Event(event)]]}"
            )
    if np.any(actions.pheromone < -1):
        raise CheckFailed(f"{where}: pheromone slots below -1: {actions.pheromone.tolist()}")
    if not np.all(np.isfinite(actions.latency)) or np.any(actions.latency < 0):
        raise CheckFailed(f"{where}: waits must be finite and >= 0, got {actions.latency.tolist()}")


class _Recorder:
    """Stands between the engine and a policy: checks every answer and keeps it by the trial's seed.

    It offers ``submit``/``planned_latency`` only where the policy does, so the engine runs the policy as
    it would without the recorder (pipelined or blocking)."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.name = getattr(policy, "name", type(policy).__name__)
        self.uses_starvation = bool(getattr(policy, "uses_starvation", False))
        self.rows: dict[int, list[Row]] = {}
        self.decisions = 0
        if hasattr(policy, "submit") and hasattr(policy, "planned_latency"):
            self.submit = self._submit
            self.planned_latency = policy.planned_latency

    def decide(self, batch: DecisionBatch) -> Actions:
        return self._keep(batch, self.policy.decide(batch))

    def _submit(self, batch: DecisionBatch) -> Any:
        return _Pending(self, batch, self.policy.submit(batch))

    def _keep(self, batch: DecisionBatch, actions: Actions) -> Actions:
        _validate(batch, actions, f"policy {self.name!r}")
        self.decisions += len(batch)
        for row in range(len(batch)):
            self.rows.setdefault(int(batch.seeds[row]), []).append(
                (
                    int(batch.robot[row]),
                    float(batch.time[row]),
                    int(batch.event[row]),
                    int(actions.action[row]),
                    int(actions.pheromone[row]),
                    float(actions.latency[row]),
                )
            )
        return actions


class _Pending:
    def __init__(self, recorder: _Recorder, batch: DecisionBatch, handle: Any) -> None:
        self.recorder, self.batch, self.handle = recorder, batch, handle
        self.actions: Actions | None = None

    def done(self) -> bool:
        return self.handle.done()

    def result(self) -> Actions:
        if self.actions is None:
            self.actions = self.recorder._keep(self.batch, self.handle.result())
        return self.actions


def _run(policy: Any, config: SimConfig, seeds: Sequence[int]) -> tuple[dict[int, dict], _Recorder]:
    """One batch of ``seeds`` under ``policy``: results and decisions by seed."""
    from llmforage.engine.sim import Simulation
    from llmforage.experiments.runner import prepare_config

    recorder = _Recorder(policy)
    cfg = prepare_config(config, policy)
    results = Simulation([cfg] * len(seeds), list(seeds)).run(recorder)
    return {r.seed: r.as_dict() for r in results}, recorder


def _fresh(policy_or_factory: Any) -> Callable[[], Any]:
    """A maker of fresh policies: a class or factory is called; a policy object is reset (when it can be)
    and reused."""
    if isinstance(policy_or_factory, type) or not hasattr(policy_or_factory, "decide"):
        return policy_or_factory

    def reuse() -> Any:
        with contextlib.suppress(AttributeError):
            policy_or_factory.reset()
        return policy_or_factory

    return reuse


def _closing(policy: Any) -> Any:
    return contextlib.closing(policy) if hasattr(policy, "close") else contextlib.nullcontext(policy)


def _same(first: dict, second: dict, what: str) -> None:
    for seed in first:
        a, b = first[seed], second[seed]
        if a != b:
            diff = {
                k: (a[k], b[k]) if not isinstance(a[k], dict | list) else "differs" for k in a if a[k] != b[k]
            }
            raise CheckFailed(f"{what}: trial with seed {seed} differs: {diff}")


def _same_rows(first: _Recorder, second: _Recorder, seeds: Sequence[int], what: str) -> None:
    for seed in seeds:
        a, b = first.rows.get(seed, []), second.rows.get(seed, [])
        if a != b:
            at = next((i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), min(len(a), len(b)))
            raise CheckFailed(
                f"{what}: the decisions of the trial with seed {seed} differ from decision {at} on "
                f"({len(a)} and {len(b)} decisions; robot, time, event, action, pheromone, wait: "
                f"{a[at] if at < len(a) else None} vs {b[at] if at < len(b) else None})"
            )


# -- the checks ----------------------------------------------------------------------------------------
def _refused(call: Callable[[], Any], error_type: type[Exception], names: str, what: str) -> None:
    """``call()`` must raise ``error_type`` with a message naming ``names`` (``what`` says what it was)."""
    try:
        call()
    except error_type as error:
        if names not in str(error):
            raise CheckFailed(f"{what} fails without naming it: {error}") from None
    else:
        raise CheckFailed(f"{what} was accepted")


def _refuses_bad_batches(policy: Any, name: str) -> None:
    empty = policy.decide(synthetic_batch([]))
    if len(empty.action) != 0:
        raise CheckFailed(f"policy {name!r}: an empty batch got {len(empty.action)} answers")
    unknown_event = synthetic_batch([{"event": 0}])
    unknown_event.event[0] = 9
    base = synthetic_batch([{}, {"robot": 1}])
    ragged = DecisionBatch(**{**base.__dict__, "event": base.event[:1]})
    for label, batch in (("an unknown event code (9)", unknown_event), ("columns of unequal length", ragged)):
        try:
            answer = policy.decide(batch)
        except Exception as error:  # any error will do, as long as it says something
            if not str(error):
                raise CheckFailed(f"policy {name!r}: a batch with {label} fails without a message") from error
            continue
        raise CheckFailed(f"policy {name!r}: a batch with {label} was answered ({answer.action.tolist()})")


def _reasons(policy: Any, recorder: _Recorder, name: str, max_fallback_rate: float) -> dict[str, int]:
    """A policy's own decision records, if it keeps them: one per decision, each answered or with a reason."""
    from llmforage.decisions.fallback import FallbackReason

    records = getattr(policy, "records", None)
    if records is None:
        return {}
    known = {reason.value for reason in FallbackReason}
    if len(records) != recorder.decisions:
        raise CheckFailed(f"policy {name!r}: {recorder.decisions} decisions but {len(records)} records")
    counts: dict[str, int] = {}
    for record in records:
        reason = getattr(record, "fallback", None)
        if reason is not None and reason not in known:
            raise CheckFailed(f"policy {name!r}: fallback reason {reason!r} is none of {sorted(known)}")
        if reason is not None:
            counts[reason] = counts.get(reason, 0) + 1
    if hasattr(policy, "metrics"):
        metrics = policy.metrics()
        if metrics.get("decisions") != recorder.decisions:
            raise CheckFailed(
                f"policy {name!r}: metrics count {metrics.get('decisions')} decisions, "
                f"{recorder.decisions} were made"
            )
        counted = {k: v for k, v in metrics.get("fallbacks", {}).items() if v}
        if counted != counts:
            raise CheckFailed(f"policy {name!r}: metrics count fallbacks {counted}, the records {counts}")
    fallen = sum(counts.values())
    if recorder.decisions and fallen / recorder.decisions > max_fallback_rate:
        raise CheckFailed(
            f"policy {name!r}: {fallen} of {recorder.decisions} decisions fell back ({counts}); "
            f"allowed: {max_fallback_rate:.0%} (max_fallback_rate)"
        )
    return counts


def check_policy(
    policy_or_factory: Any,
    *,
    config: SimConfig | None = None,
    seeds: Sequence[int] = CHECK_SEEDS,
    deterministic: bool = True,
    max_fallback_rate: float = 0.0,
    min_decisions: int = 1,
) -> dict[str, Any]:
    """Check a policy: a class or factory (called for a fresh policy per run) or a policy object (reset
    between runs where it has ``reset``).  ``deterministic=False`` (a remote model that samples) skips
    the comparisons of runs and checks only that every decision is answered.  ``max_fallback_rate`` is the
    share of decisions that may fall back (LLM policies; each must name its reason anyway)."""
    make = _fresh(policy_or_factory)
    config = config or check_config()
    seeds = [int(s) for s in seeds]
    if len(seeds) < 2 or len(set(seeds)) != len(seeds):
        raise ValueError(f"check_policy needs at least two distinct seeds, got {seeds}")
    with _closing(make()) as policy:
        name = getattr(policy, "name", type(policy).__name__)
        _refuses_bad_batches(policy, name)
    with _closing(make()) as policy:
        first, recorded = _run(policy, config, seeds)
        fallbacks = _reasons(policy, recorded, name, max_fallback_rate)
    if recorded.decisions < min_decisions:
        raise CheckFailed(f"policy {name!r}: {recorded.decisions} decisions in {len(seeds)} trials")
    report = {"policy": name, "decisions": recorded.decisions, "fallbacks": fallbacks, "runs": 2}
    if not deterministic:
        return {**report, "skipped": ["determinism", "batch independence"]}
    with _closing(make()) as policy:
        again, rerecorded = _run(policy, config, seeds)
    _same(first, again, f"policy {name!r}, the same seeds twice")
    _same_rows(recorded, rerecorded, seeds, f"policy {name!r}, the same seeds twice")
    # the same trials in reverse order, and the middle one alone
    for batch in (seeds[::-1], seeds[1:2]):
        with _closing(make()) as policy:
            other, otherrecorded = _run(policy, config, batch)
        what = f"policy {name!r}, seeds {seeds} batched as {batch}"
        _same({s: first[s] for s in batch}, other, what)
        _same_rows(recorded, otherrecorded, batch, what)
    return {**report, "runs": 5}


def check_backend(
    backend: Any,
    *,
    backend_options: dict[str, Any] | None = None,
    config: SimConfig | None = None,
    seeds: Sequence[int] = CHECK_SEEDS,
    deterministic: bool = True,
    max_fallback_rate: float = 0.0,
    latency: str = "fixed:2",
    **policy_options: Any,
) -> dict[str, Any]:
    """Check an LLM backend: a :class:`~llmforage.llm.base.Backend` (or any ``robot_id -> client``
    callable), or a name registered in :data:`llmforage.llm.BACKENDS` built with ``backend_options``.

    Every robot must get its own client; one decision asked directly must be answered with an allowed
    action; then :func:`check_policy` runs the backend inside :class:`~llmforage.policies.llm.LLMPolicy`
    (``latency`` and ``policy_options`` go to it).  A name is also built with an unknown option, which must
    be refused (``BackendConfigError``)."""
    from llmforage.llm.base import BackendConfigError
    from llmforage.llm.registry import create_backend
    from llmforage.policies.llm import LLMPolicy

    owned = isinstance(backend, str)
    if owned:
        name = backend
        _refused(
            lambda: create_backend(name, **(backend_options or {}), no_such_option=1).close(),
            BackendConfigError,
            "no_such_option",
            f"backend {name!r}: an unknown option (no_such_option=1)",
        )
        backend = create_backend(name, **(backend_options or {}))
    elif backend_options:
        raise ValueError("backend_options only apply when backend is a registered name")
    try:
        return _check_backend(
            backend, LLMPolicy, config, seeds, deterministic, max_fallback_rate, latency, policy_options
        )
    finally:
        if owned:
            backend.close()


def _check_backend(
    backend, policy_class, config, seeds, deterministic, max_fallback_rate, latency, policy_options
) -> dict[str, Any]:
    name = str(getattr(backend, "name", type(backend).__name__))
    first, second = backend("tb0_0"), backend("tb0_0")
    if first is second:
        raise CheckFailed(f"backend {name!r}: two calls for one robot returned the same client object")
    for client in (first, second):
        if getattr(client, "robot_id", None) != "tb0_0":
            raise CheckFailed(
                f"backend {name!r}: a client's robot_id is {getattr(client, 'robot_id', None)!r}"
            )
        if not (hasattr(client, "complete") or hasattr(client, "acomplete")):
            raise CheckFailed(f"backend {name!r}: a client has neither complete() nor acomplete()")
    asked = synthetic_batch([{}, {"event": Event.SEARCH_STARVATION_DECISION, "robot": 1}])
    with policy_class(backend, latency=latency, probe=False, **policy_options) as policy:
        actions = policy.decide(asked)
        records = list(policy.records)
        policy.dispatcher.close([first, second])
    _validate(asked, actions, f"backend {name!r}")
    failed = [r for r in records if r.fallback is not None]
    if len(failed) > max_fallback_rate * len(records):
        detail = "; ".join(f"{r.fallback}: {r.error or r.raw_answer!r}" for r in failed)
        raise CheckFailed(f"backend {name!r}: a decision asked directly fell back ({detail})")

    def fresh() -> Any:
        return policy_class(backend, latency=latency, probe=False, **policy_options)

    report = check_policy(
        fresh, config=config, seeds=seeds, deterministic=deterministic, max_fallback_rate=max_fallback_rate
    )
    return {**report, "backend": name, "model": str(getattr(backend, "model", ""))}


def check_preset(
    name: str, *, duration: float = 60.0, robots: int | None = None, seeds: Sequence[int] = (5, 6)
) -> dict[str, Any]:
    """Check a named configuration of :data:`llmforage.config.SIM_PRESETS`: it builds the same
    configuration each time, refuses a negative duration, and a ``duration``-second CPFA trial of it (with
    ``robots`` robots instead of the preset's, when given) is deterministic and batch-independent."""
    from llmforage.config.presets import SIM_PRESETS
    from llmforage.policies.cpfa import CPFAPolicy

    if name not in SIM_PRESETS:
        raise ValueError(f"preset = {name!r}; allowed: {', '.join(SIM_PRESETS)}")
    make = SIM_PRESETS[name]
    built, rebuilt = make(), make()
    if built.config_hash() != rebuilt.config_hash():
        raise CheckFailed(f"preset {name!r}: two builds give different configurations")
    if SimConfig.model_validate(built.model_dump()).config_hash() != built.config_hash():
        raise CheckFailed(f"preset {name!r}: its configuration does not survive a dump and reload")
    _refused(lambda: make(duration=-1.0), ValueError, "duration", f"preset {name!r}: a negative duration")
    short = make(duration=duration)
    if robots is not None:
        short = short.model_copy(update={"trial": short.trial.model_copy(update={"robots": int(robots)})})
    seeds = [int(s) for s in seeds]
    together, recorded = _run(CPFAPolicy(), short, seeds)
    again, rerecorded = _run(CPFAPolicy(), short, seeds)
    _same(together, again, f"preset {name!r}, the same seeds twice")
    _same_rows(recorded, rerecorded, seeds, f"preset {name!r}, the same seeds twice")
    alone, alonerecorded = _run(CPFAPolicy(), short, seeds[-1:])
    _same({seeds[-1]: together[seeds[-1]]}, alone, f"preset {name!r}, seed {seeds[-1]} alone and batched")
    _same_rows(recorded, alonerecorded, seeds[-1:], f"preset {name!r}, seed {seeds[-1]} alone and batched")
    return {
        "preset": name,
        "config_hash": built.config_hash(),
        "robots": short.trial.robots,
        "decisions": recorded.decisions,
        "deposited": sum(r["deposited"] for r in together.values()),
    }


__all__ = ["CHECK_SEEDS", "CheckFailed", "check_backend", "check_config", "check_policy", "check_preset"]
