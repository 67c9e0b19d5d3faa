"""Training the learned policy: one shared MLP for every robot of the paper's training cell, by PPO with
action masks (docs/llm-foraging.md, "Learned policy").

    result = train(LearnSettings(timesteps=1_000_000, envs=64, seed=0), "out/learned")

The environment is :class:`~llmforage.envs.vector.DecisionVectorEnv` (LLM-Foraging's three decision points,
a step per decision, the team's deposits as the reward), adapted to stable-baselines3 by
:mod:`llmforage.tuning.sb3_vec`, its observations normalised by SB3's ``VecNormalize`` (running mean and
variance, clipped) and its rewards scaled by the same wrapper's running return variance.  sb3-contrib's
``MaskablePPO`` learns the actor and critic (separate MLPs, ``hidden`` units each).  What comes out:

- ``weights.npz``: the actor's layers and the observation normalisation as
  :class:`~llmforage.policies.learned.LearnedWeights` (the numpy policy ``run --policy learned`` loads), its
  provenance holding the library versions, the settings, the training configuration, the seed, the
  timesteps, the wall time, the learning curve's first and last points and an evaluation of the exported
  policy against the rules policy on held-out seeds of the training cell;
- ``learning_curve.csv`` (one row per rollout: timesteps, wall seconds, trials finished, their mean
  deposits) and, with a ``plot`` function (``viz.learning.plot_learning_curve``), its picture;
- ``checkpoint/``: every ``checkpoint_every`` rollouts the SB3 model, the normalisation statistics and the
  weights so far, so a stopped run keeps its last checkpoint; Ctrl-C or SIGTERM writes ``weights.npz`` from
  the network as it is then (provenance ``complete = false``).

stable-baselines3, sb3-contrib and torch are the ``rl`` extra, imported only here and only when training;
without them :func:`require_rl` raises :class:`MissingExtraError`.  Training seeds: trial seeds of the
training episodes start at ``TRAIN_SEED_BASE + seed * 10**7``, far from the evaluation seeds 0, 1, ...
"""

from __future__ import annotations

import contextlib
import csv
import datetime as dt
import importlib
import json
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

import llmforage
from llmforage.config import SHIPPED_PARAMS, ConfigError, SimConfig, load_params, paper_training_cell
from llmforage.config.models import Frozen
from llmforage.decisions.features import LAYOUT_ID
from llmforage.policies.learned import LearnedPolicy, LearnedWeights

#: The extra training needs, and the modules that make it.
RL_EXTRA = "pip install 'llmforage[rl]'"
RL_MODULES = ("gymnasium", "torch", "stable_baselines3", "sb3_contrib")
#: First trial seed of the training episodes (seed 0); evaluation uses seeds 0, 1, ...
TRAIN_SEED_BASE = 1_000_000_000
#: The settings that are MaskablePPO's own keyword arguments.
PPO_KEYS = (
    "learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range", "ent_coef",
    "vf_coef", "max_grad_norm",
)  # fmt: skip
CURVE_FIELDS = ("rollout", "timesteps", "wall_s", "trials", "mean_deposited", "mean_decisions")


class MissingExtraError(ConfigError):
    """An optional dependency of a command is not installed."""


def require_rl() -> None:
    """Import the rl extra's modules, or say which extra to install (MissingExtraError)."""
    for module in RL_MODULES:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise MissingExtraError(
                f"training needs the rl extra: {RL_EXTRA} ({exc.name or module} is not installed)"
            ) from None


