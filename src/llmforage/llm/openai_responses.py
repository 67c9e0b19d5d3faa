"""The ``openai`` backend: OpenAI's Responses API with structured output (paper Sec. 5, "LLM settings").

The paper queried gpt-5-mini through the Responses API with ``reasoning_effort = low``,
``max_output_tokens = 1024`` and a 30 s per-call timeout; those are the defaults here. The answer format is
requested as a strict JSON schema (``text.format = json_schema``), so a capable model can only answer with a
whitelisted action. OpenAI's strict mode rejects ``maxLength``, so the rationale cap is stated in the prompt
and enforced by the parser instead.

Each robot gets its own ``AsyncOpenAI`` client (own session and connection pool). ``base_url`` points the
SDK elsewhere (tests use a loopback server speaking the same wire format).
"""

from __future__ import annotations

from typing import Any

from llmforage.llm.base import LLMRequest
from llmforage.llm.openai_common import SDKBackend, SDKClient, chat_messages, require_openai, resolve_api_key
from llmforage.llm.pricing import model_prices


class OpenAIResponsesBackend(SDKBackend):
    name = "openai"
    default_concurrency = 64

    def __init__(
        self,
        model: str = "gpt-5-mini",
        *,
        reasoning_effort: str | None = "low",
        max_output_tokens: int = 1024,
        timeout: float = 30.0,
        api_key: str | None = None,
        api_key_env: str = "OPENAI_API_KEY",
        base_url: str | None = None,
        structured: bool = True,
        max_retries: int = 0,
        prices: tuple[float, float] | None = None,
    ) -> None:
        require_openai()
        self.model = model
        self.reasoning_effort = reasoning_effort
        self.max_output_tokens = int(max_output_tokens)
        # The key is resolved now, so a missing key fails before the first trial, not at the first decision.
        self._connect(resolve_api_key(api_key, api_key_env, required=True), base_url, timeout, max_retries)
        self.structured = structured
        self.response_format = "json_schema" if structured else "text"  # what the preflight reports
        self.prices = prices if prices is not None else model_prices(model)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "reasoning_effort": self.reasoning_effort, "base_url": self.base_url}


class ResponsesClient(SDKClient):
    async def _create(self, request: LLMRequest) -> Any:
        backend = self.backend
        arguments: dict[str, Any] = {
            "model": backend.model,
            "input": chat_messages(request),
            "max_output_tokens": backend.max_output_tokens,
            "timeout": request.timeout,
        }
        if backend.reasoning_effort is not None:
            arguments["reasoning"] = {"effort": backend.reasoning_effort}
        if backend.structured:
            schema = dict(request.schema)
            schema["properties"] = {
                name: {k: v for k, v in spec.items() if k != "maxLength"}
                for name, spec in schema["properties"].items()
            }
            arguments["text"] = {
                "format": {
                    "type": "json_schema",
                    "name": request.schema_name,
                    "schema": schema,
                    "strict": True,
                }
            }
        return await self.sdk_client.responses.create(**arguments)

    def _read(self, response: Any) -> tuple[str, int, int]:
        usage = response.usage
        return (
            response.output_text,
            int(usage.input_tokens) if usage else 0,
            int(usage.output_tokens) if usage else 0,
        )


OpenAIResponsesBackend.client_class = ResponsesClient
