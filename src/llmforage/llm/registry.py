"""The LLM backend registry: one name per backend family (docs/design.md, "Registries").

Entries are ``"module:Class"`` paths resolved on first use, so ``import llmforage.llm`` imports neither
``openai`` nor ``llama_cpp``; a backend's heavy import happens when it is built. Calling
``create_backend(name, **options)`` returns a :class:`~llmforage.llm.base.Backend`, which is the
per-robot client factory an :class:`~llmforage.policies.llm.LLMPolicy` takes.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from llmforage.llm.base import Backend, BackendConfigError

DEFAULT_BACKEND = "embedded"

BACKENDS: dict[str, str | Callable[..., Backend]] = {
    "embedded": "llmforage.llm.embedded:EmbeddedBackend",
    "openai": "llmforage.llm.openai_responses:OpenAIResponsesBackend",
    "openai-compatible": "llmforage.llm.openai_chat:OpenAICompatibleBackend",
}


def register_backend(name: str, factory: str | Callable[..., Backend]) -> None:
    """Add a backend: a ``"module:Class"`` path or any callable returning a Backend."""
    BACKENDS[name] = factory


def backend_names() -> list[str]:
    return sorted(BACKENDS)


def backend_factory(name: str) -> Callable[..., Backend]:
    """The class (or factory) registered under ``name``, imported now."""
    try:
        entry = BACKENDS[name]
    except KeyError:
        raise BackendConfigError(f"unknown LLM backend {name!r}; known: {backend_names()}") from None
    if callable(entry):
        return entry
    module_name, _, attribute = entry.partition(":")
    return getattr(importlib.import_module(module_name), attribute)


def create_backend(name: str = DEFAULT_BACKEND, **options: Any) -> Backend:
    """Build backend ``name`` with its options; configuration errors surface here, before any trial."""
    factory = backend_factory(name)
    try:
        return factory(**options)
    except TypeError as error:
        raise BackendConfigError(f"bad options for LLM backend {name!r}: {error}") from None
