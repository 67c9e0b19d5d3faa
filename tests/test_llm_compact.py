"""The compact option prompt, the whitelist CHOICE and letter scoring on the real embedded model
(issue 9, item 8)."""

from __future__ import annotations

import numpy as np
import pytest

from llmforage.config.experiment import LLMPolicySpec
from llmforage.decisions import (
    ALLOWED_NAMES,
    CHOICE_LETTERS,
    COMPACT_VERSION,
    SYSTEM_PROMPTS,
    WHITELISTS,
    answer_schema,
    build_prompt,
    choice_labels,
    decision_seed,
    observations_from_batch,
    schema_name,
)
from llmforage.decisions.observation import allowed_for
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import Event
from llmforage.llm import LLMRequest
from needs import need_module


def test_config_prompt_versions_are_the_released_ones():
    allowed = LLMPolicySpec.model_fields["prompt_version"].annotation.__args__[0].__args__
    assert set(allowed) == set(SYSTEM_PROMPTS)


def test_letters_are_distinct_and_every_action_has_one():
    every = {a for names in ALLOWED_NAMES.values() for a in names}
    assert set(CHOICE_LETTERS) == every
    assert len(set(CHOICE_LETTERS.values())) == len(CHOICE_LETTERS)
    assert choice_labels("v1", ("UNINFORMED_SEARCH",)) is None
    assert choice_labels(COMPACT_VERSION, ("CONTINUE_SEARCH", "RETURN_FOR_INFO")) == ("C", "R")


def test_the_compact_user_message_states_the_robots_own_facts_and_its_options():
    rows = [
        {"robot": 0, "event": Event.POST_DEPOSIT_DECISION, "density": 6, "x": 0.0, "y": 0.0},
        {"robot": 1, "event": Event.CENTRAL_ZONE_ARRIVAL_DECISION, "has_site": False, "pheromone_count": 0},
        {"robot": 2, "event": Event.SEARCH_STARVATION_DECISION, "search_elapsed": 241.6},
    ]
    post, arrival, starving = (
        build_prompt(o, COMPACT_VERSION)[1] for o in observations_from_batch(synthetic_batch(rows))
    )
    # site (2.0, 1.5) seen from the nest: 2.5 m; 6 items there; two pheromones by default
    assert post.startswith("Delivered food at the nest. Last site: 6 items, 2.5 m away.")
    assert "Pheromones: 2, nearest 1.8 m, strongest 0.8." in post
    assert post.endswith("Options: S P E. Answer:")
    assert "No pickup site yet." in arrival and "No pheromones." in arrival
    assert starving.startswith("Searched 242 s without food.")
    assert starving.endswith("Options: C R. Answer:")
    for text in (post, arrival, starving):
        assert "tb0_" not in text and "{" not in text  # no id, no JSON: only the robot's local state


def test_the_feasible_whitelist_offers_only_what_the_robot_can_do():
    post = Event.POST_DEPOSIT_DECISION
    assert allowed_for(post, True, 3, "paper") == ALLOWED_NAMES[post]
    assert allowed_for(post, True, 3, "feasible") == ALLOWED_NAMES[post]
    assert allowed_for(post, False, 3, "feasible") == ("FOLLOW_PHEROMONE", "UNINFORMED_SEARCH")
    assert allowed_for(post, True, 0, "feasible") == ("USE_SITE_FIDELITY", "UNINFORMED_SEARCH")
    assert allowed_for(post, False, 0, "feasible") == ("UNINFORMED_SEARCH",)
    starving = Event.SEARCH_STARVATION_DECISION
    assert allowed_for(starving, False, 0, "feasible") == ALLOWED_NAMES[starving]
    with pytest.raises(ValueError, match="whitelist = 'all'; allowed: paper, feasible"):
        allowed_for(post, True, 1, "all")
    assert WHITELISTS == ("paper", "feasible")
    batch = synthetic_batch([{"event": Event.CENTRAL_ZONE_ARRIVAL_DECISION, "has_site": False}])
    (paper,) = observations_from_batch(batch)
    (feasible,) = observations_from_batch(batch, "feasible")
    assert "USE_SITE_FIDELITY" in paper.allowed_actions
    assert feasible.allowed_actions == ("FOLLOW_PHEROMONE", "UNINFORMED_SEARCH")


