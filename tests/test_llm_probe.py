"""probe(): total-variation distance of action distributions across input variations."""

from __future__ import annotations

import json

import numpy as np
import pytest

from llm_server import LoopbackLLMServer, default_answer
from llmforage.llm.base import LLMReply, LLMRequest
from llmforage.llm.openai_chat import OpenAICompatibleBackend
from llmforage.llm.probe import FACTORS, probe, total_variation
from llmforage.llm.scripted import ScriptedBackend


def scripted(choose, probs=None) -> ScriptedBackend:
    """Answers with ``choose(observation, request)``; optionally reports probabilities (logits style)."""

    def script(request: LLMRequest) -> LLMReply:
        observation = json.loads(request.user)
        action = choose(observation, request)
        p = probs(observation, request) if probs else None
        return LLMReply(
            json.dumps({"action": action, "rationale": ""}), 1, 1, 0.0, action=action, action_probs=p
        )

    return ScriptedBackend(script, blocking=True)


def test_total_variation():
    assert total_variation({"a": 1.0}, {"b": 1.0}) == 1.0
    assert total_variation({"a": 0.5, "b": 0.5}, {"a": 0.5, "b": 0.5}) == 0.0
    assert total_variation({"a": 0.7, "b": 0.3}, {"a": 0.4, "b": 0.6}) == pytest.approx(0.3)


def test_a_model_that_reads_its_inputs_reacts_to_every_factor():
    report = probe(scripted(lambda obs, _r: default_answer(obs)), samples=6)
    assert report["insensitive"] is False and report["unresponsive_factors"] == []
    assert report["max_tv"] == report["mean_tv"] == 1.0
    assert set(report["factors"]) == {f.name for f in FACTORS}
    assert report["method"] == "sampling" and report["failures"] == 0
    json.dumps(report)  # JSON-ready for the CLI


def test_a_model_that_ignores_its_inputs_is_flagged():
    report = probe(scripted(lambda _obs, request: request.allowed[0]), samples=6)
    assert report["insensitive"] is True and report["max_tv"] == 0.0
    assert report["unresponsive_factors"] == [f.name for f in FACTORS]


def test_probabilities_are_used_where_the_backend_reports_them():
    def probs(observation, request):
        # Reacts to search time only, and only a little (TV 0.1): above the 0.05 threshold.
        shift = 0.1 if observation.get("elapsed_search_sec", 0) > 300 else 0.0
        p = np.full(len(request.allowed), 1 / len(request.allowed))
        p[0] -= shift
        p[-1] += shift
        return dict(zip(request.allowed, p.tolist(), strict=True))

    backend = scripted(lambda _obs, request: request.allowed[0], probs=probs)
    report = probe(backend, samples=2)
    assert report["method"] == "logits"
    assert report["factors"]["search_time"]["tv"] == pytest.approx(0.1)
    assert report["factors"]["search_time"]["reacts"] and report["factors"]["search_time"]["noise_tv"] == 0.0
    assert report["unresponsive_factors"] == ["resource_density", "pheromone_count"]
    assert not report["insensitive"]
    assert probe(backend, samples=2, threshold=0.2)["insensitive"]


def test_answers_that_vary_but_not_with_the_inputs_are_noise_not_sensitivity():
    # each robot always answers the same, whatever the factor: the two variants' answer sets are equal
    # (TV 0), while the two halves of one variant's robots differ (noise > 0); nothing may count as reacting
    def by_robot(observation, request):
        robot = int(observation["robot_id"].removeprefix("tb0_"))
        return request.allowed[0] if robot < 8 else request.allowed[-1]

    report = probe(scripted(by_robot), samples=16)
    assert report["method"] == "sampling"
    for factor in report["factors"].values():
        assert factor["tv"] == 0.0 and factor["noise_tv"] == 1.0 and not factor["reacts"]
    assert report["insensitive"]


def test_a_reaction_must_beat_the_sampling_noise():
    # low variant: robots 0-7 take the first action, 8-15 the last; high: all take the last. TV 0.5 is over
    # the threshold, yet the low variant's own two halves differ entirely: the factor does not count.
    def split(observation, request):
        robot = int(observation["robot_id"].removeprefix("tb0_"))
        starving_long = observation.get("elapsed_search_sec", 0) > 300
        return request.allowed[-1] if starving_long or robot >= 8 else request.allowed[0]

    report = probe(scripted(split), samples=16)
    search = report["factors"]["search_time"]
    assert search["tv"] == pytest.approx(0.5) and search["noise_tv"] == pytest.approx(1.0)
    assert not search["reacts"] and report["insensitive"]


def test_probe_over_the_real_sdk_on_the_loopback_server():
    with LoopbackLLMServer() as server:
        report = probe(OpenAICompatibleBackend("loopback-model", base_url=server.base_url), samples=3)
        assert len(server.requests) == report["calls"] == 2 * 3 * len(FACTORS)
    assert report["backend"] == "openai-compatible" and not report["insensitive"]
    with pytest.raises(ValueError, match="samples >= 1"):
        probe(scripted(lambda _o, r: r.allowed[0]), samples=0)
