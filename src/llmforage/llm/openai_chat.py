"""The ``openai-compatible`` backend: Chat Completions against any OpenAI-compatible server.

For self-hosted models behind vLLM, SGLang, Ollama or the llama.cpp server (docs/llm-foraging.md,
"Backends": any model that returns the JSON answer can be substituted).  Servers differ in how they take
structured output, so the answer format is a setting, ``response_format``:

``json_schema``         ``{"type": "json_schema", "json_schema": {...}}`` (OpenAI, vLLM, SGLang);
``json_object+schema``  ``{"type": "json_object", "schema": {...}}`` (llama.cpp's Python server, which
                        refuses json_schema and builds a grammar from this schema);
``json_object``         ``{"type": "json_object"}``: any JSON object, the action checked by the parser;
``text``                no ``response_format``: the prompt alone asks for the JSON, the parser is strict
                        about the action;
``json_object`` given as a choice means json_object with the schema where the server takes it, else
plain; ``auto`` (the default) tries them in the order above.  The choice is made once per run, in the
preflight (:meth:`OpenAICompatibleBackend.preflight`): a mode the server refuses (HTTP 400, 422 or 500)
is skipped, a server that cannot be reached or is not OpenAI-compatible fails the run before its first
trial.  Without a preflight, ``auto`` sends ``json_schema``.  The API key is optional.
"""

from __future__ import annotations

from typing import Any

from llmforage.llm.base import BackendConfigError, EndpointError, LLMRequest, LLMTransportError
from llmforage.llm.openai_common import SDKBackend, SDKClient, chat_messages, require_openai, resolve_api_key
from llmforage.llm.preflight import answer_summary, ask_once, preflight_request, what_failed
from llmforage.llm.pricing import model_prices

#: What goes over the wire, in the order ``auto`` tries them.
WIRE_FORMATS = ("json_schema", "json_object+schema", "json_object", "text")
#: What a user may ask for (``--response-format``), and the wire formats each may end up as.
RESPONSE_FORMATS: dict[str, tuple[str, ...]] = {
    "auto": WIRE_FORMATS,
    "json_schema": ("json_schema",),
    "json_object": ("json_object+schema", "json_object"),
    "text": ("text",),
    **{wire: (wire,) for wire in WIRE_FORMATS},
}
#: HTTP statuses with which a server refuses a request's shape (not the server being down or lost).
REFUSED_STATUSES = frozenset({400, 422, 500})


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
        response_format: str | None = "auto",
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
        response_format = "text" if response_format is None else response_format
        if response_format not in RESPONSE_FORMATS:
            raise BackendConfigError(
                f"response_format = {response_format!r}; allowed: {', '.join(RESPONSE_FORMATS)}"
            )
        self.model = model
        self._connect(resolve_api_key(api_key, api_key_env, required=False), base_url, timeout, max_retries)
        self.requested_format = response_format
        # The wire format in use: the first candidate until the preflight has negotiated one.
        self.response_format = RESPONSE_FORMATS[response_format][0]
        self.temperature = temperature
        self.max_tokens = int(max_tokens)
        self.send_seed = send_seed
        # A self-hosted model costs no API money; a known hosted model name keeps its list price.
        self.prices = prices if prices is not None else (model_prices(model) or (0.0, 0.0))

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "base_url": self.base_url, "response_format": self.response_format}

    def preflight(self, timeout: float = 30.0) -> dict[str, Any]:
        """Negotiate the structured-output mode with one decision request per candidate; the first the
        server accepts is used for the whole run.  :class:`EndpointError` when the server cannot be
        reached, is not OpenAI-compatible, or refuses every candidate."""
        request = preflight_request(timeout)
        refused: dict[str, str] = {}
        for mode in RESPONSE_FORMATS[self.requested_format]:
            self.response_format = mode
            try:
                reply, seconds = ask_once(self, request)
            except LLMTransportError as error:
                if error.status in REFUSED_STATUSES:
                    refused[mode] = str(error)[:200]
                    continue
                raise EndpointError(what_failed(error, self.base_url, request.timeout)) from None
            except Exception as error:
                raise EndpointError(what_failed(error, self.base_url, request.timeout)) from None
            return {
                "checked": True,
                "base_url": self.base_url,
                "response_format": mode,
                "requested_format": self.requested_format,
                "refused_formats": refused,
                "latency_s": round(seconds, 3),
                **answer_summary(reply, request),
            }
        self.response_format = RESPONSE_FORMATS[self.requested_format][0]
        tried = "; ".join(f"{mode}: {why}" for mode, why in refused.items())
        raise EndpointError(f"{self.base_url} refused every structured-output mode tried ({tried})")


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
        mode = backend.response_format
        if mode == "json_schema":
            arguments["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": request.schema_name, "schema": request.schema, "strict": True},
            }
        elif mode == "json_object+schema":
            arguments["response_format"] = {"type": "json_object", "schema": request.schema}
        elif mode == "json_object":
            arguments["response_format"] = {"type": "json_object"}
        return await self.sdk_client.chat.completions.create(**arguments)

    def _read(self, response: Any) -> tuple[str, int, int]:
        choices = getattr(response, "choices", None)
        if not choices or getattr(choices[0], "message", None) is None:
            raise LLMTransportError("the response holds no choices: not a chat completion")
        usage = response.usage
        choice = choices[0]
        return (
            choice.message.content or "",
            int(usage.prompt_tokens or 0) if usage else 0,
            int(usage.completion_tokens or 0) if usage else 0,
        )


OpenAICompatibleBackend.client_class = ChatClient
