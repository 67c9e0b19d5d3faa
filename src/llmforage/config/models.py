"""Frozen configuration models (docs/design.md, "Configuration"; docs/cpfa.md for every default).

Every model rejects unknown keys (``extra="forbid"``) and every number has a validated range, so a typo
or an out-of-range value fails loudly with the field's dotted name and its allowed range
(:func:`llmforage.config.errors.format_validation_error`).  Angles are radians everywhere.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

FOUR_PI = 4.0 * math.pi


class Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)

    def config_hash(self) -> str:
        """A stable 16-hex-digit hash of the canonical JSON form (sorted keys)."""
        text = json.dumps(self._hashed(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def _hashed(self) -> dict:
        return self.model_dump(mode="json")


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


#: GA bounds per parameter, in PARAM_NAMES order (docs/cpfa.md, "Parameters").
PARAM_BOUNDS: dict[str, tuple[float, float]] = {
    name: (
        float(CPFAParams.model_fields[name].metadata[0].ge),
        float(CPFAParams.model_fields[name].metadata[1].le),
    )
    for name in PARAM_NAMES
}


class RobotPreset(Frozen):
    """A robot body and how it moves (docs/cpfa.md, "Arena, robots, motion").

    The reference controller (docs/reference-mechanics.md) uses the speeds, sizes, step, controller period,
    turn command rate and proximity range; the ``continuous`` controller uses the speeds, sizes and its own
    motion law, safety distance, tolerance and gain.
    """

    name: str
    linear_speed: float = Field(gt=0.0, le=10.0, description="forward speed, m/s")
    angular_speed: float = Field(gt=0.0, le=20.0, description="turn rate in place, rad/s")
    radius: float = Field(gt=0.0, le=1.0, description="body radius, m")
    pickup_radius: float = Field(gt=0.0, le=5.0, description="m")
    density_radius: float = Field(gt=0.0, le=5.0, description="m, for the resource density count c")
    nest_radius: float = Field(gt=0.0, le=10.0, description="m")
    search_step: float = Field(gt=0.0, le=5.0, description="m per 0.5 s search step")
    walls: bool
    start: Literal["ring", "grid"]
    start_spacing: float = Field(0.2, gt=0.0, le=10.0, description="centre spacing of the start grid, m")
    forage_clearance: float = Field(
        ge=0.0, le=5.0, description="forage range = arena half-size - radius - this, m (default of arena)"
    )
    # reference controller
    control_period: float = Field(
        1.0 / 16.0, gt=0.0, le=1.0, description="reference controller period, s (CPFA-ARGoS: 16 Hz)"
    )
    turn_seconds_per_rad: float = Field(
        gt=0.0, le=100.0, description="s per rad the reference controller commands a turn for"
    )
    actuation_lag: float = Field(
        ge=0.0, le=1.0, description="s the body follows a wheel command late (one physics step)"
    )
    proximity_range: float = Field(0.1, gt=0.0, le=5.0, description="proximity rays beyond the body, m")
    proximity_curve: Literal["footbot", "exponential"] = Field(
        description="reading of a ray that hits at distance d: the foot-bot sensor's 0.0100527 / (d + "
        "0.000163144), 1 below 9.9 mm, or ARGoS's generic exp(-d)"
    )
    gripper_bump: float = Field(
        ge=0.0, le=0.5, description="radius of the bump at the front edge of the body the rays also see, m"
    )
    # contact dynamics of the reference controller (engine.dynamics)
    mass: float = Field(gt=0.0, le=1000.0, description="body mass, kg")
    drive_force: float = Field(
        gt=0.0, le=1e5, description="most force the wheels servo the body to its command with, N"
    )
    contact_friction: float = Field(ge=0.0, le=10.0, description="friction coefficient between two bodies")
    physics_step: float = Field(
        gt=0.0, le=0.1, description="contact solver step, s (ARGoS: 10 steps per 1/16 s tick)"
    )
    solver_iterations: int = Field(ge=1, le=1000, description="impulse iterations per physics step")
    # continuous controller
    motion: Literal["continuous", "turn_then_go"]
    safety_distance: float = Field(gt=0.0, le=5.0, description="centre distance at which robots yield, m")
    arrival_tolerance: float = Field(0.05, gt=0.0, le=1.0, description="m, a target counts as reached")
    heading_gain: float = Field(3.0, gt=0.0, le=100.0, description="1/s, continuous-drive turn gain")
    turn_tolerance: float = Field(0.1, gt=0.0, le=math.pi, description="rad, turn-then-go heading slack")


ROBOT_PRESETS: dict[str, RobotPreset] = {
    # TurtleBot3 Burger as in the paper's Gazebo setup (0.3 m/s, 1.0 rad/s); body 0.105 m is the Burger
    # footprint (CHOICE).  Reference controller: CPFA-ARGoS's settings and cadence (the paper's code is a
    # migration of it), with turns commanded at the robot's true rate (CHOICE: the foot-bot's under-rotation
    # comes from its own wheel geometry, which a TurtleBot port would not share) and Gazebo's 1 ms physics
    # step as the actuation lag.  It starts on the reference's grid, spaced for its body (CHOICE: a ring of
    # robots all heading for the origin is symmetric and never resolves).
    "turtlebot3": RobotPreset(
        name="turtlebot3",
        linear_speed=0.3,
        angular_speed=1.0,
        radius=0.105,
        pickup_radius=0.3,
        density_radius=math.sqrt(0.08),
        nest_radius=0.5,
        search_step=0.15,
        walls=True,
        start="grid",
        start_spacing=0.24,
        forage_clearance=0.1,
        turn_seconds_per_rad=1.0,
        actuation_lag=0.001,
        # CHOICE: the reference controller's ring as ARGoS's generic proximity sensor (exp(-d)), no bump
        proximity_curve="exponential",
        gripper_bump=0.0,
        # CHOICE, dynamics2d's contact model with the Burger's constants: 1 kg (ROBOTIS e-Manual,
        # TurtleBot3 Burger specification); drive force = the traction of its wheels on the floor, mu m g
        # with mu = 1 (the XL430-W250 motors' stall torque, 1.4 N m at 11.1 V on 0.033 m wheels, is 85 N for
        # the pair, far above traction); friction between two bodies as the foot-bot's; stepped as
        # dynamics2d steps
        mass=1.0,
        drive_force=9.81,
        contact_friction=0.49,
        physics_step=1.0 / 160.0,
        solver_iterations=10,
        motion="continuous",
        safety_distance=0.4,
    ),
    # The foot-bot of CPFA-ARGoS (CPFAExample.xml): wheels 16 cm/s forward and +-8 cm/s turning on a 0.14 m
    # axis, 8/7 rad/s; BaseController commands a turn for 0.105 m x degrees / 8 cm/s = 0.752 s per rad; in
    # dynamics2d (10 sub-steps per 1/16 s tick) the body follows a new wheel command one sub-step late.
    # Body, sensor and contact constants are ARGoS 3's (file names of its source tree):
    # dynamics2d_footbot_model.cpp (radius 0.085036758 m, base 1.6 kg + gripper 1.6 / 20 kg, friction
    # 0.7 per shape, so 0.7 * 0.7 between two robots, max force 15 N of the wheels' pivot joint),
    # footbot_proximity_default_sensor.cpp (the reading curve), dynamics2d_engine / physics_engine.cpp
    # (10 steps per tick and 10 solver iterations), and the gripper's 0.01 m disc at the front edge.
    "footbot": RobotPreset(
        name="footbot",
        linear_speed=0.16,
        angular_speed=0.16 / 0.14,
        radius=0.085036758,
        pickup_radius=0.13,
        density_radius=math.sqrt(0.08),
        nest_radius=0.25,
        search_step=0.08,
        walls=False,
        start="grid",
        forage_clearance=0.0,
        turn_seconds_per_rad=0.105 * 180.0 / math.pi / 8.0,
        actuation_lag=1.0 / 160.0,
        proximity_curve="footbot",
        gripper_bump=0.01,
        mass=1.6 + 1.6 / 20.0,
        drive_force=15.0,
        contact_friction=0.7 * 0.7,
        physics_step=1.0 / 160.0,
        solver_iterations=10,
        motion="turn_then_go",
        safety_distance=0.3,
    ),
}

CONTROLLERS = ("reference", "continuous")
#: How the reference controller's bodies touch: dynamics (discs with mass servoed to their wheels by a
#: bounded force, as ARGoS's dynamics2d) or geometric (a robot's move loses its component towards another).
CONTACT_MODELS = ("dynamics", "geometric")

DISTRIBUTIONS = ("clustered", "powerlaw", "random")
#: The paper's resource count per arena side (6 m -> 64, 8 m -> 128, 10 m -> 256).
PAPER_RESOURCES = {6.0: 64, 8.0: 128, 10.0: 256}


def paper_resources(arena_size: float) -> int:
    """The paper's count for a 6/8/10 m arena; other sizes scale 128 by area (rounded to 4s)."""
    if float(arena_size) in PAPER_RESOURCES:
        return PAPER_RESOURCES[float(arena_size)]
    return max(4, int(round(128 * (arena_size / 8.0) ** 2 / 4.0)) * 4)


