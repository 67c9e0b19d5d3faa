"""The team-size curve next to CPFA-ARGoS itself: deposits of 6, 24, 60 and 120 foot-bots with the
CPFAExample setup (10 x 10 m, 256 powerlaw, 1800 s, the reference start-up), the engine at ARGoS's tick
(1/16 s) and at the default 0.1 s, against the unmodified reference measured seed by seed
(llmforage/data/argos_teamsize.json); and how the start-up crowd of 60 robots dissolves: the time until the
10th, 30th and 50th robot reached the nest centre and got its first edge target, and the robots within 1 m
of the nest centre.  Prints one JSON object: per team size both means and sds and their ratio, with the
tolerance the engine is held to (deposits within 15 % at 24 and 60 robots, 25 % at 120; release times
within 20 %).

    .venv/bin/python benchmarks/teamsize_argos.py [--trials 10] [--seed 1] [--contact dynamics]
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import llmforage
from llmforage.config import CONTACT_MODELS, footbot_example, merge
from llmforage.experiments.teamsize import team_size_curve

DATA = Path(llmforage.__file__).resolve().parent / "data" / "argos_teamsize.json"
#: ratio tolerances of the deposits by team size (none at 6: the fidelity benchmark holds those)
DEPOSIT_TOLERANCE = {24: 0.15, 60: 0.15, 120: 0.25}
RELEASE_TOLERANCE = 0.20
RELEASED = (10, 30, 50)


def _release(size: dict) -> list[float]:
    """Mean over trials of the time the 10th, 30th and 50th robot got its first edge target (1800 s if
    it never did)."""
    out = []
    for k in RELEASED:
        times = [t[k - 1] if len(t) >= k else 1800.0 for t in size["first_edge_target_s"]]
        out.append(statistics.fmean(times))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--contact", choices=CONTACT_MODELS, default="dynamics")
    args = parser.parse_args()
    argos = json.loads(DATA.read_text())
    reference = {int(n): list(v.values()) for n, v in argos["deposits_by_seed"].items()}
    startup = argos["start_up_release_60_robots"]
    ref_release = [
        statistics.fmean(startup[key][j] for key in startup if key.startswith("seed_")) for j in range(3)
    ]
    ref_queue = statistics.fmean(startup["queue_within_1m_mean"].values())
    sizes = sorted(reference)
    out: dict = {"benchmark": "teamsize_argos", "trials": args.trials, "contact": args.contact}
    out["reference"] = argos["reference_versions"]
    passed = []
    for tick in (0.0625, 0.1):
        base = merge(footbot_example(), trial={"tick": tick}, contact=args.contact)
        curve = team_size_curve(sizes, args.trials, args.seed, 1800.0, base)
        rows = []
        for size in curve["sizes"]:
            n = size["robots"]
            ref = reference[n]
            ratio = size["deposits_mean"] / statistics.fmean(ref)
            row = {
                "robots": n,
                "ours_mean": round(size["deposits_mean"], 2),
                "ours_sd": round(size["deposits_sd"], 2),
                "argos_mean": round(statistics.fmean(ref), 2),
                "argos_sd": round(statistics.stdev(ref), 2),
                "argos_seeds": len(ref),
                "ratio": round(ratio, 3),
                "ours_queue_within_1m_mean": round(size["nest"]["queue_within_1m_mean"]["mean"], 1),
                "ours_frac_time_in_contact": round(size["profile"]["frac_time_in_contact"]["mean"], 4),
                "ours_time_to_first_edge_target_s": round(
                    size["profile"]["time_to_first_wall_target_s_mean"]["mean"], 1
                ),
            }
            if n in DEPOSIT_TOLERANCE:
                row["within_tolerance"] = abs(ratio - 1.0) <= DEPOSIT_TOLERANCE[n]
                passed.append(row["within_tolerance"])
            if n == 60:
                ours = _release(size)
                ratios = [a / b for a, b in zip(ours, ref_release, strict=True)]
                ok = all(abs(r - 1.0) <= RELEASE_TOLERANCE for r in ratios)
                passed.append(ok)
                row["start_up_release_s"] = {
                    "robots": list(RELEASED),
                    "ours": [round(v, 1) for v in ours],
                    "argos": [round(v, 1) for v in ref_release],
                    "ratio": [round(r, 3) for r in ratios],
                    "within_tolerance": ok,
                }
                row["argos_queue_within_1m_mean"] = round(ref_queue, 1)
            rows.append(row)
        out[f"tick_{tick:g}s"] = {"sizes": rows, "wall_s": round(curve["wall_s"], 1)}
    out["all_within_tolerance"] = all(passed)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