class LearnSettings(Frozen):
    """PPO on the training cell.  Defaults: a team reward over ~200-350 decisions per 1200 s trial, so
    gamma is near 1 (0.995 per decision: a deposit 200 decisions later still counts 37 %)."""

    timesteps: int = Field(1_000_000, ge=1, le=10**9, description="decisions to train on (all envs)")
    envs: int = Field(64, ge=1, le=4096, description="trials stepping together")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="torch's seed and the training trials' seeds")
    duration: float = Field(1200.0, gt=0.0, le=1e5, description="simulated seconds per training trial")
    n_steps: int = Field(128, ge=1, le=100_000, description="decisions per env per rollout")
    batch_size: int = Field(2048, ge=2, le=10**7)
    n_epochs: int = Field(5, ge=1, le=100)
    learning_rate: float = Field(3e-4, gt=0.0, le=1.0)
    gamma: float = Field(0.995, gt=0.0, le=1.0)
    gae_lambda: float = Field(0.95, ge=0.0, le=1.0)
    clip_range: float = Field(0.2, gt=0.0, le=1.0)
    ent_coef: float = Field(0.01, ge=0.0, le=1.0)
    vf_coef: float = Field(0.5, ge=0.0, le=10.0)
    max_grad_norm: float = Field(0.5, gt=0.0, le=100.0)
    hidden: tuple[int, ...] = Field((64, 64), description="units of each hidden layer (actor and critic)")
    activation: Literal["tanh", "relu"] = "tanh"
    whitelist: Literal["paper", "feasible"] = Field(
        "feasible", description="masks of training and of the exported policy"
    )
    norm_reward: bool = True
    clip_obs: float = Field(10.0, gt=0.0, le=1e6)
    bootstrap_time_limit: bool = False
    checkpoint_every: int = Field(10, ge=1, le=10**6, description="rollouts between checkpoints")
    eval_trials: int = Field(20, ge=0, le=10_000, description="held-out trials the exported policy runs")
    torch_threads: int | None = Field(None, ge=1, le=256)
    time_limit_s: float | None = Field(
        None, gt=0.0, le=1e7, description="stop at the first rollout's end past this many wall seconds"
    )


@dataclass
class LearnResult:
    weights: Path
    curve: Path
    picture: Path | None
    complete: bool
    stopped: str | None  # the signal that stopped it (SIGINT, SIGTERM), None when it ran to the end
    timesteps: int
    wall_s: float
    evaluation: dict[str, Any]
    curve_rows: list[dict[str, Any]] = field(default_factory=list)


def training_config(duration: float = 1200.0) -> SimConfig:
    """The paper's training cell (6 robots, 8 x 8 m, 128 powerlaw) with the shipped GA-CPFA parameters
    (what the rules and LLM policies run with) and LLM-Foraging's starvation event."""
    cfg = paper_training_cell(duration=duration)
    return cfg.model_copy(update={"params": load_params(SHIPPED_PARAMS)}).with_starvation(True)


def train_seed(seed: int) -> int:
    return TRAIN_SEED_BASE + int(seed) * 10_000_000


def evaluate(cfg: SimConfig, policy: Any, seeds: Sequence[int]) -> list[int]:
    """Deposits per trial of ``policy`` on ``cfg`` (its three decision points) for ``seeds``."""
    from llmforage.engine.sim import Simulation

    sim = Simulation([cfg] * len(seeds), [int(s) for s in seeds])
    return [r.deposited for r in sim.run(policy)]


def export_weights(model: Any, normaliser: Any, settings: LearnSettings, provenance: dict) -> LearnedWeights:
    """The actor of a MaskablePPO model and a VecNormalize's observation statistics as numpy weights."""
    import torch

    policy = model.policy
    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    hidden = [(m.weight.detach().cpu().numpy(), m.bias.detach().cpu().numpy()) for m in linears]
    head = policy.action_net
    action = (head.weight.detach().cpu().numpy(), head.bias.detach().cpu().numpy())
    rms = normaliser.obs_rms
    meta = {
        "layout_id": LAYOUT_ID,
        "activation": settings.activation,
        "whitelist": settings.whitelist,
        "clip": float(normaliser.clip_obs),
        "epsilon": float(normaliser.epsilon),
        "provenance": provenance,
    }
    return LearnedWeights(rms.mean, rms.var, hidden, action, meta)


