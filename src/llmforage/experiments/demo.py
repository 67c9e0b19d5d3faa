"""The main job (``make demo``): LLM-Foraging vs GA-CPFA vs rules on one small configuration.

All three policies face the same seeds, so the same layouts (paper Sec. 5).  LLM-Foraging uses the embedded
offline model by default (llama.cpp + SmolLM2-135M from PyPI) with the paper's fixed 6.6 s latency, the
``feasible`` whitelist (a robot is only offered actions it can carry out: a documented deviation from the
paper, which lists every action of the event; a 135M model otherwise spends most decisions on infeasible
ones) and the same CPFA parameters as the GA-CPFA baseline it is compared with (spec/llm-foraging.md).
Writes a comparison table, the operational metrics with the model's probe verdict, a box plot, the initial
layout and, for one LLM-Foraging trial with its decisions, an animation, the HTML viewer and a pickup ->
deposit -> decision snapshot strip.
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from llmforage.config import DISTRIBUTIONS, CPFAParams, SimConfig, load_params, paper_cell
from llmforage.config.models import TrialConfig
from llmforage.experiments.runner import RunResult, run_trials
from llmforage.policies import closing, make_policy

DEMO_ROBOTS = 4
DEMO_ARENA = 6.0
DEMO_DISTRIBUTION = "clustered"
SHIPPED_PARAMS = Path(__file__).resolve().parents[1] / "data" / "ga_cpfa_paper.toml"


def demo_config(duration: float, params: CPFAParams | None = None) -> SimConfig:
    cfg = paper_cell(DEMO_ROBOTS, DEMO_ARENA, DEMO_DISTRIBUTION)
    cfg = cfg.model_copy(update={"trial": TrialConfig(robots=DEMO_ROBOTS, duration=duration)})
    if params is not None:
        cfg = cfg.model_copy(update={"params": params})
    return cfg


def ga_params() -> tuple[CPFAParams, str]:
    if SHIPPED_PARAMS.exists():
        return load_params(SHIPPED_PARAMS), f"GA-tuned ({SHIPPED_PARAMS.name})"
    return CPFAParams(), "CPFAExample reference set"


def watch_trial(watched: RunResult, records: list, out_dir: Path, trial: int = 0) -> dict[str, str]:
    """The recording of the watched policy, and of its trial ``trial`` an animation, the HTML viewer and a
    snapshot strip (pickup -> deposit -> decision), each with the trial's decisions from ``records``."""
    from llmforage.viz.animate import animate
    from llmforage.viz.decisions import trial_decisions
    from llmforage.viz.html import write_viewer
    from llmforage.viz.snapshots import NoTripError, snapshot_strip

    traj = watched.trajectory
    stem = f"{watched.policy}_trial{trial}"
    files = {"trajectory": str(traj.save(out_dir / f"{watched.policy}_trajectory.npz"))}
    decisions = trial_decisions(traj, trial, records or None)
    files["animation"] = str(animate(traj, trial, out_dir / f"{stem}.gif", decisions=decisions))
    files["viewer"] = str(write_viewer(traj, trial, out_dir / f"{stem}.html", decisions=decisions))
    # A trial too short for one whole trip has no strip.
    with contextlib.suppress(NoTripError):
        strip = snapshot_strip(traj, trial, out_dir / f"{stem}_snapshots.png", None, decisions)
        files["snapshots"] = str(strip)
    return files


def run_demo(
    out_dir: Path,
    trials: int = 3,
    duration: float = 300.0,
    seed: int = 2026,
    with_llm: bool = True,
    console: Console | None = None,
    err: Console | None = None,
) -> dict[str, Any]:
    console = console or Console()
    err = err or Console(stderr=True)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    params, params_source = ga_params()
    cfg = demo_config(duration, params)
    console.print(
        f"[bold]llmforage demo[/]: {cfg.label()} ({cfg.robot}), {trials} trials × {duration:g} s, "
        f"base seed {seed}; CPFA parameters: {params_source}"
    )
    runs: dict[str, RunResult] = {}
    llm_records: list = []
    policies: list[tuple[str, dict[str, Any]]] = [("cpfa", {}), ("rules", {})]
    if with_llm:
        policies.insert(
            0, ("llm", {"backend_factory": "embedded", "latency": "fixed:6.6", "whitelist": "feasible"})
        )
        console.print(
            "LLM-Foraging: embedded model, latency fixed:6.6, whitelist [bold]feasible[/] (only actions the "
            "robot can carry out are offered; the paper offers the event's full list)"
        )
    for name, kwargs in policies:
        started = time.perf_counter()
        err.print(f"running {name} …")
        record_every = 10 if name == "llm" or (name == "cpfa" and not with_llm) else 0
        with closing(make_policy(name, **kwargs)) as policy:
            runs[name] = run_trials(cfg, policy, trials, seed, record_every=record_every)
            if name == "llm":
                from llmforage.decisions.log import save_decision_log

                llm_records = list(policy.records)
                save_decision_log(llm_records, out_dir / "llm_decisions.jsonl")
        err.print(f"  {name}: {time.perf_counter() - started:.1f} s")

    labels = {"llm": "LLM-Foraging", "cpfa": "GA-CPFA", "rules": "rules"}
    table = Table(title=f"resources deposited per trial — {cfg.label()}, {duration:g} s")
    table.add_column("policy")
    for i in range(trials):
        table.add_column(f"seed {seed + i}", justify="right")
    table.add_column("mean ± sd", justify="right")
    for name, result in runs.items():
        s = result.summary()
        table.add_row(labels[name], *map(str, result.deposited), f"{s['mean']:.1f} ± {s['sd']:.1f}")
    console.print(table)
    if "llm" in runs and runs["llm"].llm:
        from llmforage.cli import print_llm_metrics

        m = runs["llm"].llm
        print_llm_metrics(m, console)
        share = m["infeasible"] / m["decisions"] if m.get("decisions") else 0.0
        console.print(f"infeasible answers: {m['infeasible']} of {m.get('decisions', 0)} ({share:.0%})")

    rows = [
        {
            "policy": labels[name],
            "distribution": cfg.resources.distribution,
            "robots": cfg.trial.robots,
            "arena": cfg.arena.size,
            "deposited": d,
        }
        for name, result in runs.items()
        for d in result.deposited
    ]
    files: dict[str, str] = {}
    from llmforage.viz.layout import plot_layouts
    from llmforage.viz.plots import boxplot_comparison

    files["boxplot"] = str(boxplot_comparison(rows, out_dir / "comparison.png"))
    layout_cfgs = {d: paper_cell(DEMO_ROBOTS, DEMO_ARENA, d) for d in DISTRIBUTIONS}
    files["layout"] = str(plot_layouts(layout_cfgs, seed, out_dir / "layout.png"))
    watched = runs.get("llm") or runs["cpfa"]
    if watched.trajectory is not None:
        files.update(watch_trial(watched, llm_records, out_dir))
    summary = {name: {**r.summary(), "deposited": r.deposited} for name, r in runs.items()}
    report = {
        "config": cfg.model_dump(mode="json"),
        "params_source": params_source,
        "base_seed": seed,
        "policies": summary,
        "llm": runs["llm"].llm if "llm" in runs else None,
        "files": files,
    }
    (out_dir / "demo.json").write_text(json.dumps(report, indent=2, default=str))
    for what, path in files.items():
        console.print(f"{what}: {path}", markup=False, highlight=False)
    console.print(f"report: {out_dir / 'demo.json'}", markup=False, highlight=False)
    return report
