"""``run --backend openai-compatible`` against llama.cpp's own server (python -m llama_cpp.server), started
here on loopback with the shipped SmolLM2 GGUF.

That server refuses ``response_format`` of type ``json_schema`` (HTTP 500) and takes ``json_object`` with a
``schema``: the preflight must find this, say so, and the trial must then get every answer through the
grammar, with no fallback caused by the answer format (transport, parse) or by the server.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from llama_server import LlamaServer
from needs import need_module

# the dev set-up has it: skipped without it, a failure under CI (tests/needs.py)
need_module(
    "llama_cpp.server.app", "llama.cpp's server needs llama-cpp-python and the dev extra's fastapi, uvicorn"
)

pytestmark = [pytest.mark.slow, pytest.mark.embedded]


def llmforage(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "llmforage.cli", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def server():
    with LlamaServer() as running:
        yield running


def test_a_trial_through_llama_cpp_server_negotiates_json_object_with_schema(server, tmp_path):
    log = tmp_path / "decisions.jsonl"
    # The server answers one request at a time: --concurrency 1 queues calls here, where queueing is not
    # charged to a robot's budget, and a generous budget absorbs a machine shared with other tests.
    done = llmforage(
        "run", "--policy", "llm", "--backend", "openai-compatible", "--base-url", server.base_url,
        "--model", server.model, "--robots", "4", "--arena", "6", "--duration", "120", "--trials", "1",
        "--seed", "1", "--concurrency", "1", "--timeout", "120", "--decisions", str(log), "--json",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr + server.log_tail()
    llm = json.loads(done.stdout)["llm"]
    assert llm["response_format"] == "json_object+schema"
    assert llm["preflight"]["response_format"] == "json_object+schema"
    assert list(llm["preflight"]["refused_formats"]) == ["json_schema"]
    assert "HTTP 500" in llm["preflight"]["refused_formats"]["json_schema"]
    assert llm["decisions"] >= 3 and llm["calls"] == llm["decisions"]
    fallbacks = llm["fallbacks"]
    # no fallback from the format or the server; only the model's own choice could still be refused
    assert fallbacks["transport"] == fallbacks["parse"] == fallbacks["backend_error"] == 0, fallbacks
    assert fallbacks["timeout"] == 0, fallbacks
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert len(records) == llm["decisions"]
    answered = [r for r in records if r["fallback"] is None]
    assert len(answered) >= len(records) - fallbacks["not_allowed"]
    for record in answered:
        assert json.loads(record["raw_answer"], strict=False)["action"] == record["action"]


def test_asking_llama_cpp_server_for_json_schema_fails_before_any_trial(server, tmp_path):
    log = tmp_path / "decisions.jsonl"
    done = llmforage(
        "run", "--policy", "llm", "--backend", "openai-compatible", "--base-url", server.base_url,
        "--model", server.model, "--response-format", "json_schema", "--duration", "60", "--trials", "1",
        "--decisions", str(log),
    )  # fmt: skip
    assert done.returncode == 3, done.stderr
    assert "refused every structured-output mode" in done.stderr and "json_schema: HTTP 500" in done.stderr
    assert not log.exists() and done.stdout == ""
