"""A policy from the command line: its options checked, turned into a spec, built by the one registry
(llmforage.policies.build, as a sweep's tasks, the demo and the GA build theirs)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import typer

from llmforage import policies
from llmforage.cli.checks import check_choice, check_meaningful, check_range
from llmforage.cli.common import UsageError

#: --response-format values (llm.openai_chat.RESPONSE_FORMATS has the wire formats each may become).
RESPONSE_FORMAT_CHOICES = ("auto", "json_schema", "json_object", "text")
#: The options only some policies take, and which: any other policy refuses them (exit 2).
LLM_OPTIONS = (
    "backend", "model", "base_url", "latency", "timeout", "concurrency", "response_format",
    "max_failure_rate", "whitelist",
)  # fmt: skip
POLICY_OPTIONS = {**{name: {"llm"} for name in LLM_OPTIONS}, "replay": {"replay"}, "weights": {"learned"}}


@dataclass(frozen=True)
class PolicyOptions:
    """The options of ``run`` that choose and set up its policy."""

    policy: str = "cpfa"
    backend: str | None = None
    model: str | None = None
    base_url: str | None = None
    latency: str = "fixed:6.6"
    timeout: float = 30.0
    concurrency: int | None = None
    response_format: str = "auto"
    max_failure_rate: float = 0.5
    whitelist: str = "paper"
    replay: Path | None = None
    weights: str | None = None


def backend_options(
    backend: str, model: str | None, base_url: str | None, response_format: str = "auto"
) -> dict[str, Any]:
    """The options of an LLM backend from the command line, each checked (exit 2) before it is built."""
    from llmforage.llm.preflight import check_base_url
    from llmforage.llm.registry import backend_names

    check_choice("--backend", backend, backend_names())
    check_choice("--response-format", response_format, RESPONSE_FORMAT_CHOICES)
    options: dict[str, Any] = {}
    if model:
        options["model"] = model
    if base_url:
        if backend == "embedded":
            raise UsageError(
                f"--base-url = {base_url!r}: the embedded backend runs in-process and takes none"
            )
        options["base_url"] = check_base_url(base_url, "--base-url")
    if response_format != "auto":
        if backend != "openai-compatible":
            raise UsageError(
                f"--response-format = {response_format!r}: only the openai-compatible backend negotiates its "
                "format (openai always sends json_schema; embedded reads token probabilities)"
            )
        options["response_format"] = response_format
    return options


def check_llm_settings(timeout: float, concurrency: int | None, max_failure_rate: float) -> None:
    check_range("--timeout", timeout, 0.0, 3600.0, low_open=True, unit=" s")
    if concurrency is not None:
        check_range("--concurrency", concurrency, 1, 4096)
    check_range("--max-failure-rate", max_failure_rate, 0.0, 1.0)


def llm_spec(options: PolicyOptions) -> dict[str, Any]:
    """LLM-Foraging's spec from the options, each checked."""
    from llmforage.decisions import WHITELISTS
    from llmforage.policies.llm import parse_latency

    backend = options.backend or "embedded"
    check_llm_settings(options.timeout, options.concurrency, options.max_failure_rate)
    try:
        parse_latency(options.latency)
    except ValueError as exc:
        raise UsageError(f"--latency: {exc}") from exc
    check_choice("--whitelist", options.whitelist, WHITELISTS)
    return {
        "kind": "llm",
        "backend": backend,
        **backend_options(backend, options.model, options.base_url, options.response_format),
        "latency": options.latency,
        "timeout": options.timeout,
        "concurrency": options.concurrency,
        "whitelist": options.whitelist,
        "max_failure_rate": options.max_failure_rate,
    }


def policy_spec(
    ctx: typer.Context | None, options: PolicyOptions, seeds: list[int] | None = None
) -> dict[str, Any]:
    """The spec of the policy the options choose; an option the policy takes no notice of is refused."""
    check_choice("--policy", options.policy, policies.kinds())
    if ctx is not None:
        check_meaningful(ctx, options.policy, POLICY_OPTIONS)
    if options.policy == "llm":
        return llm_spec(options)
    if options.policy == "replay":
        return {"kind": "replay", "records": load_replay(options.replay, seeds)}
    if options.policy == "learned":
        return {"kind": "learned", "weights": options.weights or "shipped"}
    return {"kind": options.policy}


def build_policy(ctx: typer.Context | None, options: PolicyOptions, seeds: list[int] | None = None):
    """The policy the options choose, built by the registry."""
    return policies.build(policy_spec(ctx, options, seeds))


def load_replay(path: Path | None, seeds: list[int] | None = None) -> list:
    """The records of a decision log to replay, each checked, and holding decisions of the run's seeds."""
    from llmforage.decisions.log import load_decision_log

    if path is None:
        raise UsageError("--policy replay needs --replay DECISIONS.jsonl (a decision log of an LLM run)")
    if not path.is_file():
        raise UsageError(f"--replay {path}: no such file")
    try:
        records = load_decision_log(path)
    except UnicodeDecodeError:
        raise UsageError(f"--replay {path}: not a decision log (not UTF-8 text)") from None
    except (OSError, ValueError) as exc:
        raise UsageError(f"--replay {path}: {exc}") from None
    if not records:
        raise UsageError(f"--replay {path}: holds no decision records (write one with: run --decisions FILE)")
    if seeds is not None:
        check_replay_seeds(path, records, seeds)
    return records


def check_replay_seeds(path: Path, records: list, seeds: list[int]) -> None:
    logged = sorted({r.seed for r in records})
    if not set(seeds) & set(logged):
        shown = ", ".join(map(str, logged[:5])) + (", ..." if len(logged) > 5 else "")
        raise UsageError(
            f"--replay {path}: holds decisions of trial seeds {shown}, none of this run's "
            f"({seeds[0]}..{seeds[-1]}); replay it with --seed {logged[0]} --trials {len(logged)} "
            "and the recorded run's configuration"
        )


def check_decision_log(path: Path | None, policy) -> None:
    """``--decisions`` only for a policy that keeps decision records (LLM-Foraging): others take no model
    decisions, and their log would stay empty."""
    if path is not None and getattr(policy, "records", None) is None:
        raise UsageError(
            f"--decisions {path}: --policy {policy.name} keeps no decision records (only llm does); "
            "leave --decisions out"
        )


def open_decision_log(path: Path | None, policy):
    """The decision log, written batch by batch as the policy's decisions resolve (None without a path)."""
    if path is None:
        return None
    from llmforage.decisions.log import DecisionLogWriter

    path.parent.mkdir(parents=True, exist_ok=True)
    log = DecisionLogWriter(path)
    policy.record_sink = log.write
    return log
