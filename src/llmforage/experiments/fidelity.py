"""Fidelity to the reference controller: the engine's foot-bot runs next to CPFA-ARGoS, the reference
CPFA controller (docs/reference-mechanics.md; its measurements: docs/data.md).

Two references: the published CPFA-ARGoS deposit counts for the CPFAExample setup (6 foot-bots, 10 x 10 m,
256 items, CPFAExample parameters) at 30 and 60 minutes, and the measured behaviour profile of that
controller (data/argos_cpfa_behaviour.json, 1800 s).  ``fidelity_report`` runs the engine's ``footbot``
preset on fresh seeds and lays every criterion next to its reference with a pass/fail:

- deposits at 1800 s and 3600 s: mean within +-15 % of the published mean;
- state shares of robot-time: within 0.05 absolute;
- search ground speed, completed trips per robot, survey time per pickup, time to first pickup: within
  +-25 %;
- share of robot-time with collision avoidance active: within +-40 %.
"""

from __future__ import annotations

import json
import time
from importlib import resources
from typing import Any

import numpy as np

from llmforage.config import footbot_example, merge
from llmforage.engine.profile import flatten
from llmforage.engine.sim import Simulation
from llmforage.policies.cpfa import CPFAPolicy

#: Published CPFA-ARGoS deposits (mean, sd) for CPFAExample, by duration (s) and distribution.
PUBLISHED_DEPOSITS: dict[float, dict[str, tuple[float, float]]] = {
    1800.0: {"random": (66.5, 8.7), "clustered": (89.1, 10.5), "powerlaw": (78.6, 10.6)},
    3600.0: {"random": (125.2, 10.2), "clustered": (170.4, 12.4), "powerlaw": (158.6, 12.1)},
}
DISTRIBUTIONS = ("random", "clustered", "powerlaw")
STATES = ("DEPARTING", "SEARCHING", "RETURNING", "SURVEYING")

#: (our measure, the reference's measure, kind, tolerance); kind "abs" = |ours - ref| <= tol,
#: "rel" = |ours / ref - 1| <= tol.
PROFILE_CRITERIA: tuple[tuple[str, str, str, float], ...] = (
    *((f"frac_time_state.{s}", f"frac_time_state.{s}", "abs", 0.05) for s in STATES),
    ("ground_speed_m_per_s.SEARCHING", "ground_speed_m_per_s.SEARCHING", "rel", 0.25),
    ("completed_trips_per_robot", "completed_trips_per_robot", "rel", 0.25),
    ("survey_time_per_pickup_s", "per_food_trip_mean_time_s.SURVEYING", "rel", 0.25),
    ("time_to_first_pickup_s_mean_over_robots", "time_to_first_pickup_s_mean_over_robots", "rel", 0.25),
    ("frac_time_avoidance_active", "frac_time_avoidance_active", "rel", 0.40),
)
#: Further measures printed beside the criteria (no tolerance: for reading, not for passing).
PROFILE_EXTRAS: tuple[str, ...] = (
    "searching_uninformed_search.ground_speed_m_per_s",
    "searching_informed_search.ground_speed_m_per_s",
    "ground_speed_m_per_s.DEPARTING",
    "ground_speed_m_per_s.RETURNING",
    "frac_time_wheels.turn",
    "frac_time_wheels.forward",
    "frac_time_wheels.zero",
    "avoidance.episodes_per_robot_minute",
    "avoidance.mean_episode_duration_s",
    "per_trip_mean_time_s.DEPARTING",
    "per_trip_mean_time_s.SEARCHING",
    "per_trip_mean_time_s.RETURNING",
    "nest_dwell_after_arrival_mean_s",
    "time_to_first_wall_target_s_mean",
    "give_ups_total",
    "pheromones_laid_total",
    "mean_resource_density_at_pickup",
    "mean_pickup_dist_from_nest_m",
    "forage_boundary_events_per_robot",
    "trips_started_total.site_fidelity",
    "trips_started_total.pheromone",
    "trips_started_total.uninformed",
)


def reference_profile() -> dict[str, Any]:
    """The measured CPFA-ARGoS behaviour profile, by distribution (data/argos_cpfa_behaviour.json)."""
    text = resources.files("llmforage").joinpath("data/argos_cpfa_behaviour.json").read_text()
    return json.loads(text)


def run_footbot(distribution: str, duration: float, seeds: list[int], tick: float = 0.1) -> Simulation:
    cfg = merge(
        footbot_example(duration=duration), resources={"distribution": distribution}, trial={"tick": tick}
    )
    sim = Simulation([cfg] * len(seeds), seeds)
    sim.run(CPFAPolicy())
    return sim


def _check(ours: float | None, ref: float, kind: str, tol: float) -> bool:
    if ours is None:
        return False
    if kind == "abs":
        return abs(ours - ref) <= tol
    return abs(ours / ref - 1.0) <= tol


def fidelity_report(
    seeds: list[int], durations: tuple[float, ...] = (1800.0, 3600.0), tick: float = 0.1
) -> dict[str, Any]:
    """Deposits at every duration and the 1800 s profile, per distribution, next to the references."""
    reference = reference_profile()["distributions"]
    report: dict[str, Any] = {"seeds": list(seeds), "tick_s": tick, "deposits": {}, "profile": {}}
    started = time.perf_counter()
    passed = []
    for dist in DISTRIBUTIONS:
        for duration in durations:
            sim = run_footbot(dist, duration, seeds, tick)
            deposits = np.array([r.deposited for r in sim.results()], dtype=float)
            mean, sd = PUBLISHED_DEPOSITS[duration][dist]
            ok = abs(deposits.mean() / mean - 1.0) <= 0.15
            passed.append(ok)
            report["deposits"][f"{dist}@{duration:g}s"] = {
                "mean": float(deposits.mean()),
                "sd": float(deposits.std(ddof=1)) if len(deposits) > 1 else 0.0,
                "reference_mean": mean,
                "reference_sd": sd,
                "ratio": float(deposits.mean() / mean),
                "within_15pct": bool(ok),
            }
            if duration != 1800.0:
                continue
            flat = flatten(sim.profile())
            ref = flatten(reference[dist])
            rows = {}
            for ours_key, ref_key, kind, tol in PROFILE_CRITERIA:
                value = flat[ours_key]["mean"]
                target = ref[ref_key]["mean"]
                ok = _check(value, target, kind, tol)
                passed.append(ok)
                rows[ours_key] = {
                    "ours": value,
                    "reference": target,
                    "tolerance": f"{kind} {tol:g}",
                    "ok": ok,
                }
            for key in PROFILE_EXTRAS:
                rows[key] = {"ours": flat[key]["mean"], "reference": ref.get(key, {}).get("mean")}
            report["profile"][dist] = rows
    report["all_within_tolerance"] = bool(all(passed))
    report["criteria_passed"] = f"{sum(passed)}/{len(passed)}"
    report["wall_s"] = time.perf_counter() - started
    return report
