"""Decision requests and actions: the engine's first-class interface to policies (docs/design.md, "The one
loop").

``Simulation.advance`` returns a :class:`DecisionBatch` of robots that reached a decision point; a policy
returns :class:`Actions` for (a subset of) them and ``Simulation.apply`` carries them out. Everything a
policy may look at is a robot's *local* state plus the pheromone list kept at the nest (CPFA's only shared
medium), snapshotted here so a policy never reads engine internals.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from llmforage.engine.codes import ALLOWED, Action, Event

#: ``ALLOWED`` as a table: ``ALLOWED_TABLE[event, action]`` is True where the event's whitelist has the
#: action (a batch's answers are checked, or its masks made, in one lookup).  Read-only.
ALLOWED_TABLE = np.zeros((len(Event), len(Action)), dtype=bool)
for _event, _actions in ALLOWED.items():
    ALLOWED_TABLE[int(_event), [int(a) for a in _actions]] = True
ALLOWED_TABLE.flags.writeable = False


@dataclass(frozen=True)
class DecisionBatch:
    """K pending decisions, one row each; all arrays have length K (``uniforms`` is K x 3).

    ``uniforms`` are three U(0,1) draws from the requesting robot's own random stream, taken when the
    request was made, so a stochastic policy (the CPFA cascade, a fallback) stays deterministic per trial
    and independent of what else is in the batch.  ``pheromone_pick`` is the pheromone slot a CPFA roulette
    wheel chooses with ``uniforms[:, 2]`` (-1 when the trial has none).
    """

    trial: np.ndarray  # int64, index of the trial in the batch
    robot: np.ndarray  # int64, index of the robot in its trial
    event: np.ndarray  # int8, Event codes
    time: np.ndarray  # float64, simulated seconds when the request was made
    x: np.ndarray  # float64, robot position (m)
    y: np.ndarray
    heading: np.ndarray  # float64, radians
    carrying: np.ndarray  # bool, still holding a resource (never true at the nest events)
    fidelity: np.ndarray  # bool, the fidelity flag f (set on pickup, cleared on give-up)
    has_site: np.ndarray  # bool, a last pickup location l_f is remembered
    site_x: np.ndarray  # float64, l_f (nan when none)
    site_y: np.ndarray
    density: np.ndarray  # int64, c = 1 + items near the last pickup (0 when none yet)
    since_pickup: np.ndarray  # float64, seconds since the last pickup (time since start when none)
    search_elapsed: np.ndarray  # float64, unsuccessful search time of the current search (starvation)
    starvation_count: np.ndarray  # int64, starvation decisions already taken in this search
    deposited_by_robot: np.ndarray  # int64, resources this robot has deposited so far
    pheromone_count: np.ndarray  # int64, active pheromones at the nest of this trial
    pheromone_nearest: np.ndarray  # float64, distance robot -> nearest pheromone waypoint (nan if none)
    pheromone_strongest: np.ndarray  # float64, largest current weight (0 if none)
    pheromone_strongest_x: np.ndarray  # float64, position of the strongest waypoint (nan if none)
    pheromone_strongest_y: np.ndarray
    pheromone_pick: np.ndarray  # int64, roulette-wheel slot (-1 if none)
    uniforms: np.ndarray  # float64, K x 3
    p_r: np.ndarray  # float64, the trial's p_r (fallback for starvation needs it)
    lambda_sf: np.ndarray  # float64, the trial's lambda_sf (the cascade needs it)
    seeds: np.ndarray  # int64, the trial's seed (for per-trial logs and LLM sampling seeds)
    t_q: float = 30.0  # starvation re-evaluation period, seconds
    check_period: float = 0.5  # CPFA decision cadence, seconds
    # several nests (docs/mpfa.md): the nest the robot serves, where it is now, and how many the trial has;
    # the pheromone fields above are that nest's list.  Left out: every robot serves nest 0 at the origin.
    nest: np.ndarray = field(default=None)  # int64
    nest_x: np.ndarray = field(default=None)  # float64, m
    nest_y: np.ndarray = field(default=None)
    n_nests: np.ndarray = field(default=None)  # int64, nests of the robot's trial

    def __post_init__(self) -> None:
        k = self.trial.shape[0]
        for name, dtype, value in (("nest", np.int64, 0), ("nest_x", np.float64, 0.0),
                                   ("nest_y", np.float64, 0.0), ("n_nests", np.int64, 1)):  # fmt: skip
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.full(k, value, dtype=dtype))

    def __len__(self) -> int:
        return int(self.trial.shape[0])

    def select(self, mask: np.ndarray) -> DecisionBatch:
        """The rows where ``mask`` is true (or the rows at the given indices)."""
        kwargs = {}
        for name, value in self.__dict__.items():
            kwargs[name] = value[mask] if isinstance(value, np.ndarray) else value
        return DecisionBatch(**kwargs)

    @property
    def events(self) -> list[Event]:
        return [Event(int(e)) for e in self.event]


@dataclass(frozen=True)
class Actions:
    """The answers for a DecisionBatch, row for row.

    ``pheromone`` is the pheromone slot to follow for FOLLOW_PHEROMONE (-1: the engine's roulette pick for
    that request).  ``latency`` is how many simulated seconds the robot stands still before acting (the
    latency model of docs/llm-foraging.md; 0 for the CPFA cascade).
    """

    action: np.ndarray  # int8, Action codes
    pheromone: np.ndarray = field(default=None)  # int64
    latency: np.ndarray = field(default=None)  # float64

    def __post_init__(self) -> None:
        k = self.action.shape[0]
        object.__setattr__(self, "action", np.asarray(self.action, dtype=np.int8))
        if self.pheromone is None:
            object.__setattr__(self, "pheromone", np.full(k, -1, dtype=np.int64))
        if self.latency is None:
            object.__setattr__(self, "latency", np.zeros(k, dtype=np.float64))
        if self.pheromone.shape[0] != k or self.latency.shape[0] != k:
            raise ValueError("Actions: action, pheromone and latency must have the same length")

    @classmethod
    def of(cls, actions: list[Action] | np.ndarray, latency: np.ndarray | None = None) -> Actions:
        arr = np.asarray([int(a) for a in actions], dtype=np.int8)
        return cls(action=arr, latency=None if latency is None else np.asarray(latency, dtype=np.float64))
