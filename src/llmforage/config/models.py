"""Frozen configuration models (design.md "config"; spec/cpfa.md for every default).

Every model rejects unknown keys (``extra="forbid"``) and every number has a validated range, so a typo
or an out-of-range value fails loudly with the field's dotted name and its allowed range
(:func:`llmforage.config.errors.format_validation_error`).  Angles are radians everywhere.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

FOUR_PI = 4.0 * math.pi


class Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)

    def config_hash(self) -> str:
        """A stable 16-hex-digit hash of the canonical JSON form (sorted keys)."""
        text = json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


PARAM_NAMES: tuple[str, ...] = ("p_s", "p_r", "rho_u", "lambda_i", "lambda_sf", "lambda_lp", "lambda_d")


class CPFAParams(Frozen):
    """The 7 parameters the GA tunes (paper Table 1); defaults = CPFA-ARGoS experiments/CPFAExample.xml."""

    p_s: float = Field(0.504, ge=0.0, le=1.0, description="P(switch travelling->searching) per 0.5 s check")
    p_r: float = Field(0.001, ge=0.0, le=1.0, description="P(give up searching) per 0.5 s check")
    rho_u: float = Field(
        math.radians(7.0), ge=0.0, le=FOUR_PI, description="uninformed search variation (rad)"
    )
    lambda_i: float = Field(0.28, ge=0.0, le=20.0, description="informed-search decay per search step")
    lambda_sf: float = Field(4.27, ge=0.0, le=20.0, description="site-fidelity Poisson rate")
    lambda_lp: float = Field(3.75, ge=0.0, le=20.0, description="pheromone-laying Poisson rate")
    lambda_d: float = Field(0.03, ge=0.0, le=20.0, description="pheromone decay rate per second")

    def as_array(self):
        import numpy as np

        return np.array([getattr(self, n) for n in PARAM_NAMES], dtype=np.float64)

    @classmethod
    def from_array(cls, values) -> CPFAParams:
        return cls(**{n: float(v) for n, v in zip(PARAM_NAMES, values, strict=True)})


#: GA bounds per parameter, in PARAM_NAMES order (spec/cpfa.md).
PARAM_BOUNDS: dict[str, tuple[float, float]] = {
    name: (
        float(CPFAParams.model_fields[name].metadata[0].ge),
        float(CPFAParams.model_fields[name].metadata[1].le),
    )
    for name in PARAM_NAMES
}


class RobotPreset(Frozen):
    """A robot body and its motion model (spec/cpfa.md "Arena, robots, motion")."""

    name: str
    linear_speed: float = Field(gt=0.0, le=10.0, description="m/s")
    angular_speed: float = Field(gt=0.0, le=20.0, description="rad/s")
    radius: float = Field(gt=0.0, le=1.0, description="body radius, m")
    pickup_radius: float = Field(gt=0.0, le=5.0, description="m")
    density_radius: float = Field(gt=0.0, le=5.0, description="m, for the resource density count c")
    nest_radius: float = Field(gt=0.0, le=10.0, description="m")
    search_step: float = Field(gt=0.0, le=5.0, description="m per 0.5 s search step")
    motion: Literal["continuous", "turn_then_go"]
    walls: bool
    start: Literal["ring", "grid"]
    safety_distance: float = Field(gt=0.0, le=5.0, description="centre distance at which robots yield, m")
    arrival_tolerance: float = Field(0.05, gt=0.0, le=1.0, description="m, a target counts as reached")
    heading_gain: float = Field(3.0, gt=0.0, le=100.0, description="1/s, continuous-drive turn gain")
    turn_tolerance: float = Field(0.1, gt=0.0, le=math.pi, description="rad, turn-then-go heading slack")


ROBOT_PRESETS: dict[str, RobotPreset] = {
    # TurtleBot3 Burger as in the paper's Gazebo setup; body 0.105 m is the Burger footprint (CHOICE).
    "turtlebot3": RobotPreset(
        name="turtlebot3",
        linear_speed=0.3,
        angular_speed=1.0,
        radius=0.105,
        pickup_radius=0.3,
        density_radius=math.sqrt(0.08),
        nest_radius=0.5,
        search_step=0.15,
        motion="continuous",
        walls=True,
        start="ring",
        safety_distance=0.4,
    ),
    # The foot-bot of CPFA-ARGoS (CPFAExample.xml).
    "footbot": RobotPreset(
        name="footbot",
        linear_speed=0.16,
        angular_speed=1.1,
        radius=0.085,
        pickup_radius=0.13,
        density_radius=math.sqrt(0.08),
        nest_radius=0.25,
        search_step=0.08,
        motion="turn_then_go",
        walls=False,
        start="grid",
        safety_distance=0.3,
    ),
}

DISTRIBUTIONS = ("clustered", "powerlaw", "random")
#: The paper's resource count per arena side (6 m -> 64, 8 m -> 128, 10 m -> 256).
PAPER_RESOURCES = {6.0: 64, 8.0: 128, 10.0: 256}


def paper_resources(arena_size: float) -> int:
    """The paper's count for a 6/8/10 m arena; other sizes scale 128 by area (rounded to 4s)."""
    if float(arena_size) in PAPER_RESOURCES:
        return PAPER_RESOURCES[float(arena_size)]
    return max(4, int(round(128 * (arena_size / 8.0) ** 2 / 4.0)) * 4)


