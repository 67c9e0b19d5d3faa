"""The circuit breaker: a run whose calls stop getting answers stops, instead of being reported as LLM.

docs/llm-foraging.md, "Fallback": a call that times out or fails in transport falls back to the CPFA
choice, and the controller never stalls.  That is right for the odd failure, and wrong for a server that died:
every decision would then be the CPFA's and the run's numbers CPFA numbers under the name LLM-Foraging.  The
breaker keeps the outcomes of the last ``window`` calls and opens -- raising
:class:`~llmforage.llm.base.CircuitOpenError` -- when more than ``max_failure_rate`` of them got no answer
from the model at all (timeout, transport, backend_error).  Answers the model did give, even unusable ones
(parse, not_allowed), never count: they are the model's own.  ``max_failure_rate = 1`` turns it off.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Iterable

from llmforage.decisions.fallback import NO_ANSWER_REASONS, FallbackReason
from llmforage.llm.base import CircuitOpenError

DEFAULT_MAX_FAILURE_RATE = 0.5
DEFAULT_WINDOW = 20


class CircuitBreaker:
    def __init__(self, max_failure_rate: float = DEFAULT_MAX_FAILURE_RATE, window: int = DEFAULT_WINDOW):
        if not 0.0 <= max_failure_rate <= 1.0:
            raise ValueError(f"max_failure_rate = {max_failure_rate!r}; allowed [0, 1] (1: never stop)")
        if not 1 <= window <= 100_000:
            raise ValueError(f"window = {window!r}; allowed [1, 100000] calls")
        self.max_failure_rate = float(max_failure_rate)
        self.window = int(window)
        self._recent: deque[FallbackReason | None] = deque(maxlen=self.window)
        self.opened: str | None = None  # the message, once open

    def describe(self) -> str:
        if self.max_failure_rate >= 1.0:
            return "circuit breaker off (max failure rate 1)"
        return (
            f"stops the run when more than {100 * self.max_failure_rate:g}% of the last {self.window} calls "
            "get no answer (timeout, transport, backend_error)"
        )

    def record(self, reasons: Iterable[FallbackReason | None]) -> None:
        """Add calls' outcomes (None: answered); raise CircuitOpenError when the breaker opens."""
        for reason in reasons:
            self._recent.append(reason)
            if len(self._recent) < self.window or self.max_failure_rate >= 1.0:
                continue
            failed = [r for r in self._recent if r in NO_ANSWER_REASONS]
            if len(failed) > self.max_failure_rate * self.window:
                counts = Counter(r.value for r in failed)
                self.opened = (
                    f"circuit breaker: {len(failed)} of the last {self.window} LLM calls got no answer "
                    f"({', '.join(f'{k} {v}' for k, v in sorted(counts.items()))}), more than the allowed "
                    f"{100 * self.max_failure_rate:g}%; the run stops rather than report CPFA fallbacks as "
                    "LLM decisions (--max-failure-rate 1 turns this off)"
                )
                raise CircuitOpenError(self.opened)
