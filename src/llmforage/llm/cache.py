"""A cache of model answers, so a resumed or repeated LLM trial pays for each answer once (docs/design.md,
"Results"; docs/llm-foraging.md, "Latency model").

An answer is keyed by everything that determines it: the model and its answer-relevant settings
(``answer_fingerprint``: the backend's ``describe()`` without what only affects speed), the prompt version,
the system and user text, the allowed actions and the call's sampling seed.  The engine is deterministic, so
a re-run of a trial asks the same questions in the same order and finds every answer it already paid for.

Only answers that came from the model are kept (a valid action, or text that failed to parse or named an
action outside the whitelist); timeouts and transport failures are not answers and are asked again.  A
cached answer is replayed with the latency it was recorded with, so the latency model gives the same wait.

New answers can also be appended, one JSON line each, to a ``journal`` file as they arrive: a sweep that is
killed mid-task keeps them, and the results store imports the journal when the sweep resumes.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from llmforage.decisions.fallback import FallbackReason
from llmforage.engine.codes import Action
from llmforage.llm.base import LLMRequest
from llmforage.llm.dispatch import CallOutcome

#: describe() keys that change how fast a model answers, never what it answers.
SPEED_ONLY_KEYS = frozenset({"n_threads", "path"})
#: Fallback reasons whose outcome still carries the model's own answer text.
MODEL_ANSWER_REASONS = frozenset({FallbackReason.PARSE, FallbackReason.NOT_ALLOWED})


def answer_fingerprint(describe: Mapping[str, Any], prompt_version: str, rationale_chars: int) -> str:
    """A short hash of what determines a model's answers (model file by name, not by where it lies)."""
    settings = {k: v for k, v in describe.items() if k not in SPEED_ONLY_KEYS}
    if "path" in describe:
        settings["model_file"] = Path(str(describe["path"])).name
    blob = json.dumps(
        {"settings": settings, "prompt_version": prompt_version, "rationale_chars": rationale_chars},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def cacheable(outcome: CallOutcome) -> bool:
    return outcome.reason is None or outcome.reason in MODEL_ANSWER_REASONS


def outcome_to_dict(outcome: CallOutcome) -> dict[str, Any]:
    return {
        "action": None if outcome.action is None else outcome.action.name,
        "rationale": outcome.rationale,
        "raw_answer": outcome.raw_answer,
        "reason": None if outcome.reason is None else outcome.reason.value,
        "error": outcome.error,
        "latency_s": outcome.latency_s,
        "tokens_in": outcome.tokens_in,
        "tokens_out": outcome.tokens_out,
        "attempts": outcome.attempts,
        "action_probs": outcome.action_probs,
    }


def outcome_from_dict(row: Mapping[str, Any]) -> CallOutcome:
    return CallOutcome(
        action=None if row["action"] is None else Action[row["action"]],
        rationale=str(row["rationale"]),
        raw_answer=row["raw_answer"],
        reason=None if row["reason"] is None else FallbackReason(row["reason"]),
        error=row["error"],
        latency_s=float(row["latency_s"]),
        tokens_in=int(row["tokens_in"]),
        tokens_out=int(row["tokens_out"]),
        attempts=int(row["attempts"]),
        action_probs=row.get("action_probs"),
    )


class AnswerCache:
    """Stored answers of one model setting (``fingerprint``); ``new`` collects the answers added since."""

    def __init__(
        self,
        fingerprint: str,
        entries: Mapping[str, Mapping[str, Any]] | None = None,
        journal: str | Path | None = None,
    ) -> None:
        self.fingerprint = fingerprint
        self._entries: dict[str, Mapping[str, Any]] = dict(entries or {})
        self.new: list[tuple[str, int, dict[str, Any]]] = []  # (key, trial seed, answer)
        self.journal = None if journal is None else Path(journal)
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._entries)

    def key(self, request: LLMRequest) -> str:
        blob = json.dumps(
            [self.fingerprint, request.system, request.user, list(request.allowed), request.seed],
            separators=(",", ":"),
        )
        return hashlib.sha256(blob.encode()).hexdigest()

    def get(self, key: str) -> CallOutcome | None:
        row = self._entries.get(key)
        if row is None:
            self.misses += 1
            return None
        self.hits += 1
        return outcome_from_dict(row)

    def put(self, key: str, trial_seed: int, outcome: CallOutcome) -> None:
        if not cacheable(outcome) or key in self._entries:
            return
        row = outcome_to_dict(outcome)
        self._entries[key] = row
        self.new.append((key, int(trial_seed), row))
        if self.journal is not None:
            line = json.dumps(
                {"key": key, "fingerprint": self.fingerprint, "trial_seed": int(trial_seed), "answer": row}
            )
            with self.journal.open("a", encoding="utf-8") as out:
                out.write(line + "\n")
                out.flush()
                os.fsync(out.fileno())


def read_journal(path: str | Path) -> list[dict[str, Any]]:
    """The answers a journal holds; a last line cut short by a kill is skipped."""
    rows = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and {"key", "fingerprint", "trial_seed", "answer"} <= set(row):
            rows.append(row)
    return rows
