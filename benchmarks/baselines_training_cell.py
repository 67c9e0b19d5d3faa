"""Every named baseline on the GA's training cell (6 robots, 8 x 8 m, 128 powerlaw): deposits at 720 s (what
the GAs trained on) and at 1200 s (the paper's trial length), on the same fresh seeds for all (paired);
docs/llm-foraging.md, "Baselines and transfer".

Baselines: the paper-protocol GA runs (``paper-protocol-0`` .. ``-4``, each seed apart), the warm-started GA
(``shipped``), CPFAExample's set, the rules policy and the learned policy (both with the shipped set and
LLM-Foraging's three decision points), and the per-configuration GA's file for the training cell.  Per
baseline and duration: mean, sample sd and n of the deposits, and the paired mean difference to the
warm-started GA with its 95 % interval (t distribution).  Prints JSON.

    .venv/bin/python benchmarks/baselines_training_cell.py [--trials 30] [--first-seed 1000000]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
from scipy import stats

from llmforage import policies
from llmforage.config import load_params, paper_training_cell
from llmforage.config.named_params import PER_CONFIG_DIR, PROTOCOL_SEEDS, named_params
from llmforage.experiments.runner import run_trials

DURATIONS = (720.0, 1200.0)
REFERENCE = "GA-CPFA warm-started"


def baselines() -> dict[str, tuple[str, object]]:
    """name -> (policy kind, CPFA parameters)."""
    label = paper_training_cell().label()
    out: dict[str, tuple[str, object]] = {
        f"GA-CPFA protocol seed {seed}": ("cpfa", named_params(f"paper-protocol-{seed}"))
        for seed in PROTOCOL_SEEDS
    }
    out[REFERENCE] = ("cpfa", named_params("shipped"))
    out[f"GA-CPFA per-config ({label})"] = ("cpfa", load_params(PER_CONFIG_DIR / f"{label}.toml"))
    out["CPFAExample"] = ("cpfa", named_params("cpfa-example"))
    out["rules"] = ("rules", named_params("shipped"))
    out["learned"] = ("learned", named_params("shipped"))
    return out


def paired(x: list[int], y: list[int]) -> dict:
    d = np.asarray(x, dtype=float) - np.asarray(y, dtype=float)
    half = stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d)) if len(d) > 1 else math.nan
    return {"mean": float(d.mean()), "ci95": [float(d.mean() - half), float(d.mean() + half)]}


def measure(trials: int, first_seed: int) -> dict:
    started = time.perf_counter()
    by_duration: dict[str, dict] = {}
    for duration in DURATIONS:
        cell = paper_training_cell(duration=duration)
        deposits = {
            name: run_trials(
                cell.model_copy(update={"params": params}), policies.build({"kind": kind}), trials, first_seed
            ).deposited
            for name, (kind, params) in baselines().items()
        }
        by_duration[f"{duration:g}"] = {
            name: {
                "mean": float(np.mean(d)),
                "sd": float(np.std(d, ddof=1)),
                "n": len(d),
                "diff_vs_warm_started": None if name == REFERENCE else paired(d, deposits[REFERENCE]),
            }
            for name, d in deposits.items()
        }
    return {
        "training_cell": paper_training_cell().label(),
        "trials": trials,
        "seeds": [first_seed, first_seed + trials - 1],
        "paired": "every baseline ran the same seeds",
        "deposits": by_duration,
        "wall_s": time.perf_counter() - started,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--first-seed", type=int, default=1_000_000, help="fresh seeds, not the GA's")
    args = parser.parse_args()
    print(json.dumps(measure(args.trials, args.first_seed), indent=2))


if __name__ == "__main__":
    main()
