"""The ``llmforage`` command line (typer): run, layout, animate, snapshots, view, tune, sweep, teamsize,
probe, demo.

Bad input (an unknown key, a value out of range, a layout that cannot fit, an unknown policy or backend, a
recording or decision log that does not load or does not belong together, an output path that cannot be
written) prints one clear message naming the value and its allowed range, exits with code 2 and writes
nothing: every check comes before any work.  Exit codes:

- 2: bad input;
- 3: the model's endpoint failed its preflight (unreachable, not OpenAI-compatible, refusing every
  structured-output mode), or the circuit breaker stopped a run whose calls got no answers (the decision
  log and the counts so far are written);
- 130 / 143: stopped by Ctrl-C / SIGTERM (the decision log and the counts so far are written).
"""

from __future__ import annotations

import json
import math
import os
import sys
import tomllib
import zipfile
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from llmforage import __version__
from llmforage.config import (
    DISTRIBUTIONS,
    SHIPPED_PARAMS,
    ConfigError,
    SimConfig,
    footbot_example,
    format_validation_error,
    load_params,
    load_sim_config,
    merge,
    paper_resources,
)
from llmforage.world.layout import LayoutError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="llmforage: decentralized swarm foraging with CPFA, GA-tuned CPFA and LLM-Foraging.",
)
out = Console()
err = Console(stderr=True, soft_wrap=True)

DEFAULT_PARAMS = SHIPPED_PARAMS


EXIT_USAGE = 2
EXIT_ENDPOINT = 3
EXIT_SIGNAL = {"SIGINT": 130, "SIGTERM": 143}
#: All trials of a run are one engine batch in memory (about 60 kB each, more when recorded).
MAX_TRIALS = 10_000


class UsageError(ValueError):
    """Bad command-line input that is not a config field (a latency spec, a missing file)."""


def _user_errors() -> tuple[type[BaseException], ...]:
    from llmforage.experiments.store import StoreMismatchError
    from llmforage.llm.base import BackendConfigError
    from llmforage.policies.replay import ReplayMismatchError
    from llmforage.tuning.ga import CheckpointError

    return (
        ConfigError,
        LayoutError,
        UsageError,
        ValidationError,
        StoreMismatchError,
        BackendConfigError,
        ReplayMismatchError,
        CheckpointError,
    )


def fail(message: str, code: int = EXIT_USAGE) -> None:
    err.print(f"[bold red]error:[/] {escape(message)}", highlight=False)
    raise typer.Exit(code=code)


def guarded(fn):
    """Run a command body; user errors become one message and exit code 2, an LLM endpoint that cannot
    serve the run exit code 3."""
    from llmforage.llm.base import CircuitOpenError, EndpointError

    try:
        return fn()
    except _user_errors() as exc:
        if isinstance(exc, ValidationError):
            fail(format_validation_error(exc, SimConfig))
        fail(str(exc))
    except EndpointError as exc:
        fail(f"LLM endpoint: {exc}", EXIT_ENDPOINT)
    except CircuitOpenError as exc:
        fail(str(exc), EXIT_ENDPOINT)


def check_range(
    name: str, value: float, low: float, high: float, *, low_open: bool = False, unit: str = ""
) -> None:
    """``value`` within [low, high] (or (low, high]) and finite, else a UsageError naming both."""
    inside = math.isfinite(value) and (value > low if low_open else value >= low) and value <= high
    if not inside:

        def shown(number: float) -> str:
            whole = isinstance(number, int) or (math.isfinite(number) and float(number).is_integer())
            return str(int(number)) if whole and abs(number) < 1e15 else f"{number:g}"

        left = "(" if low_open else "["
        raise UsageError(f"{name} = {shown(value)}; allowed {left}{shown(low)}, {shown(high)}]{unit}")


def check_seed(name: str, seed: int, trials: int = 1) -> None:
    """Seeds ``seed .. seed + trials - 1`` within [0, 2^62]: they are stored as 64-bit integers."""
    from llmforage.experiments.runner import MAX_SEED

    if not 0 <= seed <= MAX_SEED - (trials - 1):
        extra = f" - {trials - 1} (the last trial's seed is seed + trials - 1)" if trials > 1 else ""
        raise UsageError(f"{name} = {seed}; allowed [0, 2^62{extra}]")


# --- configuration from options -------------------------------------------------------------------


def build_config(
    config: Path | None,
    robot: str | None,
    robots: int | None,
    arena: float | None,
    resources: int | None,
    distribution: str | None,
    duration: float | None,
    tick: float | None,
    params: Path | None,
    default_params: bool = True,
    controller: str | None = None,
    preset: str | None = None,
) -> SimConfig:
    from llmforage.config import SIM_PRESETS

    if preset is not None and config is not None:
        raise UsageError("--preset and --config both name a configuration; give one")
    if preset is not None and preset not in SIM_PRESETS:
        raise UsageError(f"--preset = {preset!r}; allowed: {', '.join(SIM_PRESETS)}")
    base = load_sim_config(config) if config else SIM_PRESETS[preset]() if preset else SimConfig()
    explicit_count = explicit_params = preset is not None  # a preset's items and parameters are its own
    if config:
        raw = tomllib.loads(Path(config).read_text(encoding="utf-8"))  # load_sim_config read it already
        resources_table = raw.get("resources", {})
        explicit_count = isinstance(resources_table, dict) and "count" in resources_table
        explicit_params = "params" in raw
    overrides: dict[str, dict[str, Any]] = {"trial": {}, "arena": {}, "resources": {}}
    if robot is not None:
        overrides["robot"] = robot  # type: ignore[assignment]
    if controller is not None:
        overrides["controller"] = controller  # type: ignore[assignment]
    if robots is not None:
        overrides["trial"]["robots"] = robots
    if duration is not None:
        overrides["trial"]["duration"] = duration
    if tick is not None:
        overrides["trial"]["tick"] = tick
    if arena is not None:
        overrides["arena"]["size"] = arena
    if distribution is not None:
        overrides["resources"]["distribution"] = distribution
    if resources is not None:
        overrides["resources"]["count"] = resources
    elif not explicit_count:
        size = arena if arena is not None else base.arena.size
        if isinstance(size, int | float) and math.isfinite(size) and size > 0:
            overrides["resources"]["count"] = paper_resources(float(size))
    cfg = merge(base, **overrides)
    if params is not None:
        cfg = cfg.model_copy(update={"params": load_params(params)})
    elif default_params and not explicit_params and cfg.robot == "turtlebot3" and DEFAULT_PARAMS.exists():
        cfg = cfg.model_copy(update={"params": load_params(DEFAULT_PARAMS)})
    return cfg


#: --response-format values (llm.openai_chat.RESPONSE_FORMATS has the wire formats each may become).
RESPONSE_FORMAT_CHOICES = ("auto", "json_schema", "json_object", "text")


