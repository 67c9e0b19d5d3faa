"""One row per decision, as the results store keeps it (docs/design.md, "Results": the decisions table).

A :class:`DecisionRecord` holds what was asked (prompt version and user text), what came back (raw answer,
action, rationale), whether and why the CPFA fallback was used, whether the action was infeasible, and what
it cost (latency, tokens). It is also the unit of a replayable decision log (:mod:`llmforage.decisions.log`):
``(seed, robot, decision_index)`` names a decision independently of how trials were batched, and
``wait_s``/``pheromone`` are exactly what the policy handed the engine, so replaying a log repeats a run.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, asdict, dataclass, fields
from typing import Any

import numpy as np

from llmforage.engine.requests import DecisionBatch


@dataclass(frozen=True)
class DecisionRecord:
    trial: int  # index of the trial in its engine batch
    robot: int
    seed: int  # the trial's seed
    decision_index: int  # 0, 1, 2, ... per robot and trial, in simulated-time order
    sim_time: float  # simulated seconds when the request was made
    event: str  # Event name
    robot_id: str
    prompt_version: str  # SYSTEM_PROMPT_VERSION of the system text the model saw
    prompt: str  # the user message (the observation's JSON)
    raw_answer: str | None  # the model's text; None when no answer came (timeout, transport)
    action: str  # Action name handed to the engine (the fallback's when fallback is set)
    rationale: str
    fallback: str | None  # FallbackReason value, or None when the model's answer was used
    infeasible: bool  # allowed but not executable; the engine degrades it to UNINFORMED_SEARCH
    latency_s: float  # wall-clock seconds of the call (until the answer or the failure)
    wait_s: float  # simulated seconds the robot stood still (the latency model's value)
    pheromone: int  # pheromone slot handed to the engine (-1 = the engine's roulette pick)
    tokens_in: int
    tokens_out: int
    backend: str
    model: str
    error: str | None = None  # the failure's message when fallback is set
    cached: bool = False  # the answer came from the answer cache (no call was made)
    # the nest the robot served where its observation named one (several nests, docs/mpfa.md); None with the
    # one nest at the origin, whose records keep the form of before (to_dict leaves the field out)
    nest: int | None = None

    def to_dict(self) -> dict[str, Any]:
        row = asdict(self)
        if row["nest"] is None:
            del row["nest"]
        return row

    @classmethod
    def from_dict(cls, row: dict[str, Any]) -> DecisionRecord:
        """A record from its JSON form, every field checked (a log is input: a replay hands its actions and
        waits to the engine), so a bad one fails here with the field's name and allowed values."""
        if not isinstance(row, dict):
            raise ValueError(f"a decision record is a JSON object, not {type(row).__name__}")
        names = {f.name for f in fields(cls)}
        unknown = set(row) - names
        if unknown:
            raise ValueError(f"decision record has unknown fields {sorted(unknown)}")
        required = {f.name for f in fields(cls) if f.default is MISSING}
        missing = required - set(row)
        if missing:
            raise ValueError(f"decision record lacks fields {sorted(missing)}")
        for name, value in row.items():
            _check_field(name, value)
        return cls(**row)

    @property
    def key(self) -> tuple[int, int, int]:
        return (self.seed, self.robot, self.decision_index)


_COUNTS = {"trial": 0, "robot": 0, "decision_index": 0, "pheromone": -1, "tokens_in": 0, "tokens_out": 0}
_SECONDS = ("sim_time", "latency_s", "wait_s")
_TEXTS = ("robot_id", "prompt_version", "prompt", "rationale", "backend", "model")
_OPTIONAL_TEXTS = ("raw_answer", "error")
_FLAGS = ("infeasible", "cached")
_OPTIONAL_COUNTS = ("nest",)


def _check_field(name: str, value: Any) -> None:
    from llmforage.decisions.fallback import FallbackReason
    from llmforage.engine.codes import Action, Event

    def bad(allowed: str) -> ValueError:
        return ValueError(f"{name} = {value!r}; allowed {allowed}")

    is_int = isinstance(value, int) and not isinstance(value, bool)
    if name in _COUNTS:
        if not is_int or value < _COUNTS[name]:
            raise bad(f"an integer >= {_COUNTS[name]}")
    elif name == "seed":
        if not is_int or not 0 <= value < 2**63:
            raise bad("an integer in [0, 2^63)")
    elif name in _SECONDS:
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if not number or not math.isfinite(value) or value < 0:
            raise bad("a finite number of seconds >= 0")
    elif name == "event":
        if value not in Event.__members__:
            raise bad(f"one of {', '.join(Event.__members__)}")
    elif name == "action":
        if value not in Action.__members__:
            raise bad(f"one of {', '.join(Action.__members__)}")
    elif name == "fallback":
        if value is not None and value not in {r.value for r in FallbackReason}:
            raise bad(f"null or one of {', '.join(r.value for r in FallbackReason)}")
    elif name in _TEXTS:
        if not isinstance(value, str):
            raise bad("a string")
    elif name in _OPTIONAL_COUNTS:
        if value is not None and (not is_int or value < 0):
            raise bad("null or an integer >= 0")
    elif name in _OPTIONAL_TEXTS:
        if value is not None and not isinstance(value, str):
            raise bad("null or a string")
    elif name in _FLAGS and not isinstance(value, bool):
        raise bad("true or false")


def decision_seed(seed: int, robot: int, decision_index: int) -> int:
    """A 31-bit sampling seed for one LLM call, a pure function of (trial seed, robot, decision index).

    SeedSequence mixes the three integers so neighbouring robots or decisions get unrelated streams, and the
    same run samples the same answers whatever else is in the batch or however calls interleave.
    """
    entropy = [int(seed) & 0xFFFFFFFFFFFFFFFF, int(robot), int(decision_index)]
    return int(np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint32)[0]) & 0x7FFFFFFF


class DecisionCounter:
    """Numbers each robot's decisions 0, 1, 2, ... within a run.

    A policy object may serve several engine runs in turn (a sweep, a GA). Simulated time only moves forward
    within a run, so a request earlier than the same robot's previous one means a new run began; its count
    starts over. ``reset()`` does that explicitly.
    """

    def __init__(self) -> None:
        self._next: dict[tuple[int, int, int], int] = {}
        self._last_time: dict[tuple[int, int, int], float] = {}

    def reset(self) -> None:
        self._next.clear()
        self._last_time.clear()

    def assign(self, batch: DecisionBatch) -> list[int]:
        """The decision index of every row of ``batch`` (rows of one robot are numbered in row order)."""
        indices = []
        for trial, robot, seed, time in zip(
            batch.trial.tolist(), batch.robot.tolist(), batch.seeds.tolist(), batch.time.tolist(), strict=True
        ):
            key = (seed, trial, robot)
            if key in self._last_time and time < self._last_time[key]:
                self._next[key] = 0
            index = self._next.get(key, 0)
            self._next[key] = index + 1
            self._last_time[key] = time
            indices.append(index)
        return indices
