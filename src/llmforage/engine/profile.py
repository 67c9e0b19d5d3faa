"""The behaviour profile: where the robots' time goes (docs/reference-mechanics.md, "Measured behaviour").

Computed from the engine's per-robot counters (engine.counters: every slice of simulated time credited to
the state and wheel command that governed it, path length per state, trips, avoidance episodes) and from
trial totals, never from sub-sampled frames.  Measure names are those of
``data/argos_cpfa_behaviour.json`` where they mean the same thing; like that file, every measure is
the mean and sample standard deviation over the trials of a batch, and time fractions are fractions of
robot-time.  The nest measures (engine.nest.nest_profile) are the sections ``nest`` (throughput, the queue
within 1 m, avoidance by distance from the nest) and ``nest_series`` (their time series: lists, aggregated
bin by bin).

    profile = sim.profile()          # nested dict, every leaf {"mean": ..., "sd": ...}
    flat = flatten(profile)          # {"frac_time_state.SEARCHING": {...}, ...}
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from llmforage.engine.codes import RobotState, TripType
from llmforage.engine.nest import nest_profile
from llmforage.engine.state import NEVER

STATES = [s.name for s in RobotState]
WHEELS = ("zero", "turn", "forward")
TRIP_NAMES = {
    TripType.SITE_FIDELITY: "site_fidelity",
    TripType.PHEROMONE: "pheromone",
    TripType.UNINFORMED: "uninformed_excl_initial",
}
SEARCH_MODES = ("searching_uninformed_search", "searching_informed_search")


def _ratio(num: float, den: float) -> float:
    return float(num) / float(den) if den > 0 else math.nan


def _per_state(values: np.ndarray, den: np.ndarray | float) -> dict[str, float]:
    den = np.broadcast_to(np.asarray(den, dtype=float), values.shape)
    return {name: _ratio(values[i], den[i]) for i, name in enumerate(STATES)}


def _trips(rob: np.ndarray, kinds: list[int]) -> dict[str, Any]:
    done = int(rob["trips"][:, kinds].sum())
    food = int(rob["trips_food"][:, kinds].sum())
    time = rob["trips_time"][:, kinds, :].sum(axis=(0, 1))
    return {"completed": done, "success_frac": _ratio(food, done), "mean_time_s": _per_state(time, done)}


def trial_profile(
    rob: np.ndarray, trial: np.void, seconds: float, nest: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The profile of one trial from its robots' records ``rob`` (n,) and its TRIAL record; with ``nest``
    (``Simulation.nest(b)``) also its nest measures."""
    n = len(rob)
    robot_time = n * seconds
    t_state = rob["t_state"].sum(axis=0)
    t_wheel = rob["t_wheel"].sum(axis=0)  # (states, wheels)
    t_avoid = rob["t_avoid"].sum(axis=0)
    path = rob["path"].sum(axis=0)
    t_search = rob["t_search"].sum(axis=0)
    path_search = rob["path_search"].sum(axis=0)
    steps_search = rob["steps_search"].sum(axis=0)
    episodes = int(rob["avoid_episodes"].sum())
    trips = int(rob["trips"].sum())
    food_trips = int(rob["trips_food"].sum())
    pickups = int(rob["pickups"].sum())
    first_pickup = rob["first_pickup_t"][rob["first_pickup_t"] != NEVER]

    def first(field: str) -> float:
        values = rob[field][rob[field] != NEVER]
        return float(values.mean()) if len(values) else math.nan

    out: dict[str, Any] = {
        "deposited": int(trial["deposited"]),
        "frac_time_state": _per_state(t_state, robot_time),
        "frac_time_avoidance_active": _ratio(t_avoid.sum(), robot_time),
        "frac_time_avoidance_trigger_ticks": _ratio(rob["avoid_trigger_t"].sum(), robot_time),
        # robot-time touching another robot (engine.dynamics; 0 with the geometric contact model)
        "frac_time_in_contact": _ratio(rob["t_contact"].sum(), robot_time),
        "frac_time_wheels": {w: _ratio(t_wheel[:, k].sum(), robot_time) for k, w in enumerate(WHEELS)},
        "frac_time_wheels_by_state": {
            s: {w: _ratio(t_wheel[i, k], t_state[i]) for k, w in enumerate(WHEELS)}
            for i, s in enumerate(STATES)
        },
        "frac_time_idle_at_target_by_state": _per_state(rob["t_idle"].sum(axis=0), t_state),
        "frac_state_time_avoidance_active": _per_state(t_avoid, t_state),
        "ground_speed_m_per_s": _per_state(path, t_state),
        "path_m_per_robot": _per_state(path, n),
        "avoidance": {
            "episodes_per_robot": episodes / n,
            "episodes_per_robot_minute": _ratio(episodes, robot_time / 60.0),
            "mean_episode_duration_s": _ratio(t_avoid.sum(), episodes),
        },
        "forage_boundary_events_per_robot": float(rob["boundary_events"].sum()) / n,
        "completed_trips_per_robot": trips / n,
        "completed_trips_gave_up_per_robot": (trips - food_trips) / n,
        "per_trip_mean_time_s": _per_state(rob["trips_time"].sum(axis=(0, 1)), trips),
        "per_trip_mean_total_s": _ratio(rob["trips_time"].sum(), trips),
        "per_trip_type": {
            **{name: _trips(rob, [int(k)]) for k, name in TRIP_NAMES.items()},
            "uninformed": _trips(rob, [int(TripType.UNINFORMED), int(TripType.INITIAL)]),
        },
        "initial_trip": _trips(rob, [int(TripType.INITIAL)]),
        "trips_started_total": {
            "site_fidelity": int(rob["trips_started"][:, int(TripType.SITE_FIDELITY)].sum()),
            "pheromone": int(rob["trips_started"][:, int(TripType.PHEROMONE)].sum()),
            "uninformed": int(
                rob["trips_started"][:, [int(TripType.UNINFORMED), int(TripType.INITIAL)]].sum()
            ),
        },
        "give_ups_total": int(rob["give_ups"].sum()),
        "pheromones_laid_total": int(trial["laid"]),
        "pickups_total": pickups,
        "mean_resource_density_at_pickup": _ratio(rob["density_sum"].sum(), pickups),
        "mean_pickup_dist_from_nest_m": _ratio(rob["pickup_dist_sum"].sum(), pickups),
        "survey_time_per_pickup_s": _ratio(t_state[int(RobotState.SURVEYING)], pickups),
        "time_to_first_pickup_s_mean_over_robots": (
            float(first_pickup.mean()) if len(first_pickup) else math.nan
        ),
        "robots_without_pickup": int(n - len(first_pickup)),
        "time_to_first_wall_target_s_mean": first("first_edge_t"),
        "time_to_first_search_s_mean": first("first_search_t"),
        "time_to_first_nest_exit_s_mean": first("first_exit_t"),
        "nest_dwell_after_arrival_mean_s": _ratio(rob["dwell_total"].sum(), rob["dwell_n"].sum()),
        "frac_time_in_nest_zone": _ratio(rob["t_in_nest"].sum(), robot_time),
    }
    search_time = t_state[int(RobotState.SEARCHING)]
    for mode, name in enumerate(SEARCH_MODES):
        out[name] = {
            "frac_of_SEARCHING_time": _ratio(t_search[mode], search_time),
            "ground_speed_m_per_s": _ratio(path_search[mode], t_search[mode]),
            "steps_issued_per_s": _ratio(steps_search[mode], t_search[mode]),
            "path_m_per_step": _ratio(path_search[mode], steps_search[mode]),
        }
    if nest is not None:
        out["nest"], out["nest_series"] = nest_profile(nest)
    return out


