"""The numbers of a sweep's report beyond means and improvements (those are viz.plots.summary_table):
per-cell tests against the baseline, saturation-aware measures, the team-size check, LLM operations.

Per cell and policy, from the trials the results store holds:

- Mann-Whitney U of the policy's deposits against the baseline's (two-sided; exact when there are no ties
  and both samples are small, else the normal approximation), with the rank-biserial effect size
  r = 2 U / (n1 n2) - 1 (+1: every trial of the policy beats every trial of the baseline);
- a 95 % bootstrap interval of the mean difference (policy - baseline): paired by seed when both ran the
  same seeds (the protocol's shared seed lists), else the two samples resampled independently;
  ``BOOTSTRAP`` resamples from a fixed seed, so a report is reproducible;
- the fraction of the items collected, the time to collect 50 % and 90 % of them (over the trials that
  did, with how many did), and the area under the deposits-over-time curve as a fraction of the most any
  policy could have (all items at t = 0);
- the team-size check of the paper: per policy, distribution and arena, do mean deposits rise with the
  number of robots?
- at the nest (what a crowd does there; engine.nest, from each trial's behaviour profile): deposits per
  minute, robots within 1 m of the nest (mean over time, and the most at once), and the fraction of the
  robot-time within 1 m with collision avoidance active and the share of all avoidance that happens there;
  means over the trials (None for a store written before these measures existed).
"""

from __future__ import annotations

import itertools
import math
import statistics
from collections import defaultdict
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from scipy import stats

BOOTSTRAP = 2000
BOOTSTRAP_SEED = 20250101
EXACT_MAX_N = 25
CURVE_POINTS = 61


def mean_sd(values) -> tuple[float, float]:
    """Mean and sample sd (ddof 1; 0 for one value, nan and nan for none)."""
    values = [float(v) for v in values]
    if not values:
        return math.nan, math.nan
    return float(statistics.fmean(values)), float(statistics.stdev(values)) if len(values) > 1 else 0.0


def time_to_fraction(deposit_times: list[float], items: int, fraction: float) -> float | None:
    """When the ceil(fraction x items)-th item was deposited, or None when it never was."""
    k = max(1, math.ceil(fraction * items - 1e-9))
    return float(deposit_times[k - 1]) if len(deposit_times) >= k else None


def curve_area(deposit_times: list[float], items: int, duration: float) -> float:
    """Area under deposits-over-time as a fraction of items x duration (1: everything at t = 0)."""
    return float(sum(max(duration - t, 0.0) for t in deposit_times)) / (items * duration)


def deposits_over_time(deposit_times: list[float], grid: np.ndarray) -> np.ndarray:
    return np.searchsorted(np.asarray(deposit_times, dtype=float), grid, side="right").astype(float)


def rank_biserial(u: float, n1: int, n2: int) -> float:
    return 2.0 * u / (n1 * n2) - 1.0


def mann_whitney(x: list[float], y: list[float]) -> tuple[float, float]:
    """(U of x, two-sided p)."""
    ties = len(set(x) | set(y)) < len(x) + len(y)
    method = "exact" if not ties and max(len(x), len(y)) <= EXACT_MAX_N else "asymptotic"
    if len(set(x) | set(y)) == 1:
        return len(x) * len(y) / 2.0, 1.0
    result = stats.mannwhitneyu(x, y, alternative="two-sided", method=method)
    return float(result.statistic), float(result.pvalue)


def bootstrap_difference(
    x: Mapping[int, float], y: Mapping[int, float], resamples: int = BOOTSTRAP, seed: int = BOOTSTRAP_SEED
) -> tuple[float, float, bool]:
    """95 % interval of mean(x) - mean(y); ``x``/``y`` map seed -> deposits.  Paired when the seeds agree."""
    rng = np.random.default_rng(seed)
    paired = set(x) == set(y)
    if paired:
        seeds = sorted(x)
        d = np.array([x[s] - y[s] for s in seeds], dtype=float)
        idx = rng.integers(0, len(d), size=(resamples, len(d)))
        means = d[idx].mean(axis=1)
    else:
        a = np.array(list(x.values()), dtype=float)
        b = np.array(list(y.values()), dtype=float)
        means = a[rng.integers(0, len(a), size=(resamples, len(a)))].mean(axis=1) - b[
            rng.integers(0, len(b), size=(resamples, len(b)))
        ].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(lo), float(hi), paired


