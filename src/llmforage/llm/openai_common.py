"""What the two OpenAI-SDK backends share: building a robot's client, and mapping SDK errors.

The ``openai`` package is imported here only inside functions, so importing :mod:`llmforage.llm` never
needs it (docs/design.md, "Registries": optional heavy backends import lazily, behind extras).
"""

from __future__ import annotations

import os
import ssl
import time
from typing import Any

from llmforage.llm.base import (
    Backend,
    BackendConfigError,
    ClientBase,
    LLMError,
    LLMReply,
    LLMRequest,
    LLMTimeoutError,
    LLMTransportError,
    MissingAPIKeyError,
    redact,
)
from llmforage.llm.preflight import check_base_url, check_endpoint


def require_openai() -> Any:
    try:
        import openai
    except ImportError:
        raise BackendConfigError(
            "the OpenAI backends need the openai package: pip install 'llmforage[llm]'"
        ) from None
    return openai


def resolve_api_key(api_key: str | None, env_var: str, required: bool, default: str = "EMPTY") -> str:
    """The key from the argument, else the environment; a clear error when a required key is missing."""
    key = api_key if api_key is not None else os.environ.get(env_var)
    if key:
        return key
    if required:
        raise MissingAPIKeyError(
            f"no API key: set {env_var} in the environment or pass api_key= (backend options)"
        )
    return default


def shared_tls_context() -> ssl.SSLContext:
    """One TLS trust configuration for all of a backend's robot clients.

    Building it reads the CA bundle (~50 ms), which per robot would make a 400-robot sweep wait 20 s before
    its first decision. It is immutable configuration, not session state: every robot still gets its own
    HTTP client and connection pool.
    """
    try:
        import certifi

        return ssl.create_default_context(cafile=certifi.where())
    except ImportError:
        return ssl.create_default_context()


def async_client(
    api_key: str, base_url: str | None, timeout: float, max_retries: int, tls: ssl.SSLContext
) -> Any:
    """A new ``openai.AsyncOpenAI`` with its own HTTP client: one per robot, no shared session or pool."""
    openai = require_openai()
    http_client = openai.DefaultAsyncHttpxClient(verify=tls, timeout=timeout)
    return openai.AsyncOpenAI(
        api_key=api_key, base_url=base_url, timeout=timeout, max_retries=max_retries, http_client=http_client
    )


def map_openai_error(error: BaseException, secrets: tuple[str, ...] = ()) -> LLMError:
    """The typed failure an SDK exception stands for (timeout, or transport with the HTTP status); the
    message has ``secrets`` (the API key a server may echo) and key-shaped text redacted."""
    openai = require_openai()
    if isinstance(error, openai.APITimeoutError):
        return LLMTimeoutError(redact(f"timeout: {error}", secrets))
    if isinstance(error, openai.APIStatusError):
        message = redact(f"HTTP {error.status_code}: {error.message}", secrets)
        return LLMTransportError(message, status=error.status_code)
    if isinstance(error, openai.APIConnectionError):
        cause = error.__cause__
        detail = f"{type(cause).__name__}: {cause}" if cause else str(error)
        return LLMTransportError(redact(f"connection error: {detail}", secrets))
    if isinstance(error, openai.APIResponseValidationError | openai.APIError):
        return LLMTransportError(redact(f"bad response: {error}", secrets))
    raise TypeError(f"not an OpenAI SDK error: {error!r}")


def is_openai_error(error: BaseException) -> bool:
    openai = require_openai()
    return isinstance(error, openai.OpenAIError)


class SDKClient(ClientBase):
    """A robot's client around its own SDK client; subclasses say how to ask and how to read the answer."""

    def __init__(self, robot_id: str, backend: Any, sdk_client: Any) -> None:
        super().__init__(robot_id)
        self.backend = backend
        self.sdk_client = sdk_client

    async def _create(self, request: LLMRequest) -> Any:
        raise NotImplementedError

    def _read(self, response: Any) -> tuple[str, int, int]:
        """``(text, tokens_in, tokens_out)`` of an SDK response."""
        raise NotImplementedError

    async def acomplete(self, request: LLMRequest) -> LLMReply:
        started = time.perf_counter()
        try:
            response = await self._create(request)
        except Exception as error:
            if is_openai_error(error):
                raise map_openai_error(error, (self.backend._api_key,)) from None
            raise
        if isinstance(response, str | bytes):  # a 200 that is not JSON: an HTML page, a proxy's banner
            raise LLMTransportError(f"not an OpenAI API response: HTTP 200 with text {response[:60]!r}")
        text, tokens_in, tokens_out = self._read(response)
        reply = LLMReply(text, tokens_in, tokens_out, latency_s=time.perf_counter() - started)
        self.remember(request, reply)
        return reply

    async def aclose(self) -> None:
        await self.sdk_client.close()


def chat_messages(request: LLMRequest) -> list[dict[str, str]]:
    """The two turns of every query: the versioned system text, then the robot's observation."""
    return [{"role": "system", "content": request.system}, {"role": "user", "content": request.user}]


class SDKBackend(Backend):
    """A backend whose robots each get their own ``AsyncOpenAI`` client (``client_class`` wraps it)."""

    client_class: type[SDKClient] = SDKClient

    def _connect(self, api_key: str, base_url: str | None, timeout: float, max_retries: int) -> None:
        self._api_key = api_key
        self.base_url = None if base_url is None else check_base_url(base_url)
        self.timeout = float(timeout)
        # The dispatcher owns retries (within the 30 s budget); SDK retries would hide faults and overrun it.
        self.max_retries = int(max_retries)
        self._tls = shared_tls_context()

    def __call__(self, robot_id: str) -> SDKClient:
        sdk_client = async_client(self._api_key, self.base_url, self.timeout, self.max_retries, self._tls)
        return self.client_class(robot_id, self, sdk_client)

    def preflight(self, timeout: float = 30.0) -> dict[str, Any]:
        """One real decision request before any trial (:mod:`llmforage.llm.preflight`)."""
        return {
            **check_endpoint(self, timeout),
            "base_url": self.base_url,
            "response_format": getattr(self, "response_format", None),
        }
