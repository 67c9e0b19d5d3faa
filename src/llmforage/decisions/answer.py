"""The answer: a JSON schema per event and a validating parser (paper Sec. 4.2).

docs/llm-foraging.md, "Answer": a model answers ``{"action": <one of allowed_actions>,
"rationale": <short text>}``; the action is validated against the event's whitelist and the rationale is
logged, never executed.

The parser is lenient about the *wrapping* -- models (small ones especially) put code fences or a lead-in
sentence around the object, or trail text after it, and some servers' grammars let a raw newline into a
string -- because that says nothing about which action they chose. It is strict about the *action*: it
must be exactly one enum name (case aside), and an unknown name or one outside the event's whitelist is an
error of its own kind (``NOT_ALLOWED`` rather than ``PARSE``), so fallback counts tell "the model cannot
write JSON" apart from "the model picked something it may not do".
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import Any

from llmforage.decisions.fallback import FallbackReason
from llmforage.decisions.prompt import MAX_RATIONALE_CHARS
from llmforage.engine.codes import ALLOWED, Action, Event


class AnswerError(ValueError):
    """A model's answer cannot be used; ``reason`` is the fallback it leads to."""

    reason: FallbackReason

    def __init__(self, message: str, text: str) -> None:
        super().__init__(message)
        self.text = text


class AnswerParseError(AnswerError):
    """No JSON object with a string ``action`` could be read from the answer."""

    reason = FallbackReason.PARSE


class ActionNotAllowedError(AnswerError):
    """The answer names an action that is unknown or not in the event's whitelist."""

    reason = FallbackReason.NOT_ALLOWED

    def __init__(self, message: str, text: str, action: str) -> None:
        super().__init__(message, text)
        self.action = action


def answer_schema(
    allowed: Event | Iterable[Action | str],
    max_rationale_chars: int | None = MAX_RATIONALE_CHARS,
) -> dict[str, Any]:
    """The JSON schema of a valid answer for one event (or an explicit whitelist).

    ``action`` is the first property so that constrained decoders, which emit properties in schema order,
    commit to the action before they spend tokens on the rationale. ``max_rationale_chars=None`` leaves
    ``maxLength`` out, for servers whose strict mode rejects it (OpenAI's strict structured outputs).
    """
    names = [a.name if isinstance(a, Action) else str(a) for a in _allowed_actions(allowed)]
    rationale: dict[str, Any] = {"type": "string", "description": "one short sentence"}
    if max_rationale_chars is not None:
        rationale["maxLength"] = int(max_rationale_chars)
    return {
        "type": "object",
        "properties": {"action": {"type": "string", "enum": names}, "rationale": rationale},
        "required": ["action", "rationale"],
        "additionalProperties": False,
    }


def schema_name(allowed: Event | Iterable[Action | str]) -> str:
    """A name for the schema (OpenAI wants one, ``[A-Za-z0-9_-]{1,64}``)."""
    if isinstance(allowed, Event):
        return allowed.name.lower()
    return (
        "decision_" + "_".join(a.name[:3] if isinstance(a, Action) else str(a)[:3] for a in allowed).lower()
    )


def _allowed_actions(allowed: Event | Iterable[Action | str]) -> tuple[Action | str, ...]:
    if isinstance(allowed, Event):
        return ALLOWED[allowed]
    return tuple(allowed)


def _strip_wrapping(text: str) -> str:
    """Drop a Markdown code fence and anything before the first ``{``."""
    stripped = text.strip()
    if stripped.startswith("```"):
        # ```json\n{...}\n``` -> {...}; the closing fence, if any, is trailing text raw_decode ignores.
        stripped = stripped[3:]
        newline = stripped.find("\n")
        stripped = stripped[newline + 1 :] if newline >= 0 else stripped
    start = stripped.find("{")
    return stripped[start:] if start >= 0 else stripped


def parse_answer(
    text: str,
    allowed: Event | Iterable[Action | str],
    max_rationale_chars: int = MAX_RATIONALE_CHARS,
) -> tuple[Action, str]:
    """``(action, rationale)`` from a model's answer text, or raise an :class:`AnswerError`.

    :raises AnswerParseError: no JSON object, or its ``action`` is missing or not a string.
    :raises ActionNotAllowedError: the action is not an enum name (case-insensitive) or not allowed here.
    """
    if not isinstance(text, str):
        raise AnswerParseError(f"answer is {type(text).__name__}, not text", repr(text))
    body = _strip_wrapping(text)
    try:
        # strict=False: a raw newline or tab inside the rationale (some servers' JSON grammars let one
        # through) is the wrapping's problem, not a sign of which action the model chose
        answer, _ = json.JSONDecoder(strict=False).raw_decode(body)
    except json.JSONDecodeError as error:
        raise AnswerParseError(f"answer is not JSON: {error.msg} at char {error.pos}", text) from None
    if not isinstance(answer, dict):
        raise AnswerParseError(f"answer is a JSON {type(answer).__name__}, not an object", text)
    action_name = answer.get("action")
    if not isinstance(action_name, str):
        raise AnswerParseError("answer has no string 'action'", text)
    allowed_names = [a.name if isinstance(a, Action) else str(a).upper() for a in _allowed_actions(allowed)]
    wanted = action_name.strip().upper()
    if wanted not in allowed_names or wanted not in Action.__members__:
        raise ActionNotAllowedError(
            f"action {action_name!r} is not one of {allowed_names}", text, action=action_name
        )
    rationale = answer.get("rationale", "")
    rationale = rationale if isinstance(rationale, str) else json.dumps(rationale)
    return Action[wanted], rationale.strip()[:max_rationale_chars]
