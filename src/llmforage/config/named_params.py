"""The shipped CPFA parameter sets by name, as experiment files and ``llmforage run --params`` name them
(docs/data.md, "Which GA-CPFA is which").

- ``shipped``: data/ga_cpfa_paper.toml, the WARM-STARTED GA (``llmforage tune --preset paper --seed 0
  --warm-start``: CPFAExample's set is one genome of the first population), the default of every command;
- ``paper-protocol-<N>``: data/ga_cpfa_protocol_seed<N>.toml, the paper's GA protocol (Sec. 5.1: a random
  initial population, population 10, 30 generations, 10 trials of 720 s on the training cell), GA seed N;
- ``cpfa-example``: CPFA-ARGoS's CPFAExample.xml set (``CPFAParams()``).

A per-configuration policy (``kind = "cpfa-per-config"``) names a folder of ``<label>.toml`` files;
``params_dir = "shipped"`` is data/ga_cpfa_per_config/ (``llmforage tune --per-config --grid paper
--warm-start --seed 0``).  Any other value is a path.  A value without a path separator and without the
``.toml`` suffix must be one of the names, so that a misspelt name is refused with the allowed ones instead
of being looked up as a file.
"""

from __future__ import annotations

from pathlib import Path

from llmforage.config.errors import ConfigError
from llmforage.config.loading import load_params
from llmforage.config.models import CPFAParams
from llmforage.config.presets import SHIPPED_PARAMS

DATA = SHIPPED_PARAMS.parent
#: GA seeds of the shipped paper-protocol (cold) GA runs.
PROTOCOL_SEEDS = (0, 1, 2, 3, 4)
#: The folder of the shipped per-configuration GA files (``params_dir = "shipped"``).
PER_CONFIG_DIR = DATA / "ga_cpfa_per_config"
PER_CONFIG_NAMED = ("shipped",)


def protocol_params_path(seed: int) -> Path:
    return DATA / f"ga_cpfa_protocol_seed{seed}.toml"


#: name -> the file holding the set (None: ``CPFAParams()``, CPFAExample's).
NAMED_PARAMS: dict[str, Path | None] = {
    "shipped": SHIPPED_PARAMS,
    "cpfa-example": None,
    **{f"paper-protocol-{seed}": protocol_params_path(seed) for seed in PROTOCOL_SEEDS},
}
PARAMS_NAMED = tuple(NAMED_PARAMS)


def is_path_like(value: str) -> bool:
    return "/" in value or "\\" in value or value.lower().endswith(".toml")


def check_params_ref(value: str) -> str:
    """``value`` when it is a named set or looks like a path (a pydantic validator's ValueError else)."""
    if value in NAMED_PARAMS or is_path_like(value):
        return value
    raise ValueError(
        f"{value!r} is no named parameter set; allowed: {', '.join(PARAMS_NAMED)}, or a parameters "
        "TOML path (ending in .toml)"
    )


def named_params(name: str) -> CPFAParams:
    """The shipped set called ``name`` (ConfigError listing the names for any other)."""
    if name not in NAMED_PARAMS:
        raise ConfigError(f"params = {name!r} is no named parameter set; allowed: {', '.join(PARAMS_NAMED)}")
    path = NAMED_PARAMS[name]
    return CPFAParams() if path is None else load_params(path)


def resolve_params(value: str | Path, folder: str | Path = ".") -> CPFAParams:
    """A named set, or the parameters TOML at ``value`` (relative to ``folder``)."""
    text = str(value)
    if text in NAMED_PARAMS:
        return named_params(text)
    try:
        check_params_ref(text)
    except ValueError as exc:
        raise ConfigError(f"params: {exc}") from None
    path = Path(text).expanduser()
    return load_params(path if path.is_absolute() else Path(folder) / path)


def resolve_params_dir(value: str, folder: str | Path = ".") -> Path:
    """The folder of per-configuration files ``params_dir`` names (``shipped``: the package's own)."""
    if value in PER_CONFIG_NAMED:
        return PER_CONFIG_DIR
    path = Path(value).expanduser()
    return path if path.is_absolute() else Path(folder) / path


__all__ = [
    "NAMED_PARAMS",
    "PARAMS_NAMED",
    "PER_CONFIG_DIR",
    "PROTOCOL_SEEDS",
    "check_params_ref",
    "named_params",
    "protocol_params_path",
    "resolve_params",
    "resolve_params_dir",
]