def _cell_key(row: Mapping[str, Any]) -> tuple:
    return (row["cell"], row["label"], row["distribution"], row["robots"], row["arena"], row["resources"])


#: Report column -> (the trial profile's nest measure, its distance band or None).
NEST_COLUMNS = {
    "nest_deposits_per_min": ("deposits_per_minute", None),
    "nest_queue_1m_mean": ("queue_within_1m_mean", None),
    "nest_queue_1m_max": ("queue_within_1m_max", None),
    "nest_avoid_frac_1m": ("avoidance_active_frac_by_distance", "0-1m"),
    "nest_avoid_share_1m": ("avoidance_active_share_by_distance", "0-1m"),
}


def nest_measures(trials: Iterable[Mapping[str, Any]]) -> dict[str, float | None]:
    """Per report column, the mean over the trials of their nest measure (trials without it left out)."""
    out: dict[str, float | None] = {}
    trials = list(trials)
    for column, (measure, band) in NEST_COLUMNS.items():
        values = []
        for row in trials:
            nest = (row.get("profile") or {}).get("nest")
            if nest is None:
                continue
            value = nest[measure] if band is None else nest[measure][band]
            if value is not None and math.isfinite(float(value)):
                values.append(float(value))
        out[column] = float(np.mean(values)) if values else None
    return out


