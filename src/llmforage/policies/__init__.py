"""Who decides at decision points: one registry of policies (design.md "policies").

A policy is any object with ``decide(batch: DecisionBatch) -> Actions`` and a ``name``; ``uses_starvation``
says whether the engine should fire SEARCH_STARVATION_DECISION (and turn p_r off) for it.  Heavy policies
(the LLM one) are imported lazily by module path so ``import llmforage.policies`` stays light.
"""

from __future__ import annotations

import contextlib
import importlib
from typing import Any, Protocol

from llmforage.engine.requests import Actions, DecisionBatch


class Policy(Protocol):
    name: str

    def decide(self, batch: DecisionBatch) -> Actions: ...


POLICIES: dict[str, str] = {
    "cpfa": "llmforage.policies.cpfa:CPFAPolicy",
    "llm": "llmforage.policies.llm:LLMPolicy",
    "rules": "llmforage.policies.rules:RulesPolicy",
    "replay": "llmforage.policies.replay:ReplayPolicy",
}


def policy_class(name: str) -> type:
    try:
        target = POLICIES[name]
    except KeyError:
        raise ValueError(f"policy = {name!r}; allowed: {sorted(POLICIES)}") from None
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def make_policy(name: str, **kwargs: Any) -> Policy:
    return policy_class(name)(**kwargs)


def uses_starvation(policy: object) -> bool:
    """LLM-Foraging replaces p_r by the starvation event; the CPFA keeps p_r (spec/llm-foraging.md)."""
    return bool(getattr(policy, "uses_starvation", False))


def closing(policy: Any) -> contextlib.AbstractContextManager:
    """``with closing(policy):`` closes a policy that holds something (the LLM policy: its robots'
    clients, and the backend it built) and does nothing for the others."""
    return contextlib.closing(policy) if hasattr(policy, "close") else contextlib.nullcontext(policy)


__all__ = ["POLICIES", "Policy", "closing", "make_policy", "policy_class", "uses_starvation"]
