"""The sweep report (viz.report): every number it prints is recomputed here independently, straight from the
store's SQL tables with this file's own arithmetic (no call into llmforage's statistics)."""

from __future__ import annotations

import csv
import itertools
import json
import math
import sqlite3
import statistics
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import stats

from llmforage.config.experiment import parse_experiment
from llmforage.experiments.analysis import mann_whitney
from llmforage.experiments.executors import make_executor
from llmforage.experiments.sweep import run_sweep
from llmforage.viz.report import write_report

EXPERIMENT = """
[experiment]
name = "rep"
trials = 4
duration = 150.0
base_seed = 11
baseline = "GA-CPFA"

[grid]
robots = [4, 6]
arenas = [6.0]
distributions = ["clustered", "random"]

[[policies]]
name = "GA-CPFA"
kind = "cpfa"

[[policies]]
name = "rules"
kind = "rules"
"""


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    loaded = parse_experiment(EXPERIMENT, "rep.toml", str(tmp))
    store = tmp / "rep.sqlite"
    run_sweep(loaded, store, make_executor("inline"))
    result = write_report(store, tmp / "out")
    return store, tmp / "out", result


def _raw(store: Path) -> dict:
    """(label, policy) -> {seed: (deposited, deposit times, items, duration, profile)}, read with plain
    SQL."""
    db = sqlite3.connect(store)
    rows = db.execute(
        "SELECT c.label, t.policy, t.seed, t.deposited, t.deposit_times, c.resources, t.duration, c.robots, "
        "c.arena, c.distribution, t.profile FROM trials t JOIN cells c USING (cell) WHERE t.status = 'ok'"
    ).fetchall()
    out: dict = {}
    for label, policy, seed, dep, times, items, duration, robots, arena, dist, profile in rows:
        out.setdefault(
            (label, policy), {"robots": robots, "arena": arena, "distribution": dist, "trials": {}}
        )
        out[(label, policy)]["trials"][seed] = (dep, json.loads(times), items, duration, json.loads(profile))
    return out


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _u(x: list[float], y: list[float]) -> float:
    return sum((a > b) + 0.5 * (a == b) for a in x for b in y)


def _exact_p(x: list[float], y: list[float]) -> float:
    pooled = x + y
    n1 = len(x)
    centre = len(x) * len(y) / 2
    observed = abs(_u(x, y) - centre)
    extreme = total = 0
    for idx in itertools.combinations(range(len(pooled)), n1):
        a = [pooled[i] for i in idx]
        b = [pooled[i] for i in range(len(pooled)) if i not in idx]
        total += 1
        extreme += abs(_u(a, b) - centre) >= observed - 1e-12
    return extreme / total


def _bootstrap(x: dict, y: dict) -> tuple[float, float]:
    rng = np.random.default_rng(20250101)
    seeds = sorted(x)
    d = np.array([x[s] - y[s] for s in seeds], dtype=float)
    means = d[rng.integers(0, len(d), size=(2000, len(d)))].mean(axis=1)
    return tuple(np.percentile(means, [2.5, 97.5]))


