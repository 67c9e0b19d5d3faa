"""The team-size curve: deposits against the number of robots in a fixed arena, with what the crowd does
to the nest (10 x 10 m, 256 powerlaw items, the CPFAExample parameters, 6 to 120 foot-bots;
docs/reference-mechanics.md for why a crowd jams: every robot first heads for the nest centre, the nest is
0.25 m, and robots push each other out of the way).

``team_size_curve`` runs every team size x trial as ONE engine batch (a batch may mix team sizes), the
trials interleaved over the sizes so that the contiguous chunks numba's threads take hold about equal
work.  Trial i of every size has seed ``base_seed + i``: the same item layout and the same streams for the
robots the sizes share, so the sizes differ by the team alone.  The result is plain JSON-ready data; the
picture is viz.teamsize.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from llmforage.config import SimConfig, footbot_example, merge
from llmforage.engine.profile import aggregate, flatten, trial_profile
from llmforage.engine.sim import Simulation
from llmforage.engine.state import NEVER
from llmforage.experiments.analysis import mean_sd
from llmforage.experiments.runner import draw_seed, trial_seeds
from llmforage.policies.cpfa import CPFAPolicy
from llmforage.world.layout import Arena, start_poses

#: The team sizes of the default curve.
DEFAULT_SIZES = (6, 12, 24, 36, 48, 60, 84, 120)
DEFAULT_TRIALS = 10
DEFAULT_DURATION = 1800.0
#: Measures of the behaviour profile kept per team size beside the nest measures (they explain a jam:
#: how long the start-up crowd takes to leave, how much of the time avoidance holds the robots).
PROFILE_KEYS = (
    "frac_time_avoidance_active",
    "frac_time_avoidance_trigger_ticks",
    "frac_time_in_contact",
    "frac_time_state.DEPARTING",
    "frac_time_state.SEARCHING",
    "frac_time_state.RETURNING",
    "frac_time_state.SURVEYING",
    "frac_time_in_nest_zone",
    "completed_trips_per_robot",
    "time_to_first_wall_target_s_mean",
    "time_to_first_search_s_mean",
    "time_to_first_pickup_s_mean_over_robots",
    "robots_without_pickup",
)


def team_size_configs(sizes: Sequence[int], base: SimConfig | None = None, duration: float | None = None):
    """One configuration per team size: ``base`` (default the CPFAExample setup) with that many robots.
    Raises pydantic's ValidationError for a size or duration out of range and LayoutError for a team whose
    start poses do not fit the arena."""
    base = footbot_example() if base is None else base
    configs = []
    for n in sizes:
        trial: dict[str, Any] = {"robots": int(n)}
        if duration is not None:
            trial["duration"] = float(duration)
        cfg = merge(base, trial=trial)
        start_poses(cfg.preset, n, Arena.from_config(cfg))
        configs.append(cfg)
    return configs


def team_size_curve(
    sizes: Sequence[int] = DEFAULT_SIZES,
    trials: int = DEFAULT_TRIALS,
    base_seed: int | None = None,
    duration: float | None = DEFAULT_DURATION,
    base: SimConfig | None = None,
    progress: Callable[[float], None] | None = None,
) -> dict[str, Any]:
    """Run ``trials`` trials of every team size under the CPFA policy; per size the deposits (every trial,
    mean, sd), deposits per robot, the nest measures (engine.nest) and a few profile measures."""
    sizes = [int(n) for n in sizes]
    if not sizes or len(set(sizes)) != len(sizes):
        raise ValueError(f"team sizes must be distinct and at least one: {sizes}")
    if trials < 1:
        raise ValueError(f"trials = {trials}; at least 1")
    configs = team_size_configs(sizes, base, duration)
    if base_seed is None:
        base_seed = draw_seed()
    seeds = trial_seeds(base_seed, trials)
    order = [(k, i) for i in range(trials) for k in range(len(sizes))]  # interleaved: balanced chunks
    started = time.perf_counter()
    sim = Simulation([configs[k] for k, _ in order], [seeds[i] for _, i in order])
    results = sim.run(CPFAPolicy(), progress=progress)
    wall = time.perf_counter() - started
    per_size = []
    for k, n in enumerate(sizes):
        rows = [b for b, (kk, _) in enumerate(order) if kk == k]
        deposits = [results[b].deposited for b in rows]
        profiles = [
            trial_profile(sim.robots[b, :n], sim.trials[b], float(sim.tick[b]) * sim.dt, results[b].nest)
            for b in rows
        ]
        profile = aggregate(profiles)
        flat = flatten(profile)
        mean, sd = mean_sd(deposits)
        per_robot_mean, per_robot_sd = mean_sd([d / n for d in deposits])
        # the start-up release: when each robot reached the nest centre and got its first edge target
        released = [sorted(float(t) for t in sim.robots["first_edge_t"][b, :n] if t != NEVER) for b in rows]
        per_size.append(
            {
                "robots": n,
                "seeds": [results[b].seed for b in rows],
                "deposits": deposits,
                "deposits_mean": mean,
                "deposits_sd": sd,
                "deposits_per_robot_mean": per_robot_mean,
                "deposits_per_robot_sd": per_robot_sd,
                "first_edge_target_s": released,
                "nest": profile["nest"],
                "nest_series": profile["nest_series"],
                "profile": {key: flat[key] for key in PROFILE_KEYS},
            }
        )
    means = [s["deposits_mean"] for s in per_size]
    peak = max(range(len(sizes)), key=lambda k: means[k])
    cfg = configs[0]
    return {
        "what": "team-size curve: deposits vs robots in a fixed arena",
        "setup": {
            "robot": cfg.robot,
            "controller": cfg.controller,
            "contact": cfg.contact,
            "arena_m": cfg.arena.size,
            "resources": cfg.resources.count,
            "distribution": cfg.resources.distribution,
            "params": cfg.params.model_dump(mode="json"),
            "duration_s": cfg.trial.duration,
            "tick_s": cfg.trial.tick,
            "start": cfg.trial.start,
            "policy": "cpfa",
            "nest_radius_m": cfg.preset.nest_radius,
        },
        "base_seed": int(base_seed),
        "trials": trials,
        "sizes": per_size,
        "peak": {"robots": sizes[peak], "deposits_mean": means[peak]},
        # past its peak, some larger team's mean is below the peak's by more than the peak's sd
        "bends_down": bool(
            peak < len(sizes) - 1 and min(means[peak + 1 :]) < means[peak] - per_size[peak]["deposits_sd"]
        ),
        "wall_s": wall,
        "robot_seconds_per_wall_s": sum(sizes) * trials * cfg.trial.duration / wall if wall > 0 else None,
    }


__all__ = ["DEFAULT_DURATION", "DEFAULT_SIZES", "DEFAULT_TRIALS", "team_size_configs", "team_size_curve"]
