"""Bodies driven by fixed wheel commands, with no controller: the contact cases of
docs/reference-mechanics.md ("Contacts between robots"), which the tests run here, in ARGoS 3's own
dynamics2d (data/argos_contact_cases.json) and in pymunk, and compare.

Each robot holds one command (forward speed v, turn rate w) for the whole run.  As in dynamics2d, the
direction of a robot's linear velocity is set from its heading at the start of each tick (the differential
steering sets the control body's velocity once per tick), and the body follows a new command one physics
step late (engine.motion_reference's ``lag``: here every command is new at t = 0).  Everything after that
is the engine's own code for the reference controller's bodies: the neighbour gathering, and the contact
model of the configuration (engine.bodies, engine.dynamics).

    poses, speeds = drive(cfg, poses, commands, duration)   # poses after every tick (ticks + 1, n, 3)
"""

from __future__ import annotations

import numpy as np

from llmforage.config.models import SimConfig
from llmforage.engine import state as S
from llmforage.engine.bodies import drive_wheels
from llmforage.engine.sim import make_consts


def drive(
    cfg: SimConfig, poses: np.ndarray, commands: np.ndarray, duration: float
) -> tuple[np.ndarray, np.ndarray]:
    """Robots of ``cfg``'s preset and contact model at ``poses`` (n, 3: x, y, heading), each driven by
    ``commands`` (n, 2: forward speed m/s, turn rate rad/s, counter-clockwise positive) for ``duration``
    seconds of ``cfg.trial.tick``: the poses after every tick (ticks + 1, n, 3) and the robots' speeds at
    the end (m/s)."""
    poses = np.asarray(poses, dtype=np.float64)
    commands = np.asarray(commands, dtype=np.float64)
    n = len(poses)
    if poses.shape != (n, 3) or commands.shape != (n, 2) or n < 1:
        raise ValueError("poses: (n, 3) x, y, heading; commands: (n, 2) speed, turn rate")
    dt = float(cfg.trial.tick)
    n_ticks = int(round(duration / dt))
    consts = make_consts(cfg, dt, max(1, int(round(0.5 / dt))))
    rb = np.zeros((1, n), dtype=S.ROBOT)[0]
    rb["x"], rb["y"], rb["th"] = poses[:, 0], poses[:, 1], poses[:, 2]
    rb["c_with"] = -1
    trials = np.zeros(1, dtype=S.TRIAL)
    trials["n_robots"] = n
    half = cfg.arena.size / 2.0 - cfg.preset.radius
    trials["wall"] = half if cfg.preset.walls else 1e9
    out = np.zeros((n_ticks + 1, n, 3))
    speeds = np.zeros(n)
    drive_wheels(rb, trials, consts, commands, n_ticks, out, speeds)
    return out, speeds


__all__ = ["drive"]
