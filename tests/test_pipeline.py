"""LLM decisions are pipelined and batch-independent (issue "LLM runtime you can trust", items 1-3).

With a fixed latency the simulation keeps advancing every robot and trial while calls are in flight and
waits only when a robot's release time comes before its answer; the results are those of the blocking
loop.  A trial asks the same questions, gets the same answers and deposits the same alone as inside a
batch, at any position.
"""

from __future__ import annotations

import asyncio
import json
import time

import numpy as np
import pytest

from llm_server import LoopbackLLMServer, default_answer
from llmforage.config import merge, paper_cell
from llmforage.engine.sim import Simulation
from llmforage.experiments.runner import prepare_config
from llmforage.llm.base import LLMRequest
from llmforage.llm.scripted import ScriptedBackend
from llmforage.policies.llm import LLMPolicy

CELL = paper_cell(4, 6.0, "powerlaw", duration=240.0)


def deterministic(delay: float = 0.0, gate=None) -> ScriptedBackend:
    """In-process model: the loopback server's scripted answer for the robot's observation, after ``delay``
    seconds and once ``gate(request)`` lets it go."""
    return ScriptedBackend(
        lambda request: (default_answer(json.loads(request.user)), "scripted"),
        name="deterministic",
        model="scripted",
        tokens=(10, 5),
        delay=delay,
        gate=gate,
    )


class Blocking:
    """The same policy without ``submit``: the engine waits for every batch's answers."""

    def __init__(self, policy: LLMPolicy) -> None:
        self.policy = policy
        self.name = policy.name
        self.uses_starvation = policy.uses_starvation

    def decide(self, batch):
        return self.policy.decide(batch)


def _run(configs, seeds, policy):
    configs = [prepare_config(c, policy) for c in configs]
    sim = Simulation(configs, seeds, log_events=True)
    sim.run(policy)
    return sim


def _decisions(records, seed):
    return sorted(
        (r.decision_index, r.robot, r.sim_time, r.event, r.prompt, r.action, r.wait_s)
        for r in records
        if r.seed == seed
    )


def test_pipelined_results_are_the_blocking_results():
    seeds = [5, 6, 7]
    with LLMPolicy(deterministic(delay=0.002), latency="fixed:6.6") as piped:
        sim_p = _run([CELL] * 3, seeds, piped)
        records_p = list(piped.records)
    with LLMPolicy(deterministic(delay=0.002), latency="fixed:6.6") as inner:
        sim_b = _run([CELL] * 3, seeds, Blocking(inner))
        records_b = list(inner.records)
    assert len(records_p) > 30
    for seed in seeds:
        assert _decisions(records_p, seed) == _decisions(records_b, seed)
    for a, b in zip(sim_p.results(), sim_b.results(), strict=True):
        assert a.as_dict() == b.as_dict()
    np.testing.assert_array_equal(sim_p.robots["x"], sim_b.robots["x"])
    ev_p = [sim_p.ev[b, : sim_p.ev_n[b]] for b in range(3)]
    ev_b = [sim_b.ev[b, : sim_b.ev_n[b]] for b in range(3)]
    for a, b in zip(ev_p, ev_b, strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_simulation_moves_on_while_answers_are_in_flight():
    # Every answer is held back until the simulation has moved 3 s past the question: a blocking loop
    # could never release it (it stops at the question); the pipeline reaches it before the 6.6 s
    # release time needs the answer.
    holder: dict = {}
    seen: list[float] = []
    duration = 200.0

    async def gate(request: LLMRequest) -> None:
        asked = json.loads(request.user)["sim_time_sec"]
        if asked > duration - 7.0:
            return  # the trial ends before this answer could be needed
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            now = float(holder["sim"].times[0])
            if now >= asked + 3.0:
                seen.append(now - asked)
                return
            await asyncio.sleep(0.001)
        raise AssertionError("the simulation did not move on while an answer was out")

    with LLMPolicy(deterministic(gate=gate), latency="fixed:6.6", timeout=60.0) as policy:
        config = prepare_config(merge(CELL, trial={"duration": duration}), policy)
        sim = Simulation(config, [1])
        holder["sim"] = sim
        sim.run(policy)
        records = policy.records
    early = [r for r in records if r.sim_time <= duration - 7.0]
    assert len(early) > 5 and len(seen) == len(early)
    assert all(r.fallback is None for r in records)
    assert min(seen) >= 3.0


@pytest.mark.parametrize("position", [0, 2])
def test_a_trial_is_the_same_alone_and_inside_a_batch(position):
    # Against the real SDK and sockets (loopback server, deterministic answers).
    target_seed, others = 11, [21, 22]
    with LoopbackLLMServer() as server:
        from llmforage.llm.openai_chat import OpenAICompatibleBackend

        def policy():
            return LLMPolicy(OpenAICompatibleBackend("m", base_url=server.base_url), latency="fixed:6.6")

        with policy() as alone:
            sim_alone = _run([CELL], [target_seed], alone)
            records_alone = list(alone.records)
        seeds = [*others[:position], target_seed, *others[position:]]
        with policy() as batched:
            sim_batch = _run([CELL] * 3, seeds, batched)
            records_batch = list(batched.records)
    assert len(records_alone) >= 8
    assert _decisions(records_batch, target_seed) == _decisions(records_alone, target_seed)
    assert {r.robot_id for r in records_alone} <= {f"tb0_{i}" for i in range(4)}
    result_alone = sim_alone.results()[0].as_dict()
    result_batch = sim_batch.results()[position].as_dict()
    assert result_batch == result_alone
