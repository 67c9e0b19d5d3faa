"""``demo`` (``make demo``): LLM-Foraging vs GA-CPFA vs rules on one small configuration, with pictures.

The engine's kernels are warmed first (compiled on a fresh install, else loaded from the cache) and that
time is reported apart from each policy's run time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from llmforage.cli.checks import check_folder, check_range, check_seed
from llmforage.cli.common import err, guarded, out
from llmforage.cli.kernels import ensure_kernels
from llmforage.cli.render import print_demo, print_files


def demo(
    out_dir: Annotated[Path, typer.Option("--out", help="output folder")] = Path("out/demo"),
    trials: Annotated[int, typer.Option(help="trials per policy, 1 to 1000")] = 3,
    duration: Annotated[float, typer.Option(help="simulated seconds per trial, (0, 100000]")] = 300.0,
    seed: Annotated[int, typer.Option(help="base seed")] = 2026,
    llm: Annotated[bool, typer.Option(help="include LLM-Foraging with the embedded model")] = True,
) -> None:
    """The main job: LLM-Foraging vs GA-CPFA vs rules on one small configuration, with pictures."""
    guarded(lambda: run_and_show_demo(out_dir, trials, duration, seed, llm))


def run_and_show_demo(out_dir: Path, trials: int, duration: float, seed: int, with_llm: bool) -> None:
    from llmforage.experiments.demo import LLM_SPEC, demo_config, ga_params, run_demo, write_demo_report
    from llmforage.viz.demo import demo_pictures

    check_range("--trials", trials, 1, 1000)
    check_range("--duration", duration, 0.0, 100_000.0, low_open=True, unit=" s")
    check_seed("--seed", seed, trials)
    check_folder(out_dir)
    params, params_source = ga_params()
    cfg = demo_config(duration, params)
    out.print(
        f"[bold]llmforage demo[/]: {cfg.label()} ({cfg.robot}), {trials} trials × {duration:g} s, "
        f"base seed {seed}; CPFA parameters: {params_source}"
    )
    if with_llm:
        out.print(
            f"LLM-Foraging: {LLM_SPEC['backend']} model, latency {LLM_SPEC['latency']}, whitelist "
            "[bold]feasible[/] (only actions the robot can carry out are offered; the paper offers the "
            "event's full list)"
        )
    ensure_kernels(cfg, trials=trials, always=True)  # before the clock of the first policy starts

    def say_time(name: str, seconds: float) -> None:
        err.print(f"  {name}: ran in {seconds:.1f} s")

    demo = run_demo(out_dir, trials, duration, seed, with_llm, timed=say_time)
    print_demo(demo)
    files = demo_pictures(demo, out_dir)
    report = write_demo_report(demo, files, out_dir)
    print_files({**files, "report": report})
