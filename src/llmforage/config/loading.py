"""TOML files into the same frozen models (``--config FILE``, ``--params FILE``)."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from llmforage.config.errors import ConfigError, format_validation_error
from llmforage.config.models import CPFAParams, SimConfig


def _read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a TOML text file (not UTF-8 text)") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def validate(model: type, data: dict[str, Any], source: str = "", prefix: str = ""):
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        where = f"{source}: " if source else ""
        text = format_validation_error(exc, model, prefix)
        raise ConfigError("\n".join(where + line for line in text.splitlines())) from exc


def load_sim_config(path: str | Path) -> SimConfig:
    """A SimConfig from a TOML file whose tables mirror the model (``[arena]``, ``[trial]``, ...)."""
    return read_sim_config(path)[0]


def read_sim_config(path: str | Path) -> tuple[SimConfig, dict[str, Any]]:
    """A SimConfig from a TOML file, and the file's tables as read (what the file sets itself), from one
    reading of the file."""
    data = _read_toml(path)
    return validate(SimConfig, data, str(path)), data


def load_params(path: str | Path) -> CPFAParams:
    """CPFA parameters from a TOML file: a ``[params]`` table (as ``llmforage tune`` writes, with its
    ``[provenance]``), or the seven keys at top level."""
    data = _read_toml(path)
    if "params" in data:
        table = data["params"]
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: params must be a table")
        return validate(CPFAParams, table, str(path), prefix="params.")
    data = {k: v for k, v in data.items() if k != "provenance"}
    return validate(CPFAParams, data, str(path))


def merge(base: SimConfig, **overrides: dict[str, Any]) -> SimConfig:
    """A copy of ``base`` with section overrides validated again (``merge(cfg, trial={"robots": 4})``)."""
    data = base.model_dump()
    for section, values in overrides.items():
        if values:
            if isinstance(data.get(section), dict):
                data[section] = {**data[section], **values}
            else:
                data[section] = values
    return validate(SimConfig, data)
