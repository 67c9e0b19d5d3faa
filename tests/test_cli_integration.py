"""The ``llmforage`` command end to end, as a user runs it: a subprocess per command (whatever module the
command lives in), checked by what it leaves behind -- the results store, the Parquet files, the GA's
checkpoint -- not by its output alone.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from needs import interruptible, stop_when

SRC = Path(__file__).resolve().parents[1] / "src"
#: The ``llmforage`` console script, run by the interpreter of these tests (pyproject: llmforage.cli:main).
COMMAND = (sys.executable, "-c", "from llmforage.cli import main; main()")

#: One cell, two policies, four trials of 60 s each: a sweep of 8 trials (a few seconds once compiled).
EXPERIMENT = """
[experiment]
name = "cli-integration"
trials = {trials}
duration = {duration}
base_seed = 3

[grid]
robots = {robots}
arenas = [6.0]
distributions = ["powerlaw"]

[[policies]]
name = "GA-CPFA"
kind = "cpfa"

[[policies]]
name = "rules"
kind = "rules"
"""


def llmforage(*args: str, check: bool = True, timeout: float = 600, **popen) -> subprocess.CompletedProcess:
    """``llmforage ARGS`` in a fresh interpreter, this checkout's package first."""
    result = subprocess.run(
        [*COMMAND, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=_env(),
        **popen,
    )
    if check and result.returncode != 0:
        raise AssertionError(
            f"llmforage {' '.join(args)} -> {result.returncode}\n{result.stdout}\n{result.stderr}"
        )
    return result


def _env() -> dict[str, str]:
    path = os.environ.get("PYTHONPATH", "")
    return {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{path}" if path else str(SRC)}


def experiment(tmp_path: Path, trials: int = 4, duration: float = 60.0, robots: tuple = (4,)) -> Path:
    path = tmp_path / "exp.toml"
    path.write_text(EXPERIMENT.format(trials=trials, duration=duration, robots=list(robots)))
    return path


def trials_of(store: Path) -> dict[tuple, tuple[int, int, int]]:
    with sqlite3.connect(store) as db:
        rows = db.execute(
            "SELECT cell, policy, seed, deposited, remaining, carried FROM trials WHERE status = 'ok'"
        ).fetchall()
    return {(cell, policy, seed): tuple(counts) for cell, policy, seed, *counts in rows}


# -- export: the Parquet files hold the store's values ---------------------------------------------------
def test_exported_parquet_holds_the_stores_values(tmp_path):
    store = tmp_path / "runs.sqlite"
    spec = experiment(tmp_path, trials=2, duration=300.0)
    llmforage("sweep", str(spec), "--store", str(store), "--executor", "inline")
    out = tmp_path / "parquet"
    llmforage("export", str(store), "--out", str(out))
    with sqlite3.connect(store) as db:
        db.row_factory = sqlite3.Row
        expected = [dict(r) for r in db.execute("SELECT * FROM trials ORDER BY id")]
        cells = [dict(r) for r in db.execute("SELECT * FROM cells ORDER BY cell")]
    assert len(expected) == 4 and all(r["status"] == "ok" for r in expected)
    trials = pq.read_table(out / "trials.parquet").to_pylist()
    assert sorted(trials, key=lambda r: r["id"]) == expected  # every column, value for value
    assert pq.read_table(out / "cells.parquet").to_pylist() == cells
    assert {r["policy"] for r in trials} == {"GA-CPFA", "rules"}
    assert all(r["deposited"] + r["remaining"] + r["carried"] == r["items"] for r in trials)
    assert all(r["deposited"] > 0 for r in trials)  # values that a lost column would show


# -- sweep under SIGTERM: stops, keeps what finished, resumes ---------------------------------------------
@pytest.mark.slow
def test_sigterm_during_a_sweep_keeps_the_finished_trials_and_a_rerun_resumes(tmp_path):
    # 4 cells x 2 policies: 8 tasks of 3 trials, so that the signal comes while tasks are left
    spec = experiment(tmp_path, trials=3, duration=300.0, robots=(3, 4, 5, 6))
    whole = tmp_path / "whole.sqlite"
    llmforage("sweep", str(spec), "--store", str(whole), "--executor", "inline")
    reference = trials_of(whole)
    assert len(reference) == 24

    store = tmp_path / "stopped.sqlite"
    sweep = subprocess.Popen(
        [*COMMAND, "sweep", str(spec), "--store", str(store), "--workers", "1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    _out, err = stop_when(
        sweep, lambda: store.exists() and _done_tasks(store) >= 1, signal.SIGTERM, "the sweep",
        poll_s=0.2, end_s=60,
    )  # fmt: skip
    # stopped, not killed: the main process ends (its workers too: communicate() sees their pipes close)
    assert sweep.returncode not in (0, -signal.SIGTERM), err
    kept = trials_of(store)
    assert 0 < len(kept) < 24
    assert all(reference[key] == value for key, value in kept.items())  # finished trials are whole
    with sqlite3.connect(store) as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    rerun = llmforage("sweep", str(spec), "--store", str(store), "--executor", "inline", "--json")
    assert trials_of(store) == reference
    summary = json.loads(rerun.stdout)
    assert summary, rerun.stdout


def _done_tasks(store: Path) -> int:
    try:
        with sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=0.1) as db:
            return db.execute("SELECT COUNT(*) FROM tasks WHERE status = 'ok'").fetchone()[0]
    except sqlite3.Error:
        return 0


# -- sweep --executor ray --ray-address: a running local head ---------------------------------------------
def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _end_processes_naming(folder: Path) -> None:
    """SIGTERM, then SIGKILL, every process whose command line names ``folder`` (Linux: /proc)."""

    def naming() -> list[int]:
        pids = []
        for entry in Path("/proc").iterdir():
            with contextlib.suppress(OSError):
                if entry.name.isdigit() and str(folder).encode() in (entry / "cmdline").read_bytes():
                    pids.append(int(entry.name))
        return pids

    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in naming():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)
        deadline = time.monotonic() + 5
        while naming() and time.monotonic() < deadline:
            time.sleep(0.2)


@pytest.fixture
def ray_head():
    """A Ray head of one CPU on a free loopback port, stopped afterwards: only its own processes (those
    with its temp folder on their command line) are ended, never another Ray on the machine."""
    ray = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))
    port = _free_port()
    temp = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    start = [ray, "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port), "--num-cpus", "1"]
    start += ["--include-dashboard", "false", "--temp-dir", str(temp), "--disable-usage-stats"]
    env = {**_env(), "RAY_USAGE_STATS_ENABLED": "0"}
    try:
        started = subprocess.run(start, capture_output=True, text=True, timeout=180, env=env)
        assert started.returncode == 0, started.stdout + started.stderr
        yield f"127.0.0.1:{port}", temp
    finally:
        _end_processes_naming(temp)
        shutil.rmtree(temp, ignore_errors=True)


@pytest.mark.slow
def test_sweep_on_a_running_ray_head(tmp_path, ray_head):
    address, head_folder = ray_head
    spec = experiment(tmp_path, trials=2, duration=60.0)
    inline = tmp_path / "inline.sqlite"
    llmforage("sweep", str(spec), "--store", str(inline), "--executor", "inline")
    store = tmp_path / "ray.sqlite"
    result = llmforage(
        "sweep", str(spec), "--store", str(store), "--executor", "ray", "--ray-address", address, "--json"
    )
    assert trials_of(store) == trials_of(inline) and len(trials_of(store)) == 4, result.stdout
    # the sweep was a driver of that head (its log is in the head's session), not of a Ray of its own
    assert list(head_folder.glob("session_*/logs/python-core-driver-*")), sorted(head_folder.rglob("*.log"))


# -- tune --resume: a stopped GA continues where it stopped ----------------------------------------------
#: Generations of the GA these tests stop: enough that it is still running when the first checkpoint is seen
#: (a generation of these trials takes a fraction of a second once the kernels are compiled).
GENERATIONS = 10
GA = ("--population", "4", "--generations", str(GENERATIONS), "--trials", "1", "--duration", "60")
GA += ("--seed", "5")
GA += ("--robots", "4", "--arena", "6")
MARK = 12345.0  # written into the checkpoint's history: only a run that continued from it can report it


def _stop_at_the_first_checkpoint(args: tuple[str, ...], out: Path, checkpoint: Path) -> None:
    """``tune ARGS`` interrupted (SIGINT) as soon as it has written its checkpoint; it writes no result."""
    tune = subprocess.Popen(
        [*COMMAND, "tune", *args, "--out", str(out), "--checkpoint", str(checkpoint)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        preexec_fn=interruptible,
    )
    stop_when(tune, checkpoint.exists, signal.SIGINT, "the GA", poll_s=0.01)
    assert tune.returncode != 0 and not (out / "ga_cpfa.toml").exists()  # a stopped GA writes none


@pytest.mark.slow
def test_tune_resume_of_an_unseeded_run_goes_on_with_its_seed(tmp_path):
    from llmforage.tuning.ga import load_checkpoint

    unseeded = GA[: GA.index("--seed")] + GA[GA.index("--seed") + 2 :]
    out, checkpoint = tmp_path / "out", tmp_path / "ga.ckpt"
    _stop_at_the_first_checkpoint(unseeded, out, checkpoint)
    drawn = load_checkpoint(checkpoint)["settings"]["seed"]
    assert isinstance(drawn, int)
    llmforage("tune", *unseeded, "--out", str(out), "--checkpoint", str(checkpoint), "--resume")
    provenance = _ga_numbers(out)["provenance"]
    assert provenance["complete"] is True and len(provenance["best_fitness_by_generation"]) == GENERATIONS
    assert provenance["seed"] == drawn


@pytest.mark.slow
def test_tune_resume_continues_a_stopped_run(tmp_path):
    from llmforage.tuning.ga import load_checkpoint

    stopped, checkpoint = tmp_path / "stopped", tmp_path / "ga.ckpt"
    _stop_at_the_first_checkpoint(GA, stopped, checkpoint)
    saved = load_checkpoint(checkpoint)
    done = len(saved["history"].best)
    assert 1 <= done < GENERATIONS
    saved["history"].best[0] = MARK
    checkpoint.write_bytes(pickle.dumps(saved))

    llmforage("tune", *GA, "--out", str(stopped), "--checkpoint", str(checkpoint), "--resume")
    whole = tmp_path / "whole"
    llmforage("tune", *GA, "--out", str(whole))
    resumed, uninterrupted = _ga_numbers(stopped), _ga_numbers(whole)
    # the resumed run kept the checkpoint's history (a fresh start would have scored generation 1 anew) ...
    history = resumed["provenance"]["best_fitness_by_generation"]
    assert history[0] == MARK and len(history) == GENERATIONS and resumed["provenance"]["complete"] is True
    # ... and went on exactly as the run that was never stopped
    assert history[1:] == uninterrupted["provenance"]["best_fitness_by_generation"][1:]
    assert resumed["params"] == uninterrupted["params"]
    for key in ("best_genome_by_generation", "trial_seeds_by_generation", "mean_fitness_by_generation"):
        assert resumed["provenance"][key] == uninterrupted["provenance"][key]


def _ga_numbers(folder: Path) -> dict:
    """The tuned parameters and the GA's history, without the clock (wall time, date)."""
    document = tomllib.loads((folder / "ga_cpfa.toml").read_text())
    for clock in ("created", "wall_time_s"):
        document["provenance"].pop(clock)
    return document
