"""Experiment files: a grid of configurations, trials per cell, and the policies to compare (paper Sec. 5;
docs/llm-foraging.md, "Experiment protocol").

    [experiment]
    name = "paper"
    trials = 10            # every policy in a cell gets the same seed list: base_seed + 0 .. trials - 1
    duration = 1200.0
    base_seed = 0
    baseline = "GA-CPFA"   # improvements are reported relative to this policy (default: the first)
    # oracle = "GA per config"       # the transfer table's reference (default: the cpfa-per-config policy)
    # baselines = ["GA-CPFA", ...]   # the relative tables' baselines (default: every cpfa, cpfa-per-config
    #                                # and rules policy)

    [grid]                 # a named preset, or robots x arenas x distributions
    preset = "paper"

    [[policies]]
    name = "GA-CPFA"
    kind = "cpfa"
    params = "shipped"     # a named set (shipped: the warm-started GA; paper-protocol-0 .. -4: the paper's
                           # cold GA, seed 0 .. 4; cpfa-example) or a parameters TOML path

    [[policies]]
    name = "GA per config"
    kind = "cpfa-per-config"
    params_dir = "shipped" # each cell's own GA (the package's files), or a folder of <label>.toml

    [[policies]]
    name = "LLM-Foraging"
    kind = "llm"
    backend = "openai"
    model = "gpt-5-mini"
    latency = "fixed:6.6"
    max_failure_rate = 0.5 # circuit breaker; openai-compatible backends also take response_format

Every cell shares the ``[experiment]`` robot, controller, tick and duration; ``[nests]`` (with
``[nests.depot]``) and ``[mechanics]`` are the configuration tables of the same names (docs/mpfa.md), and
``experiment.goal_fraction`` and ``grid.clusters`` set ``trial.goal_fraction`` and ``resources.clusters``:

    [nests]                # four static nests in the quadrant centres of every arena
    count = 4
    layout = "quadrants"

A policy may also be ``kind = "replay"`` with ``log = "decisions.jsonl"`` (a decision log that
``llmforage run --policy llm --decisions FILE`` wrote, played back on the same seeds and configuration),
``kind = "learned"`` with ``weights = "shipped"`` or a weights file that ``llmforage learn`` wrote, or
the kind of a policy registered with ``llmforage.policies.register_policy``, its own settings in a
``settings = { ... }`` table.

Frozen models that reject unknown keys, like the rest of config; a relative path in the file is relative to
the file.  ``presets`` ships ``paper`` (36 x 10, 1200 s, LLM-Foraging against the named baselines),
``transfer`` (the same grid: how the baselines trained on one cell transfer, against the per-configuration
GA) and ``quick``.  The named sets are docs/data.md, "Which GA-CPFA is which".
"""

from __future__ import annotations

import hashlib
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, Discriminator, Field, Tag, field_validator, model_validator

from llmforage.config.errors import ConfigError
from llmforage.config.loading import validate
from llmforage.config.models import (
    DISTRIBUTIONS,
    MAX_SEED,
    Frozen,
    MechanicsConfig,
    NestConfig,
    ResourceConfig,
    TrialConfig,
    paper_resources,
)
from llmforage.config.named_params import PARAMS_NAMED, check_params_ref
from llmforage.config.presets import PAPER_ARENAS, PAPER_ROBOTS

EXPERIMENT_PRESETS = ("paper", "quick", "transfer")
#: A policy's CPFA parameters: a named set (``PARAMS_NAMED``) or a parameters TOML path.
ParamsRef = Annotated[str, AfterValidator(check_params_ref)]


