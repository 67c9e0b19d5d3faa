"""Named configurations: the paper's 36-cell grid, its GA training cell, the CPFAExample foot-bot setup.

Paper Sec. 5: robots {4, 6, 8, 10} x arena {6, 8, 10} m (64/128/256 resources) x {clustered, powerlaw,
random}, 1200 s trials; the GA trained on 6 robots / 128 / powerlaw / 8 x 8 m with 720 s trials.
"""

from __future__ import annotations

from pathlib import Path

from llmforage.config.models import (
    DISTRIBUTIONS,
    PAPER_RESOURCES,
    ArenaConfig,
    CPFAParams,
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


GRIDS = {"paper": paper_grid}
