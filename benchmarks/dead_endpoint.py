"""How fast a dead, wrong or non-LLM endpoint is reported: wall seconds from starting ``llmforage run``,
``sweep`` and ``probe`` to their exit, per endpoint, with the exit code and the first line of the error.

Endpoints: a closed loopback port, an HTTP server that answers 404, one that answers an HTML page (200),
and ``not a url``.  Each command is a fresh process (its import time included, as a user sees it).  Prints
one JSON object.

    .venv/bin/python benchmarks/dead_endpoint.py
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from llm_server import LLM_EXPERIMENT, NonLLMServer, closed_port_url


def command(kind: str, url: str, folder: Path) -> list[str]:
    llmforage = [sys.executable, "-m", "llmforage.cli"]
    if kind == "run":
        return [*llmforage, "run", "--policy", "llm", "--backend", "openai-compatible", "--model", "m",
                "--base-url", url, "--trials", "1", "--duration", "60"]  # fmt: skip
    if kind == "probe":
        return [*llmforage, "probe", "--backend", "openai-compatible", "--model", "m", "--base-url", url]
    experiment = folder / "exp.toml"
    experiment.write_text(LLM_EXPERIMENT.format(url=url))
    return [*llmforage, "sweep", str(experiment), "--store", str(folder / "s.sqlite"), "--executor", "inline"]


def main() -> None:
    rows = []
    with NonLLMServer("404") as not_found, NonLLMServer("html") as html, tempfile.TemporaryDirectory() as tmp:
        endpoints = {
            "closed port": closed_port_url(),
            "HTTP 404 server": not_found.base_url,
            "HTML page server": html.base_url,
            "not a url": "not a url",
        }
        for name, url in endpoints.items():
            for kind in ("run", "sweep", "probe"):
                started = time.perf_counter()
                done = subprocess.run(
                    command(kind, url, Path(tmp)), capture_output=True, text=True, timeout=300
                )
                rows.append(
                    {
                        "endpoint": name,
                        "command": kind,
                        "exit_code": done.returncode,
                        "wall_s": round(time.perf_counter() - started, 2),
                        "error": " ".join(done.stderr.split())[:160],
                    }
                )
    started = time.perf_counter()  # what any command costs before it does anything
    subprocess.run([sys.executable, "-m", "llmforage.cli", "version"], capture_output=True, check=True)
    startup = round(time.perf_counter() - started, 2)
    print(json.dumps({"startup_s_of_llmforage_version": startup, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