def cell_measures(rows: Iterable[Mapping[str, Any]], baseline: str) -> list[dict[str, Any]]:
    """One dict per cell and policy: saturation measures, and the tests against the baseline."""
    by_cell: dict[tuple, dict[str, list[Mapping[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        by_cell[_cell_key(row)][row["policy"]].append(row)
    out = []
    for key in sorted(by_cell):
        cell, label, dist, robots, arena, items = key
        policies = by_cell[key]
        base = {r["seed"]: float(r["deposited"]) for r in policies.get(baseline, [])}
        for policy in sorted(policies, key=lambda p: (p != baseline, p)):
            trials = policies[policy]
            deposited = [float(r["deposited"]) for r in trials]
            duration = float(trials[0]["duration"])
            t50 = [time_to_fraction(r["deposit_times"], items, 0.5) for r in trials]
            t90 = [time_to_fraction(r["deposit_times"], items, 0.9) for r in trials]
            reached50 = [t for t in t50 if t is not None]
            reached90 = [t for t in t90 if t is not None]
            row: dict[str, Any] = {
                "cell": cell,
                "label": label,
                "distribution": dist,
                "robots": robots,
                "arena": arena,
                "resources": items,
                "policy": policy,
                "n": len(trials),
                "mean": float(np.mean(deposited)),
                "fraction_collected": float(np.mean(deposited)) / items,
                "t50_s": float(np.mean(reached50)) if reached50 else None,
                "t50_reached": len(reached50),
                "t90_s": float(np.mean(reached90)) if reached90 else None,
                "t90_reached": len(reached90),
                "auc": float(np.mean([curve_area(r["deposit_times"], items, duration) for r in trials])),
                "u": None,
                "p_value": None,
                "effect_size": None,
                "diff_ci_low": None,
                "diff_ci_high": None,
                "paired": None,
                **nest_measures(trials),
            }
            if policy != baseline and base:
                mine = {r["seed"]: float(r["deposited"]) for r in trials}
                u, p = mann_whitney(list(mine.values()), list(base.values()))
                lo, hi, paired = bootstrap_difference(mine, base)
                row.update(
                    u=u,
                    p_value=p,
                    effect_size=rank_biserial(u, len(mine), len(base)),
                    diff_ci_low=lo,
                    diff_ci_high=hi,
                    paired=paired,
                )
            out.append(row)
    return out


def team_size_check(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per policy, distribution and arena with two or more team sizes: do mean deposits rise with robots?"""
    groups: dict[tuple, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        groups[(row["policy"], row["distribution"], row["arena"])][int(row["robots"])].append(
            row["deposited"]
        )
    out = []
    for (policy, dist, arena), by_size in sorted(groups.items()):
        if len(by_size) < 2:
            continue
        sizes = sorted(by_size)
        means = [float(np.mean(by_size[s])) for s in sizes]
        out.append(
            {
                "policy": policy,
                "distribution": dist,
                "arena": arena,
                "robots": sizes,
                "means": means,
                "rising": all(b > a for a, b in itertools.pairwise(means)),
            }
        )
    return out


def mean_curves(rows: Iterable[Mapping[str, Any]]) -> dict[tuple, dict[str, Any]]:
    """Per cell: the time grid and each policy's mean deposits over time."""
    by_cell: dict[tuple, dict[str, list[Mapping[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        by_cell[_cell_key(row)][row["policy"]].append(row)
    out = {}
    for key, policies in sorted(by_cell.items()):
        duration = max(float(r["duration"]) for trials in policies.values() for r in trials)
        grid = np.linspace(0.0, duration, CURVE_POINTS)
        out[key] = {
            "grid": grid,
            "items": key[5],
            "policies": {
                p: np.mean([deposits_over_time(r["deposit_times"], grid) for r in trials], axis=0)
                for p, trials in policies.items()
            },
        }
    return out


def llm_operations(
    metrics: Iterable[Mapping[str, Any]], decisions: Iterable[Mapping[str, Any]]
) -> list[dict]:
    """Per LLM policy: calls, decisions, fallbacks by reason, infeasible, latency, tokens, cost, cached."""
    per: dict[str, dict[str, Any]] = {}
    for entry in metrics:
        m = entry["metrics"]
        agg = per.setdefault(
            entry["policy"],
            {"policy": entry["policy"], "backend": m.get("backend"), "model": m.get("model"), "calls": 0,
             "decisions": 0, "fallbacks": defaultdict(int), "infeasible": 0, "tokens_in": 0, "tokens_out": 0,
             "cost_usd": 0.0, "cost_known": True, "cached_answers": 0,
             "latency_model": m.get("latency_model")},
        )  # fmt: skip
        agg["calls"] += int(m.get("calls", 0))
        agg["decisions"] += int(m.get("decisions", 0))
        for reason, count in m.get("fallbacks", {}).items():
            agg["fallbacks"][reason] += int(count)
        agg["infeasible"] += int(m.get("infeasible", 0))
        agg["tokens_in"] += int(m.get("tokens_in", 0))
        agg["tokens_out"] += int(m.get("tokens_out", 0))
        cost = m.get("cost_usd")
        if cost is None:
            agg["cost_known"] = False
        else:
            agg["cost_usd"] += float(cost)
        agg["cached_answers"] += int(m.get("cached_answers", 0))
    latencies: dict[str, list[float]] = defaultdict(list)
    for d in decisions:
        if d["policy"] in per and d["latency_s"] is not None:
            latencies[d["policy"]].append(float(d["latency_s"]))
    out = []
    for policy, agg in per.items():
        lat = np.asarray(latencies.get(policy, []), dtype=float)
        agg["fallbacks"] = dict(agg["fallbacks"])
        agg["fallbacks_total"] = sum(agg["fallbacks"].values())
        agg["latency_mean_s"] = float(lat.mean()) if lat.size else None
        agg["latency_p50_s"] = float(np.percentile(lat, 50)) if lat.size else None
        agg["latency_p95_s"] = float(np.percentile(lat, 95)) if lat.size else None
        if not agg["cost_known"]:
            agg["cost_usd"] = None
        out.append(agg)
    return out
