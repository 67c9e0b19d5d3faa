"""The MPFA reference's experiment in the engine (docs/mpfa.md, "Agreement with the reference"): minutes to
338 of 384 targets, 24 foot-bots on 10 x 10 m, for the CPFA, the static MPFA and the dynamic MPFA on the
three distributions, each with its own GA-tuned parameters, next to the minutes recorded in the reference's
repository.  Prints a table and, with --json, every figure (per seed).

    python benchmarks/mpfa_reference.py --seeds 20
"""

from __future__ import annotations

import argparse
import json
import time

from llmforage.experiments.mpfa import DISTRIBUTIONS, VARIANTS, reference_comparison


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="fresh seeds per case (default 20)")
    ap.add_argument("--base-seed", type=int, default=1_000_000)
    ap.add_argument("--duration", type=float, default=2400.0, help="simulated seconds per trial")
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=VARIANTS)
    ap.add_argument("--distributions", nargs="*", default=list(DISTRIBUTIONS), choices=DISTRIBUTIONS)
    ap.add_argument("--json", help="write every figure here")
    args = ap.parse_args()
    seeds = list(range(args.base_seed, args.base_seed + args.seeds))
    started = time.perf_counter()
    rows = reference_comparison(seeds, tuple(args.variants), tuple(args.distributions), args.duration)
    wall = time.perf_counter() - started
    print(f"minutes to 338 of 384 (24 foot-bots, 10 x 10 m); ours: {args.seeds} fresh seeds per case")
    print(f"{'variant':<14}{'distribution':<12}{'ours mean (sd)':>18}{'recorded mean (sd)':>22}{'n rec':>7}"
          f"{'ratio':>8}  pass")  # fmt: skip
    for r in rows:
        miss = f" ({r['ours_not_reached']} not reached)" if r["ours_not_reached"] else ""
        print(
            f"{r['variant']:<14}{r['distribution']:<12}{r['ours_mean']:>10.2f} ({r['ours_sd']:.2f}){'':>2}"
            f"{r['recorded_mean']:>14.2f} ({r['recorded_sd']:.2f}){r['recorded_n']:>7}{r['ratio']:>8.3f}  "
            f"{'yes' if r['passed'] else 'NO'}{miss}"
        )
    print(f"passed {sum(r['passed'] for r in rows)} of {len(rows)}; wall {wall:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"seeds": seeds, "duration": args.duration, "wall_s": wall, "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
