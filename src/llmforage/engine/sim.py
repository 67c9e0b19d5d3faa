"""The batched simulation: many CPFA trials at once, with decision points as the interface (docs/design.md,
"The one loop").

    sim = Simulation(configs, seeds)
    while not sim.done:
        batch = sim.advance()
        if len(batch):
            sim.apply(batch, policy.decide(batch))
    results = sim.results()

The trials' arrays are one named tuple, ``sim.batch`` (engine.state.Batch), which the kernels of
engine.driver take whole; ``sim.robots``, ``sim.ev`` and the other fields read it.

One seed per trial drives everything: ``numpy.random.SeedSequence(seed)`` spawns the children for the
layout, for each robot's motion/decision stream, and for LLM sampling (``TrialSeeds``).  An unseeded trial
draws a seed from fresh entropy and records it (Gymnasium's seeding rule).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from llmforage.config.models import SimConfig
from llmforage.engine import driver
from llmforage.engine import nest as N
from llmforage.engine import state as S
from llmforage.engine.codes import Action, Event
from llmforage.engine.cpfa_logic import apply_actions
from llmforage.engine.pheromones import request_fields
from llmforage.engine.requests import ALLOWED_TABLE, Actions, DecisionBatch
from llmforage.engine.rng import OWN_STREAM_SALT
from llmforage.engine.trajectory import Trajectory
from llmforage.world.layout import Arena, LayoutError, nest_start_poses, place_resources, start_poses

#: Batches at least this large step their trials in parallel (numba prange); smaller ones run serially,
#: since a parallel call costs a thread-pool wake-up that a small batch does not repay.
PARALLEL_MIN_TRIALS = 8
#: A batch with fewer trials than threads runs the robots of each trial in parallel (engine.bodies) when a
#: trial has at least this many robots: below it a tick's work does not repay three thread-pool wake-ups.
INTRA_MIN_ROBOTS = 256


def kernel_choice(n_trials: int, max_robots: int, threads: int, controller: str = "reference") -> str:
    """``trials`` (trials in parallel), ``robots`` (each trial's robots in parallel) or ``serial``.  Every
    choice gives the same result; this only decides how fast."""
    if threads > 1 and n_trials >= max(threads, PARALLEL_MIN_TRIALS):
        return "trials"
    if threads > 1 and controller == "reference" and max_robots >= INTRA_MIN_ROBOTS:
        return "robots" if n_trials < threads else "trials"
    return "serial"


@dataclass(frozen=True)
class TrialSeeds:
    """The per-trial seed and its SeedSequence children (layout, robots, llm, start poses, depots)."""

    seed: int
    layout: np.random.SeedSequence
    robots: np.random.SeedSequence
    llm: np.random.SeedSequence
    start: np.random.SeedSequence
    depots: np.random.SeedSequence

    @classmethod
    def from_seed(cls, seed: int | None) -> TrialSeeds:
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**63))
        # spawn(5)'s first four children are spawn(4)'s: adding the depots' child changed no other stream
        layout, robots, llm, start, depots = np.random.SeedSequence(int(seed)).spawn(5)
        return cls(seed=int(seed), layout=layout, robots=robots, llm=llm, start=start, depots=depots)

    def nest_states(self, n: int) -> np.ndarray:
        """The initial state of each nest's random stream (a dynamic depot's drift)."""
        return self.depots.generate_state(max(n, 1), np.uint64)[:n]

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
    #: throughput, queue and avoidance by distance from the nest (engine.nest.trial_nest), and per nest:
    #: ``deposits_by_nest``, ``nest_positions`` (where each is at the end) and ``depot_moving_s``
    nest: dict = field(default_factory=dict)
    #: when the trial's goal-th deposit was made (trial.goal; None: no goal, or not reached)
    goal_time: float | None = None

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _check_batch(configs: list[SimConfig]) -> None:
    if not configs:
        raise ValueError("Simulation needs at least one trial configuration")
    first = configs[0]
    for cfg in configs[1:]:
        for name in ("robot", "controller", "contact", "decisions", "pheromones", "mechanics"):
            if getattr(cfg, name) != getattr(first, name):
                raise ValueError(f"all trials of a batch must share {name!r}")
        for name in ("dynamic", "depot", "arrival_factor"):
            if getattr(cfg.nests, name) != getattr(first.nests, name):
                raise ValueError(f"all trials of a batch must share nests.{name}")
        if cfg.trial.tick != first.trial.tick or cfg.trial.duration != first.trial.duration:
            raise ValueError("all trials of a batch must share trial.tick and trial.duration")


class _InBatch:
    """``sim.robots`` is ``sim.batch.robots`` (one attribute per field of state.Batch, assignable)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, sim: Simulation | None, owner: type | None = None):
        return self if sim is None else getattr(sim.batch, self.name)

    def __set__(self, sim: Simulation, value: np.ndarray) -> None:
        sim.batch = sim.batch._replace(**{self.name: value})


