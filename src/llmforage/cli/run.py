"""``run`` (trials of one configuration), ``layout`` (the initial arena) and ``probe`` (how much a
model's decisions move with its inputs)."""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Annotated, Any

import typer

from llmforage.cli.checks import MAX_TRIALS, check_output, check_range, check_seed, check_ticks
from llmforage.cli.common import EXIT_ENDPOINT, EXIT_SIGNAL, err, fail, guarded, out, say
from llmforage.cli.config import (
    ArenaOpt,
    ConfigOpt,
    ConfigOptions,
    ControllerOpt,
    DistOpt,
    DurationOpt,
    JsonOpt,
    ParamsOpt,
    PresetOpt,
    ResourcesOpt,
    RobotOpt,
    RobotsOpt,
    TickOpt,
    build_config,
)
from llmforage.cli.kernels import ensure_kernels
from llmforage.cli.policy import (
    PolicyOptions,
    backend_options,
    build_policy,
    check_decision_log,
    open_decision_log,
)
from llmforage.cli.progress import track
from llmforage.cli.render import emit, preflight_line, print_profile, print_run
from llmforage.config import DISTRIBUTIONS, SimConfig

TrialsOpt = Annotated[int, typer.Option(help="number of trials")]
SeedOpt = Annotated[int | None, typer.Option(help="base seed; trial i gets seed + i (default: drawn)")]
PolicyOpt = Annotated[str, typer.Option(help="cpfa, llm, rules, replay, learned or a registered policy")]
BackendOpt = Annotated[str | None, typer.Option(help="LLM backend: embedded, openai, openai-compatible")]
ModelOpt = Annotated[str | None, typer.Option(help="LLM model name or GGUF path")]
BaseUrlOpt = Annotated[str | None, typer.Option(help="base URL of an OpenAI-compatible server")]
LatencyOpt = Annotated[
    str, typer.Option(help="fixed:<seconds> (default fixed:6.6, the paper's mean), measured or none")
]
TimeoutOpt = Annotated[float, typer.Option(help="per-call LLM timeout, s, in (0, 3600]")]
ConcurrencyOpt = Annotated[int | None, typer.Option(help="concurrent LLM calls, 1 to 4096")]
FormatOpt = Annotated[
    str,
    typer.Option(
        help="openai-compatible structured output: auto (negotiated), json_schema, json_object, text"
    ),
]
FailureRateOpt = Annotated[
    float,
    typer.Option(
        help="stop when more than this share of the last 20 LLM calls got no answer, 0 to 1 (1: never)"
    ),
]
WhitelistOpt = Annotated[
    str,
    typer.Option(
        help="actions offered: paper (the event's full list) or feasible (only those the robot can do)"
    ),
]
ReplayOpt = Annotated[Path | None, typer.Option(help="decision log to replay (--policy replay)")]
WeightsOpt = Annotated[
    str | None,
    typer.Option(help="--policy learned: 'shipped' (the default) or a weights file from llmforage learn"),
]
DecisionsLogOpt = Annotated[
    Path | None, typer.Option(help="write the LLM decision log here (JSON lines; --policy llm only)")
]
RecordOpt = Annotated[Path | None, typer.Option(help="write a trajectory (.npz) here")]
RecordEveryOpt = Annotated[int, typer.Option(help="ticks between recorded frames")]
ProfileOpt = Annotated[
    bool, typer.Option("--profile", help="print where the robots' time goes (--json: a profile object)")
]


@dataclass(frozen=True)
class RunRequest:
    """Everything ``run`` was asked: the configuration, the policy, and the run's own options."""

    setup: ConfigOptions
    choice: PolicyOptions
    trials: int = 10
    seed: int | None = None
    decisions: Path | None = None
    record: Path | None = None
    record_every: int = 10
    profile: bool = False
    as_json: bool = False

    @classmethod
    def of(cls, values: dict[str, Any]) -> RunRequest:
        """From the command's parameters by name."""

        def part(kind: type) -> Any:
            return kind(**{f.name: values[f.name] for f in fields(kind) if f.name in values})

        own = {f.name: values[f.name] for f in fields(cls) if f.name in values}
        return cls(setup=part(ConfigOptions), choice=part(PolicyOptions), **own)