def backend_options(
    backend: str, model: str | None, base_url: str | None, response_format: str = "auto"
) -> dict[str, Any]:
    """The options of an LLM backend from the command line, each checked (exit 2) before it is built."""
    from llmforage.llm.preflight import check_base_url
    from llmforage.llm.registry import backend_names

    if backend not in backend_names():
        raise UsageError(f"--backend = {backend!r}; allowed: {', '.join(backend_names())}")
    if response_format not in RESPONSE_FORMAT_CHOICES:
        raise UsageError(
            f"--response-format = {response_format!r}; allowed: {', '.join(RESPONSE_FORMAT_CHOICES)}"
        )
    options: dict[str, Any] = {}
    if model:
        options["model"] = model
    if base_url:
        if backend == "embedded":
            raise UsageError(
                f"--base-url = {base_url!r}: the embedded backend runs in-process and takes none"
            )
        options["base_url"] = check_base_url(base_url, "--base-url")
    if response_format != "auto":
        if backend != "openai-compatible":
            raise UsageError(
                f"--response-format = {response_format!r}: only the openai-compatible backend negotiates its "
                "format (openai always sends json_schema; embedded reads token probabilities)"
            )
        options["response_format"] = response_format
    return options


def check_llm_settings(timeout: float, concurrency: int | None, max_failure_rate: float) -> None:
    check_range("--timeout", timeout, 0.0, 3600.0, low_open=True, unit=" s")
    if concurrency is not None:
        check_range("--concurrency", concurrency, 1, 4096)
    check_range("--max-failure-rate", max_failure_rate, 0.0, 1.0)


def build_policy(
    policy: str,
    backend: str | None,
    model: str | None,
    base_url: str | None,
    latency: str,
    timeout: float,
    concurrency: int | None,
    replay: Path | None,
    whitelist: str = "paper",
    response_format: str = "auto",
    max_failure_rate: float = 0.5,
    replay_seeds: list[int] | None = None,
):
    from llmforage.policies import POLICIES, make_policy

    if policy not in POLICIES:
        raise UsageError(f"--policy = {policy!r}; allowed: {', '.join(sorted(POLICIES))}")
    if policy == "llm":
        from llmforage.policies.llm import parse_latency

        backend = backend or "embedded"
        check_llm_settings(timeout, concurrency, max_failure_rate)
        try:
            parse_latency(latency)
        except ValueError as exc:
            raise UsageError(f"--latency: {exc}") from exc
        from llmforage.decisions import WHITELISTS

        if whitelist not in WHITELISTS:
            raise UsageError(f"--whitelist = {whitelist!r}; allowed: {', '.join(WHITELISTS)}")
        options = backend_options(backend, model, base_url, response_format)
        return make_policy(
            "llm",
            backend_factory=backend,
            backend_options=options,
            latency=latency,
            timeout=timeout,
            concurrency=concurrency,
            whitelist=whitelist,
            max_failure_rate=max_failure_rate,
        )
    if policy == "replay":
        return make_policy("replay", records=load_replay(replay, replay_seeds))
    return make_policy(policy)


def load_replay(path: Path | None, seeds: list[int] | None = None) -> list:
    """The records of a decision log to replay, each checked, and holding decisions of the run's seeds."""
    from llmforage.decisions.log import load_decision_log

    if path is None:
        raise UsageError("--policy replay needs --replay DECISIONS.jsonl (a decision log of an LLM run)")
    if not path.is_file():
        raise UsageError(f"--replay {path}: no such file")
    try:
        records = load_decision_log(path)
    except UnicodeDecodeError:
        raise UsageError(f"--replay {path}: not a decision log (not UTF-8 text)") from None
    except (OSError, ValueError) as exc:
        raise UsageError(f"--replay {path}: {exc}") from None
    if not records:
        raise UsageError(f"--replay {path}: holds no decision records (write one with: run --decisions FILE)")
    if seeds is not None:
        logged = sorted({r.seed for r in records})
        if not set(seeds) & set(logged):
            shown = ", ".join(map(str, logged[:5])) + (", ..." if len(logged) > 5 else "")
            raise UsageError(
                f"--replay {path}: holds decisions of trial seeds {shown}, none of this run's "
                f"({seeds[0]}..{seeds[-1]}); replay it with --seed {logged[0]} --trials {len(logged)} "
                "and the recorded run's configuration"
            )
    return records


def progress_bar(description: str, enabled: bool = True) -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err,
        transient=True,
        disable=not enabled,
    )


def print_run(result, console: Console = out) -> None:
    table = Table(title=escape(f"{result.policy} on {result.config.label()} ({result.config.robot})"))
    table.add_column("trial", justify="right")
    table.add_column("seed", justify="right")
    table.add_column("deposited", justify="right")
    for i, t in enumerate(result.trials):
        table.add_row(str(i), str(t.seed), str(t.deposited))
    console.print(table)
    s = result.summary()
    console.print(
        f"deposited: mean {s['mean']:.2f} ± {s['sd']:.2f} (sd), n = {s['n']}, "
        f"min {s['min']}, max {s['max']}; wall {result.wall_time_s:.1f} s"
    )
    stopped = result.extra.get("interrupted")
    if stopped:
        console.print(
            f"interrupted ({stopped['reason']}) at t = {stopped['sim_time_reached_s']:.1f} s of "
            f"{stopped['duration_s']:g} s: the counts above are those reached so far",
            markup=False,
            highlight=False,
        )
    if result.llm:
        print_llm_metrics(result.llm, console)


#: The measures ``run --profile`` prints (the JSON carries every measure of engine.profile).
PROFILE_ROWS = (
    ("frac_time_state.DEPARTING", "time DEPARTING (fraction)"),
    ("frac_time_state.SEARCHING", "time SEARCHING"),
    ("frac_time_state.RETURNING", "time RETURNING"),
    ("frac_time_state.SURVEYING", "time SURVEYING"),
    ("frac_time_state.WAITING", "time WAITING"),
    ("frac_time_wheels.turn", "turning in place"),
    ("frac_time_wheels.forward", "driving forward"),
    ("frac_time_wheels.zero", "stopped"),
    ("frac_time_avoidance_active", "avoidance active"),
    ("ground_speed_m_per_s.DEPARTING", "ground speed DEPARTING, m/s"),
    ("ground_speed_m_per_s.SEARCHING", "ground speed SEARCHING, m/s"),
    ("ground_speed_m_per_s.RETURNING", "ground speed RETURNING, m/s"),
    ("searching_uninformed_search.ground_speed_m_per_s", "uninformed search speed, m/s"),
    ("completed_trips_per_robot", "completed trips per robot"),
    ("per_trip_mean_total_s", "time per trip, s"),
    ("per_trip_mean_time_s.DEPARTING", "  of it DEPARTING, s"),
    ("per_trip_mean_time_s.SEARCHING", "  of it SEARCHING, s"),
    ("per_trip_mean_time_s.RETURNING", "  of it RETURNING, s"),
    ("per_trip_mean_time_s.SURVEYING", "  of it SURVEYING, s"),
    ("per_trip_type.site_fidelity.completed", "trips by site fidelity"),
    ("per_trip_type.pheromone.completed", "trips following a pheromone"),
    ("per_trip_type.uninformed.completed", "uninformed trips"),
    ("give_ups_total", "give-ups"),
    ("pheromones_laid_total", "pheromones laid"),
    ("survey_time_per_pickup_s", "survey time per pickup, s"),
    ("time_to_first_pickup_s_mean_over_robots", "time to first pickup, s"),
    ("nest_dwell_after_arrival_mean_s", "nest dwell after arrival, s"),
    ("avoidance.episodes_per_robot_minute", "avoidance episodes per robot-minute"),
    ("nest.deposits_per_minute", "nest: deposits per minute"),
    ("nest.queue_within_1m_mean", "nest: robots within 1 m (mean)"),
    ("nest.queue_within_1m_max", "nest: robots within 1 m (most)"),
    ("nest.avoidance_active_share_by_distance.0-1m", "share of avoidance within 1 m of the nest"),
)
#: Rows printed for every distance band of the profile (engine.nest.DISTANCE_BANDS).
PROFILE_BAND_ROWS = (("nest.avoidance_active_frac_by_distance.", "avoidance active at {} from the nest"),)


