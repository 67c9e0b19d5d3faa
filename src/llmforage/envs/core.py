"""The engine side of the environments: trials of one Simulation that each present their pending decisions
one at a time (docs/envs.md, "Stepping"; the decision points of docs/llm-foraging.md, "Three decision
points").

A trial pauses at a tick where some of its robots reached a decision point (engine.driver); the
DecisionStream hands those decisions out one by one, in the order ``Simulation.run`` gives them to a
policy (by robot index), and once the last answer of a pause is in it applies them together, as
``Simulation.run`` does, and advances that trial alone to its next pause.  Trials whose pause is not fully
answered stay where they are: ``Simulation.advance`` with a trial's current time as its stop moves nothing
of a trial paused after its tick's logic.

Everything per step is vectorised over the trials (no Python objects per decision): the pending decisions
live in padded (trial, slot) arrays of features (decisions.features), masks, robot, event, time and the
engine's pheromone pick.  This module needs no gymnasium: the environments in ``vector``, ``single`` and
``pettingzoo`` wrap it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from llmforage.config.models import DecisionConfig, SimConfig
from llmforage.decisions.fallback import fallback_actions
from llmforage.decisions.features import N_ACTIONS, N_FEATURES, action_masks, feature_matrix
from llmforage.decisions.observation import WHITELISTS, robot_id
from llmforage.engine.codes import Action, Event
from llmforage.engine.requests import DecisionBatch
from llmforage.engine.sim import Simulation

#: What happens to an action the pending decision's mask rules out: ``raise`` a ValueError naming it and
#: the allowed ones, or carry out the CPFA's parameter-driven choice instead (``fallback``: LLM-Foraging's
#: rule for an answer outside the whitelist, docs/llm-foraging.md, "Fallback"), flagged in the infos.
MASKED_ACTIONS = ("raise", "fallback")
#: Trial seeds stay within [0, MAX_SEED] (as experiments.runner's; stored as 64-bit integers).
MAX_SEED = 2**62
#: The message every environment module raises when gymnasium or pettingzoo is missing.
MISSING_EXTRA = "llmforage.envs needs gymnasium and pettingzoo: pip install 'llmforage[env]'"

_ARRAY_FIELDS = tuple(f.name for f in dataclasses.fields(DecisionBatch) if f.default is dataclasses.MISSING)
_ACTION_NAMES = tuple(a.name for a in Action)


def check_choice(field: str, value: str, allowed: tuple[str, ...], hint: str = "") -> str:
    """``value`` if it is one of ``allowed``; else a ValueError naming the field and the allowed values."""
    if value not in allowed:
        raise ValueError(f"{field} = {value!r}; allowed: {', '.join(allowed)}{hint}")
    return value


def check_seed(field: str, seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= int(seed) <= MAX_SEED:
        raise ValueError(f"{field} = {seed!r}; allowed: an integer in [0, 2**62]")
    return int(seed)


def draw_seed() -> int:
    """A base seed from fresh entropy (an unseeded environment records the seeds it drew)."""
    return int(np.random.SeedSequence().entropy % MAX_SEED)


def decision_config(config: SimConfig) -> SimConfig:
    """``config`` with LLM-Foraging's three decision points: the starvation event on, p_r off (as
    experiments.runner.prepare_config does for a policy with ``uses_starvation``)."""
    if not isinstance(config, SimConfig):
        raise ValueError(f"config: expected a llmforage.config.SimConfig, got {type(config).__name__}")
    if config.decisions.starvation:
        return config
    dec = DecisionConfig(**{**config.decisions.model_dump(), "starvation": True})
    return config.model_copy(update={"decisions": dec})


class SeedPlan:
    """Trial seeds in order: a reset with seed s gives its trials s, s + 1, ...; every later trial (an
    autoreset, an unseeded reset) takes the next unused one, so no two episodes share a seed."""

    def __init__(self, seed: int | None) -> None:
        self.default = None if seed is None else check_seed("seed", seed)
        self.next: int | None = None

    def take(self, count: int, seed: int | None = None) -> list[int]:
        if seed is not None:
            self.next = check_seed("seed", seed)
        elif self.next is None:
            self.next = self.default if self.default is not None else draw_seed()
        if self.next + count - 1 > MAX_SEED:
            raise ValueError(f"seed: trial seeds would pass 2**62 (next {self.next}, {count} more)")
        seeds = list(range(self.next, self.next + count))
        self.next += count
        return seeds


class DecisionStream:
    """``n`` trials of ``config`` in one Simulation; each presents one pending decision at a time.

    After :meth:`start` (or :meth:`restart` of some trials), row i's current decision is slot
    ``cursor[i]`` of the padded arrays (``obs``, ``mask``, ``robot``, ``event``, ``time``); :meth:`answer`
    takes one action per trial.  ``pending[i]`` is the number of decisions of trial i's current pause (0
    once the trial has ended)."""

    def __init__(self, config: SimConfig, n: int, whitelist: str = "paper", masked_action: str = "raise"):
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"num_envs = {n!r}; allowed: an integer >= 1")
        self.whitelist = check_choice("whitelist", whitelist, WHITELISTS)
        self.masked_action = check_choice("masked_action", masked_action, MASKED_ACTIONS)
        self.config = decision_config(config)
        self.n = int(n)
        robots = self.config.trial.robots
        self.robots = robots
        self.sim: Simulation | None = None
        shape = (self.n, robots)
        self.obs = np.zeros((*shape, N_FEATURES), dtype=np.float32)
        self.mask = np.zeros((*shape, N_ACTIONS), dtype=bool)
        self.robot = np.zeros(shape, dtype=np.int64)
        self.event = np.zeros(shape, dtype=np.int64)
        self.time = np.zeros(shape, dtype=np.float64)
        self.pick = np.full(shape, -1, dtype=np.int64)
        self.fallback = np.zeros(shape, dtype=np.int64)
        self.answers = np.zeros(shape, dtype=np.int64)
        #: the slot each trial's last answer went to (a trial that ended keeps that decision's rows)
        self.answered = np.zeros(self.n, dtype=np.int64)
        self.pending = np.zeros(self.n, dtype=np.int64)
        self.cursor = np.zeros(self.n, dtype=np.int64)
        #: decisions answered in each trial's current episode
        self.decisions = np.zeros(self.n, dtype=np.int64)
        #: deposits already credited as reward (trial, and per robot)
        self.credited = np.zeros(self.n, dtype=np.int64)
        self.credited_robot = np.zeros(shape, dtype=np.int64)
        self._rows = np.arange(self.n)
        self._slots = np.arange(robots)
        # where each trial's pending rows came from, for pending_decisions(): a batch and its first row
        self._batches: dict[int, DecisionBatch] = {}
        self._source = np.full(self.n, -1, dtype=np.int64)
        self._first_row = np.zeros(self.n, dtype=np.int64)
        self._batch_count = 0

    # --- starting trials ---------------------------------------------------------------------------
    def start(self, seeds: list[int]) -> None:
        """A fresh Simulation of ``n`` trials with these seeds, each advanced to its first decision."""
        self.sim = Simulation([self.config] * self.n, list(seeds))
        self.credited[:] = 0
        self.credited_robot[:] = 0
        self.decisions[:] = 0
        self._advance(np.ones(self.n, dtype=bool))
        self._check_started(self._rows)

    def restart(self, rows: np.ndarray, seeds: list[int]) -> None:
        """Trials ``rows`` start again as the trials of ``seeds`` (Simulation.reset_trials); the others
        stay where they are."""
        self.sim.reset_trials(rows, seeds)
        self.credited[rows] = 0
        self.credited_robot[rows] = 0
        self.decisions[rows] = 0
        run = np.zeros(self.n, dtype=bool)
        run[rows] = True
        self._advance(run)
        self._check_started(rows)

    def _check_started(self, rows: np.ndarray) -> None:
        empty = rows[self.pending[rows] == 0]
        if len(empty):
            seed = int(self.sim.trial_seeds[int(empty[0])].seed)
            raise ValueError(
                f"trial.duration = {self.config.trial.duration:g} s: the trial of seed {seed} ends before "
                "any robot reaches a decision point; a longer duration gives an episode"
            )

    # --- stepping ----------------------------------------------------------------------------------
    def seeds(self) -> np.ndarray:
        return np.array([s.seed for s in self.sim.trial_seeds], dtype=np.int64)

    def current(self) -> tuple[np.ndarray, np.ndarray]:
        """Each trial's current decision as (features (n, 22) float32, mask (n, 5) bool); fresh arrays."""
        return self.obs[self._rows, self.cursor], self.mask[self._rows, self.cursor]

    def check_actions(self, actions: object, field: str) -> np.ndarray:
        """``actions`` as one int64 action code per trial, or a ValueError naming the field."""
        a = np.asarray(actions)
        if a.shape != (self.n,):
            raise ValueError(
                f"{field}: expected shape ({self.n},), one action code per sub-environment; got {a.shape}"
            )
        if a.dtype.kind not in "iu":
            raise ValueError(
                f"{field}: expected integer action codes 0..{N_ACTIONS - 1}, got dtype {a.dtype}"
            )
        bad = (a < 0) | (a >= N_ACTIONS)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"{_at(field, i, self.n)} = {int(a[i])}: not an action code; allowed: "
                + ", ".join(f"{k} {name}" for k, name in enumerate(_ACTION_NAMES))
            )
        return a.astype(np.int64, copy=False)

    def answer(self, actions: np.ndarray, field: str = "actions") -> tuple[np.ndarray, np.ndarray]:
        """Each trial's current decision gets ``actions`` (checked int64, one per trial).  Returns
        (ended, masked_out): the trials that reached their end (no decision left), and those whose
        action the mask ruled out and that took the CPFA fallback (``masked_action="fallback"``)."""
        rows, cursor = self._rows, self.cursor
        allowed = self.mask[rows, cursor, actions]
        masked_out = ~allowed
        if masked_out.any():
            if self.masked_action == "raise":
                self._refuse(actions, int(np.flatnonzero(masked_out)[0]), field)
            actions = np.where(masked_out, self.fallback[rows, cursor], actions)
        self.answers[rows, cursor] = actions
        self.answered[:] = cursor
        cursor += 1
        self.decisions += 1
        complete = cursor >= self.pending
        if complete.any():
            trial, slot = np.nonzero(complete[:, None] & (self._slots < self.pending[:, None]))
            self.sim.apply_rows(
                trial, self.robot[trial, slot], self.event[trial, slot], self.time[trial, slot],
                self.answers[trial, slot], self.pick[trial, slot],
            )  # fmt: skip
            self._advance(complete)
        return complete & (self.pending == 0), masked_out

    def _refuse(self, actions: np.ndarray, i: int, field: str) -> None:
        c = self.cursor[i]
        allowed = [_ACTION_NAMES[k] for k in np.flatnonzero(self.mask[i, c])]
        a = int(actions[i])
        who = robot_id(int(self.robot[i, c]))
        raise ValueError(
            f"{_at(field, i, self.n)} = {a} ({_ACTION_NAMES[a]}) is masked out: {who}'s "
            f"{Event(int(self.event[i, c])).name} at t = {self.time[i, c]:.1f} s allows "
            f"{', '.join(f'{int(Action[name])} {name}' for name in allowed)} (whitelist {self.whitelist!r})"
        )

    def credit(self) -> tuple[np.ndarray, np.ndarray]:
        """Deposits not yet credited: per trial (n,) and per robot (n, robots); they are now."""
        trials = self.sim.trials["deposited"]
        robots = self.sim.robots["deposits"][:, : self.robots]
        team = trials - self.credited
        own = robots - self.credited_robot
        self.credited[:] = trials
        self.credited_robot[:] = robots
        return team, own

    def _advance(self, run: np.ndarray) -> None:
        """Trials ``run`` go on to their next pause (or end); the others stay at their current tick."""
        sim = self.sim
        until = np.where(run, float(self.config.trial.duration), sim.times)
        batch = sim.advance(until)
        self.pending[run] = 0
        self.cursor[run] = 0
        if len(batch) == 0:
            return
        trial = batch.trial
        counts = np.bincount(trial, minlength=self.n)
        first = np.cumsum(counts) - counts
        slot = np.arange(len(batch)) - first[trial]
        self.obs[trial, slot] = feature_matrix(batch)
        self.mask[trial, slot] = action_masks(batch, self.whitelist)
        self.robot[trial, slot] = batch.robot
        self.event[trial, slot] = batch.event
        self.time[trial, slot] = batch.time
        self.pick[trial, slot] = batch.pheromone_pick
        if self.masked_action == "fallback":
            self.fallback[trial, slot] = fallback_actions(batch).action
        paused = counts > 0
        self.pending[paused] = counts[paused]
        key = self._batch_count
        self._batch_count += 1
        self._batches[key] = batch
        self._source[paused] = key
        self._first_row[paused] = first[paused]
        if len(self._batches) > 4:
            live = set(np.unique(self._source).tolist())
            self._batches = {k: b for k, b in self._batches.items() if k in live}

    def pending_decisions(self) -> DecisionBatch:
        """Each trial's current decision as one row of a DecisionBatch (row i: trial i), what the engine
        handed out: a policy of llmforage.policies answers it (an expert for imitation, a baseline)."""
        if np.any(self.pending == 0):
            raise ValueError("pending_decisions: some trials have ended and have no decision")
        columns: dict[str, list[np.ndarray]] = {name: [] for name in _ARRAY_FIELDS}
        order = []
        scalars = {}
        for key in np.unique(self._source).tolist():
            batch = self._batches[key]
            rows = np.flatnonzero(self._source == key)
            part = batch.select(self._first_row[rows] + self.cursor[rows])
            for name in _ARRAY_FIELDS:
                columns[name].append(getattr(part, name))
            order.append(rows)
            scalars = {"t_q": batch.t_q, "check_period": batch.check_period}
        inverse = np.argsort(np.concatenate(order), kind="stable")
        return DecisionBatch(
            **{name: np.concatenate(parts)[inverse] for name, parts in columns.items()}, **scalars
        )


def _at(field: str, i: int, n: int) -> str:
    return f"{field}[{i}]" if n > 1 or field.endswith("s") else field


__all__ = [
    "MASKED_ACTIONS",
    "MAX_SEED",
    "MISSING_EXTRA",
    "DecisionStream",
    "SeedPlan",
    "check_choice",
    "check_seed",
    "decision_config",
    "draw_seed",
]
