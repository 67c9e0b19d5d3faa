"""Sweeps (experiments.sweep) into a results store: every executor gives the same numbers, a resumed sweep
skips what is done, a killed sweep loses nothing and duplicates nothing, a failed task is recorded and the
sweep goes on, a changed experiment file is refused."""

from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from llmforage.config.experiment import load_experiment, parse_experiment
from llmforage.experiments.executors import make_executor
from llmforage.experiments.store import ResultsStore, StoreMismatchError
from llmforage.experiments.sweep import run_sweep

SMALL = """
[experiment]
name = "small"
trials = 4
duration = 120.0
base_seed = 7
batch = 2

[grid]
robots = [4, 6]
arenas = [6.0]
distributions = ["powerlaw", "random"]

[[policies]]
name = "GA-CPFA"
kind = "cpfa"

[[policies]]
name = "rules"
kind = "rules"
"""
COMPARED = ("cell", "policy", "seed", "deposited", "remaining", "carried", "deposit_times", "profile",
            "pheromones_laid", "requests")  # fmt: skip


def _write(tmp_path: Path, text: str, name: str = "exp.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _results(store: Path) -> list[tuple]:
    with ResultsStore.open_existing(store) as s:
        return [tuple(json.dumps(r[k], sort_keys=True) for k in COMPARED) for r in s.trial_rows()]


@pytest.fixture(scope="module")
def reference_store(tmp_path_factory):
    """The small sweep, uninterrupted, inline."""
    tmp = tmp_path_factory.mktemp("ref")
    loaded = load_experiment(_write(tmp, SMALL))
    summary = run_sweep(loaded, tmp / "ref.sqlite", make_executor("inline"))
    assert summary.trials == 2 * 2 * 2 * 4 and summary.trials_failed == 0 and summary.tasks == 16
    return tmp / "ref.sqlite"


def test_the_store_holds_every_trial_once_with_its_curve_and_profile(reference_store):
    with ResultsStore.open_existing(reference_store) as store:
        rows = store.trial_rows()
        meta = store.meta()
        tasks = store.tasks()
    assert len(rows) == 32 and len({(r["cell"], r["policy"], r["seed"]) for r in rows}) == 32
    assert {r["seed"] for r in rows} == {7, 8, 9, 10}
    assert all(r["status"] == "ok" for r in rows) and len(tasks) == 16
    for r in rows:
        assert len(r["deposit_times"]) == r["deposited"]
        assert r["deposit_times"] == sorted(r["deposit_times"]) and r["deposit_times"][-1] <= 120.0
        assert r["profile"]["deposited"] == r["deposited"]
        assert r["remaining"] + r["deposited"] + r["carried"] == r["items"] == 64
    assert meta["experiment"] == "small" and len(meta["experiment_sha256"]) == 64
    assert meta["experiment_toml"] == SMALL and meta["baseline"] == "GA-CPFA"
    # both policies of a cell ran the same seeds: they faced the same layouts
    by_cell = {}
    for r in rows:
        by_cell.setdefault((r["cell"], r["policy"]), set()).add(r["seed"])
    assert len({frozenset(v) for v in by_cell.values()}) == 1


def test_process_pool_gives_the_same_results(tmp_path, reference_store):
    loaded = load_experiment(_write(tmp_path, SMALL))
    executor = make_executor("process", 2)
    try:
        run_sweep(loaded, tmp_path / "p.sqlite", executor)
    finally:
        executor.close()
    assert _results(tmp_path / "p.sqlite") == _results(reference_store)


@pytest.mark.slow
def test_ray_gives_the_same_results_as_the_process_pool(tmp_path, reference_store):
    loaded = load_experiment(_write(tmp_path, SMALL))
    executor = make_executor("ray", 2)
    try:
        summary = run_sweep(loaded, tmp_path / "r.sqlite", executor)
    finally:
        executor.close()
    assert summary.trials_failed == 0
    assert _results(tmp_path / "r.sqlite") == _results(reference_store)


def test_resuming_skips_what_is_done_and_a_changed_file_is_refused(tmp_path, reference_store):
    store = tmp_path / "s.sqlite"
    loaded = load_experiment(_write(tmp_path, SMALL))
    first = run_sweep(loaded, store, make_executor("inline"))
    again = run_sweep(loaded, store, make_executor("inline"))
    assert first.tasks_skipped == 0 and again.tasks_skipped == again.tasks == 16
    assert again.trials_done_before == 32
    assert _results(store) == _results(reference_store)
    changed = load_experiment(_write(tmp_path, SMALL.replace("duration = 120.0", "duration = 90.0")))
    with pytest.raises(StoreMismatchError, match="--new"):
        run_sweep(changed, store, make_executor("inline"))
    summary = run_sweep(changed, store, make_executor("inline"), new=True)
    assert summary.new_store and summary.trials_done_before == 0
    kept = list(tmp_path.glob("s.sqlite.old-*"))
    assert len(kept) == 1 and _results(kept[0]) == _results(reference_store)


def test_a_failed_task_is_recorded_and_the_sweep_goes_on(tmp_path):
    # a model file that is not there fails each LLM task as it builds its policy (not a dead endpoint)
    text = SMALL + '\n[[policies]]\nname = "LLM"\nkind = "llm"\nbackend = "embedded"\nmodel = "gone.gguf"\n'
    loaded = parse_experiment(text, "exp.toml", str(tmp_path))
    store = tmp_path / "f.sqlite"
    summary = run_sweep(loaded, store, make_executor("inline"))
    assert summary.trials == 48 and summary.trials_failed == 16 and summary.tasks_failed == 8
    with ResultsStore.open_existing(store) as s:
        ok = s.trial_rows()
        failed = s.trial_rows(status="failed")
        tasks = {t["task"]: t for t in s.tasks()}
    assert len(ok) == 32 and {r["policy"] for r in ok} == {"GA-CPFA", "rules"}
    assert len(failed) == 16 and all("model file not found" in r["error"] for r in failed)
    llm_tasks = [t for t in tasks.values() if t["policy"] == "LLM"]
    assert len(llm_tasks) == 8
    assert all(t["status"] == "failed" and "model file not found" in t["error"] for t in llm_tasks)
    # run again: only the failed tasks are tried again (and fail again, recorded as a second attempt)
    again = run_sweep(loaded, store, make_executor("inline"))
    assert again.tasks_skipped == 16 and again.trials_failed == 16
    with ResultsStore.open_existing(store) as s:
        assert all(t["attempts"] == 2 for t in s.tasks() if t["policy"] == "LLM")
        assert len(s.trial_rows(status=None)) == 48


# About 8 s of work in 320 one-trial tasks (the engine is fast), so kills land mid-sweep.
CRASH = (
    SMALL.replace("trials = 4", "trials = 40")
    .replace("batch = 2", "batch = 1")
    .replace("duration = 120.0", "duration = 1200.0")
    .replace("arenas = [6.0]", "arenas = [8.0]")
)
CRASH_TRIALS = 4 * 2 * 40


def _sweep_command(exp: Path, store: Path) -> list[str]:
    return [sys.executable, "-m", "llmforage.cli", "sweep", str(exp), "--store", str(store), "--workers", "2"]


@pytest.mark.slow
def test_a_sweep_killed_at_random_moments_resumes_to_exactly_the_uninterrupted_result(tmp_path):
    exp = _write(tmp_path, CRASH)
    reference = tmp_path / "uninterrupted.sqlite"
    run_sweep(load_experiment(exp), reference, make_executor("inline"))
    store = tmp_path / "killed.sqlite"
    rng = random.Random(2026)
    kills = 0
    progress = []
    for _ in range(6):
        proc = subprocess.Popen(
            _sweep_command(exp, store),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        time.sleep(rng.uniform(2.0, 5.0))
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            kills += 1
        proc.wait()
        if store.exists():
            with sqlite3.connect(store) as db:
                progress.append(db.execute("SELECT COUNT(*) FROM trials WHERE status = 'ok'").fetchone()[0])
    assert kills >= 3, "the sweep finished before it could be killed; make it longer"
    final = subprocess.run(_sweep_command(exp, store), capture_output=True, text=True, timeout=600)
    assert final.returncode == 0, final.stderr
    with sqlite3.connect(store) as db:
        rows = db.execute(
            "SELECT cell, policy, seed, COUNT(*) FROM trials GROUP BY cell, policy, seed"
        ).fetchall()
    assert len(rows) == CRASH_TRIALS and all(n == 1 for *_k, n in rows)
    assert _results(store) == _results(reference)
    # the kills landed while it was running: progress was made in steps, not all at once
    assert progress == sorted(progress) and any(0 < n < CRASH_TRIALS for n in progress), progress
