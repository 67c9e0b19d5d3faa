"""The commands' printers: tables and paragraphs for people (``--json`` prints the objects instead).

User text (model names, paths) is printed as text, never as rich markup.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from llmforage.cli.common import out, say


def emit(value: Any, as_json: bool, printer: Callable[[Any], None], **dumps: Any) -> None:
    """``value`` as one JSON line on stdout and nothing else (``--json``), else as ``printer`` writes it."""
    if as_json:
        sys.stdout.write(json.dumps(value, **dumps) + "\n")
    else:
        printer(value)


def print_run(result, console: Console = out) -> None:
    """Deposits per trial and their mean; with several nests each nest's deposits, with a goal
    (``trial.goal_fraction``) when each trial reached it."""
    s = result.summary()
    by_nest, goal = "deposits_by_nest_mean" in s, s.get("goal")
    table = Table(title=escape(f"{result.policy} on {result.config.label()} ({result.config.robot})"))
    table.add_column("trial", justify="right")
    table.add_column("seed", justify="right")
    table.add_column("deposited", justify="right")
    if by_nest:
        table.add_column("by nest", justify="right")
    if goal:
        table.add_column(f"deposit {goal['deposits']} at", justify="right")
    for i, t in enumerate(result.trials):
        row = [str(i), str(t.seed), str(t.deposited)]
        if by_nest:
            row.append(" / ".join(map(str, t.nest["deposits_by_nest"])))
        if goal:
            row.append("not reached" if t.goal_time is None else f"{t.goal_time:.1f} s")
        table.add_row(*row)
    console.print(table)
    console.print(
        f"deposited: mean {s['mean']:.2f} ± {s['sd']:.2f} (sd), n = {s['n']}, "
        f"min {s['min']}, max {s['max']}; wall {result.wall_time_s:.1f} s"
    )
    lines = []
    if by_nest:
        means = " / ".join(f"{m:.2f}" for m in s["deposits_by_nest_mean"])
        lines.append(f"deposited by nest (0 to {len(s['deposits_by_nest_mean']) - 1}): mean {means}")
    if goal:
        lines.append(goal_line(goal, s["n"]))
    for line in lines:  # one line each, however narrow the terminal
        console.print(line, markup=False, highlight=False, soft_wrap=True)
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


def goal_line(goal: dict[str, Any], trials: int) -> str:
    """``trial.goal_fraction``'s line of a run: how many trials reached it, and when."""
    head = (
        f"goal ({goal['fraction'] * 100:g} % of the items, deposit {goal['deposits']}): reached in "
        f"{goal['reached']} of {trials} trials"
    )
    if not goal["reached"]:
        return head
    return f"{head}, mean {goal['time_mean']:.1f} s ({goal['time_min']:.1f} to {goal['time_max']:.1f} s)"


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


def print_ga(result, settings, training, files: dict[str, Any], console: Console = out) -> None:
    """A GA run: best and mean fitness by generation, the best parameters, the paper's cost model."""
    from llmforage.tuning import cost_comparison

    table = Table(title=f"GA on {training.label()}: best fitness {result.best_fitness:.2f}")
    table.add_column("generation", justify="right")
    table.add_column("best", justify="right")
    table.add_column("mean", justify="right")
    by_generation = zip(result.best_fitness_by_generation, result.mean_fitness_by_generation, strict=True)
    for g, (best, mean) in enumerate(by_generation):
        table.add_row(str(g + 1), f"{best:.2f}", f"{mean:.2f}")
    console.print(table)
    for name, value in result.best_params.model_dump().items():
        console.print(f"  {name} = {value:.6g}")
    console.print(cost_comparison(settings, result.wall_time_s).format())
    say(f"parameters: {files['parameters']}\nfitness plot: {files['fitness plot']}", console)


def print_sweep(summary, console: Console = out) -> None:
    """What a sweep did: the endpoints' preflight, trials stored, skipped and failed, what to run next."""
    for name, report in (summary.preflight or {}).items():
        told = preflight_line(report)
        if told:
            say(f"{name}: {told}", console)
    say(
        f"{summary.trials - summary.trials_failed} of {summary.trials} trials in {summary.store} "
        f"({summary.trials_done_before} already there, {summary.tasks_skipped} of {summary.tasks} tasks "
        f"skipped, {summary.trials_failed} trials failed); {summary.wall_s:.1f} s",
        console,
    )
    if summary.trials_failed:
        console.print("failed tasks keep their error in the store's tasks table; run again to retry them")
    say(f"next: llmforage report {summary.store} --out report/", console)


def print_report(result: dict[str, Any], console: Console = out) -> None:
    """The report's headline: each policy against the baseline over all cells, and the files written."""
    for t in result["totals"]:
        if t["scope"] == "all":
            rel = t["mean_rel_improvement"]
            say(
                f"{t['policy']} vs {t['baseline']}: wins {t['wins']} of {t['cells']} cells, "
                f"mean relative improvement {'n/a' if rel is None else f'{100 * rel:+.1f}%'}, mean gain "
                f"{t['mean_gain']:+.1f}",
                console,
            )
    for t in result.get("transfer_totals") or []:
        if t["scope"] == "all" and t["mean_ratio"] is not None:
            say(
                f"{t['policy']}: {t['mean_ratio']:.2f} of {t['oracle']}'s deposits (mean per-cell ratio)",
                console,
            )
    print_files(result["files"], console)


def print_files(files: dict[str, Any], console: Console = out) -> None:
    for name, path in files.items():
        say(f"{name}: {path}", console)


def print_demo(demo, console: Console = out) -> None:
    """The demo's comparison: deposits per seed and policy, and the LLM arm's operational metrics."""
    from llmforage.experiments.demo import LABELS

    cfg, seeds = demo.config, demo.seeds
    table = Table(title=f"resources deposited per trial — {cfg.label()}, {cfg.trial.duration:g} s")
    table.add_column("policy")
    for seed in seeds:
        table.add_column(f"seed {seed}", justify="right")
    table.add_column("mean ± sd", justify="right")
    for name, result in demo.runs.items():
        s = result.summary()
        table.add_row(LABELS[name], *map(str, result.deposited), f"{s['mean']:.1f} ± {s['sd']:.1f}")
    console.print(table)
    m = demo.runs["llm"].llm if "llm" in demo.runs else None
    if m:
        print_llm_metrics(m, console)
        share = m["infeasible"] / m["decisions"] if m.get("decisions") else 0.0
        console.print(f"infeasible answers: {m['infeasible']} of {m.get('decisions', 0)} ({share:.0%})")
