"""Engine throughput: robot-simulated-seconds per wall-second (the engine's speed).

Cases: one trial of 6 robots, and a batch of 100 trials x 6 robots, 1200 s each, on the paper's training
arena (8 x 8 m, 128 powerlaw), CPFA cascade policy, tick 0.1 s unless --tick; both controllers (the
reference controller, the default, and the idealised continuous one) from one run, and the reference
controller with the geometric contact model (``reference_geometric``).  Compilation is
excluded (a warm-up run first); layout construction is reported separately.  Prints one JSON object.

    .venv/bin/python benchmarks/engine_throughput.py [--tick 0.1] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from llmforage.config import CONTROLLERS, SimConfig, TrialConfig, merge, paper_cell
from llmforage.engine.sim import Simulation
from llmforage.policies.cpfa import CPFAPolicy


def case(
    trials: int,
    robots: int,
    duration: float,
    tick: float,
    repeat: int,
    controller: str,
    contact: str = "dynamics",
) -> dict:
    base = merge(paper_cell(robots, 8.0, "powerlaw"), controller=controller, contact=contact)
    cfg = base.model_copy(update={"trial": TrialConfig(robots=robots, duration=duration, tick=tick)})
    best = None
    build = None
    deposits: list[int] = []
    for rep in range(repeat):
        t0 = time.perf_counter()
        sim = Simulation([cfg] * trials, [1000 * rep + i for i in range(trials)])
        t1 = time.perf_counter()
        results = sim.run(CPFAPolicy())
        t2 = time.perf_counter()
        deposits += [r.deposited for r in results]
        if best is None or t2 - t1 < best:
            best, build = t2 - t1, t1 - t0
    robot_seconds = trials * robots * duration
    return {
        "controller": controller,
        "contact": contact,
        "trials": trials,
        "robots": robots,
        "duration_s": duration,
        "tick_s": tick,
        "wall_s": best,
        "layout_build_s": build,
        "robot_sim_seconds_per_wall_second": robot_seconds / best,
        "including_build": robot_seconds / (best + build),
        "mean_deposited": float(np.mean(deposits)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tick", type=float, default=0.1)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    SimConfig()  # import/validation warm-up
    for controller in CONTROLLERS:  # JIT warm-up of both batch paths (cached on disk)
        warm = merge(paper_cell(6, 8.0, "powerlaw", duration=10.0), controller=controller)
        Simulation([warm] * 8, list(range(8))).run(CPFAPolicy())
        Simulation(warm, [0]).run(CPFAPolicy())
    report = {
        "benchmark": "engine_throughput",
        "cores": os.cpu_count(),
        "numba_threads": int(os.environ.get("NUMBA_NUM_THREADS", os.cpu_count() or 1)),
    }
    for controller in CONTROLLERS:
        report[controller] = {
            "single_trial": case(1, 6, 1200.0, args.tick, args.repeat, controller),
            "batch_100": case(100, 6, 1200.0, args.tick, args.repeat, controller),
        }
    # the reference controller's bodies with the geometric contact model (nobody is pushed), for comparison
    report["reference_geometric"] = {
        "single_trial": case(1, 6, 1200.0, args.tick, args.repeat, "reference", "geometric"),
        "batch_100": case(100, 6, 1200.0, args.tick, args.repeat, "reference", "geometric"),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