def aggregate(values: list[Any]) -> Any:
    """Mean and sample sd over trials of every leaf of their (equally shaped) profiles; NaN values (a
    measure a trial has no data for) are left out, and a list (a time series) is aggregated bin by bin."""
    first = values[0]
    if isinstance(first, dict):
        return {k: aggregate([v[k] for v in values]) for k in first}
    if isinstance(first, list):  # a time series: bin by bin, over the trials that reached the bin
        bins = max(len(v) for v in values)
        columns = [[v[k] if k < len(v) else math.nan for v in values] for k in range(bins)]
        stats = [aggregate(col) for col in columns]
        return {"mean": [s["mean"] for s in stats], "sd": [s["sd"] for s in stats]}
    arr = np.array(values, dtype=float)
    arr = arr[~np.isnan(arr)]
    if len(arr) == 0:
        return {"mean": None, "sd": None}  # e.g. the speed in a state no robot was ever in
    sd = float(arr.std(ddof=1)) if len(arr) > 1 else 0.0
    return {"mean": float(arr.mean()), "sd": sd}


def behaviour_profile(sim) -> dict[str, Any]:
    """Mean and sample sd over the batch's trials of every measure of ``trial_profile``."""
    per_trial = []
    for b, cfg in enumerate(sim.configs):
        n = cfg.trial.robots
        seconds = float(sim.tick[b]) * sim.dt
        per_trial.append(trial_profile(sim.robots[b, :n], sim.trials[b], seconds, sim.nest(b)))
    profile = aggregate(per_trial)
    profile["trials"] = len(per_trial)
    return profile


def flatten(profile: dict[str, Any], prefix: str = "") -> dict[str, dict[str, float]]:
    """``{"a.b.c": {"mean": ., "sd": .}}`` for every leaf of a (nested) profile."""
    out: dict[str, dict[str, float]] = {}
    for key, value in profile.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and "mean" in value and "sd" in value:
            out[name] = value
        elif isinstance(value, dict):
            out.update(flatten(value, name + "."))
    return out