def test_per_cell_numbers_are_recomputed_from_the_store(report):
    store, out, _result = report
    raw = _raw(store)
    cells = {(r["distribution"], r["robots"], r["policy"]): r for r in _csv(out / "cells.csv")}
    assert len(cells) == 8
    for (label, policy), entry in raw.items():
        row = cells[(entry["distribution"], str(entry["robots"]), policy)]
        deposits = [v[0] for v in entry["trials"].values()]
        base = {s: v[0] for s, v in raw[(label, "GA-CPFA")]["trials"].items()}
        mean, base_mean = statistics.fmean(deposits), statistics.fmean(base.values())
        assert float(row["mean"]) == pytest.approx(mean)
        assert float(row["sd"]) == pytest.approx(statistics.stdev(deposits))
        items = next(iter(entry["trials"].values()))[2]
        assert float(row["fraction_collected"]) == pytest.approx(mean / items)
        # times to 50 % / 90 % of the items: the k-th deposit, over the trials that got there
        for frac, key in ((0.5, "t50"), (0.9, "t90")):
            k = math.ceil(frac * items)
            reached = [v[1][k - 1] for v in entry["trials"].values() if len(v[1]) >= k]
            assert int(row[f"{key}_reached"]) == len(reached)
            if reached:
                assert float(row[f"{key}_s"]) == pytest.approx(statistics.fmean(reached))
            else:
                assert row[f"{key}_s"] == ""
        auc = statistics.fmean(sum(v[3] - t for t in v[1]) / (v[2] * v[3]) for v in entry["trials"].values())
        assert float(row["auc"]) == pytest.approx(auc)
        if policy == "GA-CPFA":
            assert row["u"] == "" and row["gain"] == ""
            continue
        assert float(row["gain"]) == pytest.approx(mean - base_mean)
        assert float(row["rel_improvement"]) == pytest.approx((mean - base_mean) / base_mean)
        assert row["beats_baseline"] == str(mean > base_mean)
        mine = {s: v[0] for s, v in entry["trials"].items()}
        u = _u(list(mine.values()), list(base.values()))
        assert float(row["u"]) == pytest.approx(u)
        assert float(row["effect_size"]) == pytest.approx(2 * u / (len(mine) * len(base)) - 1)
        p = float(row["p_value"])
        values = list(mine.values()) + list(base.values())
        if len(set(values)) == len(values):
            assert p == pytest.approx(_exact_p(list(mine.values()), list(base.values())))
        elif len(set(values)) == 1:
            assert p == 1.0  # nothing to rank: no evidence either way
        else:  # ties: scipy's normal approximation with the tie correction, the same test
            expected = stats.mannwhitneyu(
                list(mine.values()), list(base.values()), alternative="two-sided", method="asymptotic"
            )
            assert p == pytest.approx(expected.pvalue, rel=1e-12)
        lo, hi = _bootstrap(mine, base)
        assert float(row["diff_ci_low"]) == pytest.approx(lo) and float(row["diff_ci_high"]) == pytest.approx(
            hi
        )
        assert row["paired"] == "True"


def _tied_normal_p(x: list[float], y: list[float]) -> float:
    """Two-sided p of the normal approximation with midranks, the tie-corrected variance and the 0.5
    continuity correction (Hollander & Wolfe, Nonparametric Statistical Methods, Sec. 4.1), by hand."""
    pooled = sorted(x + y)
    rank = {v: statistics.fmean(i + 1 for i, w in enumerate(pooled) if w == v) for v in set(pooled)}
    n1, n2, n = len(x), len(y), len(x) + len(y)
    u = sum(rank[v] for v in x) - n1 * (n1 + 1) / 2
    ties = sum(t**3 - t for t in (pooled.count(v) for v in set(pooled)))
    sigma = math.sqrt(n1 * n2 / 12 * ((n + 1) - ties / (n * (n - 1))))
    z = (abs(u - n1 * n2 / 2) - 0.5) / sigma
    return min(1.0, math.erfc(z / math.sqrt(2)))


@pytest.mark.parametrize(
    ("x", "y"),
    [
        ([12, 15, 15, 18, 20], [10, 12, 12, 14, 15]),  # ties within and across the groups
        ([30, 30, 31, 33, 35, 35, 36], [28, 30, 30, 29, 31]),
        ([5, 5, 5, 6], [5, 6, 6, 6]),
    ],
)
def test_mann_whitney_with_ties_is_scipys_tie_corrected_test(x, y):
    u, p = mann_whitney(x, y)
    expected = stats.mannwhitneyu(x, y, alternative="two-sided", method="asymptotic")
    assert u == _u(x, y) == expected.statistic
    assert p == pytest.approx(expected.pvalue, rel=1e-12)
    assert p == pytest.approx(_tied_normal_p(x, y), rel=1e-9)


