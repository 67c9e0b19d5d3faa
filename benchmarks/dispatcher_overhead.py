"""Per-decision overhead of the LLM policy and its dispatcher (goal: < 1 ms per decision at concurrency 64).

What LLM-Foraging adds around a model call -- observation, prompt, schema, dispatch, validation, fallback,
record, metrics -- must be negligible next to the call itself. Three cases over ``--decisions`` decisions
(default 2000) in batches of ``--batch`` (default 100), concurrency 64:

``policy_instant``  the whole ``LLMPolicy.decide`` with an in-process client that answers at once: this is
                    the overhead of the policy plus the dispatcher alone;
``dispatch_only``   ``Dispatcher.run`` on prebuilt requests with the same client (the dispatcher's share);
``policy_http``     the whole policy through the real ``openai`` SDK (openai-compatible backend) to the
                    loopback test server in another process: overhead plus SDK plus local HTTP.

Prints one JSON object with milliseconds per decision.

    .venv/bin/python benchmarks/dispatcher_overhead.py [--decisions 2000] [--batch 100] [--concurrency 64]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
from pathlib import Path

from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import Event
from llmforage.llm.base import Backend, ClientBase, LLMReply, LLMRequest
from llmforage.llm.dispatch import Dispatcher
from llmforage.policies.llm import LLMPolicy

TESTS = Path(__file__).resolve().parents[1] / "tests"


class InstantBackend(Backend):
    """Every robot's client answers its first allowed action immediately (no I/O, no model)."""

    name = "instant"
    model = "instant"

    def __call__(self, robot_id: str) -> ClientBase:
        class InstantClient(ClientBase):
            async def acomplete(self, request: LLMRequest) -> LLMReply:
                return LLMReply(json.dumps({"action": request.allowed[0], "rationale": ""}), 0, 0, 0.0)

        return InstantClient(robot_id)


def batches(total: int, size: int, trials: int = 10) -> list:
    """Decision batches of ``size`` rows from ``trials`` trials' robots, all three events."""
    events = list(Event)
    out = []
    for step in range(total // size):
        rows = [
            {
                "trial": i % trials,
                "robot": i // trials,
                "time": 10.0 * (step + 1),
                "event": events[(i + step) % 3],
            }
            for i in range(size)
        ]
        out.append(synthetic_batch(rows))
    return out


def time_policy(policy: LLMPolicy, work: list) -> float:
    policy.decide(work[0])  # warm-up: clients made, loop started
    started = time.perf_counter()
    for batch in work[1:]:
        policy.decide(batch)
    return (time.perf_counter() - started) / sum(len(b) for b in work[1:])


def serve(queue, stop) -> None:
    sys.path.insert(0, str(TESTS))
    from llm_server import LoopbackLLMServer

    with LoopbackLLMServer(max_requests=10**7, max_seconds=3600) as server:
        queue.put(server.base_url)
        stop.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=2000)
    parser.add_argument("--batch", type=int, default=100)
    parser.add_argument("--concurrency", type=int, default=64)
    args = parser.parse_args()
    work = batches(args.decisions + args.batch, args.batch)  # one extra batch for warm-up
    report: dict = {
        "benchmark": "dispatcher_overhead",
        "decisions": args.decisions,
        "batch": args.batch,
        "concurrency": args.concurrency,
        "cpu_count": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
    }

    with LLMPolicy(InstantBackend(), concurrency=args.concurrency, latency="none") as policy:
        report["policy_instant_ms_per_decision"] = 1e3 * time_policy(policy, work)

    backend = InstantBackend()
    clients = [backend(f"tb{i % 10}_{i // 10}") for i in range(args.batch)]
    request = LLMRequest("system", "{}", ("FOLLOW_PHEROMONE",), {}, "s", seed=0, timeout=30.0)
    jobs = list(zip(clients, [request] * args.batch, strict=True))
    dispatcher = Dispatcher(concurrency=args.concurrency)
    dispatcher.run(jobs)
    started = time.perf_counter()
    for _ in range(args.decisions // args.batch):
        dispatcher.run(jobs)
    report["dispatch_only_ms_per_decision"] = 1e3 * (time.perf_counter() - started) / args.decisions
    dispatcher.close()

    try:
        from llmforage.llm.openai_chat import OpenAICompatibleBackend
    except ImportError:
        report["policy_http_ms_per_decision"] = None
    else:
        context = multiprocessing.get_context("spawn")
        queue, stop = context.Queue(), context.Event()
        server = context.Process(target=serve, args=(queue, stop), daemon=True)
        server.start()
        try:
            base_url = queue.get(timeout=60)
            http_backend = OpenAICompatibleBackend("loopback-model", base_url=base_url)
            with LLMPolicy(http_backend, concurrency=args.concurrency, timeout=30.0) as policy:
                report["policy_http_ms_per_decision"] = 1e3 * time_policy(policy, work)
                report["policy_http_fallbacks"] = policy.metrics()["fallbacks_total"]
        finally:
            stop.set()
            server.join(timeout=10)
    report["goal_ms_per_decision"] = 1.0
    report["meets_goal"] = bool(report["policy_instant_ms_per_decision"] < 1.0)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
