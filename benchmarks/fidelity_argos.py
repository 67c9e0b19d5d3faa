"""Fidelity to CPFA-ARGoS: the footbot preset with the CPFAExample parameters next to the reference.

Deposits at 1800 s and 3600 s (mean and sd over the seeds) next to the published CPFA-ARGoS counts (6
foot-bots, 10 x 10 m, 256 items), and the 1800 s behaviour profile next to the reference controller's
measured profile (llmforage/data/argos_cpfa_behaviour.json), each with its tolerance and pass/fail
(llmforage.experiments.fidelity).  Prints one JSON object.

    .venv/bin/python benchmarks/fidelity_argos.py [--seeds 10] [--first-seed 1] [--tick 0.1]
"""

from __future__ import annotations

import argparse
import json

from llmforage.experiments.fidelity import fidelity_report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="trials per distribution and duration")
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--tick", type=float, default=0.1)
    args = parser.parse_args()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    report = fidelity_report(seeds, tick=args.tick)
    print(json.dumps({"benchmark": "fidelity_argos", **report}, indent=2))


if __name__ == "__main__":
    main()