def versions() -> dict[str, str]:
    import gymnasium
    import sb3_contrib
    import stable_baselines3
    import torch

    return {
        "llmforage_version": llmforage.__version__,
        "numpy_version": np.__version__,
        "torch_version": torch.__version__,
        "stable_baselines3_version": stable_baselines3.__version__,
        "sb3_contrib_version": sb3_contrib.__version__,
        "gymnasium_version": gymnasium.__version__,
    }


class _Stop:
    """SIGINT / SIGTERM during training: stop after the current rollout (and write what there is)."""

    def __init__(self) -> None:
        self.signal: str | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Stop:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(ValueError):  # not the main thread: signals stay as they are
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: Any) -> None:
        self.signal = signal.Signals(signum).name

    def __exit__(self, *_exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _callback(
    adapter: Any,
    normaliser: Any,
    settings: LearnSettings,
    out: Path,
    rows: list[dict[str, Any]],
    stop: _Stop,
    started: float,
    progress: Callable[[int, int], None] | None,
    provenance: Callable[[bool], dict],
):
    from stable_baselines3.common.callbacks import BaseCallback

    curve_path = out / "learning_curve.csv"

    class Curve(BaseCallback):
        def _on_step(self) -> bool:
            return stop.signal is None and not self.timed_out

        def _on_rollout_end(self) -> None:
            done = adapter.finished[self.seen :]
            self.seen = len(adapter.finished)
            row = {
                "rollout": len(rows) + 1,
                "timesteps": int(self.num_timesteps),
                "wall_s": round(time.perf_counter() - started, 2),
                "trials": len(done),
                "mean_deposited": round(float(np.mean([d["deposited"] for d in done])), 3) if done else "",
                "mean_decisions": round(float(np.mean([d["decisions"] for d in done])), 1) if done else "",
            }
            rows.append(row)
            with curve_path.open("a", newline="") as handle:
                csv.DictWriter(handle, CURVE_FIELDS).writerow(row)
            if row["rollout"] % settings.checkpoint_every == 0:
                folder = out / "checkpoint"
                folder.mkdir(exist_ok=True)
                self.model.save(folder / "model.zip")
                normaliser.save(str(folder / "vecnormalize.pkl"))
                export_weights(self.model, normaliser, settings, provenance(False)).save(
                    folder / "weights.npz"
                )
            if progress is not None:
                progress(int(self.num_timesteps), settings.timesteps)
            limit = settings.time_limit_s
            self.timed_out = limit is not None and time.perf_counter() - started > limit

    curve = Curve()
    curve.seen = 0
    curve.timed_out = False
    with curve_path.open("w", newline="") as handle:
        csv.DictWriter(handle, CURVE_FIELDS).writeheader()
    return curve


def curve_ends(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The learning curve's first and last rollouts in which training trials finished."""
    filled = [r for r in rows if r["trials"]]
    return {"rollouts": len(rows), "first": filled[0] if filled else {}, "last": filled[-1] if filled else {}}


def summary(values: Sequence[float]) -> dict[str, float]:
    arr = np.asarray(values, dtype=np.float64)
    return {"mean": float(arr.mean()), "sd": float(arr.std(ddof=1)) if len(arr) > 1 else 0.0}


def train(
    settings: LearnSettings,
    out_dir: str | Path,
    *,
    plot: Callable[[list[dict[str, Any]], Path], Path] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> LearnResult:
    """Train, export and evaluate (module docstring); returns where everything went."""
    require_rl()
    import torch
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import VecNormalize

    from llmforage.envs.vector import DecisionVectorEnv
    from llmforage.policies.rules import RulesPolicy
    from llmforage.tuning.sb3_vec import DecisionSB3VecEnv

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if settings.torch_threads:
        torch.set_num_threads(settings.torch_threads)
    cfg = training_config(settings.duration)
    env = DecisionVectorEnv(cfg, settings.envs, reward="team", whitelist=settings.whitelist)
    adapter = DecisionSB3VecEnv(env, train_seed(settings.seed), settings.bootstrap_time_limit)
    normaliser = VecNormalize(
        adapter,
        norm_obs=True,
        norm_reward=settings.norm_reward,
        clip_obs=settings.clip_obs,
        gamma=settings.gamma,
    )
    activation = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[settings.activation]
    model = MaskablePPO(
        "MlpPolicy",
        normaliser,
        **settings.model_dump(include=set(PPO_KEYS)),
        policy_kwargs={
            "net_arch": {"pi": list(settings.hidden), "vf": list(settings.hidden)},
            "activation_fn": activation,
        },
        seed=settings.seed,
        device="cpu",
        verbose=0,
    )
    rows: list[dict[str, Any]] = []
    started = time.perf_counter()
    created = dt.datetime.now(dt.UTC).replace(microsecond=0).isoformat()

    def provenance(complete: bool, evaluation: dict | None = None) -> dict[str, Any]:
        return {
            "tool": "llmforage.tuning.rl",
            **versions(),
            "algorithm": "sb3_contrib.MaskablePPO",
            "created": created,
            "complete": complete,
            "stopped_by_time_limit": bool(callback.timed_out),
            "seed": settings.seed,
            "train_trial_seed_base": train_seed(settings.seed),
            "timesteps": int(model.num_timesteps),
            "timesteps_trained": int(rows[-1]["timesteps"]) if rows else 0,
            "timesteps_asked": settings.timesteps,
            "trials_trained": len(adapter.finished),
            "wall_time_s": round(time.perf_counter() - started, 1),
            "settings": json.loads(settings.model_dump_json()),
            "training": json.loads(cfg.model_dump_json()),
            "learning_curve": curve_ends(rows),
            "evaluation": evaluation or {},
        }

    with _Stop() as stop:
        callback = _callback(adapter, normaliser, settings, out, rows, stop, started, progress, provenance)
        model.learn(total_timesteps=settings.timesteps, callback=callback, progress_bar=False)
    wall = time.perf_counter() - started
    timed_out = bool(callback.timed_out)
    complete = stop.signal is None and (timed_out or model.num_timesteps >= settings.timesteps)
    weights = export_weights(model, normaliser, settings, provenance(complete))
    evaluation: dict[str, Any] = {}
    if settings.eval_trials and complete:
        seeds = list(range(settings.eval_trials))
        learned = evaluate(cfg, LearnedPolicy(weights), seeds)
        rules = evaluate(cfg, RulesPolicy(), seeds)
        diff = np.asarray(learned, dtype=float) - np.asarray(rules, dtype=float)
        evaluation = {
            "config": cfg.label(),
            "duration_s": cfg.trial.duration,
            "trials": len(seeds),
            "seeds": f"{seeds[0]}..{seeds[-1]}",
            "learned": {**summary(learned), "deposited": learned},
            "rules": {**summary(rules), "deposited": rules},
            "learned_minus_rules_mean": float(diff.mean()),
        }
    weights.meta["provenance"] = provenance(complete, evaluation)
    weights.meta["provenance"]["wall_time_s"] = round(wall, 1)
    path = weights.save(out / "weights.npz")
    env.close()
    picture = plot(rows, out / "learning_curve.png") if plot is not None and rows else None
    return LearnResult(
        weights=path,
        curve=out / "learning_curve.csv",
        picture=picture,
        complete=complete,
        stopped=stop.signal,
        timesteps=int(model.num_timesteps),
        wall_s=wall,
        evaluation=evaluation,
        curve_rows=rows,
    )


__all__ = [
    "RL_EXTRA",
    "LearnResult",
    "LearnSettings",
    "MissingExtraError",
    "evaluate",
    "export_weights",
    "require_rl",
    "train",
    "training_config",
]
