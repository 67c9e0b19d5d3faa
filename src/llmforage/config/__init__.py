"""Configuration: frozen pydantic models, presets and TOML loading (design.md "config")."""

from llmforage.config.errors import ConfigError, format_validation_error
from llmforage.config.loading import load_params, load_sim_config, merge, validate
from llmforage.config.models import (
    CONTROLLERS,
    DISTRIBUTIONS,
    PARAM_BOUNDS,
    PARAM_NAMES,
    ROBOT_PRESETS,
    ArenaConfig,
    CPFAParams,
    DecisionConfig,
    PheromoneConfig,
    ResourceConfig,
    RobotPreset,
    SimConfig,
    TrialConfig,
    paper_resources,
)
from llmforage.config.presets import (
    SHIPPED_PARAMS,
    footbot_example,
    paper_cell,
    paper_grid,
    paper_training_cell,
)

__all__ = [
    "CONTROLLERS",
    "DISTRIBUTIONS",
    "PARAM_BOUNDS",
    "PARAM_NAMES",
    "ROBOT_PRESETS",
    "SHIPPED_PARAMS",
    "ArenaConfig",
    "CPFAParams",
    "ConfigError",
    "DecisionConfig",
    "PheromoneConfig",
    "ResourceConfig",
    "RobotPreset",
    "SimConfig",
    "TrialConfig",
    "footbot_example",
    "format_validation_error",
    "load_params",
    "load_sim_config",
    "merge",
    "paper_cell",
    "paper_grid",
    "paper_resources",
    "paper_training_cell",
    "validate",
]