class Simulation:
    """State of B trials: ``batch`` (state.Batch), the named tuple of their arrays that the kernels take,
    with record arrays over (trial, robot) and (trial); see engine.state for the fields.  Each array is also
    an attribute of its own (``sim.robots``, ``sim.ev``)."""

    robots = _InBatch()
    rng = _InBatch()
    trials = _InBatch()
    consts = _InBatch()
    items = _InBatch()
    ialive = _InBatch()
    cstart = _InBatch()
    citems = _InBatch()
    pher = _InBatch()
    tick = _InBatch()
    fr_pose = _InBatch()
    fr_int = _InBatch()
    fr_trial = _InBatch()
    ev = _InBatch()
    ev_n = _InBatch()
    nest_dep = _InBatch()
    nest_queue = _InBatch()
    nest_band = _InBatch()
    nests = _InBatch()
    nest_rng = _InBatch()
    fr_nest = _InBatch()

    def __init__(
        self,
        configs: list[SimConfig] | SimConfig,
        seeds: list[int | None] | None = None,
        record_every: int = 0,
        log_events: bool | None = None,
        layouts: list[np.ndarray] | None = None,
        poses: list[np.ndarray] | None = None,
    ) -> None:
        """``layouts`` (per trial, (N, 2) item positions) and ``poses`` (per trial, (R, 3) x, y, heading)
        replace the seeded layout and the preset's start poses, for scenarios and experiments of one's own;
        items must lie inside the forage range."""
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
        self._seed_array = np.array([s.seed for s in self.trial_seeds], dtype=np.int64)
        first = configs[0]
        self.preset = first.preset
        self.controller = first.controller
        self.dt = float(first.trial.tick)
        # the configuration refuses this too; a copy made with model_copy(update=...) is not validated again
        if first.mechanics.avoidance == "mpfa" and abs(first.control_period - self.dt) > 1e-9:
            raise ValueError(
                f"mechanics.avoidance = 'mpfa' counts its delay in controller periods: trial.tick must be "
                f"the control period {first.control_period:g} s"
            )
        self.check_every = int(round(0.5 / self.dt))
        self.n_ticks = int(round(first.trial.duration / self.dt))
        self.record_every = int(record_every)
        self.log_events = bool(record_every > 0 if log_events is None else log_events)
        for name, given in (("layouts", layouts), ("poses", poses)):
            if given is not None and len(given) != len(configs):
                raise ValueError(f"{name}: one entry per trial configuration")
        self._build(layouts, poses)

    # --- construction --------------------------------------------------------------------------------
    def _build(self, given_layouts: list[np.ndarray] | None, given_poses: list[np.ndarray] | None) -> None:
        cfgs = self.configs
        p = self.preset
        nb = len(cfgs)
        nr = max(c.trial.robots for c in cfgs)
        arenas = [Arena.from_config(c) for c in cfgs]
        # A layout depends only on (robot, arena, resources, seed): a GA generation evaluates every genome
        # on the same seeds, so place each distinct layout once and share the (read-only) array.
        cache: dict[tuple, np.ndarray] = {}
        layouts = []
        for b, (c, s, a) in enumerate(zip(cfgs, self.trial_seeds, arenas, strict=True)):
            if given_layouts is not None:
                layouts.append(_checked_layout(given_layouts[b], a, b))
                continue
            key = (c.robot, c.arena, c.resources, s.seed)
            if key not in cache:
                cache[key] = _seeded_layout(c, s, a)
            layouts.append(cache[key])
        ni = max(max(len(x) for x in layouts), 1)
        robots = np.zeros((nb, nr), dtype=S.ROBOT)
        trials = np.zeros(nb, dtype=S.TRIAL)
        rng = np.zeros((nb, nr), dtype=np.uint64)
        items = np.zeros((nb, ni, 2))
        ialive = np.zeros((nb, ni), dtype=np.uint8)
        # the items' spatial hash: one grid for the whole batch, wide enough for its largest arena
        self._cell = max(p.pickup_radius, p.density_radius)
        self._half = max(a.forage_half for a in arenas) + p.radius + 1.0
        self._ncx = int(math.ceil(2 * self._half / self._cell)) + 1
        cstart = np.zeros((nb, self._ncx * self._ncx + 1), dtype=np.int64)
        citems = np.zeros((nb, ni), dtype=np.int64)
        pher = _empty_pheromones((nb, cfgs[0].pheromones.capacity))
        self.layouts = layouts
        self.arenas = arenas
        consts = make_consts(cfgs[0], self.dt, self.check_every)
        nframes = self.n_ticks // self.record_every + 1 if self.record_every > 0 else 1
        shape = (nframes, nb, nr) if self.record_every > 0 else (1, 1, 1)
        c = consts[0]
        self.nest_centres = [c_.nests.centres(c_.arena.size) for c_ in cfgs]
        nn = max(len(n) for n in self.nest_centres)
        self.batch = S.Batch(
            robots=robots,
            rng=rng,
            trials=trials,
            consts=consts,
            items=items,
            ialive=ialive,
            cstart=cstart,
            citems=citems,
            pher=pher,
            tick=np.zeros(nb, dtype=np.int64),
            fr_pose=np.zeros((*shape, 3), dtype=np.float32),
            fr_int=np.zeros((*shape, 2), dtype=np.int8),
            fr_trial=np.zeros((shape[0], shape[1], 2), dtype=np.int32),
            record_every=self.record_every,
            ev=np.zeros((nb, 4096 if self.log_events else 1, S.LOG_FIELDS)),
            ev_n=np.zeros(nb, dtype=np.int64),
            log=self.log_events,
            nest_dep=np.zeros((nb, N.series_bins(self.n_ticks, int(c["dep_bin"]))), dtype=np.int64),
            nest_queue=np.zeros((nb, N.series_bins(self.n_ticks, int(c["queue_bin"]))), dtype=np.int64),
            nest_band=np.zeros((nb, 3, N.N_BANDS)),
            nests=np.zeros((nb, nn), dtype=S.NEST),
            nest_rng=np.zeros((nb, nn), dtype=np.uint64),
            fr_nest=np.zeros((shape[0], shape[1], nn if self.record_every > 0 else 1, 2), dtype=np.float32),
        )
        for b in range(nb):
            self._fill_trial(b, None if given_poses is None else given_poses[b])
        driver.init_robots(self.batch)

    def _fill_trial(self, b: int, given_poses: np.ndarray | None) -> None:
        """Trial b's start: its layout (``self.layouts[b]``) in the items' hash, its arena and parameters,
        its robots' start poses and random streams.  Its rows must be as _build allocated them (zeros)."""
        cfg = self.configs[b]
        arena = self.arenas[b]
        pts = self.layouts[b]
        seeds = self.trial_seeds[b]
        p = self.preset
        half, cell, ncx = self._half, self._cell, self._ncx
        robots = self.robots
        n = len(pts)
        self.items[b, :n] = pts
        self.ialive[b, :n] = 1
        tr = self.trials[b]
        tr["forage"] = arena.forage_half
        tr["wall"] = arena.wall_half if math.isfinite(arena.wall_half) else 1e9
        tr["grid_origin"] = -half
        tr["cell"] = cell
        tr["ncx"] = ncx
        tr["n_items"] = n
        tr["left"] = n
        tr["n_robots"] = cfg.trial.robots
        tr["start_edge"] = int(cfg.trial.start == "edge")
        for name, value in zip(S.PARAM_FIELDS, cfg.params.as_array(), strict=True):
            tr[name] = value
        centres = np.asarray(self.nest_centres[b], dtype=np.float64)
        nn = len(centres)
        tr["n_nests"] = nn
        tr["goal"] = 0 if cfg.trial.goal_fraction is None else math.ceil(cfg.trial.goal_fraction * n - 1e-9)
        tr["goal_t"] = S.NEVER
        nests = self.nests[b]
        for field_, col in (("x", 0), ("y", 1), ("tx", 0), ("ty", 1)):
            nests[field_][:nn] = centres[:, col]
        self.nest_rng[b, :nn] = seeds.nest_states(nn)
        cx = ((pts[:, 0] + half) / cell).astype(np.int64)
        cy = ((pts[:, 1] + half) / cell).astype(np.int64)
        cid = cx * ncx + cy
        self.citems[b, :n] = np.argsort(cid, kind="stable")
        self.cstart[b, 1:] = np.cumsum(np.bincount(cid, minlength=ncx * ncx))
        r = cfg.trial.robots
        central = nn == 1 and centres[0, 0] == 0.0 and centres[0, 1] == 0.0 and cfg.nests.start == "grid"
        if given_poses is None and central:
            poses = start_poses(p, r, arena)
            jitter = cfg.trial.start_jitter
            poses += np.random.default_rng(seeds.start).uniform(-jitter, jitter, poses.shape)
        elif given_poses is None:
            poses = nest_start_poses(p, r, arena, cfg.nests, centres, np.random.default_rng(seeds.start),
                                     cfg.trial.start_jitter)  # fmt: skip
        else:
            poses = _checked_poses(given_poses, r, b)
        robots["x"][b, :r] = poses[:, 0]
        robots["y"][b, :r] = poses[:, 1]
        robots["th"][b, :r] = poses[:, 2]
        self.rng[b, :r] = seeds.robot_states(r)
        robots["arng"][b, :r] = self.rng[b, :r] ^ np.uint64(OWN_STREAM_SALT)

    def reset_trials(self, indices: np.ndarray | list[int], seeds: list[int | None]) -> None:
        """Put fresh trials into rows ``indices`` of this batch while the others go on: row ``indices[k]``
        starts again at t = 0 as the trial of ``seeds[k]`` (its layout, start poses and random streams),
        under the row's configuration, and evolves exactly as that seed's trial run alone would.  Its
        results, records and recorded frames start again from zero; a vector environment's autoreset
        (docs/envs.md, "Autoreset")."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if len(idx) != len(seeds):
            raise ValueError(f"reset_trials: {len(idx)} indices for {len(seeds)} seeds")
        if len(idx) == 0:
            return
        if np.any((idx < 0) | (idx >= self.n_trials)) or len(np.unique(idx)) != len(idx):
            raise ValueError(f"reset_trials: indices must be distinct rows of 0..{self.n_trials - 1}")
        for b, seed in zip(idx.tolist(), seeds, strict=True):
            cfg = self.configs[b]
            fresh = TrialSeeds.from_seed(seed)
            layout = _seeded_layout(cfg, fresh, self.arenas[b])
            if len(layout) > self.items.shape[1]:
                raise ValueError(f"reset_trials: seed {seed} places more items than row {b} holds")
            self.trial_seeds[b] = fresh
            self._seed_array[b] = fresh.seed
            self.layouts[b] = layout
        # every per-trial array back to what _build allocates
        for name in ("robots", "rng", "trials", "items", "ialive", "cstart", "citems", "tick", "ev", "ev_n"):
            getattr(self, name)[idx] = 0
        for name in ("nest_dep", "nest_queue", "nest_band", "nests", "nest_rng"):
            getattr(self, name)[idx] = 0
        self.pher[idx] = _empty_pheromones(1)[0]
        if self.record_every > 0:
            self.fr_pose[:, idx] = 0
            self.fr_int[:, idx] = 0
            self.fr_trial[:, idx] = 0
            self.fr_nest[:, idx] = 0
        for b in idx.tolist():
            self._fill_trial(b, None)
        # init_robots runs over every trial of the batch it gets: give it only the fresh rows
        part = self.batch._replace(
            robots=self.robots[idx], rng=self.rng[idx], trials=self.trials[idx], nests=self.nests[idx]
        )
        driver.init_robots(part)
        self.robots[idx] = part.robots
        self.rng[idx] = part.rng
        self.trials[idx] = part.trials

    # --- the loop ------------------------------------------------------------------------------------
    @property
    def n_trials(self) -> int:
        return len(self.configs)

    @property
    def done(self) -> bool:
        return bool(np.all((self.tick >= self.n_ticks) & (self.trials["logic_done"] == 1)))

    @property
    def times(self) -> np.ndarray:
        return self.tick * self.dt

    @property
    def seeds(self) -> np.ndarray:
        """Each trial's seed (int64, a copy), as ``trial_seeds[b].seed``."""
        return self._seed_array.copy()

    def advance(self, until: float | np.ndarray | None = None) -> DecisionBatch:
        """Step every trial until some robots reach a decision point (each trial pauses at the first tick
        whose logic raised requests) or the trial reaches ``until`` seconds / its end.  Returns the new
        requests."""
        if until is None:
            stop = np.full(self.n_trials, self.n_ticks, dtype=np.int64)
        else:
            stop = np.minimum(
                np.ceil(np.asarray(until, dtype=np.float64) / self.dt - 1e-9).astype(np.int64), self.n_ticks
            )
            stop = np.broadcast_to(stop, (self.n_trials,)).copy()
        choice = kernel_choice(
            self.n_trials, int(self.trials["n_robots"].max()), numba.get_num_threads(), self.controller
        )
        while True:
            if choice == "trials":
                driver.advance_parallel(self.batch, stop, True)
            else:
                driver.advance_serial(self.batch, stop, True, choice == "robots")
            batch = self._gather()
            at_stop = (self.tick >= stop) & (self.trials["logic_done"] == 1)
            if len(batch) or np.all(at_stop | (self.trials["awaiting"] == 1)):
                return batch
            self._grow_events()

    def _grow_events(self) -> None:
        if self.log_events and np.any(self.ev_n >= self.ev.shape[1] - 8 * self.trials["n_robots"]):
            grown = np.zeros((self.n_trials, self.ev.shape[1] * 2, S.LOG_FIELDS))
            grown[:, : self.ev.shape[1]] = self.ev
            self.batch = self.batch._replace(ev=grown)

    def _gather(self) -> DecisionBatch:
        b, r = np.nonzero(self.robots["req"] == S.REQ_NEW)
        self.robots["req"][b, r] = S.REQ_OUT
        rows = self.robots[b, r]
        t = rows["req_t"]
        homes = rows["home"].copy()
        count, nearest, strongest, sx, sy, pick = request_fields(
            self.pher, self.trials, self.consts[0], b, t, rows["x"], rows["y"], rows["u"][:, 2].copy(), homes
        )
        pickup_t = rows["pickup_t"]
        has_site = rows["has_site"] == 1
        return DecisionBatch(
            trial=b.astype(np.int64),
            robot=r.astype(np.int64),
            event=rows["pend_event"].astype(np.int8),
            time=t,
            x=rows["x"],
            y=rows["y"],
            heading=rows["th"],
            carrying=rows["carrying"] == 1,
            fidelity=rows["fidelity"] == 1,
            has_site=has_site,
            site_x=np.where(has_site, rows["site_x"], np.nan),
            site_y=np.where(has_site, rows["site_y"], np.nan),
            density=rows["density"].copy(),
            since_pickup=np.where(pickup_t >= 0, t - pickup_t, t),
            search_elapsed=rows["search_el"],
            starvation_count=rows["starve_n"].copy(),
            deposited_by_robot=rows["deposits"].copy(),
            pheromone_count=count,
            pheromone_nearest=nearest,
            pheromone_strongest=strongest,
            pheromone_strongest_x=sx,
            pheromone_strongest_y=sy,
            pheromone_pick=pick,
            uniforms=rows["u"].copy(),
            p_r=self.trials["p_r"][b],
            lambda_sf=self.trials["lambda_sf"][b],
            seeds=self._seed_array[b],
            t_q=float(self.consts[0]["t_q"]),
            check_period=self.check_every * self.dt,
            nest=homes,
            nest_x=self.nests["x"][b, homes],
            nest_y=self.nests["y"][b, homes],
            n_nests=self.trials["n_nests"][b].astype(np.int64),
        )

    def expect(self, batch: DecisionBatch, latency: np.ndarray) -> None:
        """The answers to ``batch`` will come later, each robot released ``latency`` seconds after its
        request: its trial goes on meanwhile and pauses only if a release time comes before its answer."""
        latency = np.asarray(latency, dtype=np.float64)
        if latency.shape != (len(batch),) or not np.all(np.isfinite(latency) & (latency > 0)):
            raise ValueError("expect() needs one finite latency > 0 per request")
        self.robots["wait_until"][batch.trial, batch.robot] = batch.time + latency
        self.robots["rel_known"][batch.trial, batch.robot] = 1

    @property
    def awaiting(self) -> np.ndarray:
        """(trial, robot) rows whose release time has come while their answer is still out."""
        rob = self.robots
        due = (
            (rob["state"] == S.WAITING)
            & (rob["req"] == S.REQ_OUT)
            & (rob["rel_known"] == 1)
            & (rob["wait_until"] <= (self.tick * self.dt)[:, None] + 1e-9)
            & (self.trials["awaiting"] == 1)[:, None]
        )
        return np.argwhere(due)

    def apply(self, batch: DecisionBatch, actions: Actions, execute_due: bool = True) -> None:
        """Carry out the policy's answers: a robot stands still for its latency, then acts (an allowed but
        infeasible action degrades to UNINFORMED_SEARCH and is counted).  ``execute_due=False`` leaves a
        robot whose release time has already come to its trial's next logic (a pipelined answer)."""
        if len(actions.action) != len(batch):
            raise ValueError(f"{len(actions.action)} actions for {len(batch)} requests")
        self.apply_rows(
            batch.trial, batch.robot, batch.event, batch.time, actions.action, actions.pheromone,
            actions.latency, execute_due,
        )  # fmt: skip

    def apply_rows(
        self,
        trial: np.ndarray,
        robot: np.ndarray,
        event: np.ndarray,
        time: np.ndarray,
        action: np.ndarray,
        pheromone: np.ndarray,
        latency: np.ndarray | None = None,
        execute_due: bool = True,
    ) -> None:
        """``apply`` for requests given by their columns (trial, robot, event and request time, as a
        DecisionBatch has them), one answer each: for callers that keep the rows of several batches
        (a vector environment answers each trial's pause when its last decision is in)."""
        if len(trial) == 0:
            return
        # the kernel is compiled for contiguous int64 / float64 columns (other types would compile again)
        trial = np.ascontiguousarray(trial, dtype=np.int64)
        robot = np.ascontiguousarray(robot, dtype=np.int64)
        act = np.ascontiguousarray(action, dtype=np.int64)
        event = np.asarray(event, dtype=np.int64)
        if np.any((act < 0) | (act >= len(Action))) or not np.all(ALLOWED_TABLE[event, act]):
            bad = [
                (Event(int(e)).name, int(a))
                for e, a in zip(event, act, strict=True)
                if not (0 <= a < len(Action) and ALLOWED_TABLE[e, a])
            ]
            raise ValueError(f"actions not allowed for their events: {bad[:5]}")
        if np.any(self.robots["req"][trial, robot] != S.REQ_OUT):
            raise ValueError("apply() got an answer for a robot with no outstanding request")
        if latency is None:
            latency = np.zeros(len(trial))
        latency = np.maximum(np.asarray(latency, dtype=np.float64), 0.0)
        if not np.all(np.isfinite(latency)):
            raise ValueError("latency must be finite")
        release = np.ascontiguousarray(time, dtype=np.float64) + latency
        now = self.tick[trial] * self.dt
        apply_actions(
            self.batch, trial, robot, act, np.ascontiguousarray(pheromone, dtype=np.int64), release,
            now.astype(np.float64), bool(execute_due),
        )  # fmt: skip

    def run(self, policy, progress=None) -> list[TrialResult]:
        """The one loop; ``progress(fraction)`` is called as time advances.

        A policy that can say its robots' waits before answering (``planned_latency``, e.g. an LLM with a
        fixed latency model) and answer asynchronously (``submit``) is pipelined: the simulation goes on
        while its answers are in flight and waits only where a robot's release time comes first.  The
        results are those of the blocking loop, whose answers the robots would have had at the same
        simulated times."""
        if hasattr(policy, "submit") and hasattr(policy, "planned_latency"):
            return self._run_pipelined(policy, progress)
        while not self.done:
            batch = self.advance()
            if len(batch):
                self.apply(batch, policy.decide(batch))
            if progress is not None:
                progress(float(self.tick.min()) / self.n_ticks)
        return self.results()

    def _run_pipelined(self, policy, progress=None) -> list[TrialResult]:
        pending: list[tuple[DecisionBatch, object]] = []

        def settle(block_on: set[tuple[int, int]] | None) -> None:
            # Apply every answer that is in; with block_on, first wait for one that holds a needed row.
            nonlocal pending
            if block_on:
                for batch, handle in pending:
                    if block_on & set(zip(batch.trial.tolist(), batch.robot.tolist(), strict=True)):
                        handle.result()
                        break
            still = []
            for batch, handle in pending:
                if handle.done():
                    self.apply(batch, handle.result(), execute_due=False)
                else:
                    still.append((batch, handle))
            pending = still

        while not self.done:
            settle(None)
            batch = self.advance()
            if len(batch):
                latency = policy.planned_latency(batch)
                if latency is None or not np.all(latency > 0):
                    self.apply(batch, policy.decide(batch))
                else:
                    self.expect(batch, latency)
                    pending.append((batch, policy.submit(batch)))
            else:
                due = self.awaiting
                if len(due):
                    settle({(int(b), int(r)) for b, r in due})
            if progress is not None:
                progress(float(self.tick.min()) / self.n_ticks)
        for batch, handle in pending:  # asked at the very end: the answers are recorded, never needed
            self.apply(batch, handle.result(), execute_due=False)
        return self.results()

    # --- results -------------------------------------------------------------------------------------
    def results(self) -> list[TrialResult]:
        out = []
        for b, (cfg, seeds) in enumerate(zip(self.configs, self.trial_seeds, strict=True)):
            r = cfg.trial.robots
            tr = self.trials[b]
            out.append(
                TrialResult(
                    seed=seeds.seed,
                    config_hash=cfg.config_hash(),
                    label=cfg.label(),
                    deposited=int(tr["deposited"]),
                    remaining=int(tr["left"]),
                    carried=int(self.robots["carrying"][b, :r].sum()),
                    pheromones_laid=int(tr["laid"]),
                    pheromones_dropped=int(tr["pher_dropped"]),
                    infeasible=int(tr["infeasible"]),
                    requests=int(tr["n_req"]),
                    deposits_by_robot=[int(v) for v in self.robots["deposits"][b, :r]],
                    nest=self.nest(b),
                    goal_time=float(tr["goal_t"]) if tr["goal"] > 0 and tr["goal_t"] >= 0 else None,
                )
            )
        return out

    def nest(self, b: int) -> dict:
        """Trial b's nest measures so far (engine.nest.trial_nest)."""
        c = self.consts[0]
        out = N.trial_nest(
            self.nest_dep[b], self.nest_queue[b], self.nest_band[b], int(self.trials["queue_max"][b]),
            int(self.tick[b]), self.dt, int(c["dep_bin"]), int(c["queue_bin"]),
        )  # fmt: skip
        nests = self.nests[b, : int(self.trials["n_nests"][b])]
        out["deposits_by_nest"] = [int(v) for v in nests["deposits"]]
        out["nest_positions"] = [[float(x), float(y)] for x, y in zip(nests["x"], nests["y"], strict=True)]
        out["depot_moving_s"] = [float(v) for v in nests["moving_s"]]
        return out

    def profile(self) -> dict:
        """Where the robots' time went (engine.profile): mean and sd over the trials of this batch."""
        from llmforage.engine.profile import behaviour_profile

        return behaviour_profile(self)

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
            lambda_d=self.trials["lambda_d"].copy(),
            pheromone_threshold=float(self.consts[0]["pher_thresh"]),
            seeds=np.array([s.seed for s in self.trial_seeds], dtype=np.int64),
            configs=[c.model_dump_json() for c in self.configs],
            pheromone_capacity=int(self.pher.shape[1]),
            pheromone_clock=int(self.consts[0]["pher_clock"]),
            nests=self.fr_nest[:nframes].copy(),
            n_nests=self.trials["n_nests"].copy(),
        )


