"""How much of each paper cell a policy collects: the fraction of items deposited per configuration.

Runs the paper's 36 configurations (robots {4, 6, 8, 10} x arenas {6, 8, 10} m x {clustered, powerlaw,
random}, 1200 s) with the CPFA cascade and a parameter file (default: the shipped GA-CPFA set), the same
seeds for every cell, and prints one JSON object: per cell the mean and sd of deposits and the fraction of
items collected, how many cells exceed 90 %, and the training cell at 720 s and 1200 s.  A policy can only
show an advantage where the world is not emptied anyway.

    .venv/bin/python benchmarks/paper_grid_saturation.py [--params FILE] [--trials 10] [--controller C]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from llmforage.config import load_params, merge, paper_grid, paper_training_cell
from llmforage.engine.sim import Simulation
from llmforage.policies.cpfa import CPFAPolicy

SHIPPED = Path(__file__).resolve().parents[1] / "src" / "llmforage" / "data" / "ga_cpfa_paper.toml"


def _deposits(configs, seeds) -> np.ndarray:
    sim = Simulation([c for c in configs for _ in seeds], [s for _ in configs for s in seeds])
    return np.array([r.deposited for r in sim.run(CPFAPolicy())], dtype=float).reshape(len(configs), -1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=SHIPPED)
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--controller", default="reference")
    args = parser.parse_args()
    params = load_params(args.params).model_dump()
    seeds = list(range(args.first_seed, args.first_seed + args.trials))
    started = time.perf_counter()
    cells = [merge(c, params=params, controller=args.controller) for c in paper_grid()]
    deposits = _deposits(cells, seeds)
    rows = []
    for cfg, dep in zip(cells, deposits, strict=True):
        rows.append(
            {
                "cell": cfg.label(),
                "mean": float(dep.mean()),
                "sd": float(dep.std(ddof=1)),
                "fraction_collected": float(dep.mean() / cfg.resources.count),
            }
        )
    fractions = np.array([r["fraction_collected"] for r in rows])
    training = {}
    for duration in (720.0, 1200.0):
        cfg = merge(paper_training_cell(duration=duration), params=params, controller=args.controller)
        dep = _deposits([cfg], seeds)[0]
        training[f"{duration:g}s"] = {"mean": float(dep.mean()), "sd": float(dep.std(ddof=1))}
    report = {
        "benchmark": "paper_grid_saturation",
        "params_file": str(args.params),
        "controller": args.controller,
        "trials_per_cell": args.trials,
        "cells": rows,
        "cells_above_90pct": int(np.sum(fractions > 0.9)),
        "mean_fraction_collected": float(fractions.mean()),
        "training_cell": training,
        "wall_s": time.perf_counter() - started,
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
