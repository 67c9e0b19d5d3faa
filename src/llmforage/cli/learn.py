"""``learn``: train the learned policy by PPO on the paper's training cell (docs/llm-foraging.md, "Learned
policy"); ``run --policy learned --weights DIR/weights.npz`` then runs it."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from llmforage.cli.checks import check_choice, check_folder, check_range
from llmforage.cli.common import EXIT_SIGNAL, err, fail, guarded, out
from llmforage.cli.kernels import ensure_kernels
from llmforage.cli.progress import track
from llmforage.cli.render import print_files

#: What one training run writes in --out.
LEARN_FILES = ("weights.npz", "learning_curve.csv", "learning_curve.png")


def learn(
    out_dir: Annotated[
        Path, typer.Option("--out", help="output folder (weights, learning curve, checkpoint)")
    ],
    timesteps: Annotated[
        int, typer.Option(help="decisions to train on, all envs together, 1 to 10^9")
    ] = 1_000_000,
    envs: Annotated[int, typer.Option(help="training trials stepping together, 1 to 4096")] = 64,
    seed: Annotated[int, typer.Option(help="seed of torch and of the training trials, 0 to 2^31 - 1")] = 0,
    duration: Annotated[
        float, typer.Option(help="simulated seconds per training trial, (0, 100000]")
    ] = 1200.0,
    n_steps: Annotated[int, typer.Option(help="decisions per env per PPO rollout")] = 128,
    whitelist: Annotated[
        str, typer.Option(help="masks of training and of the policy: feasible (default) or paper")
    ] = "feasible",
    eval_trials: Annotated[
        int, typer.Option(help="held-out trials the exported policy and the rules policy run, 0 to 10000")
    ] = 20,
    threads: Annotated[int | None, typer.Option(help="torch threads (default: torch's)")] = None,
    time_limit: Annotated[
        float | None, typer.Option(help="wall seconds after which training ends at the next rollout's end")
    ] = None,
) -> None:
    """Train the learned policy (PPO with action masks, one network for every robot) on the paper's
    training cell; write its weights, learning curve and checkpoints."""
    options = dict(locals())
    guarded(lambda: learn_and_report(**options))


def learn_and_report(
    out_dir: Path,
    timesteps: int = 1_000_000,
    envs: int = 64,
    seed: int = 0,
    duration: float = 1200.0,
    n_steps: int = 128,
    whitelist: str = "feasible",
    eval_trials: int = 20,
    threads: int | None = None,
    time_limit: float | None = None,
) -> None:
    from llmforage.tuning.rl import LearnSettings, require_rl, train, training_config
    from llmforage.viz.learning import plot_learning_curve

    require_rl()
    check_range("--timesteps", timesteps, 1, 10**9)
    check_range("--envs", envs, 1, 4096)
    check_range("--seed", seed, 0, 2**31 - 1)
    check_range("--duration", duration, 0.0, 100_000.0, low_open=True, unit=" s")
    check_range("--n-steps", n_steps, 1, 100_000)
    check_choice("--whitelist", whitelist, ("feasible", "paper"))
    check_range("--eval-trials", eval_trials, 0, 10_000)
    if threads is not None:
        check_range("--threads", threads, 1, 256)
    if time_limit is not None:
        check_range("--time-limit", time_limit, 0.0, 1e7, low_open=True, unit=" s")
    check_folder(out_dir, files=LEARN_FILES)
    batch = min(2048, max(2, envs * n_steps))
    settings = LearnSettings(
        timesteps=timesteps, envs=envs, seed=seed, duration=duration, n_steps=n_steps, batch_size=batch,
        whitelist=whitelist, eval_trials=eval_trials, torch_threads=threads, time_limit_s=time_limit,
    )  # fmt: skip
    cfg = training_config(duration)
    from llmforage.envs.core import ENVS_PER_SPARE

    ensure_kernels(cfg, trials=envs + max(1, envs // ENVS_PER_SPARE))  # the vector env's batch, spares too
    err.print(
        f"training on {escape(cfg.label())}, {duration:g} s trials, {envs} at a time …", highlight=False
    )
    with track("PPO timesteps", timesteps) as update:
        result = train(
            settings, out_dir, plot=plot_learning_curve, progress=lambda done, _total: update(completed=done)
        )
    curve = result.curve_rows
    filled = [r for r in curve if r["mean_deposited"] != ""]
    if filled:
        first, last = filled[0], filled[-1]
        out.print(
            f"learning curve: {first['mean_deposited']} deposits per trial at {first['timesteps']:,} "
            f"timesteps, {last['mean_deposited']} at {last['timesteps']:,} ({len(curve)} rollouts, "
            f"{result.wall_s:.0f} s)"
        )
    if result.evaluation:
        ev = result.evaluation
        out.print(
            f"held-out seeds {ev['seeds']}: learned {ev['learned']['mean']:.1f} vs rules "
            f"{ev['rules']['mean']:.1f} deposits per trial"
        )
    files = {"weights": result.weights, "learning curve": result.curve}
    if result.picture is not None:
        files["learning curve picture"] = result.picture
    print_files(files)
    if not result.complete:
        code = EXIT_SIGNAL.get(result.stopped or "SIGINT", 130)
        fail(
            f"training stopped after {result.timesteps:,} timesteps; weights so far in {result.weights}", code
        )


__all__ = ["LEARN_FILES", "learn"]
