"""A trial configuration from the command line: a preset or a TOML file, then the options over it.

The options every configuring command shares are defined here once (``ConfigOpt``, ``RobotsOpt``...).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from llmforage.cli.checks import check_choice
from llmforage.cli.common import UsageError
from llmforage.config import (
    DISTRIBUTIONS,
    SHIPPED_PARAMS,
    SimConfig,
    load_params,
    merge,
    paper_resources,
)
from llmforage.config.loading import read_sim_config
from llmforage.config.named_params import PARAMS_NAMED, resolve_params

DEFAULT_PARAMS = SHIPPED_PARAMS

ConfigOpt = Annotated[Path | None, typer.Option("--config", help="TOML file with SimConfig tables")]
RobotOpt = Annotated[str | None, typer.Option("--robot", help="robot preset: turtlebot3 (default), footbot")]
RobotsOpt = Annotated[int | None, typer.Option("--robots", help="robots per trial (default 6)")]
ArenaOpt = Annotated[float | None, typer.Option("--arena", help="arena side, m (default 8)")]
ResourcesOpt = Annotated[
    int | None, typer.Option("--resources", help="resource count (default: the paper's for the arena)")
]
DistOpt = Annotated[str | None, typer.Option("--distribution", help=f"one of {', '.join(DISTRIBUTIONS)}")]
DurationOpt = Annotated[float | None, typer.Option("--duration", help="simulated seconds (default 1200)")]
TickOpt = Annotated[
    float | None,
    typer.Option("--tick", help="integration step, s (default 0.1; at most 10 million ticks per trial)"),
]
ControllerOpt = Annotated[
    str | None,
    typer.Option("--controller", help="reference (CPFA-ARGoS mechanics, default) or continuous (idealised)"),
]
ParamsOpt = Annotated[
    str | None,
    typer.Option(
        "--params",
        help=f"CPFA parameters: a named set ({', '.join(PARAMS_NAMED)}; shipped is the warm-started GA, "
        "paper-protocol-N the paper's cold GA with seed N) or a parameters TOML (llmforage tune)",
    ),
]
PresetOpt = Annotated[
    str | None,
    typer.Option(
        help="a named configuration (cpfa-example, paper-training, swarm-1k, swarm-10k); other options "
        "override it"
    ),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="print one JSON object and nothing else")]


@dataclass(frozen=True)
class ConfigOptions:
    """The configuring options of a command (None: not given)."""

    config: Path | None = None
    robot: str | None = None
    robots: int | None = None
    arena: float | None = None
    resources: int | None = None
    distribution: str | None = None
    duration: float | None = None
    tick: float | None = None
    params: str | None = None
    controller: str | None = None
    preset: str | None = None
    #: a turtlebot3 configuration without parameters of its own runs the shipped GA-tuned set
    default_params: bool = True

    def any_given(self) -> bool:
        return any(
            getattr(self, name) is not None for name in self.__dataclass_fields__ if name != "default_params"
        )


def base_config(options: ConfigOptions) -> tuple[SimConfig, bool, bool]:
    """The configuration the options start from (a file, a preset or the defaults), and whether it sets
    its own resource count and its own CPFA parameters.  A file is read once."""
    from llmforage.config import SIM_PRESETS

    if options.preset is not None and options.config is not None:
        raise UsageError("--preset and --config both name a configuration; give one")
    if options.preset is not None:
        check_choice("--preset", options.preset, SIM_PRESETS)
        return SIM_PRESETS[options.preset](), True, True  # a preset's items and parameters are its own
    if options.config is None:
        return SimConfig(), False, False
    base, raw = read_sim_config(options.config)
    resources_table = raw.get("resources", {})
    explicit_count = isinstance(resources_table, dict) and "count" in resources_table
    return base, explicit_count, "params" in raw


def overrides(options: ConfigOptions, base: SimConfig, explicit_count: bool) -> dict[str, Any]:
    """The sections the options change; without a resource count anywhere, the paper's for the arena."""
    sections: dict[str, Any] = {"trial": {}, "arena": {}, "resources": {}}
    for key, value in (("robot", options.robot), ("controller", options.controller)):
        if value is not None:
            sections[key] = value
    for section, key, value in (
        ("trial", "robots", options.robots),
        ("trial", "duration", options.duration),
        ("trial", "tick", options.tick),
        ("arena", "size", options.arena),
        ("resources", "distribution", options.distribution),
        ("resources", "count", options.resources),
    ):
        if value is not None:
            sections[section][key] = value
    if options.resources is None and not explicit_count:
        size = options.arena if options.arena is not None else base.arena.size
        if isinstance(size, int | float) and math.isfinite(size) and size > 0:
            sections["resources"]["count"] = paper_resources(float(size))
    return sections


def build_config(options: ConfigOptions) -> SimConfig:
    """The configuration the options describe, validated (a bad value: a ConfigError naming the field)."""
    base, explicit_count, explicit_params = base_config(options)
    cfg = merge(base, **overrides(options, base, explicit_count))
    if options.params is not None:
        return cfg.model_copy(update={"params": resolve_params(options.params)})
    if (
        options.default_params
        and not explicit_params
        and cfg.robot == "turtlebot3"
        and DEFAULT_PARAMS.exists()
    ):
        return cfg.model_copy(update={"params": load_params(DEFAULT_PARAMS)})
    return cfg