class ArenaConfig(Frozen):
    size: float = Field(8.0, ge=1.0, le=200.0, description="side of the square arena, m")
    wall_clearance: float = Field(
        0.1, ge=0.0, le=5.0, description="forage range = half-size - robot radius - this, m"
    )


class ResourceConfig(Frozen):
    count: int = Field(128, ge=1, le=1_000_000)
    distribution: Literal["clustered", "powerlaw", "random"] = "powerlaw"
    spacing: float = Field(0.15, gt=0.0, le=5.0, description="grid spacing inside a cluster, m")
    min_separation: float = Field(0.10, gt=0.0, le=5.0, description="minimum item-to-item distance, m")
    nest_clearance: float = Field(
        0.05, ge=0.0, le=5.0, description="extra distance beyond the nest radius, m"
    )
    max_tries: int = Field(10_000, ge=1, le=10_000_000, description="rejection-sampling tries per cluster")


class DecisionConfig(Frozen):
    """Which CPFA choices are decision points (spec/llm-foraging.md)."""

    starvation: bool = Field(False, description="fire SEARCH_STARVATION_DECISION (LLM mode); turns p_r off")
    t_s: float = Field(60.0, gt=0.0, le=1e6, description="s of unsuccessful search before the first event")
    t_q: float = Field(30.0, gt=0.0, le=1e6, description="s between later starvation events")


class TrialConfig(Frozen):
    robots: int = Field(6, ge=1, le=10_000)
    duration: float = Field(1200.0, gt=0.0, le=1e7, description="simulated seconds")
    tick: float = Field(0.1, gt=0.0, le=0.5, description="integration step, s; must divide 0.5 s")
    seed: int | None = Field(None, ge=0, le=2**63 - 1)

    @field_validator("tick")
    @classmethod
    def _tick_divides_check(cls, tick: float) -> float:
        ratio = 0.5 / tick
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError("must divide the 0.5 s CPFA check (e.g. 0.1, 0.05, 1/32)")
        return tick


class PheromoneConfig(Frozen):
    capacity: int = Field(256, ge=1, le=100_000, description="pheromones kept per trial; weakest dropped")
    threshold: float = Field(0.001, gt=0.0, lt=1.0, description="a pheromone is removed at weight <= this")


class SimConfig(Frozen):
    """One configuration: everything a trial needs except its seed's per-trial children."""

    robot: Literal["turtlebot3", "footbot"] = "turtlebot3"
    arena: ArenaConfig = ArenaConfig()
    resources: ResourceConfig = ResourceConfig()
    params: CPFAParams = CPFAParams()
    trial: TrialConfig = TrialConfig()
    decisions: DecisionConfig = DecisionConfig()
    pheromones: PheromoneConfig = PheromoneConfig()

    @property
    def preset(self) -> RobotPreset:
        return ROBOT_PRESETS[self.robot]

    def label(self) -> str:
        return (
            f"{self.trial.robots}r-{self.arena.size:g}m-{self.resources.count}-{self.resources.distribution}"
        )