def print_profile(profile: dict[str, Any], console: Console = out) -> None:
    from llmforage.engine.profile import flatten

    flat = flatten(profile)
    table = Table(title=f"behaviour profile (mean ± sd over {profile['trials']} trials)")
    table.add_column("measure")
    table.add_column("mean", justify="right")
    table.add_column("sd", justify="right")
    rows = list(PROFILE_ROWS)
    for prefix, label in PROFILE_BAND_ROWS:
        rows += [(key, label.format(key[len(prefix) :])) for key in flat if key.startswith(prefix)]
    for key, label in rows:
        value = flat.get(key)
        if value is not None and value["mean"] is not None:
            table.add_row(label, f"{value['mean']:.4g}", f"{value['sd']:.3g}")
    console.print(table)


def print_llm_metrics(m: dict[str, Any], console: Console = out) -> None:
    """One paragraph of operational metrics; model names and other user text are printed as text."""
    fb = m.get("fallbacks", {})
    cost = m.get("cost_usd")
    priced = (
        f"est. cost ${cost:.4f}" if cost is not None else f"cost unknown (no price for {m.get('model')!r})"
    )
    wire = f", response format {m['response_format']}" if m.get("response_format") else ""
    console.print(
        f"LLM ({m.get('backend', '?')} {m.get('model', '')}{wire}): {m.get('calls', 0)} calls, "
        f"fallbacks {m.get('fallbacks_total', 0)} ({', '.join(f'{k} {v}' for k, v in fb.items())}), "
        f"infeasible {m.get('infeasible', 0)}, latency mean {m.get('latency_mean_s', 0):.3f} s "
        f"p50 {m.get('latency_p50_s', 0):.3f} s p95 {m.get('latency_p95_s', 0):.3f} s, "
        f"tokens in {m.get('tokens_in', 0)} out {m.get('tokens_out', 0)}, {priced}; "
        f"prompt {m.get('prompt_version', '?')}, whitelist {m.get('whitelist', 'paper')}",
        markup=False,
        highlight=False,
    )
    if m.get("circuit_breaker"):
        console.print(f"circuit breaker: {m['circuit_breaker']}", markup=False, highlight=False)
    verdict = m.get("probe")
    if verdict and verdict.get("verdict") == "unavailable":
        console.print(f"probe verdict: unavailable ({verdict.get('error')})", markup=False, highlight=False)
    elif verdict:
        tvs = ", ".join(f"{k} {v:.3f}" for k, v in verdict.get("tv", {}).items())
        console.print(
            f"probe verdict: {verdict['verdict']} (TV {tvs}; threshold {verdict['threshold']}, "
            f"{verdict['calls']} calls, {verdict['method']})",
            markup=False,
            highlight=False,
        )


def preflight_line(report: dict[str, Any]) -> str | None:
    """What the preflight found, for stderr (None for an in-process backend: nothing was asked)."""
    if not report.get("checked"):
        return None
    refused = report.get("refused_formats") or {}
    also = f" ({', '.join(f'{mode} refused' for mode in refused)})" if refused else ""
    answer = (
        f"answered {report['answer_action']}"
        if report.get("answer_valid")
        else f"answer unusable ({report.get('answer_problem')})"
    )
    return (
        f"LLM endpoint {report.get('base_url') or 'API'}: ok in {report.get('latency_s', 0):.2f} s, "
        f"structured output {report.get('response_format')}{also}, {answer}"
    )


# --- commands ---------------------------------------------------------------------------------------

ConfigOpt = Annotated[Path | None, typer.Option("--config", help="TOML file with SimConfig tables")]
RobotOpt = Annotated[str | None, typer.Option("--robot", help="robot preset: turtlebot3 (default), footbot")]
RobotsOpt = Annotated[int | None, typer.Option("--robots", help="robots per trial (default 6)")]
ArenaOpt = Annotated[float | None, typer.Option("--arena", help="arena side, m (default 8)")]
ResourcesOpt = Annotated[
    int | None, typer.Option("--resources", help="resource count (default: the paper's for the arena)")
]
DistOpt = Annotated[str | None, typer.Option("--distribution", help=f"one of {', '.join(DISTRIBUTIONS)}")]
DurationOpt = Annotated[float | None, typer.Option("--duration", help="simulated seconds (default 1200)")]
TickOpt = Annotated[float | None, typer.Option("--tick", help="integration step, s (default 0.1)")]
ControllerOpt = Annotated[
    str | None,
    typer.Option("--controller", help="reference (CPFA-ARGoS mechanics, default) or continuous (idealised)"),
]
ParamsOpt = Annotated[Path | None, typer.Option("--params", help="CPFA parameters TOML (llmforage tune)")]


