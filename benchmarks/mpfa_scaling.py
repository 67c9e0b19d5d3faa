"""The MPFA scaling curve (docs/mpfa.md, "Swarms"): deposits per robot per minute against team size at the
MPFA's density, CPFA vs static vs dynamic MPFA, and each variant's largest team against 24 robots.  Prints
JSON (the curve of experiments.scaling.scaling_curve).

    python benchmarks/mpfa_scaling.py --sizes 6,24,96,384,1536,10000 --trials 3 --duration 600
"""

from __future__ import annotations

import argparse
import json
import sys

from llmforage.experiments.scaling import scaling_curve


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="6,24,96,384,1536,10000")
    ap.add_argument("--variants", default="CPFA,static_MPFA,dynamic_MPFA")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--seed", type=int, default=1_000_000)
    ap.add_argument("--out", help="also write the curve here")
    args = ap.parse_args()
    curve = scaling_curve(
        [int(s) for s in args.sizes.split(",")], tuple(args.variants.split(",")), args.trials, args.seed,
        args.duration, progress=lambda line: print(line, file=sys.stderr, flush=True),
    )  # fmt: skip
    text = json.dumps(curve, indent=1)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    summary = {
        variant: {p["robots"]: round(p["per_robot_per_min_mean"], 4) for p in points}
        for variant, points in curve["curves"].items()
    }
    print(json.dumps({"per_robot_per_min": summary, "largest_vs_24": curve["largest_vs_24"],
                      "wall_s": curve["wall_s"]}, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
