"""Who decides at decision points: one registry of policies (docs/design.md, "Registries").

A policy is any object with ``decide(batch: DecisionBatch) -> Actions`` and a ``name``; ``uses_starvation``
says whether the engine should fire SEARCH_STARVATION_DECISION (and turn p_r off) for it.  Policies are
imported lazily by module path (the LLM one is heavy) so ``import llmforage.policies`` stays light.

Every command builds its policy from a spec here -- a kind and its settings, a plain mapping such as an
experiment file's ``[[policies]]`` table -- with :func:`build`: ``run``, ``sweep``, ``demo`` and the GA's
evaluator alike, so a policy registered once with :func:`register_policy` is usable by all of them::

    register_policy("tiny", TinyPolicy)          # or "my.module:TinyPolicy"
    build({"kind": "tiny", "settings": {"boost": 2}})
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from llmforage.engine.requests import Actions, DecisionBatch


class Policy(Protocol):
    name: str

    def decide(self, batch: DecisionBatch) -> Actions: ...


#: The policy classes by kind ("module:attr", or the class itself for one registered at run time).
POLICIES: dict[str, str | type] = {
    "cpfa": "llmforage.policies.cpfa:CPFAPolicy",
    "llm": "llmforage.policies.llm:LLMPolicy",
    "rules": "llmforage.policies.rules:RulesPolicy",
    "replay": "llmforage.policies.replay:ReplayPolicy",
    "learned": "llmforage.policies.learned:LearnedPolicy",
}
#: Kinds whose spec is not their class's keyword arguments: the function that builds one from its settings
#: (and the context the caller gives, such as a worker's thread count).  Any other kind is built as
#: ``cls(**settings)``.
FROM_SPEC: dict[str, str | Callable[..., Policy]] = {
    "llm": "llmforage.policies.llm:from_spec",
    "replay": "llmforage.policies.replay:from_spec",
    "learned": "llmforage.policies.learned:from_spec",
}
#: Spec kinds that are another kind's policy (an experiment's CPFA with per-cell parameters is the CPFA).
ALIASES = {"cpfa-per-config": "cpfa"}
#: Spec keys that say how a policy is run, not how it is built (an experiment's name and CPFA parameters).
RUN_KEYS = frozenset({"kind", "name", "params", "params_dir", "settings"})


def _resolve(target: str | Any) -> Any:
    if not isinstance(target, str):
        return target
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def kinds() -> list[str]:
    """The policy kinds a spec may name (sorted)."""
    return sorted(POLICIES)


def policy_class(name: str) -> type:
    try:
        target = POLICIES[ALIASES.get(name, name)]
    except KeyError:
        raise ValueError(f"policy = {name!r}; allowed: {kinds()}") from None
    return _resolve(target)


def register_policy(
    kind: str, target: str | type, *, from_spec: str | Callable[..., Policy] | None = None
) -> None:
    """Make ``kind`` a policy every command can build: ``target`` is its class (or "module:Class");
    ``from_spec`` a function building it from a spec's settings when they are not the class's keyword
    arguments.  An experiment file may then name it (``kind = "..."``, settings in ``settings = {...}``)."""
    from llmforage.config.experiment import register_policy_kind

    if kind in ALIASES:
        raise ValueError(f"policy kind {kind!r} is an alias of {ALIASES[kind]!r}")
    POLICIES[kind] = target
    if from_spec is not None:
        FROM_SPEC[kind] = from_spec
    else:
        FROM_SPEC.pop(kind, None)
    register_policy_kind(kind)


def spec_settings(spec: Mapping[str, Any]) -> dict[str, Any]:
    """A spec's settings: its keys other than how it is run, and its ``settings`` table."""
    settings = {k: v for k, v in spec.items() if k not in RUN_KEYS}
    return {**settings, **(spec.get("settings") or {})}


def build(spec: Mapping[str, Any], **context: Any) -> Policy:
    """The policy a spec (``{"kind": ..., **settings}``) describes; ``context`` (``threads``: the cores a
    worker gives it) goes to a kind's ``from_spec`` function only."""
    kind = ALIASES.get(spec["kind"], spec["kind"])
    cls = policy_class(kind)
    settings = spec_settings(spec)
    if kind in FROM_SPEC:
        return _resolve(FROM_SPEC[kind])(settings, **context)
    return cls(**settings)


def make_policy(name: str, **kwargs: Any) -> Policy:
    """The policy of kind ``name`` built from its class's keyword arguments (a spec: :func:`build`)."""
    return policy_class(name)(**kwargs)


def uses_starvation(policy: object) -> bool:
    """LLM-Foraging replaces p_r by the starvation event; the CPFA keeps p_r
    (docs/llm-foraging.md, "Three decision points")."""
    return bool(getattr(policy, "uses_starvation", False))


def closing(policy: Any) -> contextlib.AbstractContextManager:
    """``with closing(policy):`` closes a policy that holds something (the LLM policy: its robots'
    clients, and the backend it built) and does nothing for the others."""
    return contextlib.closing(policy) if hasattr(policy, "close") else contextlib.nullcontext(policy)


__all__ = [
    "POLICIES",
    "Policy",
    "build",
    "closing",
    "kinds",
    "make_policy",
    "policy_class",
    "register_policy",
    "spec_settings",
    "uses_starvation",
]