def _seeded_layout(cfg: SimConfig, seeds: TrialSeeds, arena: Arena) -> np.ndarray:
    """The resource layout of a trial's seed (its own SeedSequence child)."""
    return place_resources(cfg, np.random.default_rng(seeds.layout), arena)


def _empty_pheromones(shape: int | tuple[int, ...]) -> np.ndarray:
    """Pheromone slots with nothing laid in them."""
    pher = np.zeros(shape, dtype=S.PHEROMONE)
    pher["t"] = S.EMPTY_SLOT
    pher["t_laid"] = S.EMPTY_SLOT
    return pher


def _checked_layout(items: np.ndarray, arena: Arena, b: int) -> np.ndarray:
    items = np.asarray(items, dtype=np.float64).reshape(-1, 2)
    if len(items) and np.abs(items).max() > arena.forage_half + 1e-9:
        raise LayoutError(f"layouts[{b}]: items must lie inside the forage range +-{arena.forage_half:g} m")
    return items


def _checked_poses(poses: np.ndarray, robots: int, b: int) -> np.ndarray:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape != (robots, 3):
        raise ValueError(f"poses[{b}]: expected shape ({robots}, 3) (x, y, heading), got {poses.shape}")
    return poses


def make_consts(cfg: SimConfig, dt: float, check_every: int) -> np.ndarray:
    """The one-record CONSTS array of a batch: robot preset, controller, tick, decision settings."""
    p = cfg.preset
    dec = cfg.decisions
    c = np.zeros(1, dtype=S.CONSTS)
    reference = cfg.controller == "reference"
    # engine.dynamics: a body is at most as fast as its wheels and the surface of a turning robot it
    # touches; a servoed body lags its free path after a change of command by at most v^2 / 2a and a
    # physics step: for both robots of a pair, twice over
    mech = cfg.mechanics
    nests = cfg.nests
    depot = nests.depot
    q = cfg.control_period
    # ARGoS steps its physics 10 times per controller tick: a faster controller steps (and lags) finer
    physics_step = p.physics_step if mech.control_rate is None else min(p.physics_step, q / 10.0)
    lag = p.actuation_lag if mech.control_rate is None else min(p.actuation_lag, q / 10.0)
    arrive_r = nests.arrival_factor * p.nest_radius
    v_reach = p.linear_speed + p.angular_speed * p.radius
    accel = p.drive_force / p.mass
    ramp_margin = 2.0 * (p.linear_speed**2 / accel + 2.0 * p.linear_speed * physics_step)
    values = {
        "controller": S.REFERENCE if reference else S.CONTINUOUS,
        "dt": dt,
        "check_every": check_every,
        "v": p.linear_speed,
        "yaw": p.angular_speed,
        "radius": p.radius,
        "pick_r": p.pickup_radius,
        "dens_r": p.density_radius,
        "nest_r": p.nest_radius,
        "step": p.search_step,
        "q": q,
        "turn_s_per_rad": p.turn_seconds_per_rad,
        "lag": lag,
        "prox_range": p.proximity_range,
        "prox_curve": S.PROX_FOOTBOT if p.proximity_curve == "footbot" else S.PROX_EXPONENTIAL,
        "bump_r": p.gripper_bump,
        "contact": S.DYNAMICS if cfg.contact == "dynamics" else S.GEOMETRIC,
        "mass": p.mass,
        "drive_force": p.drive_force,
        "mu": p.contact_friction,
        "h": physics_step,
        "iters": p.solver_iterations,
        "v_reach": v_reach,
        "ramp_margin": ramp_margin,
        "motion": 0 if p.motion == "continuous" else 1,
        "safety": p.safety_distance,
        "tol": p.arrival_tolerance,
        "k_head": p.heading_gain,
        "turn_tol": p.turn_tolerance,
        "t_s": dec.t_s,
        "t_q": dec.t_q,
        "starvation": 1 if dec.starvation else 0,
        "pher_thresh": cfg.pheromones.threshold,
        "pher_clock": 1 if reference else 0,
        "dep_bin": N.bin_ticks(N.DEPOSIT_BIN_S, dt),
        "queue_bin": N.bin_ticks(N.QUEUE_BIN_S, dt),
        "queue_r": N.QUEUE_RADIUS_M,
        "arrive_r2": arrive_r * arrive_r,
        "dynamic": int(nests.dynamic),
        "depot_step": depot.speed * dt,
        "pullback": depot.pullback,
        "clear_r2": depot.clearance * depot.clearance,
        "idle_min": depot.idle_minutes,
        "drift": depot.drift,
        "drift_margin": depot.drift_margin,
        "switch_every": int(round(mech.switch_period / dt)),
        "giveup_every": int(round(mech.give_up_period / dt)),
        "informed_rule": S.RULE_MPFA if mech.informed_turn == "mpfa" else S.RULE_CPFA,
        "avoid_rule": S.RULE_MPFA if mech.avoidance == "mpfa" else S.RULE_CPFA,
    }
    for name, value in values.items():
        c[0][name] = value
    return c


__all__ = ["LayoutError", "Simulation", "TrialResult", "TrialSeeds"]
