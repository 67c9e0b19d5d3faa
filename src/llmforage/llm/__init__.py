"""LLM backends and the concurrent dispatcher (docs/llm-foraging.md, "Backends"; paper Sec. 5).

``create_backend("embedded" | "openai" | "openai-compatible", **options)`` builds a backend; calling a
backend with a robot id makes that robot's own client. Heavy SDKs (openai, llama_cpp) are imported only when
a backend is built.
"""

from llmforage.llm.base import (
    Backend,
    BackendConfigError,
    CircuitOpenError,
    EndpointError,
    LLMError,
    LLMReply,
    LLMRequest,
    LLMTimeoutError,
    LLMTransportError,
    MissingAPIKeyError,
)
from llmforage.llm.dispatch import CallOutcome, Dispatcher
from llmforage.llm.registry import BACKENDS, DEFAULT_BACKEND, backend_names, create_backend, register_backend

__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "Backend",
    "BackendConfigError",
    "CallOutcome",
    "CircuitOpenError",
    "Dispatcher",
    "EndpointError",
    "LLMError",
    "LLMReply",
    "LLMRequest",
    "LLMTimeoutError",
    "LLMTransportError",
    "MissingAPIKeyError",
    "backend_names",
    "create_backend",
    "register_backend",
]
