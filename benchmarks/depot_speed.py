"""Speed of a big trial with depots (docs/mpfa.md, "Swarms"): the 10,000-robot trial of ``swarm-10k`` (1,681
dynamic depots) against the same trial with one central nest, and with the same nests static, alternated in
one run; robot-simulated-seconds per wall-second of each (the layout and start-up excluded), and the ratios.

    python benchmarks/depot_speed.py --robots 10000 --duration 60 --rounds 2
"""

from __future__ import annotations

import argparse
import json
import time

from llmforage.config.presets import mpfa_swarm
from llmforage.engine.sim import Simulation
from llmforage.policies.cpfa import CPFAPolicy


def configs(robots: int, duration: float) -> dict:
    dynamic = mpfa_swarm(robots, "dynamic_MPFA", duration=duration)
    static = dynamic.model_copy(update={"nests": dynamic.nests.model_copy(update={"dynamic": False})})
    one = mpfa_swarm(robots, "CPFA", duration=duration)
    # the same trial but its nests: the dynamic variant's parameters and mechanics with one central nest
    one = dynamic.model_copy(update={"nests": one.nests})
    return {"dynamic depots": dynamic, "static nests": static, "one nest": one}


def timed(cfg, seed: int) -> dict:
    sim = Simulation(cfg, [seed])
    started = time.perf_counter()
    (result,) = sim.run(CPFAPolicy())
    wall = time.perf_counter() - started
    return {
        "wall_s": wall,
        "robot_s_per_wall_s": cfg.trial.robots * cfg.trial.duration / wall,
        "deposited": result.deposited,
        "nests": cfg.nests.count,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=10_000)
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per trial")
    ap.add_argument("--rounds", type=int, default=2, help="alternated rounds (best of them is reported)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    cfgs = configs(args.robots, args.duration)
    for cfg in cfgs.values():  # the kernels' first call compiles or loads them: not timed
        Simulation(cfg.model_copy(update={"trial": cfg.trial.model_copy(update={"robots": 24})}), [0])
    runs: dict[str, list[dict]] = {name: [] for name in cfgs}
    for _ in range(args.rounds):
        for name, cfg in cfgs.items():
            runs[name].append(timed(cfg, args.seed))
    best = {name: max(r["robot_s_per_wall_s"] for r in rs) for name, rs in runs.items()}
    out = {
        "robots": args.robots,
        "duration_s": args.duration,
        "runs": runs,
        "best_robot_s_per_wall_s": best,
        "dynamic_over_one_nest": best["dynamic depots"] / best["one nest"],
        "dynamic_over_static": best["dynamic depots"] / best["static nests"],
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
