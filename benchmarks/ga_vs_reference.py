"""Does the shipped GA-tuned parameter set beat the CPFAExample reference on the training cell?

Paired comparison over fresh seeds (not the GA's): both parameter sets face the same layouts and robot
streams, so the per-seed difference removes most layout noise.  Prints JSON with the mean difference and
its 95% confidence interval (t distribution).

    .venv/bin/python benchmarks/ga_vs_reference.py [--params FILE] [--seeds 30] [--first-seed 1000000]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from llmforage.config import CPFAParams, load_params, paper_training_cell
from llmforage.experiments.runner import run_trials
from llmforage.policies.cpfa import CPFAPolicy

SHIPPED = Path(__file__).resolve().parents[1] / "src" / "llmforage" / "data" / "ga_cpfa_paper.toml"
# two-sided 97.5% quantiles of Student's t for small n (n - 1 degrees of freedom)
T975 = {9: 2.262, 19: 2.093, 29: 2.045, 49: 2.010, 99: 1.984}


def compare(params: CPFAParams, seeds: int, first_seed: int) -> dict:
    cell = paper_training_cell()
    tuned = run_trials(cell.model_copy(update={"params": params}), CPFAPolicy(), seeds, first_seed).deposited
    ref = run_trials(
        cell.model_copy(update={"params": CPFAParams()}), CPFAPolicy(), seeds, first_seed
    ).deposited
    diff = np.asarray(tuned, dtype=float) - np.asarray(ref, dtype=float)
    se = diff.std(ddof=1) / math.sqrt(seeds)
    t = T975.get(seeds - 1, 1.96)
    return {
        "training_cell": cell.label(),
        "duration_s": cell.trial.duration,
        "seeds": seeds,
        "first_seed": first_seed,
        "tuned_mean": float(np.mean(tuned)),
        "reference_mean": float(np.mean(ref)),
        "mean_difference": float(diff.mean()),
        "ci95": [float(diff.mean() - t * se), float(diff.mean() + t * se)],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=SHIPPED)
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument("--first-seed", type=int, default=1_000_000)
    args = parser.parse_args()
    report = compare(load_params(args.params), args.seeds, args.first_seed)
    report["params_file"] = str(args.params)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
