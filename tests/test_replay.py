"""ReplayPolicy: a recorded decision log answers a run again, exactly, or fails loudly."""

from __future__ import annotations

import numpy as np
import pytest

from llm_server import FaultPlan, LoopbackLLMServer
from llmforage.decisions import load_decision_log, save_decision_log
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import Event
from llmforage.policies.llm import LLMPolicy
from llmforage.policies.replay import ReplayMismatchError, ReplayPolicy


def recorded_policy(server: LoopbackLLMServer, **options) -> LLMPolicy:
    from llmforage.llm.openai_chat import OpenAICompatibleBackend

    backend = OpenAICompatibleBackend("loopback-model", base_url=server.base_url)
    return LLMPolicy(backend, timeout=5.0, **options)


def batches() -> list:
    """Three steps of a two-trial run, robots asking at different events and times."""
    events = list(Event)
    return [
        synthetic_batch(
            [
                {
                    "trial": t,
                    "robot": r + 3 * t,  # distinct names across the two trials, for the fault plan
                    "seeds": 10 + t,
                    "time": 20.0 * step + r,
                    "event": events[(r + step) % 3],
                    "search_elapsed": 60.0 + 40 * step,
                    "pheromone_count": step,
                }
                for t in range(2)
                for r in range(3)
            ],
            uniforms=np.random.default_rng(step).uniform(size=(6, 3)),
        )
        for step in range(3)
    ]


def assert_same_actions(a, b):
    np.testing.assert_array_equal(a.action, b.action)
    np.testing.assert_array_equal(a.pheromone, b.pheromone)
    np.testing.assert_array_equal(a.latency, b.latency)


def test_replay_repeats_every_answer_latency_included(tmp_path):
    plan = FaultPlan(by_robot={"tb0_1": ["http500", "good", "malformed"], "tb0_5": "not_allowed"})
    with LoopbackLLMServer(plan) as server, recorded_policy(server) as policy:
        recorded = [policy.decide(batch) for batch in batches()]
        records = policy.records
    assert {r.fallback for r in records} >= {"transport", "parse", "not_allowed", None}

    path = tmp_path / "decisions.jsonl"
    save_decision_log(records, path)
    for replay in (ReplayPolicy(path), ReplayPolicy(load_decision_log(path)), ReplayPolicy(records)):
        assert len(replay) == len(records)
        for batch, original in zip(batches(), recorded, strict=True):
            assert_same_actions(replay.decide(batch), original)
        assert replay.replayed == records


def test_replay_is_independent_of_batching():
    with LoopbackLLMServer() as server, recorded_policy(server, latency="fixed:6.6") as policy:
        recorded = [policy.decide(batch) for batch in batches()]
    replay = ReplayPolicy(policy.records)
    for batch, original in zip(batches(), recorded, strict=True):
        # Row by row, in reverse: keys are (seed, robot, decision index), not batch positions.
        for row in reversed(range(len(batch))):
            mask = np.zeros(len(batch), dtype=bool)
            mask[row] = True
            one = replay.decide(batch.select(mask))
            assert one.action[0] == original.action[row] and one.latency[0] == 6.6


def test_replay_fails_loudly_when_the_run_diverges():
    with LoopbackLLMServer() as server, recorded_policy(server) as policy:
        policy.decide(synthetic_batch([{"robot": 0, "seeds": 1, "time": 5.0}]))
    records = policy.records

    with pytest.raises(ReplayMismatchError, match="no decision 1 of robot 0"):
        replay = ReplayPolicy(records)
        replay.decide(synthetic_batch([{"robot": 0, "seeds": 1, "time": 5.0}]))
        replay.decide(synthetic_batch([{"robot": 0, "seeds": 1, "time": 6.0}]))
    with pytest.raises(ReplayMismatchError, match="seed 2"):
        ReplayPolicy(records).decide(synthetic_batch([{"robot": 0, "seeds": 2, "time": 5.0}]))
    with pytest.raises(ReplayMismatchError, match="the log holds POST_DEPOSIT_DECISION"):
        ReplayPolicy(records).decide(
            synthetic_batch(
                [{"robot": 0, "seeds": 1, "time": 5.0, "event": Event.SEARCH_STARVATION_DECISION}]
            )
        )
    with pytest.raises(ReplayMismatchError, match=r"t = 5.5"):
        ReplayPolicy(records).decide(synthetic_batch([{"robot": 0, "seeds": 1, "time": 5.5}]))
    ReplayPolicy(records, time_tolerance=None).decide(
        synthetic_batch([{"robot": 0, "seeds": 1, "time": 5.5}])
    )


def test_two_trials_with_one_seed_are_told_apart_by_trial():
    rows = [{"trial": t, "robot": 0, "seeds": 3, "density": 1 + 7 * t} for t in range(2)]
    with LoopbackLLMServer() as server, recorded_policy(server) as policy:
        original = policy.decide(synthetic_batch(rows))
    assert original.action[0] != original.action[1]  # the loopback answers by density
    assert_same_actions(ReplayPolicy(policy.records).decide(synthetic_batch(rows)), original)
    with pytest.raises(ReplayMismatchError, match="recorded in trials"):
        ReplayPolicy(policy.records).decide(synthetic_batch([{"trial": 5, "robot": 0, "seeds": 3}]))


# -- end to end with the engine ----------------------------------------------------------------------------
def record_and_replay_run(policy: LLMPolicy, tmp_path, trials: int = 2, duration: float = 240.0):
    """Run a short LLM-Foraging configuration, save its decision log, replay it; both runs' results.

    The helper for any end-to-end replay check: ``(recorded_results, replayed_results, records)``.
    """
    from llmforage.config import paper_cell
    from llmforage.experiments.runner import run_trials

    cfg = paper_cell(4, 6.0, "clustered", duration=duration)
    recorded = run_trials(cfg, policy, trials=trials, base_seed=2026)
    path = tmp_path / "run.jsonl"
    save_decision_log(policy.records, path)
    replayed = run_trials(cfg, ReplayPolicy(path), trials=trials, base_seed=2026)
    return recorded, replayed, policy.records


@pytest.mark.slow
def test_replay_reproduces_a_recorded_runs_deposits(tmp_path):
    plan = FaultPlan(sequence=["good", "http429", "good", "malformed", "good", "slow"] * 4)
    with LoopbackLLMServer(plan, slow_seconds=2.0) as server, recorded_policy(server) as policy:
        policy.dispatcher.timeout = 1.0
        recorded, replayed, records = record_and_replay_run(policy, tmp_path)
    assert len(records) > 20
    assert {r.event for r in records} >= {"POST_DEPOSIT_DECISION", "SEARCH_STARVATION_DECISION"}
    assert any(r.fallback for r in records)
    assert [t.deposited for t in replayed.trials] == [t.deposited for t in recorded.trials]
    assert [t.deposits_by_robot for t in replayed.trials] == [t.deposits_by_robot for t in recorded.trials]
    assert sum(t.deposited for t in recorded.trials) > 0
