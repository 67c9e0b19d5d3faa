"""The team-size curve next to CPFA-ARGoS itself (issue 11): deposits of 6, 24, 60 and 120 foot-bots with
the CPFAExample setup (10 x 10 m, 256 powerlaw, 1800 s, the reference start-up), the engine at ARGoS's tick
(1/16 s) and at the default 0.1 s, against the unmodified reference measured seed by seed
(llmforage/data/argos_teamsize.json).  Prints one JSON object with, per team size, both means and sds and
their ratio.

    .venv/bin/python benchmarks/teamsize_argos.py [--trials 10] [--seed 1]
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import llmforage
from llmforage.config import footbot_example, merge
from llmforage.experiments.teamsize import team_size_curve

DATA = Path(llmforage.__file__).resolve().parent / "data" / "argos_teamsize.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    argos = json.loads(DATA.read_text())
    reference = {int(n): list(v.values()) for n, v in argos["deposits_by_seed"].items()}
    sizes = sorted(reference)
    out: dict = {"benchmark": "teamsize_argos", "trials": args.trials}
    out["reference"] = argos["reference_versions"]
    for tick in (0.0625, 0.1):
        base = merge(footbot_example(), trial={"tick": tick})
        curve = team_size_curve(sizes, args.trials, args.seed, 1800.0, base)
        rows = []
        for size in curve["sizes"]:
            ref = reference[size["robots"]]
            ref_mean = statistics.fmean(ref)
            rows.append(
                {
                    "robots": size["robots"],
                    "ours_mean": round(size["deposits_mean"], 2),
                    "ours_sd": round(size["deposits_sd"], 2),
                    "argos_mean": round(ref_mean, 2),
                    "argos_sd": round(statistics.stdev(ref), 2),
                    "argos_seeds": len(ref),
                    "ratio": round(size["deposits_mean"] / ref_mean, 3),
                    "ours_queue_within_1m_mean": round(size["nest"]["queue_within_1m_mean"]["mean"], 1),
                    "ours_time_to_first_edge_target_s": round(
                        size["profile"]["time_to_first_wall_target_s_mean"]["mean"], 1
                    ),
                }
            )
        out[f"tick_{tick:g}s"] = {"sizes": rows, "wall_s": round(curve["wall_s"], 1)}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
