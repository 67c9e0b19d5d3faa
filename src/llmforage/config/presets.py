"""Named configurations: the paper's 36-cell grid, its GA training cell, the CPFAExample foot-bot setup,
the MPFA reference's experiment (docs/mpfa.md, "Agreement with the reference") and swarms of foot-bots
beyond the paper at the MPFA's density with dynamic depots on a grid (``swarm-1k``, ``swarm-10k``;
docs/mpfa.md, "Swarms").

Paper Sec. 5: robots {4, 6, 8, 10} x arena {6, 8, 10} m (64/128/256 resources) x {clustered, powerlaw,
random}, 1200 s trials; the GA trained on 6 robots / 128 / powerlaw / 8 x 8 m with 720 s trials.
"""

from __future__ import annotations

import json
import math
from functools import partial
from importlib import resources
from pathlib import Path
from typing import Any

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


# --- the MPFA reference's experiment and swarms at its density ---------------------------------------

#: The variants of the MPFA reference: its own CPFA (one nest), static nests, dynamic depots.
MPFA_VARIANTS = ("CPFA", "static_MPFA", "dynamic_MPFA")
#: The MPFA experiment's density: 24 foot-bots, 384 targets and 4 nests on 10 x 10 m.
MPFA_ROBOTS_PER_M2 = 0.24
MPFA_ITEMS_PER_ROBOT = 16
MPFA_ROBOTS_PER_DEPOT = 6
#: The reference stops at 88 % of its targets: 338 of 384.
MPFA_GOAL_FRACTION = 0.88


def mpfa_reference() -> dict[str, Any]:
    """data/mpfa_reference.json: per variant and distribution, the parameters and the recorded minutes."""
    return json.loads(resources.files("llmforage").joinpath("data/mpfa_reference.json").read_text())


def mpfa_params(variant: str, distribution: str) -> CPFAParams:
    """The GA-tuned parameters of the reference's experiment file for that variant and distribution."""
    if variant not in MPFA_VARIANTS:
        raise ValueError(f"variant = {variant!r}; allowed: {', '.join(MPFA_VARIANTS)}")
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution = {distribution!r}; allowed: {', '.join(DISTRIBUTIONS)}")
    return CPFAParams(**mpfa_reference()["variants"][variant][distribution]["params"])


def mpfa_config(
    variant: str,
    distribution: str,
    duration: float = 2400.0,
    robots: int = 24,
    arena: float = 10.0,
    items: int = 384,
    depots: int = 4,
    params: CPFAParams | None = None,
) -> SimConfig:
    """One case of the MPFA reference's experiment (its CPFA folder's, Static_MPFA's or Dynamic_MPFA's
    files; docs/mpfa.md, "The MPFA controller"):

    - foot-bots ticking 32 times a second, p_s and p_r tested every 5 s, the MPFA's avoidance; the MPFA
      variants' spiral informed turn (the CPFA folder's files of the recorded era turn as CPFA-ARGoS);
    - a nest counts as reached at twice its radius; robots start uniform in 1 m boxes around the nests
      (the CPFA: in [-0.6, 0.6]^2 around its one nest), facing anywhere, on their first edge targets;
    - random, 6 clusters of 8 x 8, or powerlaw items; the time of the 88 % deposit is recorded.

    ``depots`` (a square: 4 is the reference's quadrants, k^2 a k x k grid of cell centres) is for the MPFA
    variants; the CPFA has one nest, and with more robots than a 1.2 m box holds they start on the
    preset's grid around it."""
    params = params if params is not None else mpfa_params(variant, distribution)
    central = variant == "CPFA"
    nests: dict[str, Any] = {"arrival_factor": 2.0, "dynamic": variant == "dynamic_MPFA"}
    if central:
        nests.update(start="box", start_box=1.2) if robots <= 24 else nests.update(start="grid")
    else:
        layout = "quadrants" if depots == 4 and arena == 10.0 else "grid"
        nests.update(count=depots, layout=layout, start="box", start_box=1.0)
    return SimConfig(
        robot="footbot",
        arena=ArenaConfig(size=arena),
        resources=ResourceConfig(count=items, distribution=distribution, clusters=6),
        params=params,
        trial=TrialConfig(
            robots=robots, duration=duration, tick=1.0 / 32.0, start="edge", goal_fraction=MPFA_GOAL_FRACTION
        ),
        pheromones=PheromoneConfig(capacity=max(256, 2 * robots)),
        nests=nests,
        mechanics={
            "control_rate": 32.0,
            "switch_period": 5.0,
            "give_up_period": 5.0,
            "informed_turn": "cpfa-argos" if central else "mpfa",
            "avoidance": "mpfa",
        },
    )


def mpfa_swarm(
    robots: int, variant: str = "dynamic_MPFA", distribution: str = "random", duration: float = 1800.0
) -> SimConfig:
    """``robots`` foot-bots at the MPFA experiment's density: 0.24 robots and 3.84 items per m^2, and for
    the MPFA variants a depot per 6 robots on a k x k grid (k = round(sqrt(robots / 6)); CHOICE: the
    reference's 4 depots for 24 robots, kept per robot), with that variant's reference parameters for the
    distribution.  24 robots is the reference's own experiment.  CHOICE: random items by default; a powerlaw
    layout's largest clusters (tens of metres wide for thousands of robots) find no spot clear of a grid of
    depots a few metres apart."""
    side, items, depots = mpfa_scale(robots)
    return mpfa_config(variant, distribution, duration, robots=robots, arena=side, items=items, depots=depots)


def mpfa_scale(robots: int) -> tuple[float, int, int]:
    """(arena side in m, items, depots) of ``robots`` robots at the MPFA experiment's density."""
    side = round(10.0 * math.sqrt(robots / (MPFA_ROBOTS_PER_M2 * 100.0)), 3)
    k = max(1, round(math.sqrt(robots / MPFA_ROBOTS_PER_DEPOT)))
    return side, MPFA_ITEMS_PER_ROBOT * robots, k * k


#: The swarm presets: (robots, arena side in m, random items, depots): dynamic depots at the MPFA's density.
SWARM_PRESETS: dict[str, tuple[int, float, int, int]] = {
    name: (robots, *mpfa_scale(robots)) for name, robots in (("swarm-1k", 1_000), ("swarm-10k", 10_000))
}


def swarm_preset(name: str, duration: float = 1800.0) -> SimConfig:
    if name not in SWARM_PRESETS:
        raise ValueError(f"preset = {name!r}; allowed: {', '.join(SIM_PRESETS)}")
    return mpfa_swarm(SWARM_PRESETS[name][0], "dynamic_MPFA", "random", duration)


#: Every named single configuration (``llmforage run --preset NAME``).
SIM_PRESETS = {
    "cpfa-example": footbot_example,
    "paper-training": paper_training_cell,
    **{name: partial(swarm_preset, name) for name in SWARM_PRESETS},
}

GRIDS = {"paper": paper_grid}
