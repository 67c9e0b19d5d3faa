"""Pipelined against blocking LLM decisions: the wall time of the same run both ways, from one run.

4 trials x 6 robots x 600 s (the paper's training arena) against the loopback OpenAI-compatible test server
answering every call after 1.0 s, the real SDK over real sockets, latency fixed:6.6, concurrency 64.  The
blocking loop waits for every batch's answers before simulated time moves on; the pipelined loop goes on
and waits only where a robot's release time comes first.  The ideal is calls x 1.0 s / concurrency (all
calls overlapping perfectly).  Both runs must give the same deposits.  Prints one JSON object.

    .venv/bin/python benchmarks/llm_pipeline.py [--delay 1.0] [--duration 600]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from llm_server import LoopbackLLMServer, default_answer
from llmforage.config import merge, paper_cell
from llmforage.engine.sim import Simulation
from llmforage.experiments.runner import prepare_config
from llmforage.llm.openai_chat import OpenAICompatibleBackend
from llmforage.policies.llm import LLMPolicy


class Blocking:
    """The policy without ``submit``: the engine blocks on every batch."""

    def __init__(self, policy: LLMPolicy) -> None:
        self.policy, self.name, self.uses_starvation = policy, policy.name, policy.uses_starvation

    def decide(self, batch):
        return self.policy.decide(batch)


def run(server, pipelined: bool, duration: float, concurrency: int) -> dict:
    backend = OpenAICompatibleBackend("loopback-model", base_url=server.base_url)
    with LLMPolicy(backend, latency="fixed:6.6", concurrency=concurrency, timeout=30.0) as policy:
        cfg = prepare_config(merge(paper_cell(6, 8.0, "powerlaw"), trial={"duration": duration}), policy)
        sim = Simulation([cfg] * 4, [1, 2, 3, 4])
        started = time.perf_counter()
        sim.run(policy if pipelined else Blocking(policy))
        wall = time.perf_counter() - started
        metrics = policy.metrics()
    return {
        "wall_s": wall,
        "calls": metrics["calls"],
        "fallbacks": metrics["fallbacks_total"],
        "deposited": [r.deposited for r in sim.results()],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--delay", type=float, default=1.0, help="seconds the server takes per answer")
    parser.add_argument("--duration", type=float, default=600.0)
    parser.add_argument("--concurrency", type=int, default=64)
    args = parser.parse_args()

    def slow(observation):
        time.sleep(args.delay)
        return default_answer(observation)

    with LoopbackLLMServer(answer=slow, max_seconds=3600, max_requests=100_000) as server:
        blocking = run(server, False, args.duration, args.concurrency)
        pipelined = run(server, True, args.duration, args.concurrency)
    ideal = pipelined["calls"] * args.delay / args.concurrency
    print(
        json.dumps(
            {
                "benchmark": "llm_pipeline",
                "server_delay_s": args.delay,
                "trials": 4,
                "robots": 6,
                "duration_s": args.duration,
                "latency_model": "fixed:6.6",
                "concurrency": args.concurrency,
                "blocking": blocking,
                "pipelined": pipelined,
                "ideal_wall_s": ideal,
                "speedup": blocking["wall_s"] / pipelined["wall_s"],
                "same_deposits": blocking["deposited"] == pipelined["deposited"],
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
