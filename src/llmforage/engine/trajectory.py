"""Recorded trajectories: every k ticks, poses, states, carrying, deposits and resources left, plus the event
log (pickups, deposits, pheromones laid, decision requests and actions), to one compressed ``.npz`` file.

Pictures, animations and the viewer read this data and never drive the simulation (docs/design.md).  Pheromone
weights need no per-frame storage: a pheromone's weight is a function of its laying event and the clock
the engine used (engine.pheromones.weight), and it is gone at weight <= threshold, so ``pheromones_at``
reconstructs the list exactly from the laying events.

Event rows are (time, robot, kind, a, b, c, d), read by column name (engine.codes.LogColumn: ``TIME``,
``ROBOT``, ``KIND``, and the payload a-d by kind): pickup (item, density, site x, site y), deposit (trial
total, x, y), pheromone (x, y, decay stamp, nest), request (event, x, y), action (action, event, slot),
give_up (by decision, x, y), search (informed, x, y).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from llmforage.engine.codes import LogColumn, LogKind

#: Event kinds by their code (engine.codes.LogKind).
LOG_KINDS = tuple(k.name.lower() for k in LogKind)
FORMAT_VERSION = 2
PHEROMONE_UPDATE_S = 0.5


@dataclass
class Trajectory:
    dt: float
    record_every: int
    poses: np.ndarray  # (F, B, R, 3) float32: x, y, heading
    robot_state: np.ndarray  # (F, B, R) int8 RobotState
    carrying: np.ndarray  # (F, B, R) int8
    deposited: np.ndarray  # (F, B) int32
    remaining: np.ndarray  # (F, B) int32
    robots: np.ndarray  # (B,) robots per trial
    items: list[np.ndarray]  # per trial (N_b, 2)
    events: list[np.ndarray]  # per trial (E_b, 7): columns codes.LogColumn
    arena_size: np.ndarray
    forage_half: np.ndarray
    nest_radius: float
    robot_radius: float
    lambda_d: np.ndarray
    pheromone_threshold: float
    seeds: np.ndarray
    configs: list[str]  # SimConfig JSON per trial
    pheromone_capacity: int = 256
    pheromone_clock: int = 0  # 0 continuous decay, 1 CPFA-ARGoS (whole-second stamps, 0.5 s updates)
    #: (F, B, N, 2) float32: each nest's position in each frame (dynamic depots move); None: one nest at the
    #: origin.  ``n_nests[b]``: how many of the N are trial b's.
    nests: np.ndarray | None = None
    n_nests: np.ndarray | None = None

    def nest_positions(self, trial: int, frame: int | None = None) -> np.ndarray:
        """(N_b, 2) trial ``trial``'s nests at frame ``frame`` (None: all frames, (F, N_b, 2))."""
        if self.nests is None:
            track = np.zeros((self.poses.shape[0], 1, 2), dtype=np.float32)
        else:
            track = self.nests[:, trial, : int(self.n_nests[trial])]
        return track if frame is None else track[frame]

    @property
    def frame_times(self) -> np.ndarray:
        return np.arange(self.poses.shape[0]) * self.dt * self.record_every

    @property
    def n_trials(self) -> int:
        return int(self.poses.shape[1])

    def events_of(self, trial: int, kind: str) -> np.ndarray:
        ev = self.events[trial]
        return ev[ev[:, LogColumn.KIND] == LOG_KINDS.index(kind)]

    def carried(self) -> np.ndarray:
        """(F, B) resources held by robots at each frame."""
        return self.carrying.astype(np.int64).sum(axis=2)

    def items_alive_at(self, trial: int, t: float) -> np.ndarray:
        """Boolean mask over the trial's items: still in the arena at time t."""
        alive = np.ones(len(self.items[trial]), dtype=bool)
        picks = self.events_of(trial, "pickup")
        alive[picks[picks[:, LogColumn.TIME] <= t + 1e-9, LogColumn.PICKUP_ITEM].astype(np.int64)] = False
        return alive

    def pheromones_at(self, trial: int, t: float, nest: int | None = None) -> np.ndarray:
        """(P, 3) active pheromones at time t: x, y, weight (only nest ``nest``'s list, when given)."""
        laid = self.events_of(trial, "pheromone")
        # The engine keeps at most `capacity` pheromones, replacing the oldest (= weakest) one when full,
        # so the list at time t is among the last `capacity` laid.
        laid = laid[laid[:, LogColumn.TIME] <= t + 1e-9][-self.pheromone_capacity :]
        w = self.pheromone_weight(trial, laid, t)
        keep = w > self.pheromone_threshold
        if nest is not None:
            keep &= laid[:, LogColumn.D] == nest
        if not keep.any():
            return np.zeros((0, 3))
        x, y = laid[keep, LogColumn.PHEROMONE_X], laid[keep, LogColumn.PHEROMONE_Y]
        return np.stack([x, y, w[keep]], axis=1)

    def pheromone_weight(self, trial: int, laid: np.ndarray, t: float) -> np.ndarray:
        """Weights at time t of pheromone-laying event rows (engine.pheromones.weight, vectorised)."""
        lam = self.lambda_d[trial]
        if self.pheromone_clock == 0:
            return np.exp(-lam * (t - laid[:, LogColumn.TIME]))
        updated = np.floor(t / PHEROMONE_UPDATE_S + 1e-9) * PHEROMONE_UPDATE_S
        stamp = laid[:, LogColumn.PHEROMONE_STAMP]
        return np.where(updated <= laid[:, LogColumn.TIME] + 1e-9, 1.0, np.exp(-lam * (updated - stamp)))

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {
            "poses": self.poses,
            "robot_state": self.robot_state,
            "carrying": self.carrying,
            "deposited": self.deposited,
            "remaining": self.remaining,
            "robots": self.robots,
            "arena_size": self.arena_size,
            "forage_half": self.forage_half,
            "lambda_d": self.lambda_d,
            "seeds": self.seeds,
        }
        if self.nests is not None:
            arrays["nests"] = self.nests
            arrays["n_nests"] = self.n_nests
        for b, (items, ev) in enumerate(zip(self.items, self.events, strict=True)):
            arrays[f"items_{b}"] = items
            arrays[f"events_{b}"] = ev
        meta = {
            "format_version": FORMAT_VERSION,
            "dt": self.dt,
            "record_every": self.record_every,
            "nest_radius": self.nest_radius,
            "robot_radius": self.robot_radius,
            "pheromone_threshold": self.pheromone_threshold,
            "pheromone_capacity": self.pheromone_capacity,
            "pheromone_clock": self.pheromone_clock,
            "configs": self.configs,
            "log_kinds": list(LOG_KINDS),
        }
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        with path.open("wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        with np.load(Path(path)) as data:
            meta = json.loads(bytes(data["meta"]).decode())
            if meta.get("format_version") != FORMAT_VERSION:
                raise ValueError(f"{path}: unsupported trajectory format {meta.get('format_version')}")
            nb = int(data["poses"].shape[1])
            return cls(
                dt=meta["dt"],
                record_every=meta["record_every"],
                poses=data["poses"],
                robot_state=data["robot_state"],
                carrying=data["carrying"],
                deposited=data["deposited"],
                remaining=data["remaining"],
                robots=data["robots"],
                items=[data[f"items_{b}"] for b in range(nb)],
                events=[data[f"events_{b}"] for b in range(nb)],
                arena_size=data["arena_size"],
                forage_half=data["forage_half"],
                nest_radius=meta["nest_radius"],
                robot_radius=meta["robot_radius"],
                lambda_d=data["lambda_d"],
                pheromone_threshold=meta["pheromone_threshold"],
                seeds=data["seeds"],
                configs=meta["configs"],
                pheromone_capacity=int(meta["pheromone_capacity"]),
                pheromone_clock=int(meta["pheromone_clock"]),
                nests=data.get("nests"),
                n_nests=data.get("n_nests"),
            )
