"""``teamsize``: deposits against the number of robots on the CPFAExample setup, and what the crowd does
to the nest."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from llmforage.cli.checks import check_choice, check_folder, check_range, check_seed, check_ticks
from llmforage.cli.common import UsageError, guarded
from llmforage.cli.kernels import ensure_kernels
from llmforage.cli.progress import track
from llmforage.cli.render import emit, print_files, print_team_size
from llmforage.config import footbot_example, merge

#: What the command writes in --out.
TEAM_SIZE_FILES = ("teamsize.json", "teamsize.png")


def parse_sizes(text: str) -> list[int]:
    """``--sizes 6,12,24``: distinct team sizes, each in the range trial.robots allows."""
    from llmforage.config.models import TrialConfig

    most = int(next(m.le for m in TrialConfig.model_fields["robots"].metadata if hasattr(m, "le")))
    allowed = f"comma-separated distinct integers in [1, {most}]"
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise UsageError(f"--sizes = {text!r}; allowed: {allowed}")
    try:
        sizes = [int(p) for p in parts]
    except ValueError:
        raise UsageError(f"--sizes = {text!r}; allowed: {allowed}") from None
    bad = [n for n in sizes if not 1 <= n <= most]
    if bad or len(set(sizes)) != len(sizes):
        what = f"{bad[0]} is out of range" if bad else "a size is repeated"
        raise UsageError(f"--sizes = {text!r}: {what}; allowed: {allowed}")
    return sizes


def teamsize(
    sizes: Annotated[
        str,
        typer.Option(
            help="team sizes, comma-separated (default: 6 to 120 foot-bots, from a few robots to a crowd "
            "that jams the nest)"
        ),
    ] = "6,12,24,36,48,60,84,120",
    trials: Annotated[int, typer.Option(help="trials per team size, 1 to 1000")] = 10,
    seed: Annotated[
        int | None, typer.Option(help="base seed; trial i gets seed + i (default: drawn)")
    ] = None,
    duration: Annotated[float, typer.Option(help="simulated seconds per trial, (0, 1e7]")] = 1800.0,
    tick: Annotated[
        float, typer.Option(help="integration step, s (CPFA-ARGoS runs at 1/16 = 0.0625 s)")
    ] = 0.1,
    start: Annotated[
        str,
        typer.Option(help="nest (the reference start-up: every robot first to the nest centre) or edge"),
    ] = "nest",
    out_dir: Annotated[Path, typer.Option("--out", help="folder for teamsize.json and teamsize.png")] = Path(
        "teamsize"
    ),
    as_json: Annotated[bool, typer.Option("--json", help="print the curve as JSON")] = False,
) -> None:
    """The team-size curve on the CPFAExample setup (foot-bot, 10 x 10 m, 256 powerlaw, its parameters):
    deposits vs robots, per robot, and what the crowd does to the nest."""
    guarded(lambda: team_size_and_report(sizes, trials, seed, duration, tick, start, out_dir, as_json))


def team_size_and_report(
    sizes: str,
    trials: int,
    seed: int | None,
    duration: float,
    tick: float,
    start: str,
    out_dir: Path,
    as_json: bool,
) -> None:
    from llmforage.experiments.runner import draw_seed
    from llmforage.experiments.teamsize import team_size_configs, team_size_curve
    from llmforage.viz.teamsize import team_size_figure

    team = parse_sizes(sizes)
    check_range("--trials", trials, 1, 1000)
    check_range("--duration", duration, 0.0, 1e7, low_open=True, unit=" s")
    if seed is not None:
        check_seed("--seed", seed, trials)
    check_folder(out_dir, files=TEAM_SIZE_FILES)
    check_choice("--start", start, ("nest", "edge"))
    base = merge(footbot_example(), trial={"tick": tick, "start": start})  # a bad tick: exit 2
    configs = team_size_configs(team, base, duration)  # every team fits the arena, before anything runs
    check_ticks(configs[0])
    ensure_kernels(configs[0], trials=trials)
    base_seed = draw_seed() if seed is None else seed
    with track(f"team sizes {sizes} × {trials} trials", enabled=not as_json) as update:
        curve = team_size_curve(
            team, trials, base_seed, duration, base, progress=lambda done: update(completed=done)
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / TEAM_SIZE_FILES[0]
    json_path.write_text(json.dumps(curve, indent=1, allow_nan=False) + "\n")
    png_path = team_size_figure(curve, out_dir / TEAM_SIZE_FILES[1])

    def print_curve(curve: dict) -> None:
        print_team_size(curve)
        print_files({"curve": json_path, "figure": png_path})

    emit(curve, as_json, print_curve, allow_nan=False)
