"""LLM-Foraging with four nests end to end (docs/mpfa.md, "Which nest a robot serves"; docs/llm-foraging.md,
"Prompt"): ``run --policy llm --config`` of a four-nest arena, through an OpenAI-compatible server on
loopback (the v1 JSON prompt), through the real embedded model (the compact prompt) and through llama.cpp's
own server with the same model (the v1 prompt, answers generated under its grammar).  Decisions are
asked at several nests, each names the nest its robot serves, and the deposits are credited to several."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from llama_server import LlamaServer
from llm_server import LoopbackLLMServer
from llmforage.cli import app
from llmforage.decisions import NEST_SYSTEM_PROMPTS
from needs import need_module

#: the simple four-nest configuration: turtlebot3, 10 m arena, a nest in each quadrant
NESTS_TOML = """\
[arena]
size = 10.0

[resources]
count = 256

[trial]
robots = 8
duration = {duration}

[nests]
count = 4
layout = "quadrants"
"""
QUADRANTS = [(2.5, 2.5), (2.5, -2.5), (-2.5, 2.5), (-2.5, -2.5)]


def nests_config(tmp_path: Path, duration: float) -> Path:
    path = tmp_path / "nests.toml"
    path.write_text(NESTS_TOML.format(duration=duration))
    return path


def check_four_nest_run(data: dict, log: Path) -> list[dict]:
    """What every four-nest LLM run must show: each decision names the nest its robot serves, several
    nests were served, and the deposits went to several nests.  Returns the decision records."""
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert len(records) == data["llm"]["decisions"] > 0
    served = {r["nest"] for r in records}
    assert served <= {0, 1, 2, 3} and len(served) >= 2, served
    (trial,) = data["trials"]
    by_nest = trial["nest"]["deposits_by_nest"]
    assert len(by_nest) == 4 and sum(by_nest) == trial["deposited"]
    assert sum(1 for d in by_nest if d > 0) >= 2, by_nest
    assert trial["nest"]["nest_positions"] == [list(p) for p in QUADRANTS]
    return records


def test_a_four_nest_run_through_an_openai_compatible_server_names_the_served_nest(tmp_path):
    log = tmp_path / "decisions.jsonl"
    with LoopbackLLMServer(max_seconds=300) as server:
        res = CliRunner().invoke(
            app,
            [
                "run", "--config", str(nests_config(tmp_path, 240.0)), "--policy", "llm",
                "--backend", "openai-compatible", "--model", "m", "--base-url", server.base_url,
                "--trials", "1", "--seed", "3", "--decisions", str(log), "--json",
            ],
            catch_exceptions=False,
        )  # fmt: skip
        requests = list(server.requests)
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["llm"]["prompt_version"] == "v1" and data["llm"]["fallbacks_total"] == 0
    records = check_four_nest_run(data, log)
    # every decision went over the wire with its nest, and the system turn said what serving a nest means
    # (the preflight and the probe ask one-nest questions of their own)
    asked = [r["body"]["messages"] for r in requests]
    with_nest = [m[0]["content"] for m in asked if '"nest": {"index": ' in m[-1]["content"]]
    assert len(with_nest) == len(records) and set(with_nest) == {NEST_SYSTEM_PROMPTS["v1"]}
    # ... and each decision's state named its robot's nest, measured from it
    for record in records:
        nest = json.loads(record["prompt"])["nest"]
        assert nest["index"] == record["nest"] and nest["count"] == 4
        assert (nest["position"]["x"], nest["position"]["y"]) == QUADRANTS[record["nest"]]
        if record["event"] != "SEARCH_STARVATION_DECISION":
            assert nest["distance"] < 1.0  # asked on arrival at the served nest


@pytest.mark.slow
@pytest.mark.embedded
def test_a_four_nest_run_with_the_embedded_model_decides_at_several_nests(tmp_path):
    need_module("llama_cpp", "llama-cpp-python is not installed (make test builds it; see the Makefile)")
    log = tmp_path / "decisions.jsonl"
    command = [
        sys.executable, "-m", "llmforage.cli", "run", "--config", str(nests_config(tmp_path, 180.0)),
        "--policy", "llm", "--trials", "1", "--seed", "3", "--timeout", "120", "--decisions", str(log),
        "--json",
    ]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    llm = data["llm"]
    assert llm["backend"] == "embedded" and llm["prompt_version"] == "v2-compact"
    assert llm["fallbacks_total"] == 0, llm["fallbacks"]
    records = check_four_nest_run(data, log)
    for record in records:
        assert record["prompt"].startswith(f"You serve nest {record['nest']} of 4, at (")
        assert record["prompt"].endswith("Answer:")


@pytest.mark.slow
@pytest.mark.embedded
def test_a_four_nest_run_through_llama_cpp_server_names_the_served_nest(tmp_path):
    need_module("llama_cpp.server.app", "llama.cpp's server needs llama-cpp-python and the dev extra")
    log = tmp_path / "decisions.jsonl"
    with LlamaServer() as server:
        # one request at a time (tests/test_llama_cpp_server.py): queued here, not charged to a robot
        command = [
            sys.executable, "-m", "llmforage.cli", "run", "--config", str(nests_config(tmp_path, 120.0)),
            "--policy", "llm", "--backend", "openai-compatible", "--base-url", server.base_url,
            "--model", server.model, "--trials", "1", "--seed", "3", "--concurrency", "1",
            "--timeout", "120", "--decisions", str(log), "--json",
        ]  # fmt: skip
        done = subprocess.run(command, capture_output=True, text=True, timeout=1200)
        assert done.returncode == 0, done.stderr + server.log_tail()
    data = json.loads(done.stdout)
    fallbacks = data["llm"]["fallbacks"]
    assert fallbacks["transport"] == fallbacks["parse"] == fallbacks["backend_error"] == 0, fallbacks
    assert fallbacks["timeout"] == 0, fallbacks
    for record in check_four_nest_run(data, log):
        assert json.loads(record["prompt"])["nest"]["index"] == record["nest"]
        if record["fallback"] is None:
            assert json.loads(record["raw_answer"], strict=False)["action"] == record["action"]