class GridSpec(Frozen):
    """The configurations: ``preset = "paper"`` (the paper's 36 cells) or explicit lists (their product)."""

    preset: Literal["paper"] | None = None
    robots: list[Annotated[int, Field(ge=1, le=10_000)]] | None = None
    arenas: list[Annotated[float, Field(ge=1.0, le=200.0)]] | None = None
    distributions: list[Literal["clustered", "powerlaw", "random"]] | None = None
    resources: Annotated[int, Field(ge=1, le=1_000_000)] | None = Field(
        None, description="items per cell (default: the paper's count for the arena)"
    )
    clusters: int = Field(
        ResourceConfig.model_fields["clusters"].default,
        ge=1,
        le=100_000,
        description="resources.clusters of every cell (clusters of the clustered distribution)",
    )

    @model_validator(mode="after")
    def _preset_or_lists(self) -> GridSpec:
        lists = (self.robots, self.arenas, self.distributions)
        if self.preset is not None and any(v is not None for v in lists):
            raise ValueError("give either preset or robots/arenas/distributions, not both")
        if self.preset is None and any(v is None or not v for v in lists):
            raise ValueError("without a preset, robots, arenas and distributions must all be non-empty lists")
        return self

    def cells(self) -> list[tuple[int, float, str]]:
        """(robots, arena, distribution) in the paper's order: distribution, then team size, then arena."""
        if self.preset == "paper":
            robots, arenas, dists = list(PAPER_ROBOTS), list(PAPER_ARENAS), list(DISTRIBUTIONS)
        else:
            robots, arenas, dists = self.robots or [], self.arenas or [], self.distributions or []
        return [(r, float(a), d) for d in dists for r in robots for a in arenas]

    def resources_for(self, arena: float) -> int:
        return self.resources if self.resources is not None else paper_resources(arena)


class _PolicyBase(Frozen):
    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9 _.+-]*$")


class CPFAPolicySpec(_PolicyBase):
    """The CPFA cascade with one parameter set for every cell."""

    kind: Literal["cpfa"]
    params: ParamsRef = Field(
        "shipped", description=f"a named set ({', '.join(PARAMS_NAMED)}) or a parameters TOML path"
    )


class PerConfigPolicySpec(_PolicyBase):
    """The CPFA cascade with each cell's own tuned parameters (``llmforage tune --per-config`` output)."""

    kind: Literal["cpfa-per-config"]
    params_dir: str = Field(
        min_length=1, description="folder of per-cell parameter files; 'shipped': the package's own"
    )


class RulesPolicySpec(_PolicyBase):
    kind: Literal["rules"]
    params: ParamsRef = "shipped"


class LLMPolicySpec(_PolicyBase):
    """LLM-Foraging: each robot asks its own model (with the same CPFA parameters as the baseline)."""

    kind: Literal["llm"]
    backend: Literal["embedded", "openai", "openai-compatible"] = "embedded"
    model: str | None = None
    base_url: str | None = None
    latency: str = Field("fixed:6.6", description="fixed:<s>, measured or none")
    timeout: float = Field(30.0, gt=0.0, le=3600.0, description="per-call budget, s")
    concurrency: int | None = Field(None, ge=1, le=4096)
    params: ParamsRef = "shipped"
    whitelist: Literal["paper", "feasible"] = Field(
        "paper", description="paper: the event's full action list; feasible: only what the robot can do"
    )
    prompt_version: Literal["v1", "v2-compact"] | None = Field(
        None, description="system prompt form (default: the backend's own, v2-compact for embedded)"
    )
    response_format: Literal["auto", "json_schema", "json_object", "text"] = Field(
        "auto", description="structured output of openai-compatible servers (auto: negotiated once per sweep)"
    )
    max_failure_rate: float = Field(
        0.5, ge=0.0, le=1.0, description="circuit breaker: stop when more of the last 20 calls get no answer"
    )

    @model_validator(mode="after")
    def _format_for_its_backend(self) -> LLMPolicySpec:
        if self.response_format != "auto" and self.backend != "openai-compatible":
            raise ValueError(
                f"response_format = {self.response_format!r} applies to backend 'openai-compatible' only"
            )
        return self

    @field_validator("latency")
    @classmethod
    def _latency(cls, value: str) -> str:
        text = value.strip().lower()
        if text in ("measured", "none"):
            return text
        if text.startswith("fixed:"):
            try:
                seconds = float(text.removeprefix("fixed:"))
            except ValueError:
                seconds = -1.0
            if 0.0 <= seconds < float("inf"):
                return text
        raise ValueError("must be 'measured', 'none' or 'fixed:<seconds >= 0>' (e.g. fixed:6.6)")


