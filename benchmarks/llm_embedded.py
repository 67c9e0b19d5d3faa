"""Embedded-model decision throughput: decisions per second with SmolLM2-135M on this machine's cores.

LLM-Foraging with the default offline model runs every decision through llama.cpp on the CPU, so its
throughput bounds how fast an LLM trial can go. Every path is measured through the whole policy
(observation -> prompt -> dispatcher -> model -> validation -> record), on the same mix of the three events,
old and new side by side in one run:

``v1-logits``     the paper's JSON prompt, each allowed action's tokens scored after ``{"action": "``
                  (the embedded default before the compact prompt);
``v1-grammar``    the paper's JSON prompt, JSON-schema-constrained generation (as an API model answers);
``v2-compact``    the compact prompt, one forward pass scoring the option letters (the default now);
``v2-feasible``   the same with the ``feasible`` whitelist (the demo's setting).

The first call of each path evaluates the system prompt once and is reported separately; later calls keep
the longest prefix their prompt shares with the cache. Prints one JSON object.

    .venv/bin/python benchmarks/llm_embedded.py [--decisions 24] [--paths v1-logits v2-compact]
        [--instances 1] [--threads 1 2]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import Event
from llmforage.llm.embedded import EmbeddedBackend
from llmforage.policies.llm import LLMPolicy


def mixed_batch(n: int, step: int):
    rng = np.random.default_rng(step)
    events = list(Event)
    rows = [
        {
            "robot": i,
            "event": events[i % 3],
            "time": 100.0 * (step + 1) + i,
            "x": float(rng.uniform(-3, 3)),
            "y": float(rng.uniform(-3, 3)),
            "density": int(rng.integers(0, 9)),
            "pheromone_count": int(rng.integers(0, 6)),
            "search_elapsed": float(rng.uniform(60, 600)),
            "has_site": bool(rng.integers(0, 2)),
        }
        for i in range(n)
    ]
    return synthetic_batch(rows, uniforms=rng.uniform(size=(n, 3)))


#: path -> (answer mode, prompt version, whitelist)
PATHS = {
    "v1-logits": ("logits", "v1", "paper"),
    "v1-grammar": ("grammar", "v1", "paper"),
    "v2-compact": ("logits", "v2-compact", "paper"),
    "v2-feasible": ("logits", "v2-compact", "feasible"),
}


def measure(path: str, decisions: int, instances: int, threads: int | None) -> dict:
    mode, version, whitelist = PATHS[path]
    started = time.perf_counter()
    backend = EmbeddedBackend(mode=mode, instances=instances, n_threads=threads)
    load_s = time.perf_counter() - started
    policy = LLMPolicy(backend, timeout=120.0, prompt_version=version, whitelist=whitelist, probe=False)
    with policy:
        t0 = time.perf_counter()
        policy.decide(mixed_batch(1, step=0))  # evaluates the system prefix once
        first_call_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        policy.decide(mixed_batch(decisions, step=1))
        wall = time.perf_counter() - t0
        records = policy.records[1:]
        metrics = policy.metrics()
    backend.close()
    latencies = np.array([r.latency_s for r in records])
    return {
        "path": path,
        "mode": mode,
        "prompt_version": version,
        "whitelist": whitelist,
        "instances": instances,
        "n_threads": backend.n_threads,
        "decisions": decisions,
        "decisions_per_s": decisions / wall,
        "wall_s": wall,
        "latency_mean_s": float(latencies.mean()),
        "latency_p50_s": float(np.percentile(latencies, 50)),
        "latency_p95_s": float(np.percentile(latencies, 95)),
        "tokens_in_mean": float(np.mean([r.tokens_in for r in records])),
        "tokens_out_mean": float(np.mean([r.tokens_out for r in records])),
        "fallbacks": metrics["fallbacks"],
        "infeasible": metrics["infeasible"],
        "actions": {a: sum(r.action == a for r in records) for a in sorted({r.action for r in records})},
        "model_load_s": load_s,
        "first_call_s": first_call_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=24)
    parser.add_argument("--paths", nargs="+", default=list(PATHS), choices=list(PATHS))
    parser.add_argument("--instances", type=int, default=1, help="model instances = concurrent calls")
    parser.add_argument("--threads", type=int, nargs="+", default=[0], help="llama.cpp threads (0: default)")
    args = parser.parse_args()
    cases = [
        measure(path, args.decisions, args.instances, threads or None)
        for path in args.paths
        for threads in args.threads
    ]
    report = {
        "benchmark": "llm_embedded",
        "cpu_count": os.cpu_count(),
        "load_average_1min_before": os.getloadavg()[0],
        "cases": cases,
        "decisions_per_s": {f"{c['path']}@{c['n_threads']}": round(c["decisions_per_s"], 2) for c in cases},
    }
    report["load_average_1min_after"] = os.getloadavg()[0]
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
