"""Decision logs as JSON lines: one :class:`DecisionRecord` per line (design.md, "Results").

A log is what :class:`llmforage.policies.replay.ReplayPolicy` reads to repeat a run at zero cost, and what
an analysis reads to study rationales. JSON lines stream, append and diff well, and survive a killed run up
to its last complete line.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

from llmforage.decisions.record import DecisionRecord


def save_decision_log(records: Iterable[DecisionRecord], path: str | Path, append: bool = False) -> int:
    """Write records to ``path`` (one JSON object per line); returns how many were written."""
    count = 0
    with Path(path).open("a" if append else "w", encoding="utf-8") as out:
        for record in records:
            out.write(json.dumps(record.to_dict(), ensure_ascii=False, allow_nan=False) + "\n")
            count += 1
    return count


def load_decision_log(path: str | Path) -> list[DecisionRecord]:
    """Read a log written by :func:`save_decision_log`; a bad line fails with its line number."""
    records = []
    with Path(path).open(encoding="utf-8") as lines:
        for number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                records.append(DecisionRecord.from_dict(json.loads(line)))
            except (ValueError, TypeError) as error:
                raise ValueError(f"{path}:{number}: not a decision record ({error})") from None
    return records