def test_a_bad_whitelist_or_prompt_version_is_refused_by_name():
    from llmforage.llm.scripted import ScriptedBackend
    from llmforage.policies.llm import LLMPolicy

    with pytest.raises(ValueError, match="whitelist = 'some'"):
        LLMPolicy(ScriptedBackend(), whitelist="some")
    with pytest.raises(ValueError, match="prompt_version = 'v9'"):
        LLMPolicy(ScriptedBackend(), prompt_version="v9")
    with pytest.raises(ValueError, match="whitelist"):
        LLMPolicySpec(kind="llm", whitelist="all")


# --- the real embedded model ------------------------------------------------------------------------


def _compact_requests(rows, whitelist="paper"):
    out = []
    for observation in observations_from_batch(synthetic_batch(rows), whitelist):
        system, user = build_prompt(observation, COMPACT_VERSION)
        event = observation.event_type
        allowed = observation.allowed_actions
        request = LLMRequest(
            system,
            user,
            allowed,
            answer_schema(event),
            schema_name(event),
            seed=decision_seed(observation.seed, observation.robot, 0),
            timeout=600.0,
            choices=choice_labels(COMPACT_VERSION, allowed),
        )
        out.append((observation.robot_id, request))
    return out


#: One decision of each event, each robot in its own situation.
ROWS = [
    dict(robot=0, event=Event.POST_DEPOSIT_DECISION, density=2, pheromone_count=0),
    dict(robot=1, event=Event.CENTRAL_ZONE_ARRIVAL_DECISION, has_site=False, pheromone_count=4),
    dict(robot=2, event=Event.SEARCH_STARVATION_DECISION, search_elapsed=420.0),
]


@pytest.fixture(scope="module")
def backend():
    need_module("llama_cpp", "llama-cpp-python is not installed (make test builds it; see the Makefile)")
    from llmforage.llm.embedded import EmbeddedBackend

    b = EmbeddedBackend(mode="logits", pick="argmax")
    yield b
    b.close()


@pytest.mark.embedded
def test_letter_scoring_is_the_models_next_token_distribution_over_the_options(backend):
    from llama_cpp import Llama

    (robot_id, request), *_ = _compact_requests(ROWS)
    reply = backend(robot_id).complete(request)
    assert reply.tokens_out == 1 and 100 < reply.tokens_in < 260
    assert set(reply.action_probs) == set(request.allowed)
    assert sum(reply.action_probs.values()) == pytest.approx(1.0)
    assert reply.action == max(reply.action_probs, key=reply.action_probs.get)  # pick="argmax"
    # The same numbers from an independent llama.cpp context evaluating the whole prompt from scratch.
    instance = backend._pool.get()
    try:
        text = instance.prompt_text(request.system, request.user)
        labels = [instance.label_token(c) for c in request.choices]
    finally:
        backend._pool.put(instance)
    fresh = Llama(model_path=str(backend.path), n_ctx=1024, logits_all=False, verbose=False, n_threads=1)
    try:
        tokens = fresh.tokenize(text.encode(), add_bos=True, special=True)
        fresh.eval(tokens)
        pointer = fresh._ctx.get_logits_ith(-1)
        logits = np.ctypeslib.as_array(pointer, shape=(fresh.n_vocab(),)).astype(np.float64)
    finally:
        fresh.close()
    chosen = logits[labels]
    expected = np.exp(chosen - chosen.max())
    expected /= expected.sum()
    for action, p in zip(request.allowed, expected, strict=True):
        assert reply.action_probs[action] == pytest.approx(p, abs=2e-3)