@app.command()
def run(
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
    preset: Annotated[
        str | None,
        typer.Option(
            help="a named configuration (cpfa-example, paper-training, swarm-1k, swarm-10k); other options "
            "override it"
        ),
    ] = None,
    trials: Annotated[int, typer.Option(help="number of trials")] = 10,
    seed: Annotated[
        int | None, typer.Option(help="base seed; trial i gets seed + i (default: drawn)")
    ] = None,
    policy: Annotated[str, typer.Option(help="cpfa, llm, rules or replay")] = "cpfa",
    backend: Annotated[
        str | None, typer.Option(help="LLM backend: embedded, openai, openai-compatible")
    ] = None,
    model: Annotated[str | None, typer.Option(help="LLM model name or GGUF path")] = None,
    base_url: Annotated[str | None, typer.Option(help="base URL of an OpenAI-compatible server")] = None,
    latency: Annotated[
        str, typer.Option(help="fixed:<seconds> (default fixed:6.6, the paper's mean), measured or none")
    ] = "fixed:6.6",
    timeout: Annotated[float, typer.Option(help="per-call LLM timeout, s, in (0, 3600]")] = 30.0,
    concurrency: Annotated[int | None, typer.Option(help="concurrent LLM calls, 1 to 4096")] = None,
    response_format: Annotated[
        str,
        typer.Option(
            help="openai-compatible structured output: auto (negotiated), json_schema, json_object, text"
        ),
    ] = "auto",
    max_failure_rate: Annotated[
        float,
        typer.Option(
            help="stop when more than this share of the last 20 LLM calls got no answer, 0 to 1 (1: never)"
        ),
    ] = 0.5,
    whitelist: Annotated[
        str,
        typer.Option(
            help="actions offered: paper (the event's full list) or feasible (only those the robot can do)"
        ),
    ] = "paper",
    replay: Annotated[Path | None, typer.Option(help="decision log to replay (--policy replay)")] = None,
    decisions: Annotated[
        Path | None, typer.Option(help="write the LLM decision log here (JSON lines)")
    ] = None,
    record: Annotated[Path | None, typer.Option(help="write a trajectory (.npz) here")] = None,
    record_every: Annotated[int, typer.Option(help="ticks between recorded frames")] = 10,
    profile: Annotated[
        bool, typer.Option("--profile", help="print where the robots' time goes (--json: a profile object)")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object and nothing else")] = False,
) -> None:
    """Run trials of one configuration and print deposits per trial and mean ± sd."""

    def body() -> None:
        from llmforage.engine.sim import Simulation
        from llmforage.experiments.runner import (
            RunInterrupted,
            draw_seed,
            run_trials,
            terminate_on_sigterm,
            trial_seeds,
        )
        from llmforage.policies import closing

        check_range("--trials", trials, 1, MAX_TRIALS)
        if record is not None:
            check_range("--record-every", record_every, 1, 1_000_000)
            check_output(record, (".npz",), "a trajectory", "--record")
        if decisions is not None:
            check_output(decisions, None, "a decision log", "--decisions")
        if seed is not None:
            check_seed("--seed", seed, trials)
        cfg = build_config(
            config, robot, robots, arena, resources, distribution, duration, tick, params, True, controller,
            preset,
        )  # fmt: skip
        # A config file's [trial] seed is the base seed when --seed is not given; it is not a field of the
        # trials themselves (trial i has seed base + i), so it leaves the config.
        configured = cfg.trial.seed
        if configured is not None:
            cfg = cfg.model_copy(update={"trial": cfg.trial.model_copy(update={"seed": None})})
        if seed is None and configured is not None:
            check_seed("[trial] seed", configured, trials)
        base_seed = seed if seed is not None else configured if configured is not None else draw_seed()
        # One trial's layout first (milliseconds): a layout that cannot fit fails before a model is loaded.
        Simulation(cfg, [base_seed])
        pol = build_policy(
            policy, backend, model, base_url, latency, timeout, concurrency, replay, whitelist,
            response_format, max_failure_rate, trial_seeds(base_seed, trials),
        )  # fmt: skip
        stopped: RunInterrupted | None = None
        with closing(pol):
            if hasattr(pol, "preflight"):
                told = preflight_line(pol.preflight())
                if told and not as_json:
                    err.print(told, markup=False, highlight=False)
            log = open_decision_log(decisions, pol)
            try:
                with terminate_on_sigterm(), progress_bar(f"{pol.name} × {trials} trials") as bar:
                    task = bar.add_task(f"{pol.name} × {trials} trials", total=1.0)
                    result = run_trials(
                        cfg,
                        pol,
                        trials,
                        base_seed,
                        record_every=record_every if record else 0,
                        progress=lambda f: bar.update(task, completed=f),
                        profile=profile,
                    )
            except RunInterrupted as interrupted:
                stopped, result = interrupted, interrupted.partial
            finally:
                if log is not None:
                    log.close()
        if record is not None and result.trajectory is not None:
            result.trajectory.save(record)
            result.extra["trajectory"] = str(record)
        if log is not None:
            result.extra["decision_log"] = str(decisions)
        if as_json:
            sys.stdout.write(json.dumps(result.as_dict()) + "\n")
        else:
            print_run(result)
            if result.profile is not None:
                print_profile(result.profile)
            for what in ("trajectory", "decision_log"):
                if what in result.extra:
                    out.print(
                        f"{what.replace('_', ' ')}: {result.extra[what]}", markup=False, highlight=False
                    )
        if stopped is not None:
            code = EXIT_SIGNAL.get(stopped.reason, EXIT_ENDPOINT)
            kept = f"; decisions so far in {decisions}" if log is not None else ""
            fail(f"run stopped ({stopped.reason}): {stopped}{kept}", code)

    guarded(body)


def open_decision_log(path: Path | None, policy):
    """The decision log, written batch by batch as the policy's decisions resolve (None without a path or
    for a policy that keeps no records)."""
    if path is None or getattr(policy, "records", None) is None:
        return None
    from llmforage.decisions.log import DecisionLogWriter

    path.parent.mkdir(parents=True, exist_ok=True)
    log = DecisionLogWriter(path)
    policy.record_sink = log.write
    return log


@app.command()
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

    def body() -> None:
        from llmforage.viz.layout import plot_layouts

        check_output(out_path, (".png",), "a layout picture")
        if seed is not None:
            check_seed("--seed", seed)
        cfgs = {
            d: build_config(
                config, robot, robots, arena, resources, d, None, None, None, default_params=False
            )
            for d in DISTRIBUTIONS
        }
        configured = next(iter(cfgs.values())).trial.seed
        drawn = seed if seed is not None else configured if configured is not None else 0
        path = plot_layouts(cfgs, drawn, out_path)
        out.print(f"layout: {path}", markup=False, highlight=False)

    guarded(body)


# --- pictures of a recording: animate, snapshots, view ---------------------------------------------

#: Above this many pictures an animation takes minutes; a faster --speed covers the trial in fewer.
MAX_ANIMATION_FRAMES = 5000
#: Without --speed an animation shows the whole trial in at most this many pictures.
DEFAULT_ANIMATION_FRAMES = 300


def load_recording(path: Path):
    """The trajectory saved by ``run --record``; a missing or unreadable file is a usage error."""
    from llmforage.engine.trajectory import Trajectory

    if not path.is_file():
        raise UsageError(f"{path}: no such recording (write one with: llmforage run --record FILE)")
    if not zipfile.is_zipfile(path):
        raise UsageError(f"{path}: not a readable llmforage recording (not an .npz archive)")
    try:
        return Trajectory.load(path)
    except (OSError, EOFError, KeyError, TypeError, ValueError, zipfile.BadZipFile) as exc:
        raise UsageError(
            f"{path}: not a readable llmforage recording ({type(exc).__name__}: {exc})"
        ) from None


def recorded_trial(traj, trial: int) -> int:
    if not 0 <= trial < traj.n_trials:
        raise UsageError(f"--trial = {trial}; the recording holds trials 0..{traj.n_trials - 1}")
    return trial


def decisions_of_trial(traj, trial: int, log: Path | None):
    """The trial's decision points, with the decision log's records (matched by trial seed) when given."""
    from llmforage.decisions.log import load_decision_log
    from llmforage.viz.decisions import DecisionLogMismatch, trial_decisions

    if log is None:
        return trial_decisions(traj, trial)
    if not log.is_file():
        raise UsageError(f"--decisions {log}: no such file (write one with: llmforage run --decisions FILE)")
    try:
        records = load_decision_log(log)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UsageError(f"--decisions {log}: {exc}") from None
    try:
        placed = trial_decisions(traj, trial, records)
    except DecisionLogMismatch as exc:
        raise UsageError(f"--decisions {log}: {exc}") from None
    if not any(d.record is not None for d in placed):
        err.print(
            f"note: {escape(str(log))} holds no decision of trial {trial} (seed {int(traj.seeds[trial])})",
            highlight=False,
        )
    return placed


def check_output(path: Path, suffixes: tuple[str, ...] | None, what: str, option: str = "--out") -> Path:
    """Refuse an output path before any work: a wrong suffix, a folder, an unwritable place."""
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise UsageError(f"{option} {path}: {what} must be a {' or '.join(suffixes)} file")
    if path.is_dir():
        raise UsageError(f"{option} {path}: is a folder, not a file")
    if path.exists():
        try:
            with path.open("ab"):  # appends nothing: the file stays as it is
                pass
        except OSError as exc:
            why = exc.strerror or exc
            raise UsageError(f"{option} {path}: exists and cannot be written ({why})") from None
    writable_ancestor(path.parent, option, path)
    return path


def check_folder(path: Path, option: str = "--out") -> Path:
    """An output folder that exists and can be written, or that can be made (nothing is made now)."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path}: is a file, not a folder")
    writable_ancestor(path, option, path)
    return path


def writable_ancestor(folder: Path, option: str, path: Path) -> None:
    """The nearest existing folder on the way to ``path`` takes a new file (tried with a temporary file,
    removed at once: permission bits say nothing to root, nor about /proc or a read-only mount)."""
    import tempfile

    folder = folder.resolve()
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise UsageError(f"{option} {path}: cannot write under {folder} (a file, not a folder)")
    try:
        handle, probe = tempfile.mkstemp(prefix=".llmforage-", dir=folder)
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot write under {folder} ({exc.strerror or exc})") from None
    os.close(handle)
    os.unlink(probe)


def size_label(path: Path) -> str:
    size = path.stat().st_size
    return f"{size / 1e6:.2f} MB" if size >= 1e6 else f"{size / 1e3:.0f} kB"


RecordingArg = Annotated[Path, typer.Argument(help="trajectory written by: llmforage run --record FILE")]
DecisionsOpt = Annotated[
    Path | None,
    typer.Option("--decisions", help="decision log of the same run (llmforage run --decisions FILE)"),
]
TrialOpt = Annotated[int, typer.Option("--trial", help="trial of the recording (0 = the first)")]


@app.command()
def animate(
    recording: RecordingArg,
    out_path: Annotated[Path, typer.Option("--out", help="trial.gif (Pillow) or trial.mp4 (ffmpeg)")],
    decisions: DecisionsOpt = None,
    trial: TrialOpt = 0,
    fps: Annotated[float, typer.Option(help="pictures per second of video, 1 to 60")] = 10.0,
    speed: Annotated[
        float | None,
        typer.Option(help="simulated seconds per second of video (default: the trial in 300 pictures)"),
    ] = None,
) -> None:
    """Animate one recorded trial: robots by state, cargo, pheromones, trails, clock and decisions."""

    def body() -> None:
        from llmforage.viz.animate import ANIMATION_SUFFIXES, MissingFFmpegError, animation_frames
        from llmforage.viz.animate import animate as render_animation

        check_output(out_path, ANIMATION_SUFFIXES, "an animation")
        if not 1 <= fps <= 60:
            raise UsageError(f"--fps = {fps:g}; allowed [1, 60]")
        if speed is not None and not 0 < speed <= 100000:
            raise UsageError(f"--speed = {speed:g}; allowed (0, 100000]")
        traj = load_recording(recording)
        recorded_trial(traj, trial)
        placed = decisions_of_trial(traj, trial, decisions)
        try:
            frames = animation_frames(traj, fps, max_frames=DEFAULT_ANIMATION_FRAMES, speed=speed)
        except ValueError as exc:
            raise UsageError(f"--speed: {exc}") from None
        if len(frames) > MAX_ANIMATION_FRAMES:
            raise UsageError(
                f"--speed = {speed:g} makes {len(frames)} pictures (at most {MAX_ANIMATION_FRAMES}); "
                "raise --speed"
            )
        stride = int(frames[1] - frames[0]) if len(frames) > 1 else 1
        shown_speed = stride * traj.dt * traj.record_every * fps
        with progress_bar("rendering") as bar:
            task = bar.add_task(f"rendering {len(frames)} pictures", total=len(frames))
            try:
                path = render_animation(
                    traj,
                    trial,
                    out_path,
                    fps=fps,
                    speed=speed,
                    max_frames=DEFAULT_ANIMATION_FRAMES,
                    decisions=placed,
                    progress=lambda done, _total: bar.update(task, completed=done),
                )
            except MissingFFmpegError as exc:  # raised before anything is rendered or written
                raise UsageError(str(exc)) from None
        out.print(
            f"animation: {escape(str(path))} ({len(frames)} pictures at {fps:g} fps, {shown_speed:g}x, "
            f"{len(placed)} decisions, {size_label(path)})",
            highlight=False,
            soft_wrap=True,
        )

    guarded(body)


@app.command()
def snapshots(
    recording: RecordingArg,
    robot: Annotated[
        int | None,
        typer.Option("--robot", help="robot whose trip is shown (default: the first to finish one)"),
    ] = None,
    decisions: DecisionsOpt = None,
    trial: TrialOpt = 0,
    out_path: Annotated[
        Path | None,
        typer.Option("--out", help="PNG file (default: RECORDING_trialK_robotR_snapshots.png beside it)"),
    ] = None,
) -> None:
    """A strip of one robot's pickup -> deposit -> decision (the paper's Fig. 4), as one PNG."""

    def body() -> None:
        from llmforage.viz.snapshots import snapshot_strip, trip_moments

        if out_path is not None:
            check_output(out_path, (".png",), "a snapshot strip")
        traj = load_recording(recording)
        recorded_trial(traj, trial)
        placed = decisions_of_trial(traj, trial, decisions)
        try:
            shown_robot, moments = trip_moments(traj, trial, robot, placed)
        except ValueError as exc:
            raise UsageError(f"--robot: {exc}" if robot is not None else str(exc)) from None
        path = out_path or recording.with_name(
            f"{recording.stem}_trial{trial}_robot{shown_robot}_snapshots.png"
        )
        check_output(path, (".png",), "a snapshot strip")
        snapshot_strip(traj, trial, path, robot=shown_robot, decisions=placed)
        told = ", ".join(f"{m.kind} {m.time:.1f} s" for m in moments)
        out.print(
            f"snapshots: {escape(str(path))} (robot {shown_robot}: {told})", highlight=False, soft_wrap=True
        )

    guarded(body)


@app.command()
def view(
    recording: RecordingArg,
    out_path: Annotated[Path, typer.Option("--out", help="HTML file (self-contained, opens offline)")],
    decisions: DecisionsOpt = None,
    trial: TrialOpt = 0,
) -> None:
    """One self-contained HTML replay of a recorded trial with play, scrub, follow and every decision."""

    def body() -> None:
        from llmforage.viz.html import write_viewer

        check_output(out_path, (".html", ".htm"), "a viewer")
        traj = load_recording(recording)
        recorded_trial(traj, trial)
        placed = decisions_of_trial(traj, trial, decisions)
        path = write_viewer(traj, trial, out_path, decisions=placed)
        logged = sum(d.record is not None for d in placed)
        out.print(
            f"viewer: {escape(str(path))} ({size_label(path)}, {len(placed)} decisions, {logged} with the "
            "model's text)",
            highlight=False,
            soft_wrap=True,
        )

    guarded(body)


def _one_thread() -> None:
    import numba

    numba.set_num_threads(1)


@app.command()
def tune(
    preset: Annotated[str, typer.Option(help="GA settings preset: paper")] = "paper",
    population: Annotated[int | None, typer.Option(help="genomes per generation")] = None,
    generations: Annotated[int | None, typer.Option(help="generations")] = None,
    ga_trials: Annotated[int | None, typer.Option("--trials", help="trials per genome")] = None,
    duration: Annotated[float | None, typer.Option(help="trial duration, s")] = None,
    seed: Annotated[int | None, typer.Option(help="GA seed (default: drawn and recorded)")] = None,
    elites: Annotated[int | None, typer.Option(help="elites kept per generation")] = None,
    mutation_sigma: Annotated[float | None, typer.Option(help="σ as a fraction of each upper bound")] = None,
    mutation_prob: Annotated[float | None, typer.Option(help="per-gene mutation probability")] = None,
    swap_prob: Annotated[float | None, typer.Option(help="uniform-crossover swap probability")] = None,
    tournament_size: Annotated[int | None, typer.Option(help="tournament size")] = None,
    warm_start: Annotated[
        bool, typer.Option(help="seed the initial population with the CPFAExample reference set")
    ] = False,
    config: ConfigOpt = None,
    robot: RobotOpt = None,
    robots: RobotsOpt = None,
    arena: ArenaOpt = None,
    resources: ResourcesOpt = None,
    distribution: DistOpt = None,
    per_config: Annotated[bool, typer.Option("--per-config", help="tune every cell of --grid")] = False,
    grid: Annotated[str, typer.Option(help="grid for --per-config: paper")] = "paper",
    workers: Annotated[int, typer.Option(help="processes for --per-config")] = 2,
    checkpoint: Annotated[Path | None, typer.Option(help="checkpoint file (single configuration)")] = None,
    resume: Annotated[bool, typer.Option(help="continue from the checkpoint(s)")] = False,
    out_dir: Annotated[Path, typer.Option("--out", help="output folder")] = Path("tuned"),
) -> None:
    """Tune the 7 CPFA parameters with the GA (paper Sec. 5.1) and write a parameters TOML."""

    def body() -> None:
        from llmforage.config import paper_training_cell, validate
        from llmforage.tuning import GASettings, cost_comparison, plot_fitness, run_ga, write_params_file
        from llmforage.tuning.engine_eval import make_evaluator

        if preset != "paper":
            raise UsageError(f"--preset = {preset!r}; allowed: paper")
        check_range("--workers", workers, 1, 4096)
        check_folder(out_dir)
        if seed is not None:
            check_seed("--seed", seed)
        if not per_config:
            if resume and checkpoint is None:
                raise UsageError("--resume needs --checkpoint FILE (the checkpoint of the run to continue)")
            if checkpoint is not None:
                check_output(checkpoint, None, "a checkpoint", "--checkpoint")
                if resume and checkpoint.exists():
                    from llmforage.tuning.ga import load_checkpoint

                    load_checkpoint(checkpoint)  # a file that is no checkpoint fails now, not after a GA
        overrides = {
            k: v
            for k, v in {
                "population": population,
                "generations": generations,
                "trials": ga_trials,
                "duration": duration,
                "seed": seed,
                "elites": elites,
                "mutation_sigma": mutation_sigma,
                "mutation_prob": mutation_prob,
                "swap_prob": swap_prob,
                "tournament_size": tournament_size,
                "warm_start": warm_start or None,
            }.items()
            if v is not None
        }
        settings = validate(GASettings, {**GASettings.paper().model_dump(), **overrides})
        if settings.seed is None:
            from llmforage.experiments.runner import draw_seed

            settings = settings.model_copy(update={"seed": draw_seed()})
        if per_config:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            from llmforage.tuning import paper_cells, tune_many

            if grid != "paper":
                raise UsageError(f"--grid = {grid!r}; allowed: paper")
            cells = paper_cells()
            err.print(f"tuning {len(cells)} configurations with {workers} workers …")
            # spawn, not fork: numba's workqueue threading layer must not be forked once started; and one
            # numba thread per worker, since the workers already fill the cores.
            context = multiprocessing.get_context("spawn")
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_one_thread)
            with pool:
                files = tune_many(
                    cells, settings, make_evaluator, executor=pool, out_dir=out_dir, resume=resume
                )
            for label, path in files.items():
                out.print(f"{label}: {path}", markup=False, highlight=False)
            comparison = cost_comparison(settings, 0.0, cells=len(cells))
            out.print(f"paper cost model for {len(cells)} cells: {comparison.gazebo_hours:,.0f} Gazebo hours")
            return
        if config or any(v is not None for v in (robot, robots, arena, resources, distribution)):
            training = build_config(
                config, robot, robots, arena, resources, distribution, settings.duration, None, None, False
            )
        else:
            training = paper_training_cell(duration=settings.duration)
        evaluator = make_evaluator(training)
        with progress_bar("GA") as bar:
            task = bar.add_task("GA generations", total=settings.generations)

            def report(stats) -> None:
                bar.update(
                    task,
                    completed=stats.generation,
                    description=f"GA {stats.generation}/{stats.generations} best {stats.best_fitness:.1f}",
                )

            result = run_ga(settings, evaluator, checkpoint=checkpoint, resume=resume, progress=report)
        out_dir.mkdir(parents=True, exist_ok=True)
        params_path = write_params_file(
            out_dir / "ga_cpfa.toml", result, settings, training.model_dump(mode="json")
        )
        plot_path = plot_fitness(result, out_dir / "ga_cpfa_fitness.png")
        table = Table(title=f"GA on {training.label()}: best fitness {result.best_fitness:.2f}")
        table.add_column("generation", justify="right")
        table.add_column("best", justify="right")
        table.add_column("mean", justify="right")
        for g, (b, m) in enumerate(
            zip(result.best_fitness_by_generation, result.mean_fitness_by_generation, strict=True)
        ):
            table.add_row(str(g + 1), f"{b:.2f}", f"{m:.2f}")
        out.print(table)
        for name, value in result.best_params.model_dump().items():
            out.print(f"  {name} = {value:.6g}")
        out.print(cost_comparison(settings, result.wall_time_s).format())
        out.print(f"parameters: {params_path}\nfitness plot: {plot_path}", markup=False, highlight=False)

    guarded(body)


@app.command()
def sweep(
    experiment: Annotated[str, typer.Argument(help="experiment TOML file, or a preset: paper, quick")],
    store: Annotated[Path | None, typer.Option(help="results store (default: runs/<name>.sqlite)")] = None,
    executor: Annotated[str, typer.Option(help="process (default), inline or ray")] = "process",
    workers: Annotated[
        int | None, typer.Option(help="worker processes / Ray CPUs (default: all cores)")
    ] = None,
    ray_address: Annotated[
        str | None, typer.Option(help="Ray cluster address (ray://host:10001 or auto); default: local")
    ] = None,
    new: Annotated[
        bool, typer.Option("--new", help="start a new store (the old one is kept beside it)")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as one JSON object")] = False,
) -> None:
    """Run an experiment's grid under all its policies into a results store; run again to resume."""

    def body() -> None:
        from dataclasses import asdict

        from llmforage.config.experiment import load_experiment
        from llmforage.experiments.executors import EXECUTORS, make_executor
        from llmforage.experiments.sweep import plan_check, run_sweep

        if executor not in EXECUTORS:
            raise UsageError(f"--executor = {executor!r}; allowed: {', '.join(EXECUTORS)}")
        if workers is not None and not 1 <= workers <= 4096:
            raise UsageError(f"--workers = {workers}; allowed [1, 4096]")
        loaded = load_experiment(experiment)
        plan_check(loaded)
        path = store or Path("runs") / f"{loaded.spec.experiment.name}.sqlite"
        check_output(path, None, "a results store", "--store")
        runner_ = make_executor(executor, workers, ray_address)
        try:
            with sweep_progress(not as_json) as (bar, task):

                def report(done: int, total: int, failed: int) -> None:
                    bar.update(task, completed=done, total=total, failed=failed)

                summary = run_sweep(loaded, path, runner_, new=new, progress=report)
        finally:
            runner_.close()
        if as_json:
            sys.stdout.write(json.dumps(asdict(summary)) + "\n")
            return
        for name, report in (summary.preflight or {}).items():
            told = preflight_line(report)
            if told:
                out.print(f"{name}: {told}", markup=False, highlight=False)
        out.print(
            f"{summary.trials - summary.trials_failed} of {summary.trials} trials in {summary.store} "
            f"({summary.trials_done_before} already there, {summary.tasks_skipped} of {summary.tasks} tasks "
            f"skipped, {summary.trials_failed} trials failed); {summary.wall_s:.1f} s",
            highlight=False,
            markup=False,
        )
        if summary.trials_failed:
            out.print("failed tasks keep their error in the store's tasks table; run again to retry them")
        out.print(f"next: llmforage report {summary.store} --out report/", highlight=False, markup=False)

    guarded(body)


