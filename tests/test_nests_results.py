"""Per-nest deposits and the goal time (docs/mpfa.md): what ``llmforage run`` prints and writes for a trial
with several nests and a ``trial.goal_fraction``, and what the results store keeps of them (a store made
before the columns reads as before and gets them when next written)."""

from __future__ import annotations

import json
import math
import sqlite3

import pytest
from typer.testing import CliRunner

from llmforage.cli import app
from llmforage.config.experiment import parse_experiment
from llmforage.experiments.executors import make_executor
from llmforage.experiments.store import SCHEMA, ResultsStore, StoreMismatchError
from llmforage.experiments.sweep import run_sweep
from llmforage.experiments.tasks import TaskResult

runner = CliRunner()

#: Four nests in a 6 m arena; the goal is the 3rd deposit of 64 (0.04 x 64 = 2.56).
TABLES = """
[trial]
goal_fraction = 0.04

[nests]
count = 4
layout = "quadrants"
"""
RUN = ("run", "--robots", "4", "--arena", "6", "--duration", "150", "--trials", "3", "--seed", "11")


def test_run_prints_and_writes_each_nests_deposits_and_the_goal_time(tmp_path):
    (tmp_path / "cfg.toml").write_text(TABLES)
    res = runner.invoke(app, [*RUN, "--config", str(tmp_path / "cfg.toml"), "--json"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    written = json.loads(res.stdout)
    trials, summary = written["trials"], written["summary"]
    for t in trials:
        assert (
            len(t["nest"]["deposits_by_nest"]) == 4 and sum(t["nest"]["deposits_by_nest"]) == t["deposited"]
        )
        assert (t["goal_time"] is not None) == (t["deposited"] >= 3)
    assert any(t["goal_time"] is not None for t in trials), "no trial reached its goal: a goal too far"
    assert summary["deposits_by_nest_mean"] == [
        sum(t["nest"]["deposits_by_nest"][k] for t in trials) / 3 for k in range(4)
    ]
    reached = [t["goal_time"] for t in trials if t["goal_time"] is not None]
    assert summary["goal"] == {
        "fraction": 0.04, "deposits": 3, "reached": len(reached),
        "time_mean": pytest.approx(sum(reached) / len(reached)), "time_min": min(reached),
        "time_max": max(reached),
    }  # fmt: skip

    shown = runner.invoke(app, [*RUN, "--config", str(tmp_path / "cfg.toml")], catch_exceptions=False)
    assert shown.exit_code == 0, shown.output
    text = shown.stdout
    assert "by nest" in text and "deposit 3 at" in text
    for t in trials:  # the same seeds: the same trials, each row with its nests and its goal time
        nests = " / ".join(map(str, t["nest"]["deposits_by_nest"]))
        goal = "not reached" if t["goal_time"] is None else f"{t['goal_time']:.1f} s"
        assert any(nests in line and goal in line and str(t["seed"]) in line for line in text.splitlines())
    means = " / ".join(f"{m:.2f}" for m in summary["deposits_by_nest_mean"])
    assert f"deposited by nest (0 to 3): mean {means}" in text
    mean = f"{summary['goal']['time_mean']:.1f} s ({min(reached):.1f} to {max(reached):.1f} s)"
    assert f"goal (4 % of the items, deposit 3): reached in {len(reached)} of 3 trials, mean {mean}" in text

    one = runner.invoke(app, [*RUN, "--duration", "20"], catch_exceptions=False)  # one nest, no goal
    assert one.exit_code == 0, one.output
    assert "by nest" not in one.stdout and "goal" not in one.stdout and "deposit " not in one.stdout


SWEEP = """
[experiment]
name = "nests"
trials = 3
duration = 150.0
base_seed = 11
goal_fraction = 0.04

[grid]
robots = [4]
arenas = [6.0]
distributions = ["powerlaw"]

[nests]
count = 4
layout = "quadrants"

[[policies]]
name = "GA-CPFA"
kind = "cpfa"
"""


def test_the_store_keeps_the_goal_time_and_each_nests_deposits(tmp_path):
    summary = run_sweep(parse_experiment(SWEEP), tmp_path / "s.sqlite", make_executor("inline"))
    assert summary.trials == 3 and summary.trials_failed == 0
    with ResultsStore.open_existing(tmp_path / "s.sqlite") as store:
        rows = store.trial_rows()
    assert len(rows) == 3
    for r in rows:
        assert len(r["deposits_by_nest"]) == 4 and sum(r["deposits_by_nest"]) == r["deposited"]
        goal = math.ceil(0.04 * r["items"])
        if r["deposited"] >= goal:  # the goal-th deposit, as the deposit times have it (to 0.1 s)
            assert abs(r["goal_time"] - r["deposit_times"][goal - 1]) <= 0.05 + 1e-9
        else:
            assert r["goal_time"] is None
    assert any(r["goal_time"] is not None for r in rows)


#: The results store as version 1 made it: ``trials`` without the columns added since.
OLD_SCHEMA = SCHEMA.replace(" goal_time REAL, deposits_by_nest TEXT,", "")


def test_a_store_older_than_the_columns_reads_and_takes_them_when_written(tmp_path):
    assert OLD_SCHEMA != SCHEMA
    path = tmp_path / "old.sqlite"
    db = sqlite3.connect(path)
    db.executescript(OLD_SCHEMA)
    meta = {"schema_version": "1", "experiment": "old", "experiment_sha256": "a" * 64, "engine": "e"}
    db.executemany("INSERT INTO meta VALUES (?, ?)", meta.items())
    db.execute("INSERT INTO cells VALUES (0, '4r-6m-64-powerlaw', 4, 6.0, 'powerlaw', 64, '{}')")
    db.execute(
        "INSERT INTO trials (cell, policy, seed, task, status, deposited, deposit_times) "
        "VALUES (0, 'GA-CPFA', 5, '0:GA-CPFA:5', 'ok', 2, '[10.5, 20.0]')"
    )
    db.commit()
    db.close()

    with ResultsStore.open_existing(path) as store:
        [old] = store.trial_rows()
        assert (old["deposited"], old["deposit_times"]) == (2, [10.5, 20.0])
        assert old["goal_time"] is None and old["deposits_by_nest"] is None
        assert store.meta()["schema_version"] == "1"  # reading changes nothing
        with pytest.raises(StoreMismatchError):  # nor does a sweep of another experiment, refused
            store.bind({**meta, "experiment_sha256": "b" * 64}, [])
        columns = {r["name"] for r in store.db.execute("PRAGMA table_info(trials)")}
        assert "goal_time" not in columns and store.meta() == meta
        trial = {"seed": 6, "status": "ok", "deposited": 3, "deposit_times": [1.0, 2.0, 3.0],
                 "goal_time": 2.0, "deposits_by_nest": [1, 2]}  # fmt: skip
        store.write_task(TaskResult("0:GA-CPFA:6", 0, "GA-CPFA", (6,), "ok", 1.0, [trial]))
        rows = {r["seed"]: r for r in store.trial_rows()}
        assert store.meta()["schema_version"] == "2"
    assert rows[5]["goal_time"] is None and rows[5]["deposit_times"] == [10.5, 20.0]
    assert (rows[6]["goal_time"], rows[6]["deposits_by_nest"]) == (2.0, [1, 2])