class LearnedPolicySpec(_PolicyBase):
    """A learned policy (``llmforage learn`` trains one): an MLP over the observation vector."""

    kind: Literal["learned"]
    weights: str = Field(
        "shipped",
        min_length=1,
        description="'shipped' or a weights file (.npz), relative to the experiment file",
    )
    whitelist: Literal["paper", "feasible"] | None = Field(
        None, description="mask of the argmax (default: the whitelist the weights were trained with)"
    )
    params: ParamsRef = "shipped"


class ReplayPolicySpec(_PolicyBase):
    """A recorded decision log played back (``llmforage run --decisions FILE`` wrote it): the recorded run
    again, decision for decision, with the same CPFA parameters as the recorded run."""

    kind: Literal["replay"]
    log: str = Field(min_length=1, description="decision log (JSON lines), relative to the experiment file")
    params: ParamsRef = "shipped"


#: Policy kinds registered beside the built-in ones (llmforage.policies.register_policy adds to it).
REGISTERED_KINDS: set[str] = set()


def register_policy_kind(kind: str) -> None:
    """Let experiment files name ``kind`` (its settings in the policy's ``settings`` table)."""
    REGISTERED_KINDS.add(kind)


class RegisteredPolicySpec(_PolicyBase):
    """A policy registered with ``llmforage.policies.register_policy``; ``settings`` are its own."""

    kind: str
    params: ParamsRef = "shipped"
    settings: dict[str, Any] = Field(default_factory=dict, description="the registered policy's settings")

    @field_validator("kind")
    @classmethod
    def _registered(cls, kind: str) -> str:
        if kind not in REGISTERED_KINDS:
            allowed = sorted({*BUILT_IN_KINDS, *REGISTERED_KINDS})
            raise ValueError(f"kind = {kind!r} is no registered policy; allowed: {', '.join(allowed)}")
        return kind


BUILT_IN_KINDS = ("cpfa", "cpfa-per-config", "rules", "llm", "replay", "learned")


def _policy_tag(value: Any) -> str:
    kind = value.get("kind") if isinstance(value, dict) else getattr(value, "kind", None)
    return kind if kind in BUILT_IN_KINDS else "registered"


PolicySpec = Annotated[
    Annotated[CPFAPolicySpec, Tag("cpfa")]
    | Annotated[PerConfigPolicySpec, Tag("cpfa-per-config")]
    | Annotated[RulesPolicySpec, Tag("rules")]
    | Annotated[LLMPolicySpec, Tag("llm")]
    | Annotated[ReplayPolicySpec, Tag("replay")]
    | Annotated[LearnedPolicySpec, Tag("learned")]
    | Annotated[RegisteredPolicySpec, Tag("registered")],
    Discriminator(_policy_tag),
]


#: Policy kinds that are baselines of the report's relative tables unless ``baselines`` names them.
BASELINE_KINDS = ("cpfa", "cpfa-per-config", "rules")
#: The kind whose policy is the transfer table's reference unless ``oracle`` names one.
ORACLE_KIND = "cpfa-per-config"


def policy_roles(
    policies: list[tuple[str, str]], oracle: str | None = None, baselines: list[str] | None = None
) -> tuple[str | None, list[str]]:
    """From ``(name, kind)`` pairs in file order: the oracle (``oracle``, else the first policy of
    :data:`ORACLE_KIND`, else None) and the baselines (``baselines``, else every policy of a
    :data:`BASELINE_KINDS` kind, in file order)."""
    if oracle is None:
        oracle = next((name for name, kind in policies if kind == ORACLE_KIND), None)
    if baselines is None:
        baselines = [name for name, kind in policies if kind in BASELINE_KINDS]
    return oracle, list(baselines)