@pytest.mark.embedded
def test_kept_prefix_reuse_gives_the_same_answer_as_a_cold_cache(backend):
    from llmforage.llm.embedded import EmbeddedBackend

    requests = _compact_requests(ROWS)
    cold = EmbeddedBackend(mode="logits", pick="argmax")
    try:
        alone = cold(requests[0][0]).complete(requests[0][1])
    finally:
        cold.close()
    # On the shared instance: two other robots first, so the cache holds their prompts' prefixes.
    for rid, req in requests[1:]:
        backend(rid).complete(req)
    again = backend(requests[0][0]).complete(requests[0][1])
    assert again.action == alone.action
    for action, p in alone.action_probs.items():
        assert again.action_probs[action] == pytest.approx(p, abs=1e-4)


@pytest.mark.embedded
def test_the_embedded_policy_defaults_to_the_compact_prompt_and_feasible_has_no_infeasible(backend):
    from llmforage.policies.llm import LLMPolicy

    rows = [
        {"robot": i, "event": Event.POST_DEPOSIT_DECISION, "has_site": i % 2 == 0, "pheromone_count": i % 3}
        for i in range(6)
    ]
    with LLMPolicy(backend, timeout=600.0, whitelist="feasible", probe=False) as policy:
        policy.decide(synthetic_batch(rows))
        metrics = policy.metrics()
    assert metrics["prompt_version"] == COMPACT_VERSION and metrics["whitelist"] == "feasible"
    assert metrics["infeasible"] == 0 and metrics["fallbacks_total"] == 0
    assert "probe" not in metrics and "probe" not in policy.run_metrics()
    for record, row in zip(policy.records, rows, strict=True):
        assert record.prompt_version == COMPACT_VERSION
        assert record.prompt.endswith("Answer:")
        if not row["has_site"]:
            assert record.action != "USE_SITE_FIDELITY"
        if row["pheromone_count"] == 0:
            assert record.action != "FOLLOW_PHEROMONE"


@pytest.mark.embedded
def test_every_llm_run_stores_the_quick_probe_verdict(backend):
    from llmforage.policies.llm import LLMPolicy

    with LLMPolicy(backend, timeout=600.0) as policy:
        policy.decide(synthetic_batch(ROWS[:1]))
        assert "probe" not in policy.metrics()  # metrics() asks nothing; run_metrics() adds the verdict
        verdict = policy.run_metrics()["probe"]
        assert policy.run_metrics()["probe"] is verdict  # asked once
    assert verdict["method"] == "logits" and verdict["calls"] == 6 and verdict["failures"] == 0
    assert verdict["prompt_version"] == COMPACT_VERSION
    assert set(verdict["tv"]) == {"resource_density", "pheromone_count", "search_time"}
    # the shipped model's measured verdict (README, "Every LLM run stores a quick probe verdict"): it reacts
    # to the pheromone count only; density and search time move its choice by less than the threshold
    assert verdict["verdict"] == "reacts" and verdict["insensitive"] is False
    assert verdict["unresponsive_factors"] == ["resource_density", "search_time"]
    assert verdict["tv"] == pytest.approx(
        {"resource_density": 0.0233, "pheromone_count": 0.154, "search_time": 0.0168}, abs=0.01
    )


def test_the_cli_refuses_a_bad_whitelist_with_exit_2_and_runs_with_a_good_one(tmp_path):
    from typer.testing import CliRunner

    from llmforage.cli import app

    runner = CliRunner()
    bad = runner.invoke(app, ["run", "--policy", "llm", "--whitelist", "all", "--trials", "1"])
    assert bad.exit_code == 2 and "--whitelist = 'all'; allowed: paper, feasible" in bad.output
    out = tmp_path / "d.jsonl"
    args = ["run", "--policy", "llm", "--backend", "embedded", "--whitelist", "feasible", "--robots", "3"]
    args += ["--arena", "6", "--duration", "120", "--trials", "1", "--seed", "3", "--json"]
    good = runner.invoke(app, [*args, "--decisions", str(out)])
    assert good.exit_code == 0, good.output
    import json

    llm = json.loads(good.stdout.strip().splitlines()[-1])["llm"]
    assert llm["whitelist"] == "feasible" and llm["prompt_version"] == COMPACT_VERSION
    assert llm["decisions"] > 0 and llm["infeasible"] == 0 and llm["probe"]["calls"] == 6
