"""LLM answers are paid for once: a sweep killed in the middle of an LLM task keeps the answers it got (the
task's journal), and the resumed sweep replays them from the store's cache instead of asking the server
again (real SDK over real sockets to the loopback OpenAI-compatible test server)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter

import pytest

from llm_server import LoopbackLLMServer, default_answer
from llmforage.config.experiment import parse_experiment
from llmforage.experiments.executors import make_executor
from llmforage.experiments.store import ResultsStore
from llmforage.experiments.sweep import run_sweep

EXPERIMENT = """
[experiment]
name = "llmcache"
trials = 2
duration = 300.0
base_seed = 3
batch = 2

[grid]
robots = [4]
arenas = [6.0]
distributions = ["powerlaw"]

[[policies]]
name = "LLM"
kind = "llm"
backend = "openai-compatible"
model = "loopback-model"
base_url = "{url}"
latency = "fixed:6.6"
timeout = 10.0
"""


def _slow_answer(observation):
    time.sleep(0.08)
    return default_answer(observation)


def _asked(server) -> Counter:
    return Counter((json.dumps(r["body"].get("messages")), r["body"].get("seed")) for r in server.requests)


def _compared(store):
    with ResultsStore.open_existing(store) as s:
        return [(r["seed"], r["deposited"], tuple(r["deposit_times"])) for r in s.trial_rows()]


@pytest.mark.slow
def test_a_killed_llm_sweep_resumes_without_asking_twice(tmp_path, monkeypatch):
    with LoopbackLLMServer(answer=_slow_answer, max_seconds=300) as server:
        exp = tmp_path / "exp.toml"
        exp.write_text(EXPERIMENT.format(url=server.base_url))
        store = tmp_path / "s.sqlite"
        cmd = [sys.executable, "-m", "llmforage.cli", "sweep", str(exp), "--store", str(store)]
        env = {**os.environ, "OPENAI_API_KEY": "test-key"}
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        proc = subprocess.Popen(cmd, start_new_session=True, env=env, **quiet)
        journal = tmp_path / "s.sqlite.journal"

        def journaled() -> int:
            return sum(len(p.read_text().splitlines()) for p in journal.glob("*.jsonl"))

        # killed once it has asked 15 questions and journaled 10 answers (several are in flight at once)
        deadline = time.time() + 60
        while (len(server.requests) < 15 or journaled() < 10) and time.time() < deadline:
            if proc.poll() is not None:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the sweep ended before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        asked_before = len(server.requests)
        assert asked_before >= 15
        with ResultsStore.open_existing(store) as s:
            assert s.trial_rows() == []  # the task was in flight: nothing of it was committed ...
        stored = journaled()
        assert stored >= 10  # ... but the answers it had got were journaled
        in_flight = asked_before - stored  # asked, but killed before the answer arrived
        before = _asked(server)
        final = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
        assert final.returncode == 0, final.stderr
        after = _asked(server) - before
        assert len(server.requests) > asked_before
        # Asked again: only questions whose answer never arrived; none of the stored answers.
        assert sum(1 for q in after if q in before) <= in_flight
        with ResultsStore.open_existing(store) as s:
            rows = s.trial_rows()
            metrics = s.llm_metrics()
            decisions = s.decisions()
        assert len(rows) == 2
        cached = [d for d in decisions if d["cached"]]
        assert len(cached) == stored and metrics[0]["metrics"]["cached_answers"] == stored
        assert metrics[0]["metrics"]["calls"] == len(decisions) - len(cached)
        # and the numbers are those of a run that was never interrupted
        fresh = tmp_path / "fresh.sqlite"
        loaded = parse_experiment(EXPERIMENT.format(url=server.base_url), "exp.toml", str(tmp_path))
        monkeypatch.setenv("OPENAI_API_KEY", "test-key")
        run_sweep(loaded, fresh, make_executor("inline"))
        assert _compared(fresh) == _compared(store)
