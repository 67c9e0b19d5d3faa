"""Does the learned policy beat the rules policy on the paper's training cell?

The learned policy (``weights``: the shipped file by default) against the rules policy, both at
LLM-Foraging's three decision points, with the GA-CPFA cascade (the shipped parameters, p_r kept) for
context; every policy runs the shipped GA-CPFA parameters and the same trial seeds, at 720 s (the GA's
training trials) and 1200 s (the paper's).  For each pair, the mean per-seed difference and its paired 95 %
bootstrap interval (``experiments.analysis.bootstrap_difference``).  The seeds (0, 1, ... by default) are
none of the training trials' (``tuning.rl.TRAIN_SEED_BASE`` and up).

With each policy's decisions counted by event and action, and its mean deposits so far at 240, 480, ...
simulated seconds, so a difference can be traced to what the policies did and when it pays off (a
720 s trial is the first 720 s of the 1200 s trial of its seed).  Prints one JSON object.

    .venv/bin/python benchmarks/learned_vs_rules.py [--trials 30] [--first-seed 0] [--weights shipped]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

from llmforage.config import SHIPPED_PARAMS, load_params, paper_training_cell
from llmforage.engine.codes import Action, Event, LogColumn, LogKind
from llmforage.engine.sim import Simulation
from llmforage.experiments.analysis import bootstrap_difference
from llmforage.experiments.runner import prepare_config
from llmforage.policies import build

#: Simulated times at which each policy's deposits so far are reported (mean over the trials).
CHECKPOINTS_S = (240.0, 480.0, 720.0, 960.0, 1200.0)


class Counted:
    """A policy whose answers are counted by (event, action)."""

    def __init__(self, policy) -> None:
        self.policy = policy
        self.name = policy.name
        self.uses_starvation = getattr(policy, "uses_starvation", False)
        self.counts: Counter = Counter()

    def decide(self, batch):
        actions = self.policy.decide(batch)
        for event, action in zip(batch.event.tolist(), actions.action.tolist(), strict=True):
            self.counts[(Event(event).name, Action(action).name)] += 1
        return actions


def shares(counts: Counter) -> dict[str, dict[str, float]]:
    by_event: dict[str, dict[str, float]] = {}
    for event in Event:
        total = sum(n for (e, _), n in counts.items() if e == event.name)
        if total:
            by_event[event.name] = {
                a: round(n / total, 3) for (e, a), n in sorted(counts.items()) if e == event.name
            }
            by_event[event.name]["decisions"] = total
    return by_event


def deposits_by_time(sim: Simulation, duration: float) -> dict[str, float]:
    """Mean deposits so far at each of CHECKPOINTS_S up to ``duration`` (from the trials' event logs)."""
    times = []
    for b in range(sim.n_trials):
        events = sim.ev[b, : min(int(sim.ev_n[b]), sim.ev.shape[1])]
        times.append(events[events[:, LogColumn.KIND] == LogKind.DEPOSIT, LogColumn.TIME])
    return {
        f"{t:g}": float(np.mean([(deposits <= t).sum() for deposits in times]))
        for t in CHECKPOINTS_S
        if t <= duration
    }


def run_duration(duration: float, trials: int, first_seed: int, weights: str) -> dict:
    cfg = paper_training_cell(duration=duration)
    cfg = cfg.model_copy(update={"params": load_params(SHIPPED_PARAMS)})
    specs = {
        "learned": {"kind": "learned", "weights": weights},
        "rules": {"kind": "rules"},
        "cpfa": {"kind": "cpfa"},
    }
    deposited: dict[str, dict[int, float]] = {}
    policies: dict[str, dict] = {}
    for name, spec in specs.items():
        counted = Counted(build(spec))
        started = time.perf_counter()
        seeds = list(range(first_seed, first_seed + trials))
        sim = Simulation([prepare_config(cfg, counted)] * trials, seeds, log_events=True)
        results = sim.run(counted)
        deposited[name] = {t.seed: float(t.deposited) for t in results}
        values = np.array(list(deposited[name].values()))
        policies[name] = {
            "mean": float(values.mean()),
            "sd": float(values.std(ddof=1)),
            "deposited_by_time": deposits_by_time(sim, duration),
            "infeasible_per_trial": float(np.mean([t.infeasible for t in results])),
            "pheromones_laid_per_trial": float(np.mean([t.pheromones_laid for t in results])),
            "decisions": shares(counted.counts),
            "wall_s": round(time.perf_counter() - started, 2),
        }
    comparisons = {}
    for a, b in (("learned", "rules"), ("learned", "cpfa"), ("rules", "cpfa")):
        lo, hi, paired = bootstrap_difference(deposited[a], deposited[b])
        diff = np.array([deposited[a][s] - deposited[b][s] for s in sorted(deposited[a])])
        comparisons[f"{a}_minus_{b}"] = {
            "mean": float(diff.mean()),
            "ci95": [lo, hi],
            "paired": paired,
            "wins": int((diff > 0).sum()),
            "losses": int((diff < 0).sum()),
        }
    return {
        "config": cfg.label(),
        "duration_s": duration,
        "trials": trials,
        "seeds": [first_seed, first_seed + trials - 1],
        "policies": policies,
        "comparisons": comparisons,
        "learned_beats_rules": comparisons["learned_minus_rules"]["ci95"][0] > 0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--weights", default="shipped")
    parser.add_argument("--durations", default="720,1200")
    args = parser.parse_args()
    durations = [float(d) for d in args.durations.split(",")]
    weights = build({"kind": "learned", "weights": args.weights}).weights
    out = {
        "benchmark": "learned_vs_rules",
        "weights": args.weights,
        "weights_provenance": {
            k: weights.provenance.get(k) for k in ("seed", "timesteps", "wall_time_s", "complete", "created")
        },
        "runs": [run_duration(d, args.trials, args.first_seed, args.weights) for d in durations],
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