class ArenaConfig(Frozen):
    size: float = Field(8.0, ge=1.0, le=1000.0, description="side of the square arena, m")
    wall_clearance: float | None = Field(
        None,
        ge=0.0,
        le=5.0,
        description="forage range = half-size - robot radius - this, m (default: the robot preset's)",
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
    clusters: int = Field(
        4, ge=1, le=100_000, description="clusters of the clustered distribution (CPFA-ARGoS 4, MPFA 6)"
    )


#: Seeds (a run's base seed, a trial's seed) stay within [0, MAX_SEED]: they are stored as 64-bit integers.
MAX_SEED = 2**62


def draw_seed() -> int:
    """A base seed from fresh entropy, for an unseeded run (which records it)."""
    import numpy as np

    return int(np.random.SeedSequence().entropy % MAX_SEED)


class DecisionConfig(Frozen):
    """Which CPFA choices are decision points (docs/llm-foraging.md, "Three decision points")."""

    starvation: bool = Field(False, description="fire SEARCH_STARVATION_DECISION (LLM mode); turns p_r off")
    t_s: float = Field(60.0, gt=0.0, le=1e6, description="s of unsuccessful search before the first event")
    t_q: float = Field(30.0, gt=0.0, le=1e6, description="s between later starvation events")


class TrialConfig(Frozen):
    robots: int = Field(6, ge=1, le=10_000)
    duration: float = Field(1200.0, gt=0.0, le=1e7, description="simulated seconds")
    tick: float = Field(0.1, gt=0.0, le=0.5, description="integration step, s; must divide 0.5 s")
    seed: int | None = Field(None, ge=0, le=MAX_SEED, description="base seed of a run (trial i: seed + i)")
    start_jitter: float = Field(
        0.001,
        ge=0.0,
        le=0.1,
        description="each robot's start pose is off its grid pose by up to this (m; and as many rad of "
        "heading), drawn from the trial's seed: a start grid's exact symmetry, which rounding breaks in "
        "ARGoS, would otherwise hold forever",
    )
    start: Literal["nest", "edge"] = Field(
        "nest",
        description="reference controller's first target: nest (CPFA-ARGoS: every robot first drives to the "
        "nest centre) or edge (CHOICE for swarms: each robot starts on its first edge target)",
    )

    goal_fraction: float | None = Field(
        None,
        gt=0.0,
        le=1.0,
        description="record when the deposits first reach ceil(this x the items) (the MPFA's stop rule: "
        "0.88, 338 of 384); the trial still runs its duration",
    )

    def goal_deposits(self, items: int) -> int | None:
        """The deposit whose time ``goal_fraction`` records, of a trial of ``items`` items (None: no goal)."""
        if self.goal_fraction is None:
            return None
        return math.ceil(self.goal_fraction * items - 1e-9)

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


NEST_LAYOUTS = ("centre", "quadrants", "grid", "custom")


class DepotConfig(Frozen):
    """How a dynamic depot moves (docs/mpfa.md, "Dynamic depots"); defaults = Dynamic_MPFA's constants."""

    speed: float = Field(
        0.032, gt=0.0, le=1.0, description="m/s a depot moves towards its target (MPFA: 1 mm per 1/32 s tick)"
    )
    pullback: float = Field(
        0.25, ge=0.0, le=5.0, description="m the centroid target is pulled back towards the depot"
    )
    clearance: float = Field(
        0.5,
        ge=0.0,
        le=5.0,
        description="m: a waypoint or site this close pushes the target one more pullback",
    )
    idle_minutes: int = Field(
        2, ge=1, le=100_000, description="whole minutes without a visit before a depot drifts"
    )
    drift: float = Field(
        1.25, ge=0.0, le=100.0, description="m, half-width per axis of an idle depot's drift"
    )
    drift_margin: float = Field(
        0.5, ge=0.0, le=100.0, description="m a drift target stays inside the forage range"
    )


class NestConfig(Frozen):
    """The nests (docs/mpfa.md, "Nests"): one central nest (the CPFA), or several (the MPFA), static or
    dynamic depots.  A robot serves the nest nearest to it when it picks an item up or gives up."""

    count: int = Field(1, ge=1, le=10_000, description="number of nests")
    layout: Literal["centre", "quadrants", "grid", "custom"] = Field(
        "centre",
        description="centre (one nest at the origin), quadrants (four at (+-L/4, +-L/4)), grid (a k x k grid "
        "of the arena's cells' centres, count = k^2) or custom (positions)",
    )
    positions: tuple[tuple[float, float], ...] = Field(
        (), description="(x, y) of each nest, m (layout = custom)"
    )
    arrival_factor: float = Field(
        1.0, gt=0.0, le=10.0, description="a returning robot has arrived within this x nest radius (MPFA: 2)"
    )
    start: Literal["grid", "box"] = Field(
        "grid",
        description="robots split evenly over the nests in turn; grid: each nest's share on the preset's "
        "start grid around it; box: uniform in a start_box square around it, facing anywhere (MPFA)",
    )
    start_box: float = Field(1.0, gt=0.0, le=100.0, description="side of each nest's start box, m")
    dynamic: bool = Field(False, description="depots move towards their robots' finds (dynamic MPFA)")
    depot: DepotConfig = DepotConfig()

    @model_validator(mode="after")
    def _count_matches(self) -> NestConfig:
        if self.layout == "centre" and self.count != 1:
            raise ValueError(
                f"nests.count: layout 'centre' has exactly 1 nest (got {self.count}); allowed 1 (or "
                "layout quadrants, grid or custom)"
            )
        if self.layout == "quadrants" and self.count != 4:
            raise ValueError(
                f"nests.count: layout 'quadrants' has exactly 4 nests (got {self.count}); allowed 4"
            )
        if self.layout == "grid" and math.isqrt(self.count) ** 2 != self.count:
            raise ValueError(
                f"nests.count: layout 'grid' needs a square count (got {self.count}); allowed 1, 4, 9, ..."
            )
        if self.layout == "custom":
            if len(self.positions) != self.count:
                raise ValueError(
                    f"nests.positions: layout 'custom' needs nests.count = {self.count} positions, "
                    f"got {len(self.positions)}"
                )
        elif self.positions:
            raise ValueError("nests.positions: only for layout = 'custom'")
        return self

    def centres(self, arena_size: float) -> list[tuple[float, float]]:
        """Each nest's (x, y), in nest order."""
        if self.layout == "centre":
            return [(0.0, 0.0)]
        if self.layout == "quadrants":
            q = arena_size / 4.0
            # Dynamic_MPFA's order: (+,+), (+,-), (-,+), (-,-)
            return [(q, q), (q, -q), (-q, q), (-q, -q)]
        if self.layout == "grid":
            k = math.isqrt(self.count)
            cell = arena_size / k
            return [(-arena_size / 2 + (i + 0.5) * cell, -arena_size / 2 + (j + 0.5) * cell)
                    for j in range(k) for i in range(k)]  # fmt: skip
        return [(float(x), float(y)) for x, y in self.positions]


class MechanicsConfig(Frozen):
    """Where the reference controller of the MPFA's code differs from CPFA-ARGoS (docs/mpfa.md, "The MPFA
    controller"); defaults = CPFA-ARGoS."""

    control_rate: float | None = Field(
        None,
        ge=1.0,
        le=1000.0,
        description="reference controller's rate, Hz (default: the preset's; MPFA 32)",
    )
    switch_period: float = Field(
        0.5, ge=0.5, le=3600.0, description="s between p_s tests, on the trial's clock (MPFA: 5)"
    )
    give_up_period: float = Field(
        0.5, ge=0.5, le=3600.0, description="s between p_r tests, on the trial's clock (MPFA: 5)"
    )
    informed_turn: Literal["cpfa-argos", "mpfa"] = Field(
        "cpfa-argos",
        description="informed search turn: cpfa-argos N(0, omega + (4 pi - omega) e^(-lambda_i t)); mpfa "
        "r + (2 pi - r) e^(-lambda_i t) with r ~ N(0, omega), a spiral",
    )
    avoidance: Literal["cpfa-argos", "mpfa"] = Field(
        "cpfa-argos",
        description="avoidance turn: cpfa-argos away by 37.5 deg + the bearing; mpfa right by the bearing, "
        "then up to 1 s in which turns drive forward instead",
    )

    @field_validator("switch_period", "give_up_period")
    @classmethod
    def _whole_checks(cls, period: float) -> float:
        ratio = period / 0.5
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError("must be a whole number of 0.5 s checks (0.5, 1, 5, ...)")
        return period


class SimConfig(Frozen):
    """One configuration: everything a trial needs except its seed's per-trial children."""

    robot: Literal["turtlebot3", "footbot"] = "turtlebot3"
    controller: Literal["reference", "continuous"] = Field(
        "reference", description="reference (CPFA-ARGoS mechanics) or continuous (idealised drive)"
    )
    contact: Literal["dynamics", "geometric"] = Field(
        "dynamics",
        description="reference controller's bodies: dynamics (robots push each other as in ARGoS's "
        "dynamics2d) or geometric (a move slides along the others, nobody is pushed)",
    )
    arena: ArenaConfig = ArenaConfig()
    resources: ResourceConfig = ResourceConfig()
    params: CPFAParams = CPFAParams()
    trial: TrialConfig = TrialConfig()
    decisions: DecisionConfig = DecisionConfig()
    pheromones: PheromoneConfig = PheromoneConfig()
    nests: NestConfig = NestConfig()
    mechanics: MechanicsConfig = MechanicsConfig()

    @model_validator(mode="after")
    def _nests_fit(self) -> SimConfig:
        preset = self.preset
        forage = self.forage_half
        centres = self.nests.centres(self.arena.size)
        for k, (x, y) in enumerate(centres):
            if abs(x) > forage or abs(y) > forage:
                raise ValueError(
                    f"nests.positions: nest {k} at ({x:g}, {y:g}) is outside the forage range "
                    f"[-{forage:g}, {forage:g}] m of a {self.arena.size:g} m arena"
                )
        gap = 2.0 * preset.nest_radius
        # the closest pair closer than the gap, sweeping the centres by x: only pairs less than the gap
        # apart in x are compared (not every pair: a grid of depots has thousands of nests)
        order = sorted(range(len(centres)), key=lambda k: centres[k][0])
        closest = None
        for a, i in enumerate(order):
            for j in order[a + 1 :]:
                dx = centres[j][0] - centres[i][0]
                if dx >= gap:
                    break
                d2 = dx * dx + (centres[j][1] - centres[i][1]) ** 2
                if d2 < gap * gap and (closest is None or (d2, min(i, j), max(i, j)) < closest):
                    closest = (d2, min(i, j), max(i, j))
        if closest is not None:
            d2, i, j = closest
            raise ValueError(
                f"nests.positions: nests {i} and {j} overlap (centres {math.sqrt(d2):.3g} m apart; at least "
                f"2 x nest radius = {gap:g} m)"
            )
        if self.nests.dynamic:
            room = forage - self.nests.depot.drift_margin
            if room <= 0.0:
                raise ValueError(
                    f"nests.depot.drift_margin: {self.nests.depot.drift_margin:g} m leaves no room for "
                    f"depots inside the forage range [-{forage:g}, {forage:g}] m"
                )
        return self

    @model_validator(mode="after")
    def _avoidance_cadence(self) -> SimConfig:
        # The MPFA's avoidance counts its forward-instead-of-turn spell in control periods, one per tick
        # (docs/mpfa.md, "The MPFA controller"); the engine refuses any other tick too.
        if self.mechanics.avoidance == "mpfa":
            period = self.control_period
            if abs(period - self.trial.tick) > 1e-9:
                rate = self.mechanics.control_rate
                source = (
                    f"mechanics.control_rate = {rate:g} Hz"
                    if rate
                    else f"the {self.robot}'s controller runs at {1.0 / period:g} Hz"
                )
                raise ValueError(
                    f"mechanics.avoidance: 'mpfa' counts its delay in control periods, so trial.tick "
                    f"(got {self.trial.tick:g} s) must be the control period; allowed trial.tick = "
                    f"{period:g} s ({source}), or mechanics.control_rate = {1.0 / self.trial.tick:g} Hz"
                )
        return self

    @property
    def forage_half(self) -> float:
        """Half-width of the forage range, m: items and search targets lie in [-f, f]^2."""
        clearance = self.arena.wall_clearance
        clearance = self.preset.forage_clearance if clearance is None else clearance
        return self.arena.size / 2.0 - self.preset.radius - clearance

    @property
    def control_period(self) -> float:
        """The reference controller's period, s: 1 / mechanics.control_rate, else the preset's."""
        rate = self.mechanics.control_rate
        return self.preset.control_period if rate is None else 1.0 / rate

    @property
    def preset(self) -> RobotPreset:
        return ROBOT_PRESETS[self.robot]

    def _hashed(self) -> dict:
        # Sections added after results were stored hash only when they differ from their defaults, so a
        # configuration that does not use them keeps the hash it always had.
        data = self.model_dump(mode="json")
        for name in ("nests", "mechanics"):
            if getattr(self, name) == type(self).model_fields[name].default:
                data.pop(name)
        if self.resources.clusters == 4:
            data["resources"].pop("clusters")
        if self.trial.goal_fraction is None:
            data["trial"].pop("goal_fraction")
        return data

    def with_starvation(self, starvation: bool) -> SimConfig:
        """This configuration with the starvation event on (LLM-Foraging's three decision points, p_r off)
        or off (the CPFA's p_r); itself when it already is (docs/llm-foraging.md, "Three decision points")."""
        if self.decisions.starvation == bool(starvation):
            return self
        decisions = self.decisions.model_copy(update={"starvation": bool(starvation)})
        return self.model_copy(update={"decisions": decisions})

    def label(self) -> str:
        return (
            f"{self.trial.robots}r-{self.arena.size:g}m-{self.resources.count}-{self.resources.distribution}"
        )