def sweep_progress(enabled: bool):
    """A progress bar of trials: done / total, rate, ETA, failures."""
    from contextlib import contextmanager

    from rich.progress import MofNCompleteColumn

    @contextmanager
    def bar():
        progress = Progress(
            TextColumn("[bold]sweep"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("trials · {task.fields[failed]} failed"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=err,
            transient=True,
            disable=not enabled,
        )
        with progress:
            yield progress, progress.add_task("sweep", total=None, failed=0)

    return bar()


@app.command()
def report(
    store: Annotated[Path, typer.Argument(help="a results store (llmforage sweep)")],
    out_dir: Annotated[Path, typer.Option("--out", help="folder for report.md, PNG and CSV")] = Path(
        "report"
    ),
    baseline: Annotated[
        str | None, typer.Option(help="policy to compare with (default: the experiment's)")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the headline numbers as JSON")] = False,
) -> None:
    """The paper's figure and tables from a results store, with tests and saturation measures."""

    def body() -> None:
        from llmforage.viz.report import write_report

        if not store.is_file():
            raise UsageError(f"{store}: no such results store")
        check_folder(out_dir)
        try:
            result = write_report(store, out_dir, baseline=baseline)
        except ValueError as exc:
            raise UsageError(str(exc)) from exc
        if as_json:
            sys.stdout.write(json.dumps(result, default=str) + "\n")
            return
        for t in result["totals"]:
            if t["scope"] == "all":
                rel = t["mean_rel_improvement"]
                out.print(
                    f"{t['policy']} vs {t['baseline']}: wins {t['wins']} of {t['cells']} cells, "
                    f"mean relative improvement {'n/a' if rel is None else f'{100 * rel:+.1f}%'}, mean gain "
                    f"{t['mean_gain']:+.1f}",
                    highlight=False,
                    markup=False,
                )
        for name, path in result["files"].items():
            out.print(f"{name}: {path}", highlight=False, markup=False)

    guarded(body)


def parse_sizes(text: str) -> list[int]:
    """``--sizes 6,12,24``: distinct team sizes, each in the range trial.robots allows."""
    from llmforage.config.models import TrialConfig

    most = int(next(m.le for m in TrialConfig.model_fields["robots"].metadata if hasattr(m, "le")))
    allowed = f"comma-separated distinct integers in [1, {most}]"
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise UsageError(f"--sizes = {text!r}; allowed: {allowed}")
    try:
        sizes = [int(p) for p in parts]
    except ValueError:
        raise UsageError(f"--sizes = {text!r}; allowed: {allowed}") from None
    bad = [n for n in sizes if not 1 <= n <= most]
    if bad or len(set(sizes)) != len(sizes):
        what = f"{bad[0]} is out of range" if bad else "a size is repeated"
        raise UsageError(f"--sizes = {text!r}: {what}; allowed: {allowed}")
    return sizes


@app.command()
def teamsize(
    sizes: Annotated[
        str, typer.Option(help="team sizes, comma-separated (default: issue 11's 6 to 120 foot-bots)")
    ] = "6,12,24,36,48,60,84,120",
    trials: Annotated[int, typer.Option(help="trials per team size")] = 10,
    seed: Annotated[
        int | None, typer.Option(help="base seed; trial i gets seed + i (default: drawn)")
    ] = None,
    duration: Annotated[float, typer.Option(help="simulated seconds per trial")] = 1800.0,
    tick: Annotated[
        float, typer.Option(help="integration step, s (CPFA-ARGoS runs at 1/16 = 0.0625 s)")
    ] = 0.1,
    start: Annotated[
        str,
        typer.Option(help="nest (the reference start-up: every robot first to the nest centre) or edge"),
    ] = "nest",
    out_dir: Annotated[Path, typer.Option("--out", help="folder for teamsize.json and teamsize.png")] = Path(
        "teamsize"
    ),
    as_json: Annotated[bool, typer.Option("--json", help="print the curve as JSON")] = False,
) -> None:
    """The team-size curve on the CPFAExample setup (foot-bot, 10 x 10 m, 256 powerlaw, its parameters):
    deposits vs robots, per robot, and what the crowd does to the nest."""

    def body() -> None:
        from llmforage.experiments.runner import draw_seed
        from llmforage.experiments.teamsize import team_size_configs, team_size_curve
        from llmforage.viz.teamsize import team_size_figure

        team = parse_sizes(sizes)
        if not 1 <= trials <= 1000:
            raise UsageError(f"--trials = {trials}; allowed [1, 1000]")
        if not (math.isfinite(duration) and 0.0 < duration <= 1e7):
            raise UsageError(f"--duration = {duration:g}; allowed (0, 1e7] s")
        base_seed = draw_seed() if seed is None else seed
        if not 0 <= base_seed <= 2**62:
            raise UsageError(f"--seed = {base_seed}; allowed [0, 2^62]")
        if out_dir.exists() and not out_dir.is_dir():
            raise UsageError(f"--out {out_dir}: is a file, not a folder")
        if start not in ("nest", "edge"):
            raise UsageError(f"--start = {start!r}; allowed: nest, edge")
        base = merge(footbot_example(), trial={"tick": tick, "start": start})  # a bad tick: exit 2
        team_size_configs(team, base, duration)  # every team fits the arena, before anything runs
        with progress_bar(f"team sizes {sizes} × {trials} trials", enabled=not as_json) as bar:
            task = bar.add_task("team-size curve", total=1.0)
            curve = team_size_curve(
                team, trials, base_seed, duration, base, progress=lambda f: bar.update(task, completed=f)
            )
        out_dir.mkdir(parents=True, exist_ok=True)
        json_path = out_dir / "teamsize.json"
        json_path.write_text(json.dumps(curve, indent=1, allow_nan=False) + "\n")
        png_path = team_size_figure(curve, out_dir / "teamsize.png")
        if as_json:
            sys.stdout.write(json.dumps(curve, allow_nan=False) + "\n")
            return
        print_team_size(curve)
        out.print(f"curve: {json_path}\nfigure: {png_path}", highlight=False, markup=False)

    guarded(body)


def print_team_size(curve: dict[str, Any], console: Console = out) -> None:
    table = Table(
        title=f"team-size curve ({curve['trials']} trials per size, base seed {curve['base_seed']})"
    )
    for name in ("robots", "deposits", "per robot", "deposits/min", "queue ≤1 m", "max", "avoid. within 1 m"):
        table.add_column(name, justify="right")
    for s in curve["sizes"]:
        nest = s["nest"]
        near = nest["avoidance_active_frac_by_distance"]["0-1m"]["mean"]
        table.add_row(
            str(s["robots"]),
            f"{s['deposits_mean']:.1f} ± {s['deposits_sd']:.1f}",
            f"{s['deposits_per_robot_mean']:.2f}",
            f"{nest['deposits_per_minute']['mean']:.2f}",
            f"{nest['queue_within_1m_mean']['mean']:.1f}",
            f"{nest['queue_within_1m_max']['mean']:.0f}",
            "" if near is None else f"{near:.2f}",
        )
    console.print(table)
    peak = curve["peak"]
    console.print(
        f"peak: {peak['robots']} robots, {peak['deposits_mean']:.1f} deposits; "
        f"{'bends down' if curve['bends_down'] else 'does not bend down'} past it; "
        f"wall {curve['wall_s']:.0f} s"
    )


@app.command()
def export(
    store: Annotated[Path, typer.Argument(help="a results store (llmforage sweep)")],
    out_dir: Annotated[Path, typer.Option("--out", help="folder for one Parquet file per table")] = Path(
        "export"
    ),
) -> None:
    """Write every table of a results store as Parquet."""

    def body() -> None:
        from llmforage.experiments.export import export_parquet

        if not store.is_file():
            raise UsageError(f"{store}: no such results store")
        check_folder(out_dir)
        for name, path in export_parquet(store, out_dir).items():
            out.print(f"{name}: {path}", highlight=False, markup=False)

    guarded(body)


@app.command()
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

    def body() -> None:
        from llmforage.llm.probe import probe as run_probe
        from llmforage.llm.registry import create_backend

        check_range("--samples", samples, 1, 10_000)
        check_range("--threshold", threshold, 0.0, 1.0)
        check_range("--timeout", timeout, 0.0, 3600.0, low_open=True, unit=" s")
        options = backend_options(backend, model, base_url, response_format)
        with create_backend(backend, **options) as built:
            told = preflight_line(built.preflight(timeout))
            if told and not as_json:
                err.print(told, markup=False, highlight=False)
            report = run_probe(built, samples=samples, threshold=threshold, timeout=timeout)
        if as_json:
            sys.stdout.write(json.dumps(report, default=str) + "\n")
            return
        out.print_json(json.dumps(report, default=str))

    guarded(body)


@app.command()
def demo(
    out_dir: Annotated[Path, typer.Option("--out", help="output folder")] = Path("out/demo"),
    trials: Annotated[int, typer.Option(help="trials per policy, 1 to 1000")] = 3,
    duration: Annotated[float, typer.Option(help="simulated seconds per trial, (0, 100000]")] = 300.0,
    seed: Annotated[int, typer.Option(help="base seed")] = 2026,
    llm: Annotated[bool, typer.Option(help="include LLM-Foraging with the embedded model")] = True,
) -> None:
    """The main job: LLM-Foraging vs GA-CPFA vs rules on one small configuration, with pictures."""

    def body() -> None:
        from llmforage.experiments.demo import run_demo

        check_range("--trials", trials, 1, 1000)
        check_range("--duration", duration, 0.0, 100_000.0, low_open=True, unit=" s")
        check_seed("--seed", seed, trials)
        check_folder(out_dir)

        run_demo(out_dir, trials=trials, duration=duration, seed=seed, with_llm=llm, console=out, err=err)

    guarded(body)


@app.command()
def version() -> None:
    """Print the llmforage version."""
    out.print(__version__)


def main() -> None:  # the console-script entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
