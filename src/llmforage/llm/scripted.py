"""An in-process backend whose robots answer from a script, not a model: no weights, no network, no cost.

For tests, benchmarks and pictures that need a real decision log (prompts, answers, rationales) of an
LLM-Foraging run without running a model.  It is not in the backend registry, so ``run --backend`` never
picks it by accident; it goes into :class:`~llmforage.policies.llm.LLMPolicy` directly.  Every robot still
gets its own client (docs/llm-foraging.md, "Prompt").
"""

from __future__ import annotations

import json
from collections.abc import Callable

from llmforage.llm.base import Backend, ClientBase, LLMReply, LLMRequest

#: ``script(request) -> (action name, rationale)``; the default takes the event's last allowed action.
Script = Callable[[LLMRequest], tuple[str, str]]


def last_allowed(request: LLMRequest) -> tuple[str, str]:
    return request.allowed[-1], f"scripted: {request.allowed[-1].lower()}"


class ScriptedClient(ClientBase):
    def __init__(self, robot_id: str, script: Script) -> None:
        super().__init__(robot_id)
        self.script = script

    async def acomplete(self, request: LLMRequest) -> LLMReply:
        action, rationale = self.script(request)
        text = json.dumps({"action": action, "rationale": rationale})
        reply = LLMReply(text, tokens_in=len(request.user) // 4, tokens_out=len(text) // 4, latency_s=0.0)
        self.remember(request, reply)
        return reply


class ScriptedBackend(Backend):
    name = "scripted"
    model = "script"
    prices = (0.0, 0.0)

    def __init__(self, script: Script = last_allowed) -> None:
        self.script = script

    def __call__(self, robot_id: str) -> ScriptedClient:
        return ScriptedClient(robot_id, self.script)
