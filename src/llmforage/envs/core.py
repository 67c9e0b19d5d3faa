"""The engine side of the environments: trials of one Simulation that each present their pending decisions
one at a time (docs/envs.md, "Stepping"; docs/llm-foraging.md, "Three decision points").

A trial pauses at a tick where some of its robots reached a decision point (engine.driver); the
DecisionStream hands those decisions out one by one, in the order ``Simulation.run`` gives them to a
policy (by robot index), and once the last answer of a pause is in it applies them together, as
``Simulation.run`` does, and advances that trial alone to its next pause.  Trials whose pause is not fully
answered stay where they are: ``Simulation.advance`` with a trial's current time as its stop moves nothing
of a trial paused after its tick's logic.

A sub-environment is a row of the Simulation (``DecisionStream.row``).  With ``spares`` the Simulation holds
that many more trials, of the next seeds, advanced to their first decision together with the others: an
autoreset swaps one in, and the ended trial's row becomes a fresh spare that advances in the next engine
call, so a new episode costs no engine call of its own.  Since a trial's evolution never depends on its
batch or on when it is advanced, the spares change nothing but the speed.

Everything per step is vectorised over the rows (no Python objects per decision): the pending decisions
live in padded (row, slot) arrays of features (decisions.features), masks, robot, event, time and the
engine's pheromone pick.  This module needs no gymnasium: the environments in ``vector``, ``single`` and
``pettingzoo`` wrap it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from llmforage.config.models import MAX_SEED, SimConfig, draw_seed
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
#: Spare trials of a vector environment: one per this many sub-environments (at least one); enough that an
#: autoreset rarely finds none ready (episodes of a batch end a few at a time).
ENVS_PER_SPARE = 8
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


def decision_config(config: SimConfig) -> SimConfig:
    """``config`` with LLM-Foraging's three decision points: the starvation event on, p_r off (as
    experiments.runner.prepare_config does for a policy with ``uses_starvation``)."""
    if not isinstance(config, SimConfig):
        raise ValueError(f"config: expected a llmforage.config.SimConfig, got {type(config).__name__}")
    return config.with_starvation(True)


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
    """``n`` sub-environments, each a trial of ``config`` in one Simulation that shows one pending decision
    at a time, and ``spares`` trials waiting at their first decision for an autoreset.

    Sub-environment i is Simulation row ``row[i]``; its current decision is slot ``cursor[row[i]]`` of the
    padded (row, slot) arrays ``obs``, ``mask``, ``robot``, ``event``, ``time``.  ``pending[r]`` is the
    number of decisions of row r's current pause (0 once its trial has ended)."""

    def __init__(
        self,
        config: SimConfig,
        n: int,
        *,
        whitelist: str = "paper",
        masked_action: str = "raise",
        spares: int | None = 0,
        seed: int | None = None,
    ) -> None:
        """``spares=None``: one per ENVS_PER_SPARE sub-environments."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"num_envs = {n!r}; allowed: an integer >= 1")
        if spares is None:
            spares = max(1, int(n) // ENVS_PER_SPARE)
        self.whitelist = check_choice("whitelist", whitelist, WHITELISTS)
        self.masked_action = check_choice("masked_action", masked_action, MASKED_ACTIONS)
        self.config = decision_config(config)
        self.plan = SeedPlan(seed)
        self.n = int(n)
        self.total = self.n + int(spares)
        self.robots = robots = self.config.trial.robots
        self.sim: Simulation | None = None
        shape = (self.total, robots)
        self.obs = np.zeros((*shape, N_FEATURES), dtype=np.float32)
        self.mask = np.zeros((*shape, N_ACTIONS), dtype=bool)
        self.robot = np.zeros(shape, dtype=np.int64)
        self.event = np.zeros(shape, dtype=np.int64)
        self.time = np.zeros(shape, dtype=np.float64)
        self.pick = np.full(shape, -1, dtype=np.int64)
        self.fallback = np.zeros(shape, dtype=np.int64)
        self.answers = np.zeros(shape, dtype=np.int64)
        self.pending = np.zeros(self.total, dtype=np.int64)
        self.cursor = np.zeros(self.total, dtype=np.int64)
        #: the slot of each row's last answer (a trial that ended keeps that decision's rows)
        self.answered = np.zeros(self.total, dtype=np.int64)
        #: decisions answered in each row's current episode
        self.decisions = np.zeros(self.total, dtype=np.int64)
        #: deposits already credited as reward (per row, and per row and robot)
        self.credited = np.zeros(self.total, dtype=np.int64)
        self.credited_robot = np.zeros(shape, dtype=np.int64)
        self.row = np.arange(self.n)
        self._spares: list[int] = []  # spare rows, lowest seed first
        self._ready = np.zeros(self.total, dtype=bool)  # advanced since its trial (re)started
        self._slots = np.arange(robots)
        # where each row's pending decisions came from, for pending_decisions(): a batch and its first row
        self._batches: dict[int, DecisionBatch] = {}
        self._source = np.full(self.total, -1, dtype=np.int64)
        self._first_row = np.zeros(self.total, dtype=np.int64)
        self._batch_count = 0

    # --- starting trials ---------------------------------------------------------------------------
    def start(self, seed: int | None = None) -> None:
        """A fresh Simulation: sub-environment i gets the i-th seed of the plan (the spares' seeds come
        first on an unseeded restart: no episode used them), every trial advanced to its first decision."""
        unused = [] if seed is not None or self.sim is None else self.sim.seeds[self._spares].tolist()
        seeds = unused + self.plan.take(self.total - len(unused), seed)
        self.sim = Simulation([self.config] * self.total, seeds)
        self.row = np.arange(self.n)
        self._spares = list(range(self.n, self.total))
        self._clear(np.arange(self.total))
        self._advance(np.ones(self.total, dtype=bool))
        self._check_started(np.arange(self.total))

    def autoreset(self, ended: np.ndarray) -> None:
        """Sub-environments ``ended`` (bool, (n,)) go on with fresh trials of the next seeds, in order of
        sub-environment: the waiting spares first; the ended rows restart as the newest spares."""
        subs = np.flatnonzero(ended)
        old = self.row[subs]
        self.sim.reset_trials(old, self.plan.take(len(subs)))
        self._clear(old)
        self._spares.extend(old.tolist())
        taken = np.array([self._spares.pop(0) for _ in subs], dtype=np.int64)
        self.row[subs] = taken
        late = taken[~self._ready[taken]]
        if len(late):  # more episodes ended than spares were ready: those start now
            run = np.zeros(self.total, dtype=bool)
            run[late] = True
            self._advance(run)
            self._check_started(late)

    def _clear(self, rows: np.ndarray) -> None:
        for counter in (self.credited, self.credited_robot, self.decisions, self.pending, self.cursor):
            counter[rows] = 0
        self._ready[rows] = False

    def _check_started(self, rows: np.ndarray) -> None:
        empty = rows[self.pending[rows] == 0]
        if len(empty):
            seed = int(self.sim.seeds[int(empty[0])])
            raise ValueError(
                f"trial.duration = {self.config.trial.duration:g} s: the trial of seed {seed} ends before "
                "any robot reaches a decision point; a longer duration gives an episode"
            )

    # --- what each sub-environment shows -------------------------------------------------------------
    def current(self) -> tuple[np.ndarray, np.ndarray]:
        """Each sub-environment's decision as (features (n, 22) float32, mask (n, 5) bool); new arrays."""
        rows = self.row
        cursor = self.cursor[rows]
        return self.obs[rows, cursor], self.mask[rows, cursor]

    def shown(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Robot, event and time of each sub-environment's current decision (new arrays)."""
        rows = self.row
        cursor = self.cursor[rows]
        return self.robot[rows, cursor], self.event[rows, cursor], self.time[rows, cursor]

    def answered_obs(self, subs: np.ndarray) -> np.ndarray:
        """The features of the decisions sub-environments ``subs`` answered last."""
        rows = self.row[subs]
        return self.obs[rows, self.answered[rows]]

    def trial_seeds(self) -> np.ndarray:
        return self.sim.seeds[self.row]

    def deposited(self) -> np.ndarray:
        return self.sim.trials["deposited"][self.row]

    # --- stepping ----------------------------------------------------------------------------------
    def check_actions(self, actions: object, field: str) -> np.ndarray:
        """``actions`` as one int64 action code per sub-environment, or a ValueError naming the field."""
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

    def one_action(self, action: object) -> np.ndarray:
        """One action code (a scalar or shape (1,)) of a one-trial environment, checked."""
        a = np.asarray(action)
        if a.shape not in ((), (1,)):
            raise ValueError(f"action: expected one action code, got shape {a.shape}")
        return self.check_actions(a.reshape(1), "action")

    def answer(self, actions: np.ndarray, field: str = "actions") -> tuple[np.ndarray, np.ndarray]:
        """Each sub-environment's current decision gets ``actions`` (checked int64, one each).  Returns
        (ended, masked_out): the sub-environments whose trial reached its end (no decision left), and
        those whose action the mask ruled out and that took the CPFA's choice (``masked_action=
        "fallback"``).  A refused call changes nothing."""
        rows = self.row
        cursor = self.cursor[rows]
        masked_out = ~self.mask[rows, cursor, actions]
        if masked_out.any():
            if self.masked_action == "raise":
                self._refuse(actions, int(np.flatnonzero(masked_out)[0]), field)
            actions = np.where(masked_out, self.fallback[rows, cursor], actions)
        self.answers[rows, cursor] = actions
        self.answered[rows] = cursor
        cursor += 1
        self.cursor[rows] = cursor
        self.decisions[rows] += 1
        complete = cursor >= self.pending[rows]
        run = ~self._ready  # spares restarted since the last engine call go to their first decision
        if complete.any():
            finished = np.zeros(self.total, dtype=bool)
            finished[rows[complete]] = True
            trial, slot = np.nonzero(finished[:, None] & (self._slots < self.pending[:, None]))
            self.sim.apply_rows(
                trial, self.robot[trial, slot], self.event[trial, slot], self.time[trial, slot],
                self.answers[trial, slot], self.pick[trial, slot],
            )  # fmt: skip
            run |= finished
        if run.any():
            fresh = np.flatnonzero(run & ~self._ready)
            self._advance(run)
            self._check_started(fresh)
        return complete & (self.pending[rows] == 0), masked_out

    def _refuse(self, actions: np.ndarray, i: int, field: str) -> None:
        r = self.row[i]
        c = self.cursor[r]
        allowed = [_ACTION_NAMES[k] for k in np.flatnonzero(self.mask[r, c])]
        a = int(actions[i])
        who = robot_id(int(self.robot[r, c]))
        raise ValueError(
            f"{_at(field, i, self.n)} = {a} ({_ACTION_NAMES[a]}) is masked out: {who}'s "
            f"{Event(int(self.event[r, c])).name} at t = {self.time[r, c]:.1f} s allows "
            f"{', '.join(f'{int(Action[name])} {name}' for name in allowed)} (whitelist {self.whitelist!r})"
        )

    def credit(self) -> tuple[np.ndarray, np.ndarray]:
        """Deposits not yet credited: per sub-environment (n,) and per robot (n, robots); they are now."""
        rows = self.row
        team = self.sim.trials["deposited"][rows]
        own = self.sim.robots["deposits"][rows, : self.robots]
        new_team = team - self.credited[rows]
        new_own = own - self.credited_robot[rows]
        self.credited[rows] = team
        self.credited_robot[rows] = own
        return new_team, new_own

    def _advance(self, run: np.ndarray) -> None:
        """Rows ``run`` go on to their next pause (or end); the others stay at their current tick."""
        sim = self.sim
        until = np.where(run, float(self.config.trial.duration), sim.times)
        batch = sim.advance(until)
        self.pending[run] = 0
        self.cursor[run] = 0
        self._ready[run] = True
        if len(batch) == 0:
            return
        trial = batch.trial
        counts = np.bincount(trial, minlength=self.total)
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
        self._ready[paused] = True
        key = self._batch_count
        self._batch_count += 1
        self._batches[key] = batch
        self._source[paused] = key
        self._first_row[paused] = first[paused]
        if len(self._batches) > 8:
            live = set(np.unique(self._source).tolist())
            self._batches = {k: b for k, b in self._batches.items() if k in live}

    def pending_decisions(self) -> DecisionBatch:
        """Each sub-environment's current decision as one row of a DecisionBatch (row i: sub-environment
        i), as the engine handed it out: a policy of llmforage.policies answers it (an expert for
        imitation, a baseline)."""
        rows = self.row
        if np.any(self.pending[rows] == 0):
            raise ValueError("pending_decisions: some trials have ended and have no decision")
        source = self._source[rows]
        at = self._first_row[rows] + self.cursor[rows]
        columns: dict[str, list[np.ndarray]] = {name: [] for name in _ARRAY_FIELDS}
        order = []
        scalars = {}
        for key in np.unique(source).tolist():
            batch = self._batches[key]
            subs = np.flatnonzero(source == key)
            part = batch.select(at[subs])
            for name in _ARRAY_FIELDS:
                columns[name].append(getattr(part, name))
            order.append(subs)
            scalars = {"t_q": batch.t_q, "check_period": batch.check_period}
        inverse = np.argsort(np.concatenate(order), kind="stable")
        return DecisionBatch(
            **{name: np.concatenate(parts)[inverse] for name, parts in columns.items()}, **scalars
        )


class StreamEnv:
    """What the three environments share: their settings, checked (``reward`` against the class's
    ``REWARDS``), the DecisionStream they step, and its views."""

    REWARDS: tuple[str, ...] = ("team",)
    REWARD_HINT = ""

    def _setup(
        self, config: SimConfig, n: int, seed: int | None, reward: str, whitelist: str, masked_action: str,
        spares: int | None = 0,
    ) -> None:  # fmt: skip
        self.reward = check_choice("reward", reward, self.REWARDS, self.REWARD_HINT)
        self._stream = DecisionStream(
            config, n, whitelist=whitelist, masked_action=masked_action, spares=spares, seed=seed
        )
        self.config = self._stream.config
        self.whitelist = whitelist
        self.masked_action = masked_action
        self.render_mode = None
        self._over = True

    def _require_decision(self) -> None:
        if self._stream.sim is None:
            raise RuntimeError(f"{type(self).__name__}: call reset() first")
        if self._over:
            raise RuntimeError(f"{type(self).__name__}: the trial has ended; call reset()")

    def pending_decisions(self) -> DecisionBatch:
        """The current decision of each sub-environment (of ``agent_selection`` in PettingZoo) as the
        engine's DecisionBatch row, which any policy of llmforage.policies answers
        (``RulesPolicy().decide(env.pending_decisions()).action``)."""
        self._require_decision()
        return self._stream.pending_decisions()

    @property
    def simulation(self) -> Simulation | None:
        """The engine's Simulation of the current trials (read it; do not step it); sub-environment i is
        its row ``trial_rows[i]``."""
        return self._stream.sim

    @property
    def trial_rows(self) -> np.ndarray:
        return self._stream.row.copy()


def _at(field: str, i: int, n: int) -> str:
    return f"{field}[{i}]" if n > 1 or field.endswith("s") else field


__all__ = [
    "ENVS_PER_SPARE",
    "MASKED_ACTIONS",
    "MISSING_EXTRA",
    "DecisionStream",
    "SeedPlan",
    "StreamEnv",
    "check_choice",
    "check_seed",
    "decision_config",
]
