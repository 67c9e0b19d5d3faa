"""Named configurations: the paper's 36-cell grid, its GA training cell, the CPFAExample foot-bot setup,
and swarms of foot-bots beyond the paper (``swarm-1k``, ``swarm-10k``: team sizes where the crowd at the
nest decides).

Paper Sec. 5: robots {4, 6, 8, 10} x arena {6, 8, 10} m (64/128/256 resources) x {clustered, powerlaw,
random}, 1200 s trials; the GA trained on 6 robots / 128 / powerlaw / 8 x 8 m with 720 s trials.
"""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path

from llmforage.config.models import (
    DISTRIBUTIONS,
    PAPER_RESOURCES,
    ArenaConfig,
    CPFAParams,
    PheromoneConfig,
    ResourceConfig,
    SimConfig,
    TrialConfig,
)

#: The shipped GA-CPFA parameters (data/ga_cpfa_paper.toml; data/README.txt says how they were made).
SHIPPED_PARAMS = Path(__file__).resolve().parents[1] / "data" / "ga_cpfa_paper.toml"

PAPER_ROBOTS = (4, 6, 8, 10)
PAPER_ARENAS = (6.0, 8.0, 10.0)
PAPER_DURATION = 1200.0
PAPER_TRIALS = 10


def paper_cell(robots: int, arena: float, distribution: str, **trial: object) -> SimConfig:
    return SimConfig(
        arena=ArenaConfig(size=arena),
        resources=ResourceConfig(count=PAPER_RESOURCES[float(arena)], distribution=distribution),
        trial=TrialConfig(robots=robots, duration=trial.pop("duration", PAPER_DURATION), **trial),
    )


def paper_grid(**trial: object) -> list[SimConfig]:
    """The 36 configurations in the paper's order: distribution, then team size, then arena."""
    return [
        paper_cell(r, a, d, **dict(trial)) for d in DISTRIBUTIONS for r in PAPER_ROBOTS for a in PAPER_ARENAS
    ]


def paper_training_cell(**trial: object) -> SimConfig:
    """The GA's training configuration (paper Sec. 5.1): 6 robots, 8 x 8 m, 128 powerlaw, 720 s."""
    return paper_cell(6, 8.0, "powerlaw", duration=trial.pop("duration", 720.0), **trial)


def footbot_example(duration: float = 1800.0, **trial: object) -> SimConfig:
    """CPFA-ARGoS experiments/CPFAExample.xml: 6 foot-bots, 10 x 10 m, 256 powerlaw, its parameters."""
    return SimConfig(
        robot="footbot",
        arena=ArenaConfig(size=10.0),
        resources=ResourceConfig(count=256, distribution="powerlaw"),
        params=CPFAParams(),
        trial=TrialConfig(robots=6, duration=duration, **trial),
    )


def swarm(robots: int, arena: float, items: int, duration: float = 1800.0, **trial: object) -> SimConfig:
    """A foot-bot swarm with the CPFAExample parameters and powerlaw items; room for two pheromones per
    robot (CPFA-ARGoS keeps every pheromone; 256 would drop most of a big swarm's trails).

    CHOICE: its robots start on their first edge targets (``trial.start = "edge"``).  With the reference
    start-up every robot first drives to within 0.05 m of the nest centre, one at a time: 400 foot-bots at
    this density get none there in 240 s (all DEPARTING, 67 % of the time avoiding), so a swarm would
    spend its trial queueing.  ``start="nest"`` keeps the reference rule (the team-size curve uses it)."""
    trial.setdefault("start", "edge")
    return SimConfig(
        robot="footbot",
        arena=ArenaConfig(size=arena),
        resources=ResourceConfig(count=items, distribution="powerlaw"),
        params=CPFAParams(),
        trial=TrialConfig(robots=robots, duration=duration, **trial),
        pheromones=PheromoneConfig(capacity=max(256, 2 * robots)),
    )


def constant_density_swarm(robots: int, duration: float = 1800.0, **trial: object) -> SimConfig:
    """N foot-bots at CPFAExample's density: arena 10 * sqrt(N / 6) m, 256 * N / 6 powerlaw items."""
    return swarm(robots, round(10.0 * math.sqrt(robots / 6.0), 3), round(256 * robots / 6), duration, **trial)


#: The swarm presets: (robots, arena side in m, powerlaw items).
SWARM_PRESETS: dict[str, tuple[int, float, int]] = {
    "swarm-1k": (1_000, 25.0, 2_500),
    "swarm-10k": (10_000, 50.0, 10_000),
}


def swarm_preset(name: str, duration: float = 1800.0, **trial: object) -> SimConfig:
    if name not in SWARM_PRESETS:
        raise ValueError(f"preset = {name!r}; allowed: {', '.join(SIM_PRESETS)}")
    robots, arena, items = SWARM_PRESETS[name]
    return swarm(robots, arena, items, duration, **trial)


#: Every named single configuration (``llmforage run --preset NAME``).
SIM_PRESETS = {
    "cpfa-example": footbot_example,
    "paper-training": paper_training_cell,
    **{name: partial(swarm_preset, name) for name in SWARM_PRESETS},
}

GRIDS = {"paper": paper_grid}
