"""What every LLM backend provides: per-robot clients, one request/reply shape, typed failures.

spec/llm-foraging.md, "Query and answer": each robot owns its own LLM client; no messages pass between
robots' LLMs and no context is shared. A :class:`Backend` is therefore a *factory* of clients: calling it
with a robot id returns a new client object that belongs to that robot alone and keeps that robot's own
history. Backends may share what carries no robot state (model weights, an API key), never a conversation
or a KV cache.

Backends translate their SDK's exceptions into :class:`LLMTimeoutError` / :class:`LLMTransportError`, so the
dispatcher maps failures to fallback reasons without importing any SDK.
"""

from __future__ import annotations

from collections import deque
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
