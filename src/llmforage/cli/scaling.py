"""``scaling``: deposits per robot per minute against team size at the MPFA's density, for the CPFA, static
nests and dynamic depots (docs/mpfa.md, "Swarms")."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from llmforage.cli.checks import check_choice, check_folder, check_range, check_seed
from llmforage.cli.common import guarded
from llmforage.cli.render import emit, out, print_files
from llmforage.cli.teamsize import parse_sizes

#: What the command writes in --out.
SCALING_FILES = ("scaling.json", "scaling.png")


def scaling(
    sizes: Annotated[str, typer.Option(help="team sizes, comma-separated")] = "6,24,96,384,1536,10000",
    variants: Annotated[
        str, typer.Option(help="comma-separated: CPFA, static_MPFA, dynamic_MPFA")
    ] = "CPFA,static_MPFA,dynamic_MPFA",
    trials: Annotated[
        int, typer.Option(help="trials per point up to 1,000 robots (one above), 1 to 100")
    ] = 3,
    seed: Annotated[
        int | None, typer.Option(help="base seed; trial i gets seed + i (default: drawn)")
    ] = None,
    duration: Annotated[float, typer.Option(help="simulated seconds per trial, (0, 1e6]")] = 600.0,
    distribution: Annotated[str, typer.Option(help="random, clustered or powerlaw items")] = "random",
    out_dir: Annotated[Path, typer.Option("--out", help="folder for scaling.json and scaling.png")] = Path(
        "scaling"
    ),
    as_json: Annotated[bool, typer.Option("--json", help="print the curve as JSON")] = False,
) -> None:
    """The scaling curve at constant density (0.24 foot-bots and 3.84 items per m², a depot per 6 robots):
    deposits per robot per minute from 6 to 10,000 robots, CPFA vs static vs dynamic MPFA."""
    guarded(
        lambda: scaling_and_report(sizes, variants, trials, seed, duration, distribution, out_dir, as_json)
    )


def scaling_and_report(
    sizes: str, variants: str, trials: int, seed: int | None, duration: float, distribution: str,
    out_dir: Path, as_json: bool,
) -> None:  # fmt: skip
    from llmforage.config.models import DISTRIBUTIONS
    from llmforage.config.presets import MPFA_VARIANTS, mpfa_swarm
    from llmforage.experiments.scaling import scaling_curve
    from llmforage.viz.scaling import scaling_figure

    team = parse_sizes(sizes)
    chosen = tuple(v.strip() for v in variants.split(",") if v.strip())
    for v in chosen or ("",):
        check_choice("--variants", v, MPFA_VARIANTS)
    check_range("--trials", trials, 1, 100)
    check_range("--duration", duration, 0.0, 1e6, low_open=True, unit=" s")
    check_choice("--distribution", distribution, DISTRIBUTIONS)
    if seed is not None:
        check_seed("--seed", seed, trials)
    check_folder(out_dir, files=SCALING_FILES)
    for n in team:  # every team fits its arena, before anything runs
        for v in chosen:
            mpfa_swarm(n, v, distribution, duration)
    curve = scaling_curve(
        team, chosen, trials, seed, duration, distribution, progress=None if as_json else out.print
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / SCALING_FILES[0]
    json_path.write_text(json.dumps(curve, indent=1, allow_nan=False) + "\n")
    png_path = scaling_figure(curve, out_dir / SCALING_FILES[1])

    def print_curve(curve: dict) -> None:
        for variant, points in curve["curves"].items():
            rates = ", ".join(f"{p['robots']}: {p['per_robot_per_min_mean']:.3f}" for p in points)
            out.print(f"{variant}: deposits per robot per minute by team size: {rates}")
        for variant, ratio in curve["largest_vs_24"].items():
            out.print(f"{variant}: largest team / 24 robots = {ratio:.2f}")
        print_files({"curve": json_path, "figure": png_path})

    emit(curve, as_json, print_curve, allow_nan=False)
