"""The batched simulation: many CPFA trials at once, with decision points as the interface (design.md).

    sim = Simulation(configs, seeds)
    while not sim.done:
        batch = sim.advance()
        if len(batch):
            sim.apply(batch, policy.decide(batch))
    results = sim.results()

One seed per trial drives everything: ``numpy.random.SeedSequence(seed)`` spawns the children for the
layout, for each robot's motion/decision stream, and for LLM sampling (``TrialSeeds``).  An unseeded trial
draws a seed from fresh entropy and records it (Gymnasium's seeding rule).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from llmforage.config.models import SimConfig
from llmforage.engine import kernels as K
from llmforage.engine.codes import ALLOWED, Action, Event
from llmforage.engine.requests import Actions, DecisionBatch
from llmforage.engine.trajectory import Trajectory
from llmforage.world.layout import Arena, LayoutError, place_resources, start_poses

#: Batches at least this large step their trials in parallel (numba prange); smaller ones run serially,
#: since a parallel call costs a thread-pool wake-up that a small batch does not repay.
PARALLEL_MIN_TRIALS = 8

_ALLOWED_TABLE = np.zeros((len(Event), len(Action)), dtype=bool)
for _event, _actions in ALLOWED.items():
    for _action in _actions:
        _ALLOWED_TABLE[int(_event), int(_action)] = True


@dataclass(frozen=True)
class TrialSeeds:
    """The per-trial seed and its SeedSequence children (layout, robots, llm)."""

    seed: int
    layout: np.random.SeedSequence
    robots: np.random.SeedSequence
    llm: np.random.SeedSequence

    @classmethod
    def from_seed(cls, seed: int | None) -> TrialSeeds:
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**63))
        layout, robots, llm = np.random.SeedSequence(int(seed)).spawn(3)
        return cls(seed=int(seed), layout=layout, robots=robots, llm=llm)

    def robot_states(self, n: int) -> np.ndarray:
        # Children built from explicit spawn keys, not robots.spawn(), which advances a counter and would
        # hand out different streams on a second call.
        children = (
            np.random.SeedSequence(self.robots.entropy, spawn_key=(*self.robots.spawn_key, i))
            for i in range(n)
        )
        return np.array([c.generate_state(1, np.uint64)[0] for c in children], dtype=np.uint64)


@dataclass
class TrialResult:
    """What one trial produced; ``seed`` reproduces it exactly."""

    seed: int
    config_hash: str
    label: str
    deposited: int
    remaining: int
    carried: int
    pheromones_laid: int
    pheromones_dropped: int
    infeasible: int
    requests: int
    deposits_by_robot: list[int] = field(default_factory=list)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _check_batch(configs: list[SimConfig]) -> None:
    if not configs:
        raise ValueError("Simulation needs at least one trial configuration")
    first = configs[0]
    for cfg in configs[1:]:
        for name in ("robot", "decisions", "pheromones"):
            if getattr(cfg, name) != getattr(first, name):
                raise ValueError(f"all trials of a batch must share {name!r}")
        if cfg.trial.tick != first.trial.tick or cfg.trial.duration != first.trial.duration:
            raise ValueError("all trials of a batch must share trial.tick and trial.duration")


class Simulation:
    """State of B trials as arrays over (trial, robot); see engine.kernels for the layout."""

    def __init__(
        self,
        configs: list[SimConfig] | SimConfig,
        seeds: list[int | None] | None = None,
        record_every: int = 0,
        log_events: bool | None = None,
    ) -> None:
        if isinstance(configs, SimConfig):
            configs = [configs]
        configs = list(configs)
        if seeds is None:
            seeds = [c.trial.seed for c in configs]
        if len(seeds) != len(configs):
            raise ValueError("one seed per trial configuration")
        _check_batch(configs)
        self.configs = configs
        self.trial_seeds = [TrialSeeds.from_seed(s) for s in seeds]
        first = configs[0]
        self.preset = first.preset
        self.dt = float(first.trial.tick)
        self.check_every = int(round(0.5 / self.dt))
        self.n_ticks = int(round(first.trial.duration / self.dt))
        self.record_every = int(record_every)
        self.log_events = bool(record_every > 0 if log_events is None else log_events)
        self._build()

    # --- construction --------------------------------------------------------------------------------
    def _build(self) -> None:
        cfgs = self.configs
        p = self.preset
        nb = len(cfgs)
        nr = max(c.trial.robots for c in cfgs)
        arenas = [Arena.from_config(c) for c in cfgs]
        # A layout depends only on (robot, arena, resources, seed): a GA generation evaluates every genome
        # on the same seeds, so place each distinct layout once and share the (read-only) array.
        cache: dict[tuple, np.ndarray] = {}
        layouts = []
        for c, s, a in zip(cfgs, self.trial_seeds, arenas, strict=True):
            key = (c.robot, c.arena, c.resources, s.seed)
            if key not in cache:
                cache[key] = place_resources(c, np.random.default_rng(s.layout), a)
            layouts.append(cache[key])
        ni = max(len(x) for x in layouts)
        self.fs = np.zeros((nb, nr, K.NF))
        self.ints = np.zeros((nb, nr, K.NI), dtype=np.int64)
        self.rng = np.zeros((nb, nr), dtype=np.uint64)
        self.tp = np.stack([c.params.as_array() for c in cfgs])
        self.tf = np.zeros((nb, K.NTF))
        self.ti = np.zeros((nb, K.NTI), dtype=np.int64)
        self.items = np.zeros((nb, ni, 2))
        self.ialive = np.zeros((nb, ni), dtype=np.uint8)
        cell = max(p.pickup_radius, p.density_radius)
        half = max(a.forage_half for a in arenas) + p.radius + 1.0
        ncx = int(math.ceil(2 * half / cell)) + 1
        self.cstart = np.zeros((nb, ncx * ncx + 1), dtype=np.int64)
        self.citems = np.zeros((nb, ni), dtype=np.int64)
        self.pher = np.zeros((nb, cfgs[0].pheromones.capacity, 3))
        self.pher[:, :, 2] = -1e300
        for b, (cfg, arena, pts, seeds) in enumerate(
            zip(cfgs, arenas, layouts, self.trial_seeds, strict=True)
        ):
            n = len(pts)
            self.items[b, :n] = pts
            self.ialive[b, :n] = 1
            self.tf[b, K.FORAGE] = arena.forage_half
            self.tf[b, K.WALL] = arena.wall_half if math.isfinite(arena.wall_half) else 1e9
            self.tf[b, K.GRID_ORIGIN] = -half
            self.tf[b, K.CELL] = cell
            self.ti[b, K.N_ITEMS] = n
            self.ti[b, K.LEFT] = n
            self.ti[b, K.N_ROBOTS] = cfg.trial.robots
            self.ti[b, K.NCX] = ncx
            cx = ((pts[:, 0] + half) / cell).astype(np.int64)
            cy = ((pts[:, 1] + half) / cell).astype(np.int64)
            cid = cx * ncx + cy
            order = np.argsort(cid, kind="stable")
            self.citems[b, :n] = order
            counts = np.bincount(cid, minlength=ncx * ncx)
            self.cstart[b, 1:] = np.cumsum(counts)
            r = cfg.trial.robots
            poses = start_poses(p, r, arena)
            self.fs[b, :r, K.X] = poses[:, 0]
            self.fs[b, :r, K.Y] = poses[:, 1]
            self.fs[b, :r, K.TH] = poses[:, 2]
            self.fs[b, :r, K.PICKUP_T] = -1.0
            self.fs[b, :r, K.SITE_X] = np.nan
            self.fs[b, :r, K.SITE_Y] = np.nan
            self.ints[b, :r, K.PEND_ACT] = -1
            self.ints[b, :r, K.STATE] = K.DEPARTING
            self.rng[b, :r] = seeds.robot_states(r)
        self.layouts = layouts
        self.arenas = arenas
        dec = cfgs[0].decisions
        pr = np.zeros(K.NPR)
        pr[K.V] = p.linear_speed
        pr[K.W] = p.angular_speed
        pr[K.RAD] = p.radius
        pr[K.PICK_R] = p.pickup_radius
        pr[K.DENS_R] = p.density_radius
        pr[K.NEST_R] = p.nest_radius
        pr[K.STEP] = p.search_step
        pr[K.MOTION] = 0.0 if p.motion == "continuous" else 1.0
        pr[K.SAFETY] = p.safety_distance
        pr[K.TOL] = p.arrival_tolerance
        pr[K.K_HEAD] = p.heading_gain
        pr[K.TURN_TOL] = p.turn_tolerance
        pr[K.DT] = self.dt
        pr[K.CHECK_EVERY] = self.check_every
        pr[K.T_S] = dec.t_s
        pr[K.T_Q] = dec.t_q
        pr[K.STARVATION] = 1.0 if dec.starvation else 0.0
        pr[K.PHER_THRESH] = cfgs[0].pheromones.threshold
        self.pr = pr
        self.tick = np.zeros(nb, dtype=np.int64)
        nframes = self.n_ticks // self.record_every + 1 if self.record_every > 0 else 1
        shape = (nframes, nb, nr) if self.record_every > 0 else (1, 1, 1)
        self.fr_pose = np.zeros((*shape, 3), dtype=np.float32)
        self.fr_int = np.zeros((*shape, 2), dtype=np.int8)
        self.fr_trial = np.zeros((shape[0], shape[1], 2), dtype=np.int32)
        self.ev = np.zeros((nb, 4096 if self.log_events else 1, K.LOG_FIELDS))
        self.ev_n = np.zeros(nb, dtype=np.int64)
        # Every robot starts DEPARTING, uninformed, towards a random search location.
        for b, cfg in enumerate(cfgs):
            for r in range(cfg.trial.robots):
                _uninformed(self, b, r)

    # --- the loop ------------------------------------------------------------------------------------
    @property
    def n_trials(self) -> int:
        return len(self.configs)

    @property
    def done(self) -> bool:
        return bool(np.all(self.tick >= self.n_ticks))

    @property
    def times(self) -> np.ndarray:
        return self.tick * self.dt

    def advance(self, until: float | np.ndarray | None = None) -> DecisionBatch:
        """Step every trial until some robots reach a decision point (each trial stops at the end of its
        first such tick) or the trial reaches ``until`` seconds / its end.  Returns the new requests."""
        if until is None:
            stop = np.full(self.n_trials, self.n_ticks, dtype=np.int64)
        else:
            stop = np.minimum(
                np.ceil(np.asarray(until, dtype=np.float64) / self.dt - 1e-9).astype(np.int64), self.n_ticks
            )
            stop = np.broadcast_to(stop, (self.n_trials,)).copy()
        while True:
            kernel = K.advance_parallel if self.n_trials >= PARALLEL_MIN_TRIALS else K.advance_serial
            kernel(
                self.fs, self.ints, self.rng, self.tp, self.tf, self.ti, self.items, self.ialive,
                self.cstart, self.citems, self.pher, self.pr, self.tick, stop, True,
                self.fr_pose, self.fr_int, self.fr_trial, self.record_every, self.ev, self.ev_n,
                self.log_events,
            )  # fmt: skip
            batch = self._gather()
            if len(batch) or np.all(self.tick >= stop):
                return batch
            self._grow_events()

    def _grow_events(self) -> None:
        if self.log_events and np.any(self.ev_n >= self.ev.shape[1] - 8 * self.ti[:, K.N_ROBOTS]):
            grown = np.zeros((self.n_trials, self.ev.shape[1] * 2, K.LOG_FIELDS))
            grown[:, : self.ev.shape[1]] = self.ev
            self.ev = grown

    def _gather(self) -> DecisionBatch:
        b, r = np.nonzero(self.ints[:, :, K.REQ] == K.REQ_NEW)
        self.ints[b, r, K.REQ] = K.REQ_OUT
        fs = self.fs[b, r]
        ints = self.ints[b, r]
        t = fs[:, K.REQ_T]
        count, nearest, strongest, sx, sy, pick = K.pheromone_fields(
            self.pher, self.tp, self.pr, b, t, fs[:, K.X], fs[:, K.Y], fs[:, K.U2]
        )
        pickup_t = fs[:, K.PICKUP_T]
        has_site = ints[:, K.HAS_SITE] == 1
        return DecisionBatch(
            trial=b.astype(np.int64),
            robot=r.astype(np.int64),
            event=ints[:, K.PEND_EVENT].astype(np.int8),
            time=t,
            x=fs[:, K.X],
            y=fs[:, K.Y],
            heading=fs[:, K.TH],
            carrying=ints[:, K.CARRY] == 1,
            fidelity=ints[:, K.FIDELITY] == 1,
            has_site=has_site,
            site_x=np.where(has_site, fs[:, K.SITE_X], np.nan),
            site_y=np.where(has_site, fs[:, K.SITE_Y], np.nan),
            density=ints[:, K.DENSITY].copy(),
            since_pickup=np.where(pickup_t >= 0, t - pickup_t, t),
            search_elapsed=fs[:, K.SEARCH_EL],
            starvation_count=ints[:, K.STARVE_N].copy(),
            deposited_by_robot=ints[:, K.DEPOSITS].copy(),
            pheromone_count=count,
            pheromone_nearest=nearest,
            pheromone_strongest=strongest,
            pheromone_strongest_x=sx,
            pheromone_strongest_y=sy,
            pheromone_pick=pick,
            uniforms=fs[:, [K.U0, K.U1, K.U2]],
            p_r=self.tp[b, K.P_R],
            lambda_sf=self.tp[b, K.LAMBDA_SF],
            seeds=np.array([self.trial_seeds[i].seed for i in b], dtype=np.int64),
            t_q=float(self.pr[K.T_Q]),
            check_period=self.check_every * self.dt,
        )

    def apply(self, batch: DecisionBatch, actions: Actions) -> None:
        """Carry out the policy's answers: a robot stands still for its latency, then acts (an allowed but
        infeasible action degrades to UNINFORMED_SEARCH and is counted)."""
        if len(actions.action) != len(batch):
            raise ValueError(f"{len(actions.action)} actions for {len(batch)} requests")
        if len(batch) == 0:
            return
        act = actions.action.astype(np.int64)
        if np.any((act < 0) | (act >= len(Action))) or not np.all(_ALLOWED_TABLE[batch.event, act]):
            bad = [
                (Event(int(e)).name, int(a))
                for e, a in zip(batch.event, act, strict=True)
                if not (0 <= a < len(Action) and _ALLOWED_TABLE[e, a])
            ]
            raise ValueError(f"actions not allowed for their events: {bad[:5]}")
        if np.any(self.ints[batch.trial, batch.robot, K.REQ] != K.REQ_OUT):
            raise ValueError("apply() got an answer for a robot with no outstanding request")
        latency = np.maximum(actions.latency.astype(np.float64), 0.0)
        if not np.all(np.isfinite(latency)):
            raise ValueError("latency must be finite")
        release = batch.time + latency
        now = self.tick[batch.trial] * self.dt
        K.apply_actions(
            self.fs, self.ints, self.rng, self.tp, self.tf, self.ti, self.pher, self.pr,
            batch.trial, batch.robot, act.astype(np.int64), actions.pheromone.astype(np.int64),
            release, now.astype(np.float64), self.ev, self.ev_n, self.log_events,
        )  # fmt: skip

    def run(self, policy, progress=None) -> list[TrialResult]:
        """The one loop with a synchronous policy; ``progress(fraction)`` is called as time advances."""
        while not self.done:
            batch = self.advance()
            if len(batch):
                self.apply(batch, policy.decide(batch))
            if progress is not None:
                progress(float(self.tick.min()) / self.n_ticks)
        return self.results()

    # --- results -------------------------------------------------------------------------------------
    def results(self) -> list[TrialResult]:
        out = []
        for b, (cfg, seeds) in enumerate(zip(self.configs, self.trial_seeds, strict=True)):
            r = cfg.trial.robots
            out.append(
                TrialResult(
                    seed=seeds.seed,
                    config_hash=cfg.config_hash(),
                    label=cfg.label(),
                    deposited=int(self.ti[b, K.DEPOSITED]),
                    remaining=int(self.ti[b, K.LEFT]),
                    carried=int(self.ints[b, :r, K.CARRY].sum()),
                    pheromones_laid=int(self.ti[b, K.LAID]),
                    pheromones_dropped=int(self.ti[b, K.PHER_DROPPED]),
                    infeasible=int(self.ti[b, K.INFEASIBLE]),
                    requests=int(self.ti[b, K.N_REQ]),
                    deposits_by_robot=[int(v) for v in self.ints[b, :r, K.DEPOSITS]],
                )
            )
        return out

    def trajectory(self) -> Trajectory:
        if self.record_every <= 0:
            raise ValueError("this simulation was not recording (record_every=0)")
        nframes = int(self.tick.max()) // self.record_every + 1
        events = [self.ev[b, : min(self.ev_n[b], self.ev.shape[1])].copy() for b in range(self.n_trials)]
        return Trajectory(
            dt=self.dt,
            record_every=self.record_every,
            poses=self.fr_pose[:nframes].copy(),
            robot_state=self.fr_int[:nframes, :, :, 0].copy(),
            carrying=self.fr_int[:nframes, :, :, 1].copy(),
            deposited=self.fr_trial[:nframes, :, 0].copy(),
            remaining=self.fr_trial[:nframes, :, 1].copy(),
            robots=np.array([c.trial.robots for c in self.configs]),
            items=[x.copy() for x in self.layouts],
            events=events,
            arena_size=np.array([c.arena.size for c in self.configs]),
            forage_half=np.array([a.forage_half for a in self.arenas]),
            nest_radius=float(self.preset.nest_radius),
            robot_radius=float(self.preset.radius),
            lambda_d=self.tp[:, K.LAMBDA_D].copy(),
            pheromone_threshold=float(self.pr[K.PHER_THRESH]),
            seeds=np.array([s.seed for s in self.trial_seeds], dtype=np.int64),
            configs=[c.model_dump_json() for c in self.configs],
            pheromone_capacity=int(self.pher.shape[1]),
        )


def _uninformed(sim: Simulation, b: int, r: int) -> None:
    # The first random search location comes from the robot's own stream, as in every later trip.
    sim.ints[b, r, K.PEND_ACT] = K.A_UNINFORMED
    sim.ints[b, r, K.PEND_PHER] = -1
    K.execute_action(
        sim.fs,
        sim.ints,
        sim.rng,
        sim.tp,
        sim.tf,
        sim.ti,
        sim.pher,
        sim.pr,
        b,
        r,
        0.0,
        sim.ev,
        sim.ev_n,
        False,
    )


__all__ = ["LayoutError", "Simulation", "TrialResult", "TrialSeeds"]
