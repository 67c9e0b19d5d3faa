"""Decision points of LLM-Foraging: observations, prompts, answer schema, validation, fallback, records.

Implements docs/llm-foraging.md, "Three decision points", "Prompt", "Answer" and "Fallback". This layer
imports only the engine's codes, request batch and CPFA cascade (docs/design.md, "Layers"); it knows
nothing of LLM transports.
Event and action names are exactly the enum names of :mod:`llmforage.engine.codes`, and the whitelists are
its ``ALLOWED``.
"""

from llmforage.decisions.answer import (
    ActionNotAllowedError,
    AnswerError,
    AnswerParseError,
    answer_schema,
    parse_answer,
    schema_name,
)
from llmforage.decisions.fallback import FallbackReason, fallback_actions, infeasible_mask
from llmforage.decisions.log import load_decision_log, save_decision_log
from llmforage.decisions.observation import (
    ALLOWED_NAMES,
    WHITELISTS,
    NestInfo,
    Observation,
    PheromoneSummary,
    Point,
    check_batch,
    observations_from_batch,
    robot_id,
)
from llmforage.decisions.prompt import (
    CHOICE_LETTERS,
    COMPACT_VERSION,
    MAX_RATIONALE_CHARS,
    NEST_SYSTEM_PROMPTS,
    SYSTEM_PROMPT,
    SYSTEM_PROMPT_VERSION,
    SYSTEM_PROMPTS,
    build_prompt,
    choice_labels,
    user_message,
)
from llmforage.decisions.record import DecisionCounter, DecisionRecord, decision_seed

__all__ = [
    "ALLOWED_NAMES",
    "CHOICE_LETTERS",
    "COMPACT_VERSION",
    "MAX_RATIONALE_CHARS",
    "NEST_SYSTEM_PROMPTS",
    "SYSTEM_PROMPT",
    "SYSTEM_PROMPTS",
    "SYSTEM_PROMPT_VERSION",
    "WHITELISTS",
    "ActionNotAllowedError",
    "AnswerError",
    "AnswerParseError",
    "DecisionCounter",
    "DecisionRecord",
    "FallbackReason",
    "NestInfo",
    "Observation",
    "PheromoneSummary",
    "Point",
    "answer_schema",
    "build_prompt",
    "check_batch",
    "choice_labels",
    "decision_seed",
    "fallback_actions",
    "infeasible_mask",
    "load_decision_log",
    "observations_from_batch",
    "parse_answer",
    "robot_id",
    "save_decision_log",
    "schema_name",
    "user_message",
]
