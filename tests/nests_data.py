"""A recorded trial with four dynamic depots (docs/mpfa.md, "Dynamic depots"): the MPFA's foot-bot
configuration of docs/mpfa.md, shortened to 240 s, for the tests of the pictures and the viewer (helper).
"""

from __future__ import annotations

from llmforage.config.models import SimConfig
from llmforage.engine.sim import Simulation
from llmforage.engine.trajectory import Trajectory
from llmforage.policies.cpfa import CPFAPolicy

SEED = 5


def four_depots(duration: float = 240.0) -> SimConfig:
    """Four dynamic depots in the quadrants, arrival at twice the nest radius, robots in start boxes."""
    return SimConfig(
        robot="footbot",
        arena={"size": 10.0},
        resources={"count": 384, "distribution": "random"},
        trial={"robots": 24, "duration": duration, "tick": 1 / 32, "start": "edge"},
        nests={"count": 4, "layout": "quadrants", "arrival_factor": 2.0, "start": "box", "dynamic": True},
        mechanics={
            "control_rate": 32,
            "switch_period": 5.0,
            "give_up_period": 5.0,
            "informed_turn": "mpfa",
            "avoidance": "mpfa",
        },
    )


def record_four_depots(seed: int = SEED, record_every: int = 32) -> Trajectory:
    """One recorded trial of ``four_depots()`` under the CPFA (a frame a second)."""
    sim = Simulation(four_depots(), [seed], record_every=record_every)
    sim.run(CPFAPolicy())
    return sim.trajectory()
