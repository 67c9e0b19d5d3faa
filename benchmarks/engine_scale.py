"""Engine scale: robot-simulated-seconds per wall-second for one big trial, as the team grows.

One trial each of 6, 60, 600 and 6,000 foot-bots at the CPFAExample density (arena 10 * sqrt(N / 6) m,
256 * N / 6 powerlaw items, CPFAExample parameters, CPFA cascade policy, tick 0.1 s) and the 10,000-robot
trial around one nest on 50 x 50 m with 10,000 powerlaw items (``one-nest-10k``, the ``swarm-10k`` preset
before it got depots; its first ``--duration`` seconds, the densest, as the target, and a ``--long`` trial
too), on 1 thread and on every thread numba
has (2 here).  Compilation is excluded (a warm-up first), layout construction is reported
apart, and each small case is repeated until it has run for at least ``--min-wall`` seconds.  The per-robot
cost ratio compares the 6,000- and 60-robot trials on the same thread count.  Prints one JSON object.

    .venv/bin/python benchmarks/engine_scale.py [--duration 120] [--min-wall 2]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numba

from llmforage.config import SimConfig
from llmforage.config.presets import constant_density_swarm, swarm
from llmforage.engine.sim import Simulation, kernel_choice
from llmforage.policies.cpfa import CPFAPolicy


def case(name: str, cfg: SimConfig, threads: int, min_wall: float) -> dict:
    numba.set_num_threads(threads)
    n = cfg.trial.robots
    walls: list[float] = []
    builds: list[float] = []
    deposits: list[int] = []
    seed = 1
    while not walls or sum(walls) < min_wall:
        t0 = time.perf_counter()
        sim = Simulation(cfg, [seed])
        t1 = time.perf_counter()
        (result,) = sim.run(CPFAPolicy())
        t2 = time.perf_counter()
        walls.append(t2 - t1)
        builds.append(t1 - t0)
        deposits.append(result.deposited)
        seed += 1
    wall = sum(walls) / len(walls)
    robot_seconds = n * cfg.trial.duration
    return {
        "case": name,
        "robots": n,
        "arena_m": cfg.arena.size,
        "items": cfg.resources.count,
        "duration_s": cfg.trial.duration,
        "threads": threads,
        "kernel": kernel_choice(1, n, threads, cfg.controller),
        "runs": len(walls),
        "wall_s": round(wall, 4),
        "layout_build_s": round(sum(builds) / len(builds), 4),
        "robot_sim_seconds_per_wall_second": round(robot_seconds / wall),
        "ns_per_robot_tick": round(wall / (n * round(cfg.trial.duration / cfg.trial.tick)) * 1e9, 1),
        "mean_deposited": sum(deposits) / len(deposits),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=120.0, help="simulated seconds per trial")
    parser.add_argument("--min-wall", type=float, default=2.0, help="repeat a case until this much wall, s")
    parser.add_argument("--long", type=float, default=600.0, help="simulated seconds of the long 10k trial")
    args = parser.parse_args()
    most = numba.get_num_threads()
    cfgs = {f"{n} robots": constant_density_swarm(n, duration=args.duration) for n in (6, 60, 600, 6000)}
    cfgs["one-nest-10k"] = swarm(10_000, 50.0, 10_000, duration=args.duration)
    # the first minutes are the densest (the swarm leaves its start grid); a longer trial spreads out
    cfgs[f"one-nest-10k {args.long:g} s"] = swarm(10_000, 50.0, 10_000, duration=args.long)
    # warm-up: compile every kernel (serial, trials in parallel, robots in parallel)
    for warm in (constant_density_swarm(6, duration=5.0), constant_density_swarm(600, duration=1.0)):
        for threads in sorted({1, most}):
            numba.set_num_threads(threads)
            Simulation(warm, [0]).run(CPFAPolicy())
    cases = [
        case(name, cfg, threads, args.min_wall) for name, cfg in cfgs.items() for threads in sorted({1, most})
    ]
    by = {(c["case"], c["threads"]): c for c in cases}
    ratio = {
        f"{t}_threads": round(
            by["6000 robots", t]["ns_per_robot_tick"] / by["60 robots", t]["ns_per_robot_tick"], 3
        )
        for t in sorted({1, most})
    }
    big = by["one-nest-10k", most]["robot_sim_seconds_per_wall_second"]
    print(
        json.dumps(
            {
                "benchmark": "engine_scale",
                "cpus": os.cpu_count(),
                "numba_threads": most,
                "cases": cases,
                "per_robot_cost_6000_vs_60": ratio,
                "one_nest_10k_robot_s_per_wall_s": big,
                f"one_nest_10k_{args.long:g}s_robot_s_per_wall_s": by[f"one-nest-10k {args.long:g} s", most][
                    "robot_sim_seconds_per_wall_second"
                ],
                "one_nest_10k_target_300k_met": big >= 300_000,
                "per_robot_cost_within_2x": all(v <= 2.0 for v in ratio.values()),
                "speedup_2_threads_one_nest_10k": round(
                    big / by["one-nest-10k", 1]["robot_sim_seconds_per_wall_second"], 3
                ),
                "density": "arena 10 * sqrt(N / 6) m, 256 * N / 6 powerlaw items, CPFAExample parameters",
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