def test_headline_and_team_size_check_are_recomputed(report):
    store, out, _result = report
    raw = _raw(store)
    labels = sorted({label for label, _ in raw})
    gains, rels = [], []
    for label in labels:
        mean = statistics.fmean(v[0] for v in raw[(label, "rules")]["trials"].values())
        base = statistics.fmean(v[0] for v in raw[(label, "GA-CPFA")]["trials"].values())
        gains.append(mean - base)
        rels.append((mean - base) / base)
    total = next(t for t in _csv(out / "totals.csv") if t["scope"] == "all")
    assert int(total["cells"]) == 4
    assert int(total["wins"]) == sum(g > 0 for g in gains) and int(total["losses"]) == sum(
        g < 0 for g in gains
    )
    assert float(total["mean_gain"]) == pytest.approx(statistics.fmean(gains))
    assert float(total["mean_rel_improvement"]) == pytest.approx(statistics.fmean(rels))
    text = (out / "report.md").read_text()
    assert f"wins {int(total['wins'])} of 4" in text
    assert f"{100 * statistics.fmean(rels):+.1f}%" in text
    # team size: 4 -> 6 robots per (policy, distribution, arena)
    team = {(t["policy"], t["distribution"]): t for t in _csv(out / "team_size.csv")}
    for policy in ("GA-CPFA", "rules"):
        for dist in ("clustered", "random"):
            means = [
                statistics.fmean(v[0] for v in entry["trials"].values())
                for (_label, p), entry in sorted(raw.items(), key=lambda kv: kv[1]["robots"])
                if p == policy and entry["distribution"] == dist
            ]
            assert team[(policy, dist)]["rising"] == str(means[1] > means[0])


def test_nest_measures_per_cell_are_recomputed_from_the_trial_profiles(report):
    """Issue 11's nest measures: each trial's deposits per minute from its deposits and duration, and the
    cell means of the profile's nest section."""
    store, out, _result = report
    trials: dict = {}
    for (_label, policy), entry in _raw(store).items():
        for deposited, _times, _items, duration, profile in entry["trials"].values():
            nest = profile["nest"]
            assert nest["deposits_per_minute"] == pytest.approx(deposited / (duration / 60.0))
            trials.setdefault((entry["distribution"], str(entry["robots"]), policy), []).append(nest)
    cells = {(r["distribution"], r["robots"], r["policy"]): r for r in _csv(out / "cells.csv")}
    assert set(cells) == set(trials)
    for key, nests in trials.items():
        for column, value in (
            ("nest_deposits_per_min", statistics.fmean(n["deposits_per_minute"] for n in nests)),
            ("nest_queue_1m_mean", statistics.fmean(n["queue_within_1m_mean"] for n in nests)),
            ("nest_queue_1m_max", statistics.fmean(n["queue_within_1m_max"] for n in nests)),
            (
                "nest_avoid_frac_1m",
                statistics.fmean(n["avoidance_active_frac_by_distance"]["0-1m"] for n in nests),
            ),
            (
                "nest_avoid_share_1m",
                statistics.fmean(n["avoidance_active_share_by_distance"]["0-1m"] for n in nests),
            ),
        ):
            assert float(cells[key][column]) == pytest.approx(value, rel=1e-9), (key, column)
    nest_table = (out / "report.md").read_text().split("### At the nest")[1].split("##")[0]
    assert nest_table.count("| GA-CPFA |") == 4 and nest_table.count("| rules |") == 4


def test_report_figures_are_real_pictures(report):
    _store, out, result = report
    for name in ("boxplot", "curves"):
        img = Image.open(result["files"][name])
        assert img.size[0] > 400 and img.size[1] > 200
        assert len(np.unique(np.asarray(img.convert("L")))) > 10
    assert (out / "report.md").read_text().count("|") > 50


def test_report_of_a_missing_or_empty_store_fails_clearly(tmp_path):
    with pytest.raises(FileNotFoundError):
        write_report(tmp_path / "none.sqlite", tmp_path / "out")
    sqlite3.connect(tmp_path / "empty.sqlite").close()
    with pytest.raises(ValueError, match="not an llmforage results store"):
        write_report(tmp_path / "empty.sqlite", tmp_path / "out")
