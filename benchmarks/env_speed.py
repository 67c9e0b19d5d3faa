"""Environment speed: decisions per wall-second of DecisionVectorEnv (docs/envs.md, "Speed") beside the bare
engine making the same decisions.

64 trials of the paper's training cell (6 robots, 8 x 8 m, 128 powerlaw) for 1200 s step together in one
DecisionVectorEnv, answered with random allowed actions from a seeded numpy generator, until every
sub-environment has finished its first episode (early finishers autoreset and go on deciding, and those
decisions count too).  In the same run, alternated with it, best of ``--repeat`` each:

- ``engine``: the same 64 trials through ``Simulation.run`` with a policy object that answers each trial's
  decisions with the env's choices for that trial's first episode, in order (its deposits must equal the
  env's: the check is part of the benchmark);
- ``cpfa``: the engine's own CPFA run (CPFAPolicy, starvation off) of the same trials.

``overhead`` is the env's wall time per decision over the engine's, minus 1.  Compilation is excluded (a
warm-up first).  Prints one JSON object.

    .venv/bin/python benchmarks/env_speed.py [--trials 64] [--duration 1200] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from llmforage.config import paper_training_cell
from llmforage.engine.requests import Actions
from llmforage.engine.sim import Simulation
from llmforage.envs.core import decision_config
from llmforage.envs.vector import DecisionVectorEnv
from llmforage.policies.cpfa import CPFAPolicy


class ChosenActions:
    """Answers trial b's k-th decision with ``table[b, k]``, vectorised over the batch."""

    name = "chosen"
    uses_starvation = True

    def __init__(self, table: np.ndarray, lengths: np.ndarray) -> None:
        self.table = table
        self.lengths = lengths
        self.used = np.zeros(len(lengths), dtype=np.int64)

    def decide(self, batch):
        trial = batch.trial
        counts = np.bincount(trial, minlength=len(self.used))
        first = np.cumsum(counts) - counts
        index = self.used[trial] + np.arange(len(batch)) - first[trial]
        self.used += counts
        return Actions(action=self.table[trial, index].astype(np.int8), pheromone=batch.pheromone_pick.copy())


def run_env(cfg, trials: int, base_seed: int, action_seed: int, episodes: int) -> dict:
    """The env until every sub-environment has ended ``episodes`` episodes; for each episode index k, the
    seeds of the sub-environments' k-th episodes, their choices in order and their deposits."""
    rng = np.random.default_rng(action_seed)
    started = time.perf_counter()
    env = DecisionVectorEnv(cfg, trials, seed=base_seed)
    _, info = env.reset()
    ended = np.zeros(trials, dtype=np.int64)  # episodes each sub-environment has ended
    chosen, episode, seeds = [], [], []
    deposited = np.zeros((episodes, trials), dtype=np.int64)
    steps = 0
    while (ended < episodes).any():
        masks = env.action_masks()
        actions = np.argmax(np.where(masks, rng.random(masks.shape), -1.0), axis=1)
        chosen.append(actions)
        episode.append(ended.copy())
        seeds.append(info["trial_seed"])
        _, _, _, truncations, info = env.step(actions)
        steps += 1
        if truncations.any():
            rows = np.flatnonzero(truncations & (ended < episodes))
            deposited[ended[rows], rows] = info["final_info"]["deposited"][rows]
            ended += truncations
    wall = time.perf_counter() - started
    chosen_a, episode_a, seeds_a = np.array(chosen), np.array(episode), np.array(seeds)
    runs = []
    for k in range(episodes):
        alive = episode_a == k
        lengths = alive.sum(axis=0)
        table = np.zeros((trials, int(lengths.max())), dtype=np.int64)
        for b in range(trials):
            table[b, : lengths[b]] = chosen_a[alive[:, b], b]
        first_step = np.argmax(alive, axis=0)
        run_seeds = seeds_a[first_step, np.arange(trials)].tolist()
        runs.append({"seeds": run_seeds, "table": table, "lengths": lengths, "deposited": deposited[k]})
    return {"wall_s": wall, "steps": steps, "decisions": steps * trials, "runs": runs}


def run_engine(cfg, seeds: list[int], policy) -> tuple[float, list]:
    started = time.perf_counter()
    results = Simulation([cfg] * len(seeds), seeds).run(policy)
    return time.perf_counter() - started, results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=64)
    parser.add_argument("--duration", type=float, default=1200.0)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1000)
    args = parser.parse_args()
    cfg = decision_config(paper_training_cell(duration=args.duration))
    cpfa_cfg = paper_training_cell(duration=args.duration)
    # warm-up: load the compiled kernels of every path used below
    warm = decision_config(paper_training_cell(duration=150.0))
    run_env(warm, args.trials, 0, 0, 1)
    run_env(warm, 1, 0, 0, 1)
    Simulation([paper_training_cell(duration=150.0)] * args.trials, list(range(args.trials))).run(
        CPFAPolicy()
    )

    best = {"env": np.inf, "engine": np.inf, "cpfa": np.inf}
    record = None
    for _ in range(args.repeat):
        env_run = run_env(cfg, args.trials, args.seed, args.seed, args.episodes)
        record = record or env_run
        for mine, first in zip(env_run["runs"], record["runs"], strict=True):
            assert np.array_equal(mine["table"], first["table"]), "the env's seeded choices changed"
        best["env"] = min(best["env"], env_run["wall_s"])
        wall = 0.0
        for run in record["runs"]:
            policy = ChosenActions(run["table"], run["lengths"])
            took, results = run_engine(cfg, run["seeds"], policy)
            wall += took
            assert np.array_equal(policy.used, run["lengths"]), (
                "the engine asked other decisions than the env"
            )
            assert [r.deposited for r in results] == run["deposited"].tolist(), (
                "deposits differ from the env's"
            )
        best["engine"] = min(best["engine"], wall)
        wall, cpfa_decisions, cpfa_deposited = 0.0, 0, []
        for run in record["runs"]:
            took, results = run_engine(cpfa_cfg, run["seeds"], CPFAPolicy())
            wall += took
            cpfa_decisions += sum(r.requests for r in results)
            cpfa_deposited += [r.deposited for r in results]
        best["cpfa"] = min(best["cpfa"], wall)

    complete = sum(int(run["lengths"].sum()) for run in record["runs"])
    env_rate = record["decisions"] / best["env"]
    engine_rate = complete / best["engine"]
    report = {
        "benchmark": "env_speed",
        "cores": os.cpu_count(),
        "trials": args.trials,
        "robots": cfg.trial.robots,
        "duration_s": args.duration,
        "episodes_per_trial": args.episodes,
        "repeat": args.repeat,
        "env": {
            "wall_s": best["env"],
            "steps": record["steps"],
            "decisions": record["decisions"],
            "decisions_in_complete_episodes": complete,
            "decisions_per_s": env_rate,
            "mean_deposited": float(np.mean([run["deposited"] for run in record["runs"]])),
        },
        "engine_same_decisions": {
            "wall_s": best["engine"],
            "decisions": complete,
            "decisions_per_s": engine_rate,
            "deposits_equal_env": True,
        },
        "cpfa": {
            "wall_s": best["cpfa"],
            "decisions": cpfa_decisions,
            "decisions_per_s": cpfa_decisions / best["cpfa"],
            "mean_deposited": float(np.mean(cpfa_deposited)),
        },
        "overhead": engine_rate / env_rate - 1.0,
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
