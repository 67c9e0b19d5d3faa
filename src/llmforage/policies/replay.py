"""Replay a recorded decision log: the same run again, decision for decision, at zero cost.

Each decision is looked up by ``(seed, robot, decision_index)`` -- the trial's seed, the robot, and how many
decisions that robot has taken in the run -- which names it independently of how trials were batched. The
recorded action, pheromone slot and wait (simulated seconds, the latency model's value) are handed back
unchanged, so with the engine's determinism per seed (docs/design.md, "Randomness") a replay repeats the
recorded run exactly. Where two recorded trials share a seed (one config grid batched together) the trial
index disambiguates. A request the log cannot answer, or one whose event differs from the recorded one, is
a divergence and fails loudly: a replay that silently improvised would not be a replay.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from llmforage.decisions import DecisionCounter, DecisionRecord, check_batch, load_decision_log
from llmforage.engine.codes import Action, Event
from llmforage.engine.requests import Actions, DecisionBatch


class ReplayMismatchError(KeyError):
    """The run asks for a decision the log does not hold (or holds for another event)."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0])


class ReplayPolicy:
    name = "replay"
    #: LLM-Foraging's starvation event replaces the per-check p_r give-up
    #: (docs/llm-foraging.md, "Three decision points").
    uses_starvation = True

    def __init__(
        self, records: Iterable[DecisionRecord] | str | Path, time_tolerance: float | None = 1e-6
    ) -> None:
        """``records`` or the path of a JSON-lines decision log; ``time_tolerance`` (s) also checks that each
        request comes at its recorded simulated time (None: do not check)."""
        if isinstance(records, str | Path):
            records = load_decision_log(records)
        self._log: dict[tuple[int, int, int], dict[int, DecisionRecord]] = defaultdict(dict)
        for record in records:
            self._log[record.key][record.trial] = record
        self.time_tolerance = time_tolerance
        self._counter = DecisionCounter()
        self.replayed: list[DecisionRecord] = []

    def __len__(self) -> int:
        return sum(len(by_trial) for by_trial in self._log.values())

    def reset(self) -> None:
        self._counter.reset()

    def lookup(self, seed: int, robot: int, decision_index: int, trial: int) -> DecisionRecord:
        by_trial = self._log.get((seed, robot, decision_index))
        if not by_trial:
            raise ReplayMismatchError(
                f"decision log has no decision {decision_index} of robot {robot} in the trial with seed "
                f"{seed} (trial {trial}); the run diverged from the recording, or the log is of another run"
            )
        if len(by_trial) == 1:
            return next(iter(by_trial.values()))
        if trial in by_trial:
            return by_trial[trial]
        raise ReplayMismatchError(
            f"seed {seed} was recorded in trials {sorted(by_trial)} and this request comes from trial "
            f"{trial}; batch the replay's trials as in the recording"
        )

    def decide(self, batch: DecisionBatch) -> Actions:
        check_batch(batch)
        indices = self._counter.assign(batch)
        action = np.empty(len(batch), dtype=np.int8)
        pheromone = np.empty(len(batch), dtype=np.int64)
        wait = np.empty(len(batch), dtype=np.float64)
        rows = zip(
            batch.trial.tolist(),
            batch.robot.tolist(),
            batch.seeds.tolist(),
            batch.event.tolist(),
            batch.time.tolist(),
            indices,
            strict=True,
        )
        for row, (trial, robot, seed, event, time, index) in enumerate(rows):
            record = self.lookup(seed, robot, index, trial)
            if record.event != Event(event).name:
                raise ReplayMismatchError(
                    f"robot {robot} (seed {seed}) decision {index}: the run asks {Event(event).name}, "
                    f"the log holds {record.event}"
                )
            if self.time_tolerance is not None and abs(record.sim_time - time) > self.time_tolerance:
                raise ReplayMismatchError(
                    f"robot {robot} (seed {seed}) decision {index}: the run asks at t = {time:.6f} s, "
                    f"the log holds t = {record.sim_time:.6f} s"
                )
            action[row] = int(Action[record.action])
            pheromone[row] = record.pheromone
            wait[row] = record.wait_s
            self.replayed.append(record)
        return Actions(action=action, pheromone=pheromone, latency=wait)


def from_spec(settings: dict, **_context) -> ReplayPolicy:
    """A replay from a spec's settings: ``records`` (decision records) or ``log`` (a decision log's path),
    and optionally ``time_tolerance``."""
    settings = dict(settings)
    records = settings.pop("records", None)
    if records is None:
        records = settings.pop("log")
    return ReplayPolicy(records, **settings)
