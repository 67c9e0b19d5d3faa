"""Decision logs as JSON lines: one :class:`DecisionRecord` per line (docs/design.md, "Results").

A log is what :class:`llmforage.policies.replay.ReplayPolicy` reads to repeat a run at zero cost, and what
an analysis reads to study rationales. JSON lines stream, append and diff well, and survive a killed run up
to its last complete line.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

from llmforage.decisions.record import DecisionRecord


def _line(record: DecisionRecord) -> str:
    return json.dumps(record.to_dict(), ensure_ascii=False, allow_nan=False) + "\n"


def save_decision_log(records: Iterable[DecisionRecord], path: str | Path, append: bool = False) -> int:
    """Write records to ``path`` (one JSON object per line); returns how many were written."""
    with DecisionLogWriter(path, append=append) as writer:
        writer.write(records)
    return writer.count


class DecisionLogWriter:
    """A log written as decisions resolve, each batch flushed: a run stopped by Ctrl-C, SIGTERM, its
    circuit breaker or a kill keeps every decision it has already paid for."""

    def __init__(self, path: str | Path, append: bool = False) -> None:
        self.path = Path(path)
        self._out = self.path.open("a" if append else "w", encoding="utf-8")
        self.count = 0

    def write(self, records: Iterable[DecisionRecord]) -> None:
        for record in records:
            self._out.write(_line(record))
            self.count += 1
        self._out.flush()

    def close(self) -> None:
        self._out.close()

    def __enter__(self) -> DecisionLogWriter:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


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
