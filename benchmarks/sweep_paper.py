"""The paper's whole grid as one sweep: 36 configurations x 10 trials x 1200 s, GA-CPFA and the rule
baseline (no LLM), on this machine's cores, into a fresh results store; then the report from that store.

Prints one JSON object: the sweep's wall time (layouts, engine, store included; target under 60 s on 2
cores, goal 30 s), trials per second, the report's wall time and headline.

    .venv/bin/python benchmarks/sweep_paper.py [--out runs/bench] [--executor process] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from pathlib import Path

from llmforage.config.experiment import parse_experiment
from llmforage.experiments.executors import make_executor
from llmforage.experiments.sweep import run_sweep
from llmforage.viz.report import write_report

EXPERIMENT = """
[experiment]
name = "paper-no-llm"
trials = 10
duration = 1200.0
base_seed = 0
baseline = "GA-CPFA"

[grid]
preset = "paper"

[[policies]]
name = "GA-CPFA"
kind = "cpfa"

[[policies]]
name = "rules"
kind = "rules"
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/bench-sweep"))
    parser.add_argument("--executor", default="process")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    if args.out.exists():
        shutil.rmtree(args.out)
    args.out.mkdir(parents=True)
    loaded = parse_experiment(EXPERIMENT, "sweep_paper", str(args.out))
    executor = make_executor(args.executor, args.workers)
    started = time.perf_counter()
    try:
        summary = run_sweep(loaded, args.out / "paper-no-llm.sqlite", executor)
    finally:
        executor.close()
    sweep_s = time.perf_counter() - started
    started = time.perf_counter()
    report = write_report(args.out / "paper-no-llm.sqlite", args.out / "report")
    report_s = time.perf_counter() - started
    headline = [t for t in report["totals"] if t["scope"] == "all"]
    print(
        json.dumps(
            {
                "benchmark": "sweep_paper",
                "cores": os.cpu_count(),
                "executor": args.executor,
                "workers": args.workers,
                "trials": summary.trials,
                "trials_failed": summary.trials_failed,
                "sweep_wall_s": sweep_s,
                "trials_per_s": summary.trials / sweep_s,
                "report_wall_s": report_s,
                "report": report["files"]["report"],
                "headline": headline,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
