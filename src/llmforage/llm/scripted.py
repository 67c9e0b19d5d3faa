"""An in-process backend whose robots answer from a script, not a model: no weights, no network, no cost.

For tests, benchmarks, pictures and :mod:`llmforage.testing` that need a real decision log (prompts,
answers, rationales) of an LLM-Foraging run without running a model.  It is not in the backend registry, so
``run --backend`` never picks it by accident; it goes into :class:`~llmforage.policies.llm.LLMPolicy`
directly.  Every robot still gets its own client (docs/llm-foraging.md, "Prompt").

``script(request)`` answers one request with

* ``(action, rationale)``: the JSON answer a model would give;
* a string: the model's raw text as it is (which may not parse: a fallback by design);
* an :class:`~llmforage.llm.base.LLMReply`: everything at once (tokens, an action read from probabilities);

or raises, as a failing client would (the dispatcher maps the exception to its fallback reason).
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Awaitable, Callable

from llmforage.llm.base import Backend, ClientBase, LLMReply, LLMRequest

Answer = tuple[str, str] | str | LLMReply
Script = Callable[[LLMRequest], Answer]


def last_allowed(request: LLMRequest) -> tuple[str, str]:
    return request.allowed[-1], f"scripted: {request.allowed[-1].lower()}"


class _Scripted(ClientBase):
    def __init__(self, robot_id: str, backend: ScriptedBackend) -> None:
        super().__init__(robot_id)
        self.backend = backend

    def reply(self, request: LLMRequest) -> LLMReply:
        answer = self.backend.script(request)
        if not isinstance(answer, LLMReply):
            text = (
                answer
                if isinstance(answer, str)
                else json.dumps({"action": answer[0], "rationale": answer[1]})
            )
            tokens_in, tokens_out = self.backend.tokens or (len(request.user) // 4, len(text) // 4)
            answer = LLMReply(text, tokens_in=tokens_in, tokens_out=tokens_out, latency_s=0.0)
        self.remember(request, answer)
        return answer


class ScriptedClient(_Scripted):
    """An asyncio client: waits ``delay`` seconds and for ``gate(request)`` (if any), then answers."""

    async def acomplete(self, request: LLMRequest) -> LLMReply:
        if self.backend.delay:
            await asyncio.sleep(self.backend.delay)
        if self.backend.gate is not None:
            await self.backend.gate(request)
        return self.reply(request)


class BlockingScriptedClient(_Scripted):
    """A blocking client (``complete``), as the embedded model's: the dispatcher runs it on a thread."""

    def complete(self, request: LLMRequest) -> LLMReply:
        return self.reply(request)


class ScriptedBackend(Backend):
    """Robots answering ``script``.  ``tokens`` fixes the (in, out) token counts of every answer (default:
    a quarter of the characters); ``blocking`` gives robots ``complete`` clients instead of asyncio ones;
    ``keep_clients`` keeps every client made in ``made``."""

    def __init__(
        self,
        script: Script = last_allowed,
        *,
        name: str = "scripted",
        model: str = "script",
        prices: tuple[float, float] | None = (0.0, 0.0),
        tokens: tuple[int, int] | None = None,
        delay: float = 0.0,
        gate: Callable[[LLMRequest], Awaitable[None]] | None = None,
        blocking: bool = False,
        keep_clients: bool = False,
    ) -> None:
        self.script = script
        self.name, self.model, self.prices, self.tokens = name, model, prices, tokens
        self.delay, self.gate, self.blocking = float(delay), gate, bool(blocking)
        self.made: list[_Scripted] | None = [] if keep_clients else None

    def __call__(self, robot_id: str) -> _Scripted:
        client = (BlockingScriptedClient if self.blocking else ScriptedClient)(robot_id, self)
        if self.made is not None:
            self.made.append(client)
        return client
