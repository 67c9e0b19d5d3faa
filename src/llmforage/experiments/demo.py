"""The main job (``make demo``): LLM-Foraging vs GA-CPFA vs rules on one small configuration.

All three policies face the same seeds, so the same layouts (paper Sec. 5).  LLM-Foraging uses the embedded
offline model by default (llama.cpp + SmolLM2-135M from PyPI) with the paper's fixed 6.6 s latency, the
``feasible`` whitelist (a robot is only offered actions it can carry out: a documented deviation from the
paper, which lists every action of the event; a 135M model otherwise spends most decisions on infeasible
ones) and the same CPFA parameters as the GA-CPFA baseline it is compared with (docs/llm-foraging.md,
"Experiment protocol").
This module runs the policies and writes ``demo.json``; the pictures (a box plot, the initial layout and,
for one LLM-Foraging trial with its decisions, an animation, the HTML viewer and a pickup -> deposit ->
decision snapshot strip) are viz.demo's, and the tables the command line's.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from llmforage import policies
from llmforage.config import DISTRIBUTIONS, CPFAParams, SimConfig, load_params, paper_cell
from llmforage.config.models import TrialConfig
from llmforage.experiments.runner import RunResult, run_trials
from llmforage.policies import closing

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


#: How the demo names its policies in tables and plots.
LABELS = {"llm": "LLM-Foraging", "cpfa": "GA-CPFA", "rules": "rules"}
#: The LLM arm's spec (the one policy registry builds it, as every command's).
LLM_SPEC = {"kind": "llm", "backend": "embedded", "latency": "fixed:6.6", "whitelist": "feasible"}


@dataclass
class Demo:
    """The demo's runs: one RunResult per policy, on the same seeds, and the LLM arm's decision records."""

    config: SimConfig
    params_source: str
    seeds: list[int]
    runs: dict[str, RunResult] = field(default_factory=dict)
    llm_records: list = field(default_factory=list)

    @property
    def watched(self) -> RunResult:
        """The run whose first trial is recorded and drawn (LLM-Foraging's, else the CPFA's)."""
        return self.runs.get("llm") or self.runs["cpfa"]


def demo_specs(with_llm: bool) -> list[dict[str, Any]]:
    """The policies compared, as specs: LLM-Foraging (when asked), GA-CPFA, rules."""
    return ([LLM_SPEC] if with_llm else []) + [{"kind": "cpfa"}, {"kind": "rules"}]


def run_demo(
    out_dir: Path,
    trials: int = 3,
    duration: float = 300.0,
    seed: int = 2026,
    with_llm: bool = True,
    timed: Callable[[str, float], None] | None = None,
) -> Demo:
    """Run every policy of the demo on the same seeds (the watched one recorded); the LLM arm's decision
    log goes to ``out_dir/llm_decisions.jsonl``.  ``timed(policy, seconds)`` hears of each as it ends."""
    from llmforage.decisions.log import save_decision_log

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    params, params_source = ga_params()
    demo = Demo(demo_config(duration, params), params_source, [seed + i for i in range(trials)])
    for spec in demo_specs(with_llm):
        name = spec["kind"]
        started = time.perf_counter()
        record_every = 10 if name == "llm" or (name == "cpfa" and not with_llm) else 0
        with closing(policies.build(spec)) as policy:
            demo.runs[name] = run_trials(demo.config, policy, trials, seed, record_every=record_every)
            if name == "llm":
                demo.llm_records = list(policy.records)
                save_decision_log(demo.llm_records, out_dir / "llm_decisions.jsonl")
        if timed is not None:
            timed(name, time.perf_counter() - started)
    return demo


def comparison_rows(demo: Demo) -> list[dict[str, Any]]:
    """One row per policy and trial: what the comparison box plot draws."""
    cfg = demo.config
    return [
        {
            "policy": LABELS[name],
            "distribution": cfg.resources.distribution,
            "robots": cfg.trial.robots,
            "arena": cfg.arena.size,
            "deposited": d,
        }
        for name, result in demo.runs.items()
        for d in result.deposited
    ]


def layout_configs() -> dict[str, SimConfig]:
    """The demo's arena under every distribution (the layout picture)."""
    return {d: paper_cell(DEMO_ROBOTS, DEMO_ARENA, d) for d in DISTRIBUTIONS}


def write_demo_report(demo: Demo, files: dict[str, str], out_dir: Path) -> Path:
    """``demo.json``: the configuration, the parameters' source, every policy's deposits, the LLM metrics
    and the files written."""
    runs = demo.runs
    report = {
        "config": demo.config.model_dump(mode="json"),
        "params_source": demo.params_source,
        "base_seed": demo.seeds[0],
        "policies": {name: {**r.summary(), "deposited": r.deposited} for name, r in runs.items()},
        "llm": runs["llm"].llm if "llm" in runs else None,
        "files": files,
    }
    path = Path(out_dir) / "demo.json"
    path.write_text(json.dumps(report, indent=2, default=str))
    return path
