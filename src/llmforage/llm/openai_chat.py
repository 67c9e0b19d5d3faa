"""The ``openai-compatible`` backend: Chat Completions against any OpenAI-compatible server.

For self-hosted models behind vLLM, SGLang, Ollama or the llama.cpp server (spec/llm-foraging.md: any model
that returns the JSON answer can be substituted). Structured output is requested as
``response_format={"type": "json_schema", ...}`` (vLLM/SGLang/llama.cpp enforce it with a grammar); servers
without it take ``response_format="json_object"`` or ``None`` (prompt-only). The API key is optional.
"""

from __future__ import annotations

from typing import Any, Literal

from llmforage.llm.base import BackendConfigError, LLMRequest
from llmforage.llm.openai_common import SDKBackend, SDKClient, chat_messages, require_openai, resolve_api_key
from llmforage.llm.pricing import model_prices

ResponseFormat = Literal["json_schema", "json_object"] | None


class OpenAICompatibleBackend(SDKBackend):
    name = "openai-compatible"
    default_concurrency = 64

    def __init__(
        self,
        model: str | None = None,
        *,
        base_url: str = "http://127.0.0.1:8000/v1",
        api_key: str | None = None,
        api_key_env: str = "OPENAI_COMPATIBLE_API_KEY",
        response_format: ResponseFormat = "json_schema",
        temperature: float | None = None,
        max_tokens: int = 1024,
        timeout: float = 30.0,
        send_seed: bool = True,
        max_retries: int = 0,
        prices: tuple[float, float] | None = None,
    ) -> None:
        require_openai()
        if not model:
            raise BackendConfigError("openai-compatible needs model= (the name the server serves)")
        if response_format not in ("json_schema", "json_object", None):
            raise BackendConfigError(
                f"response_format must be 'json_schema', 'json_object' or None, not {response_format!r}"
            )
        self.model = model
        self._connect(resolve_api_key(api_key, api_key_env, required=False), base_url, timeout, max_retries)
        self.response_format = response_format
        self.temperature = temperature
        self.max_tokens = int(max_tokens)
        self.send_seed = send_seed
        # A self-hosted model costs no API money; a known hosted model name keeps its list price.
        self.prices = prices if prices is not None else (model_prices(model) or (0.0, 0.0))

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "base_url": self.base_url, "response_format": self.response_format}


class ChatClient(SDKClient):
    async def _create(self, request: LLMRequest) -> Any:
        backend = self.backend
        arguments: dict[str, Any] = {
            "model": backend.model,
            "messages": chat_messages(request),
            "max_tokens": backend.max_tokens,
            "timeout": request.timeout,
        }
        if backend.temperature is not None:
            arguments["temperature"] = backend.temperature
        if backend.send_seed and request.seed is not None:
            arguments["seed"] = request.seed
        if backend.response_format == "json_schema":
            arguments["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": request.schema_name, "schema": request.schema, "strict": True},
            }
        elif backend.response_format == "json_object":
            arguments["response_format"] = {"type": "json_object"}
        return await self.sdk_client.chat.completions.create(**arguments)

    def _read(self, response: Any) -> tuple[str, int, int]:
        usage = response.usage
        choice = response.choices[0] if response.choices else None
        return (
            (choice.message.content or "") if choice else "",
            int(usage.prompt_tokens or 0) if usage else 0,
            int(usage.completion_tokens or 0) if usage else 0,
        )


OpenAICompatibleBackend.client_class = ChatClient