def run(
    ctx: typer.Context,
    config: ConfigOpt = None,
    robot: RobotOpt = None,
    robots: RobotsOpt = None,
    arena: ArenaOpt = None,
    resources: ResourcesOpt = None,
    distribution: DistOpt = None,
    duration: DurationOpt = None,
    tick: TickOpt = None,
    params: ParamsOpt = None,
    controller: ControllerOpt = None,
    preset: PresetOpt = None,
    trials: TrialsOpt = 10,
    seed: SeedOpt = None,
    policy: PolicyOpt = "cpfa",
    backend: BackendOpt = None,
    model: ModelOpt = None,
    base_url: BaseUrlOpt = None,
    latency: LatencyOpt = "fixed:6.6",
    timeout: TimeoutOpt = 30.0,
    concurrency: ConcurrencyOpt = None,
    response_format: FormatOpt = "auto",
    max_failure_rate: FailureRateOpt = 0.5,
    whitelist: WhitelistOpt = "paper",
    replay: ReplayOpt = None,
    weights: WeightsOpt = None,
    decisions: DecisionsLogOpt = None,
    record: RecordOpt = None,
    record_every: RecordEveryOpt = 10,
    profile: ProfileOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Run trials of one configuration and print deposits per trial and mean ± sd."""
    request = RunRequest.of({name: value for name, value in locals().items() if name != "ctx"})
    guarded(lambda: run_and_report(ctx, request))


def check_run_outputs(request: RunRequest) -> None:
    check_range("--trials", request.trials, 1, MAX_TRIALS)
    if request.record is not None:
        check_range("--record-every", request.record_every, 1, 1_000_000)
        check_output(request.record, (".npz",), "a trajectory", "--record")
    if request.decisions is not None:
        check_output(request.decisions, None, "a decision log", "--decisions")
    if request.seed is not None:
        check_seed("--seed", request.seed, request.trials)


def run_config(request: RunRequest) -> tuple[SimConfig, int]:
    """The run's configuration and base seed.  A config file's [trial] seed is the base seed when --seed is
    not given; it is not a field of the trials themselves (trial i has seed base + i), so it leaves the
    config."""
    from llmforage.engine.sim import Simulation
    from llmforage.experiments.runner import draw_seed

    cfg = build_config(request.setup)
    check_ticks(cfg)
    configured = cfg.trial.seed
    if configured is not None:
        cfg = cfg.model_copy(update={"trial": cfg.trial.model_copy(update={"seed": None})})
    if request.seed is None and configured is not None:
        check_seed("[trial] seed", configured, request.trials)
    seed = request.seed if request.seed is not None else configured if configured is not None else draw_seed()
    # One trial's layout first (milliseconds): a layout that cannot fit fails before a model is loaded.
    Simulation(cfg, [seed])
    return cfg, seed


def run_policy(cfg: SimConfig, pol, request: RunRequest, seed: int):
    """Run the trials under a progress bar, the decision log written as they go; the result, and the
    interruption that stopped it early (None: it ran to the end)."""
    from llmforage.experiments.runner import RunInterrupted, run_trials, terminate_on_sigterm

    if hasattr(pol, "preflight"):
        told = preflight_line(pol.preflight())
        if told and not request.as_json:
            say(told, err)
    ensure_kernels(cfg, trials=request.trials)
    log = open_decision_log(request.decisions, pol)
    title = f"{pol.name} × {request.trials} trials"
    try:
        with terminate_on_sigterm(), track(title) as update:
            every = request.record_every if request.record else 0
            result = run_trials(
                cfg, pol, request.trials, seed, record_every=every,
                progress=lambda done: update(completed=done), profile=request.profile,
            )  # fmt: skip
        return result, None
    except RunInterrupted as interrupted:
        return interrupted.partial, interrupted
    finally:
        if log is not None:
            log.close()


def print_outcome(result, request: RunRequest) -> None:
    if request.as_json:
        emit(result.as_dict(), True, print)
        return
    print_run(result)
    if result.profile is not None:
        print_profile(result.profile)
    for what in ("trajectory", "decision_log"):
        if what in result.extra:
            say(f"{what.replace('_', ' ')}: {result.extra[what]}")


def run_and_report(ctx: typer.Context, request: RunRequest) -> None:
    from llmforage.experiments.runner import trial_seeds
    from llmforage.policies import closing

    check_run_outputs(request)
    cfg, seed = run_config(request)
    pol = build_policy(ctx, request.choice, trial_seeds(seed, request.trials))
    with closing(pol):
        check_decision_log(request.decisions, pol)
        result, stopped = run_policy(cfg, pol, request, seed)
    if request.record is not None and result.trajectory is not None:
        result.trajectory.save(request.record)
        result.extra["trajectory"] = str(request.record)
    if request.decisions is not None:
        result.extra["decision_log"] = str(request.decisions)
    print_outcome(result, request)
    if stopped is not None:
        code = EXIT_SIGNAL.get(stopped.reason, EXIT_ENDPOINT)
        kept = f"; decisions so far in {request.decisions}" if request.decisions is not None else ""
        fail(f"run stopped ({stopped.reason}): {stopped}{kept}", code)


def layout(
    config: ConfigOpt = None,
    robot: RobotOpt = None,
    robots: RobotsOpt = None,
    arena: ArenaOpt = None,
    resources: ResourcesOpt = None,
    seed: Annotated[
        int | None, typer.Option(help="trial seed whose layout is drawn (default: [trial] seed, else 0)")
    ] = None,
    out_path: Annotated[Path, typer.Option("--out", help="PNG file to write")] = Path("layout.png"),
) -> None:
    """Write a PNG of the initial arena for each distribution (walls, nest, robots, resources; Fig. 3)."""
    options = ConfigOptions(config, robot, robots, arena, resources, default_params=False)
    guarded(lambda: draw_layouts(options, seed, out_path))


def draw_layouts(options: ConfigOptions, seed: int | None, out_path: Path) -> None:
    from dataclasses import replace

    from llmforage.viz.layout import plot_layouts

    check_output(out_path, (".png",), "a layout picture")
    if seed is not None:
        check_seed("--seed", seed)
    cfgs = {d: build_config(replace(options, distribution=d)) for d in DISTRIBUTIONS}
    configured = next(iter(cfgs.values())).trial.seed
    drawn = seed if seed is not None else configured if configured is not None else 0
    say(f"layout: {plot_layouts(cfgs, drawn, out_path)}")


def probe(
    backend: Annotated[str, typer.Option(help="LLM backend")] = "embedded",
    model: Annotated[str | None, typer.Option(help="model name or GGUF path")] = None,
    base_url: Annotated[str | None, typer.Option(help="OpenAI-compatible base URL")] = None,
    samples: Annotated[int, typer.Option(help="samples per input variation, 1 to 10000")] = 8,
    threshold: Annotated[
        float, typer.Option(help="flag a model whose choices move less than this, 0 to 1")
    ] = 0.05,
    timeout: Annotated[float, typer.Option(help="per-call timeout, s, in (0, 3600]")] = 30.0,
    response_format: Annotated[
        str, typer.Option(help="structured output (openai-compatible): auto, json_schema, json_object, text")
    ] = "auto",
    as_json: Annotated[bool, typer.Option("--json", help="print JSON only")] = False,
) -> None:
    """Measure how much a model's decisions move with its inputs; flag a model that barely reacts."""

    def probe_model() -> None:
        from llmforage.llm.probe import probe as run_probe
        from llmforage.llm.registry import create_backend

        check_range("--samples", samples, 1, 10_000)
        check_range("--threshold", threshold, 0.0, 1.0)
        check_range("--timeout", timeout, 0.0, 3600.0, low_open=True, unit=" s")
        options = backend_options(backend, model, base_url, response_format)
        with create_backend(backend, **options) as built:
            told = preflight_line(built.preflight(timeout))
            if told and not as_json:
                say(told, err)
            report = run_probe(built, samples=samples, threshold=threshold, timeout=timeout)
        emit(report, as_json, lambda found: out.print_json(json.dumps(found, default=str)), default=str)

    guarded(probe_model)
