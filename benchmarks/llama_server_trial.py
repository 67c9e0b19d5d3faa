"""LLM-Foraging through llama.cpp's own OpenAI-compatible server: one trial of 4 robots, 300 s.

Starts ``python -m llama_cpp.server`` on loopback with the shipped SmolLM2-135M GGUF (tests/llama_server.py),
runs ``llmforage run --policy llm --backend openai-compatible`` against it (response format ``auto``:
negotiated in the preflight; one call at a time, as that server answers them; a 120 s budget for a
machine shared with other work), and prints one JSON object: the negotiated mode and what was refused,
calls, fallbacks by reason, latency, deposits, and the wall times of the server's start and of the run.

    .venv/bin/python benchmarks/llama_server_trial.py [--duration 300] [--robots 4] [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from llama_server import LlamaServer


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=300.0)
    parser.add_argument("--robots", type=int, default=4)
    parser.add_argument("--threads", type=int, default=1, help="llama.cpp threads of the server")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    started = time.perf_counter()
    with LlamaServer(n_threads=args.threads) as server:
        ready = time.perf_counter() - started
        command = [
            sys.executable, "-m", "llmforage.cli", "run", "--policy", "llm", "--backend", "openai-compatible",
            "--base-url", server.base_url, "--model", server.model, "--robots", str(args.robots),
            "--arena", "6", "--duration", f"{args.duration:g}", "--trials", "1", "--seed", str(args.seed),
            "--concurrency", "1", "--timeout", "120", "--json",
        ]  # fmt: skip
        began = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        wall = time.perf_counter() - began
    if done.returncode != 0:
        raise SystemExit(f"run failed ({done.returncode}): {done.stderr}")
    result = json.loads(done.stdout)
    llm = result["llm"]
    print(
        json.dumps(
            {
                "trial": f"{args.robots} robots, {args.duration:g} s, {result['label']}, seed {args.seed}",
                "server_threads": args.threads,
                "response_format": llm["response_format"],
                "refused_formats": llm["preflight"]["refused_formats"],
                "preflight_s": llm["preflight"]["latency_s"],
                "calls": llm["calls"],
                "decisions": llm["decisions"],
                "fallbacks": llm["fallbacks"],
                "latency_mean_s": round(llm["latency_mean_s"], 2),
                "latency_p95_s": round(llm["latency_p95_s"], 2),
                "tokens_in": llm["tokens_in"],
                "tokens_out": llm["tokens_out"],
                "deposited": result["trials"][0]["deposited"],
                "server_start_s": round(ready, 1),
                "run_wall_s": round(wall, 1),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