class ExperimentSpec(Frozen):
    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
    trials: int = Field(10, ge=1, le=100_000, description="trials per cell and policy")
    duration: float = Field(1200.0, gt=0.0, le=1e7, description="simulated seconds per trial")
    base_seed: int = Field(0, ge=0, le=MAX_SEED)
    robot: Literal["turtlebot3", "footbot"] = "turtlebot3"
    controller: Literal["reference", "continuous"] = "reference"
    tick: float = Field(0.1, gt=0.0, le=0.5)
    baseline: str | None = Field(None, description="policy the others are compared with (default: first)")
    oracle: str | None = Field(
        None, description="policy the transfer table divides by (default: the cpfa-per-config policy)"
    )
    baselines: list[str] | None = Field(
        None,
        description="policies the relative-improvement tables compare with (default: every policy of kind "
        + ", ".join(BASELINE_KINDS)
        + ")",
    )
    batch: int | None = Field(None, ge=1, le=100_000, description="trials per task (default: all of a cell)")
    goal_fraction: float | None = Field(
        None, gt=0.0, le=1.0, description=TrialConfig.model_fields["goal_fraction"].description
    )


class Experiment(Frozen):
    """A whole experiment file; ``text`` is kept out of the model and hashed by :func:`load_experiment`."""

    experiment: ExperimentSpec
    grid: GridSpec
    policies: list[PolicySpec] = Field(min_length=1)
    nests: NestConfig = NestConfig()
    mechanics: MechanicsConfig = MechanicsConfig()

    @model_validator(mode="after")
    def _names(self) -> Experiment:
        names = [p.name for p in self.policies]
        if len(set(names)) != len(names):
            raise ValueError(f"policy names must be unique, got {names}")
        exp = self.experiment
        named = [("baseline", exp.baseline), ("oracle", exp.oracle)]
        named += [(f"baselines[{i}]", b) for i, b in enumerate(exp.baselines or [])]
        for key, name in named:
            if name is not None and name not in names:
                raise ValueError(f"experiment.{key} = {name!r} is not a policy name; allowed: {names}")
        return self

    @property
    def roles(self) -> tuple[str | None, list[str]]:
        """The transfer table's oracle and the relative tables' baselines (:func:`policy_roles`)."""
        pairs = [(p.name, p.kind) for p in self.policies]
        return policy_roles(pairs, self.experiment.oracle, self.experiment.baselines)

    @property
    def baseline(self) -> str:
        return self.experiment.baseline or self.policies[0].name

    @property
    def seeds(self) -> list[int]:
        return [self.experiment.base_seed + i for i in range(self.experiment.trials)]

    def policy(self, name: str):
        for p in self.policies:
            if p.name == name:
                return p
        raise KeyError(name)


class LoadedExperiment(Frozen):
    """An experiment with where it came from: its text (hashed into the results store) and folder."""

    spec: Experiment
    text: str
    source: str
    folder: str

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode()).hexdigest()

    def resolve(self, path: str) -> Path:
        """A path of the file, relative to the file's folder."""
        p = Path(path).expanduser()
        return p if p.is_absolute() else Path(self.folder) / p


def preset_text(name: str) -> str:
    if name not in EXPERIMENT_PRESETS:
        raise ConfigError(f"experiment preset {name!r}; allowed: {', '.join(EXPERIMENT_PRESETS)}")
    return resources.files("llmforage").joinpath(f"data/experiments/{name}.toml").read_text()


def parse_experiment(text: str, source: str = "<text>", folder: str = ".") -> LoadedExperiment:
    try:
        data: dict[str, Any] = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from exc
    spec = validate(Experiment, data, source)
    return LoadedExperiment(spec=spec, text=text, source=source, folder=folder)


def load_experiment(path_or_preset: str | Path) -> LoadedExperiment:
    """An experiment from a TOML file, or a shipped preset by name (``paper``, ``transfer``, ``quick``)."""
    text_name = str(path_or_preset)
    path = Path(text_name)
    if text_name in EXPERIMENT_PRESETS and not path.exists():
        return parse_experiment(preset_text(text_name), f"preset {text_name}", ".")
    if not path.is_file():
        raise ConfigError(f"{path}: no such experiment file (or a preset: {', '.join(EXPERIMENT_PRESETS)})")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text file ({exc})") from exc
    return parse_experiment(text, str(path), str(path.resolve().parent))
