"""What every LLM backend provides: per-robot clients, one request/reply shape, typed failures.

docs/llm-foraging.md, "Prompt": each robot owns its own LLM client; no messages pass between
robots' LLMs and no context is shared. A :class:`Backend` is therefore a *factory* of clients: calling it
with a robot id returns a new client object that belongs to that robot alone and keeps that robot's own
history. Backends may share what carries no robot state (model weights, an API key), never a conversation
or a KV cache.

Backends translate their SDK's exceptions into :class:`LLMTimeoutError` / :class:`LLMTransportError`, so the
dispatcher maps failures to fallback reasons without importing any SDK.
"""

from __future__ import annotations

import re
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

#: How many exchanges a client keeps for inspection. The history is never sent to the model: each prompt
#: is the robot's current local state only (spec), so the bound just caps memory over long sweeps.
HISTORY_LENGTH = 32


class BackendConfigError(ValueError):
    """A backend cannot be built as configured (missing package, model file, option); raised before trials."""


class MissingAPIKeyError(BackendConfigError):
    """An API backend has no key: neither ``api_key=`` nor the environment variable is set."""


class LLMError(Exception):
    """A call failed without an answer."""


class EndpointError(LLMError):
    """The model's endpoint cannot serve a run: unreachable, not an OpenAI-compatible server, refusing every
    request or every structured-output mode.  Raised by the preflight, before any trial."""


class CircuitOpenError(LLMError):
    """So many calls got no answer that the run stops, rather than report CPFA fallbacks as LLM results."""


class LLMTimeoutError(LLMError):
    """No answer within the call's time budget."""


class LLMTransportError(LLMError):
    """The transport failed: HTTP 429/5xx, a dropped connection, an unreadable response."""

    def __init__(self, message: str, status: int | None = None) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class LLMRequest:
    """One decision's query. ``timeout`` is the seconds this attempt may take (the dispatcher's budget)."""

    system: str
    user: str
    allowed: tuple[str, ...]  # the event's whitelist, action names
    schema: dict[str, Any]  # answer_schema(...) for the event
    schema_name: str
    seed: int | None = None  # per-call sampling seed (decision_seed); backends without seeds ignore it
    timeout: float = 30.0
    choices: tuple[str, ...] | None = None  # option labels aligned with ``allowed`` (compact prompts)


@dataclass(frozen=True)
class LLMReply:
    """A model's answer. ``action_probs`` is set when the backend read the action from token probabilities."""

    text: str
    tokens_in: int
    tokens_out: int
    latency_s: float  # wall-clock seconds of the call
    action: str | None = None  # the chosen action's name, when the backend picked it directly
    action_probs: dict[str, float] | None = None


#: Error text kept with a decision (log, results store) is cut to this many characters.
MAX_ERROR_CHARS = 500
REDACTED = "[redacted]"
_SECRET_PATTERNS = (
    re.compile(r"()\bsk-[A-Za-z0-9_\-]{8,}"),  # OpenAI-style keys
    re.compile(r"(?i)(bearer\s+)[A-Za-z0-9._\-~+/=]{8,}"),  # an Authorization header echoed back
    re.compile(r"(?i)(api[_-]?key[\"']?\s*[:=]\s*[\"']?)[^\s\"',;}]{4,}"),  # api_key=..., "api-key": "..."
)


def redact(text: str, secrets: Iterable[str | None] = ()) -> str:
    """``text`` without the given secrets (an API key a server echoed in its error) or anything shaped like
    a key, cut to :data:`MAX_ERROR_CHARS`: error text is stored with every decision."""
    for secret in secrets:
        if secret and len(secret) >= 4 and secret != "EMPTY":
            text = text.replace(secret, REDACTED)
    for pattern in _SECRET_PATTERNS:
        text = pattern.sub(lambda match: match.group(1) + REDACTED, text)
    if len(text) > MAX_ERROR_CHARS:
        text = text[: MAX_ERROR_CHARS - 1] + "…"
    return text


@runtime_checkable
class LLMClient(Protocol):
    """One robot's client: ``complete`` (blocking) or ``acomplete`` (asyncio); the dispatcher uses either."""

    robot_id: str
    history: deque


@dataclass
class ClientBase:
    """Shared bookkeeping of a robot's client: its id and its own bounded history of exchanges."""

    robot_id: str
    history: deque = field(default_factory=lambda: deque(maxlen=HISTORY_LENGTH))

    def remember(self, request: LLMRequest, reply: LLMReply | None) -> None:
        self.history.append((request.user, None if reply is None else reply.text))


class Backend:
    """A configured model; ``backend(robot_id)`` makes that robot's own client.

    ``default_concurrency`` is how many calls are worth running at once (64 for remote APIs, the number of
    model instances for a CPU-bound embedded model); ``prices`` are USD per million input/output tokens, or
    ``None`` when unknown.
    """

    name: str = "backend"
    model: str = ""
    default_concurrency: int = 64
    prices: tuple[float, float] | None = None

    def __call__(self, robot_id: str) -> Any:
        raise NotImplementedError

    def close(self) -> None:
        """Release what the backend itself holds (loaded weights); clients are closed by their owner."""

    def describe(self) -> dict[str, Any]:
        """What a results store needs to say which model answered."""
        return {"backend": self.name, "model": self.model}

    def preflight(self, timeout: float = 30.0) -> dict[str, Any]:
        """Check, before the first trial, that the backend can answer; raise :class:`EndpointError` if not.

        Returns what was found (for the run's output).  An in-process backend has nothing to reach: it was
        checked when it was built."""
        return {"checked": False, "why": "in-process backend, checked when it was built"}

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
