"""The report's transfer and relative tables (docs/llm-foraging.md, "Baselines and transfer"), on a store
built by hand: every deposit is chosen here, and every expected number is written out as a literal
worked out from them (no call into llmforage's statistics)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from llmforage.config.experiment import policy_roles
from llmforage.experiments.report import read_report, store_roles
from llmforage.experiments.store import ResultsStore
from llmforage.experiments.summary import relative_tables, transfer_table, transfer_totals
from llmforage.experiments.tasks import TaskResult
from llmforage.viz.report import write_report

EXPERIMENT = """
[experiment]
name = "hand"
trials = 2
duration = 100.0
baseline = "warm"

[grid]
robots = [4, 6]
arenas = [6.0]
distributions = ["clustered", "random"]

[[policies]]
name = "warm"
kind = "cpfa"
params = "shipped"

[[policies]]
name = "cold 0"
kind = "cpfa"
params = "paper-protocol-0"

[[policies]]
name = "oracle"
kind = "cpfa-per-config"
params_dir = "shipped"

[[policies]]
name = "rules"
kind = "rules"

[[policies]]
name = "LLM-Foraging"
kind = "llm"

[[policies]]
name = "learned"
kind = "learned"
"""

#: (distribution, robots) -> policy -> deposits of seeds 0 and 1 (arena 6 m, 64 items).  The random 6-robot
#: cell is not in the store: a cell a sweep has not reached yet.
DEPOSITS = {
    ("clustered", 4): {
        "warm": (10, 30), "cold 0": (10, 10), "oracle": (40, 40), "rules": (0, 20), "LLM-Foraging": (30, 30),
        "learned": (20, 60),
    },
    ("clustered", 6): {
        "warm": (20, 20), "cold 0": (5, 15), "oracle": (25, 15), "rules": (10, 10), "LLM-Foraging": (30, 20),
        "learned": (10, 10),
    },
    ("random", 4): {
        "warm": (8, 8), "cold 0": (4, 4), "oracle": (16, 16), "rules": (0, 0), "LLM-Foraging": (12, 12),
        "learned": (16, 16),
    },
}  # fmt: skip


def _store(path: Path, experiment: str = EXPERIMENT) -> Path:
    cells = [("clustered", 4), ("clustered", 6), ("random", 4), ("random", 6)]
    with ResultsStore(path) as store:
        store.bind(
            {"experiment": "hand", "experiment_toml": experiment, "experiment_sha256": "x", "engine": "e",
             "baseline": "warm"},
            [{"cell": i, "label": f"{d}-{r}", "robots": r, "arena": 6.0, "distribution": d, "resources": 64,
              "config_json": "{}"} for i, (d, r) in enumerate(cells)],
        )  # fmt: skip
        for i, key in enumerate(cells):
            for policy, deposits in DEPOSITS.get(key, {}).items():
                trials = [
                    {"seed": seed, "status": "ok", "deposited": n, "items": 64, "duration": 100.0,
                     "deposit_times": [1.0] * n, "profile": None}
                    for seed, n in enumerate(deposits)
                ]  # fmt: skip
                store.write_task(TaskResult(f"{i}:{policy}:0", i, policy, (0, 1), "ok", 0.0, trials))
    return path


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hand")
    store = _store(tmp / "hand.sqlite")
    return read_report(store), write_report(store, tmp / "out"), tmp / "out"


def test_roles_come_from_the_kinds_of_the_stored_file(written):
    report, _, _ = written
    assert report.oracle == "oracle"
    assert report.baselines == ["warm", "cold 0", "oracle", "rules"]
    assert sorted(report.compared) == ["LLM-Foraging", "learned"]  # a registered kind needs no code


def test_transfer_ratios_per_cell_and_their_means(written):
    _, _, out = written
    rows = {(r["distribution"], r["robots"], r["policy"]): r for r in _csv(out / "transfer.csv")}
    assert len(rows) == 3 * 5  # 3 cells with trials x the 5 policies that are not the oracle
    expected = {
        ("clustered", "4", "warm"): (20.0, 40.0, 0.5),
        ("clustered", "4", "cold 0"): (10.0, 40.0, 0.25),
        ("clustered", "4", "learned"): (40.0, 40.0, 1.0),
        ("clustered", "6", "warm"): (20.0, 20.0, 1.0),
        ("clustered", "6", "rules"): (10.0, 20.0, 0.5),
        ("clustered", "6", "LLM-Foraging"): (25.0, 20.0, 1.25),
        ("random", "4", "cold 0"): (4.0, 16.0, 0.25),
        ("random", "4", "rules"): (0.0, 16.0, 0.0),
    }
    for key, (mean, oracle_mean, ratio) in expected.items():
        row = rows[key]
        assert (float(row["mean"]), float(row["oracle_mean"]), float(row["ratio"])) == (
            mean,
            oracle_mean,
            ratio,
        )
        assert float(row["cost"]) == 1.0 - ratio
    totals = {(t["policy"], t["scope"]): t for t in _csv(out / "transfer_totals.csv")}
    # warm: ratios 0.5, 1.0 (clustered), 0.5 (random); means 20 + 20 + 8 over 40 + 20 + 16
    assert float(totals[("warm", "all")]["mean_ratio"]) == pytest.approx(2.0 / 3.0)
    assert float(totals[("warm", "all")]["pooled_ratio"]) == pytest.approx(48.0 / 76.0)
    assert float(totals[("warm", "clustered")]["mean_ratio"]) == 0.75
    assert float(totals[("warm", "clustered")]["pooled_ratio"]) == pytest.approx(40.0 / 60.0)
    assert float(totals[("warm", "random")]["mean_ratio"]) == 0.5
    # LLM-Foraging: 30/40, 25/20, 12/16
    assert float(totals[("LLM-Foraging", "all")]["mean_ratio"]) == pytest.approx((0.75 + 1.25 + 0.75) / 3)
    assert int(totals[("LLM-Foraging", "all")]["cells"]) == 3
    assert ("oracle", "all") not in totals


def test_relative_improvement_against_each_baseline(written):
    report, _, out = written
    rows = {
        (r["distribution"], r["robots"], r["policy"], r["baseline"]): r for r in _csv(out / "relative.csv")
    }
    # every policy against each of the 4 baselines, the baseline itself left out, in 3 cells
    assert len(rows) == 3 * (4 * 5)
    llm = {b: float(rows[("clustered", "4", "LLM-Foraging", b)]["rel_improvement"]) for b in report.baselines}
    assert llm == {"warm": 0.5, "cold 0": 2.0, "oracle": -0.25, "rules": 2.0}
    assert rows[("random", "4", "LLM-Foraging", "rules")]["rel_improvement"] == ""  # rules deposited nothing
    assert float(rows[("random", "4", "LLM-Foraging", "rules")]["gain"]) == 12.0
    assert float(rows[("clustered", "6", "cold 0", "warm")]["baseline_mean"]) == 20.0
    totals = {(t["policy"], t["baseline"], t["scope"]): t for t in _csv(out / "relative_totals.csv")}
    # LLM-Foraging vs warm: +50 %, +25 %, +50 %; vs cold 0: +200 %, +150 %, +200 %
    assert float(totals[("LLM-Foraging", "warm", "all")]["mean_rel_improvement"]) == pytest.approx(
        0.125 * 10 / 3
    )
    assert float(totals[("LLM-Foraging", "cold 0", "all")]["mean_rel_improvement"]) == pytest.approx(5.5 / 3)
    assert float(totals[("LLM-Foraging", "cold 0", "clustered")]["mean_rel_improvement"]) == 1.75
    assert int(totals[("LLM-Foraging", "oracle", "all")]["wins"]) == 1  # only clustered 6: 25 > 20
    # vs rules the random cell has no relative improvement: the mean is over the two clustered cells
    assert float(totals[("LLM-Foraging", "rules", "all")]["mean_rel_improvement"]) == pytest.approx(
        (2.0 + 1.5) / 2
    )
    assert int(totals[("LLM-Foraging", "rules", "all")]["wins"]) == 3
    assert float(totals[("learned", "warm", "all")]["mean_gain"]) == pytest.approx((20 - 10 + 8) / 3)


def test_report_md_shows_the_tables(written):
    _, result, out = written
    text = (out / "report.md").read_text()
    assert "## Transfer: mean deposits relative to the per-configuration GA (oracle)" in text
    assert (
        "| distribution | robots | arena | oracle mean | LLM-Foraging | learned | warm | cold 0 | rules |"
        in text
    )
    assert "| clustered | 4 | 6 | 40.0 | 0.75 | 1.00 | 0.50 | 0.25 | 0.25 |" in text
    assert "| **mean, all cells** |  |  |  | 0.92 | 0.83 | 0.67 | 0.33 | 0.25 |" in text
    assert "| LLM-Foraging | +41.7% (3/3) | +183.3% (3/3) | -8.3% (1/3) | +175.0% (3/3) |" in text
    assert "### LLM-Foraging against each baseline, per cell (the paper's table)" in text
    assert "### learned against each baseline, per cell (the paper's table)" in text
    assert "| random | 4 | 6 | +50.0% | +200.0% | -25.0% | n/a |" in text
    assert {"transfer", "transfer_totals", "relative", "relative_totals"} <= set(result["files"])


def test_the_file_may_name_the_oracle_and_the_baselines(tmp_path):
    text = EXPERIMENT.replace(
        'baseline = "warm"', 'baseline = "warm"\noracle = "warm"\nbaselines = ["rules"]'
    )
    report = read_report(_store(tmp_path / "named.sqlite", text))
    assert (report.oracle, report.baselines) == ("warm", ["rules"])
    assert sorted(report.compared) == ["LLM-Foraging", "cold 0", "learned", "oracle"]
    ratios = {(r["distribution"], r["robots"], r["policy"]): r["ratio"] for r in report.transfer}
    assert ratios[("clustered", 4, "oracle")] == 2.0
    assert {r["baseline"] for r in report.relative} == {"rules"}


def test_a_store_without_its_file_has_no_oracle():
    assert store_roles({}, ["a", "b"], "a") == (None, ["a"], ["b"])
    pairs = [("x", "llm"), ("p", "cpfa-per-config"), ("q", "cpfa-per-config"), ("r", "rules")]
    assert policy_roles(pairs) == ("p", ["p", "q", "r"])
    roles = store_roles({"experiment_toml": EXPERIMENT}, ["LLM-Foraging", "warm", "x"], "warm")
    assert roles == (None, ["warm"], ["LLM-Foraging", "x"])


def test_transfer_of_an_oracle_that_deposited_nothing():
    rows = [
        {"policy": p, "distribution": "random", "robots": 4, "arena": 6.0, "deposited": d}
        for p, d in (("o", 0), ("o", 0), ("a", 3), ("a", 1))
    ]
    (row,) = transfer_table(rows, "o")
    assert (row["mean"], row["oracle_mean"], row["ratio"], row["cost"]) == (2.0, 0.0, None, None)
    (total, _) = transfer_totals([row])
    assert total["mean_ratio"] is None and total["pooled_ratio"] is None
    (rel,) = relative_tables(rows, ["o"])
    assert (rel["gain"], rel["rel_improvement"]) == (2.0, None)
