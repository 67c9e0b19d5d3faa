"""llmforage.testing over every registry entry, and the checks catching what they are meant to catch.

Every policy kind of ``policies.POLICIES``, every LLM backend of ``llm.BACKENDS`` (the embedded model once,
the API backends against the loopback server, the scripted backend) and every preset of
``config.SIM_PRESETS`` must pass; a registry entry without a case here fails the coverage test.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from llm_server import LoopbackLLMServer, default_answer
from llmforage.config import SIM_PRESETS
from llmforage.engine.cascade import cascade_actions
from llmforage.engine.codes import Action
from llmforage.engine.requests import Actions, DecisionBatch
from llmforage.llm import BACKENDS
from llmforage.llm.base import Backend
from llmforage.llm.scripted import ScriptedBackend
from llmforage.policies import POLICIES, make_policy
from llmforage.policies.llm import LLMPolicy
from llmforage.testing import (
    CHECK_SEEDS,
    CheckFailed,
    check_backend,
    check_config,
    check_policy,
    check_preset,
)


def reads_its_input(request):
    """A scripted model that answers from the observation (the loopback server's rule)."""
    return default_answer(json.loads(request.user)), "scripted"


def scripted_llm() -> LLMPolicy:
    return LLMPolicy(ScriptedBackend(reads_its_input), probe=False)


def recorded_replay():
    """A replay of a scripted LLM run over the checks' own trials."""
    from llmforage.testing import _run

    with scripted_llm() as policy:
        _run(policy, check_config(), CHECK_SEEDS)
        records = list(policy.records)
    return lambda: make_policy("replay", records=records)


#: How each registered policy kind is made for the check (a kind missing here fails the coverage test).
POLICY_FACTORIES = {
    "cpfa": lambda: lambda: make_policy("cpfa"),
    "rules": lambda: lambda: make_policy("rules"),
    "llm": lambda: scripted_llm,
    "replay": recorded_replay,
    "learned": lambda: lambda: make_policy("learned"),  # the shipped weights
}


def test_every_registered_policy_and_backend_has_a_check():
    assert set(POLICY_FACTORIES) == set(POLICIES)
    assert set(BACKEND_CASES) == set(BACKENDS)


@pytest.mark.parametrize("kind", sorted(POLICY_FACTORIES))
def test_every_registered_policy_passes(kind):
    report = check_policy(POLICY_FACTORIES[kind]())
    assert report["decisions"] > 20 and report["runs"] == 5
    assert report["fallbacks"] == {}


@pytest.mark.parametrize("name", sorted(SIM_PRESETS))
def test_every_preset_passes(name):
    # a swarm of 10,000 robots takes about 6 s a simulated second here: one second of it
    report = check_preset(name, duration=1.0 if name.startswith("swarm") else 120.0)
    assert report["preset"] == name and len(report["config_hash"]) > 8


# -- backends -------------------------------------------------------------------------------------------
def _api_case(kind: str):
    def run():
        from llmforage.llm.openai_chat import OpenAICompatibleBackend
        from llmforage.llm.openai_responses import OpenAIResponsesBackend

        with LoopbackLLMServer() as server:
            if kind == "openai":
                backend = OpenAIResponsesBackend(base_url=server.base_url, api_key="test-key")
            else:
                backend = OpenAICompatibleBackend("loopback-model", base_url=server.base_url)
            return check_backend(backend, timeout=10.0, seeds=(11, 12))

    return run


def _embedded_case():
    # the real model, once: two trials of 180 s (about 20 decisions a run, 0.1-0.2 s each)
    return check_backend(
        "embedded", backend_options={"n_threads": 2}, config=check_config(duration=180.0), seeds=(11, 12)
    )


BACKEND_CASES = {
    "openai": _api_case("openai"),
    "openai-compatible": _api_case("openai-compatible"),
    "embedded": _embedded_case,
}


@pytest.mark.parametrize("name", sorted(set(BACKEND_CASES) - {"embedded"}))
def test_every_api_backend_passes_against_the_loopback_server(name):
    report = BACKEND_CASES[name]()
    assert report["decisions"] > 10 and report["fallbacks"] == {}


@pytest.mark.slow
@pytest.mark.embedded
def test_the_embedded_backend_passes():
    report = BACKEND_CASES["embedded"]()
    assert report["backend"] == "embedded" and report["decisions"] > 10


def test_the_scripted_backend_passes():
    report = check_backend(ScriptedBackend(reads_its_input))
    assert report["backend"] == "scripted" and report["fallbacks"] == {}


def test_a_registered_name_must_refuse_an_unknown_option(monkeypatch):
    class Lenient(ScriptedBackend):
        def __init__(self, **_anything) -> None:
            super().__init__(reads_its_input)

    monkeypatch.setitem(BACKENDS, "lenient", Lenient)
    with pytest.raises(CheckFailed, match="unknown option"):
        check_backend("lenient")
    monkeypatch.setitem(BACKENDS, "strict", lambda: ScriptedBackend(reads_its_input))
    assert check_backend("strict", seeds=(11, 12))["decisions"] > 0


# -- the checks fail where they should ------------------------------------------------------------------
class Cascade:
    name = "broken"

    def decide(self, batch):
        return cascade_actions(batch)


class GlobalDice(Cascade):
    """Draws from a generator shared by all trials (not from the robots' own uniforms)."""

    def __init__(self) -> None:
        self.rng = np.random.default_rng()

    def decide(self, batch):
        uniforms = self.rng.uniform(size=(len(batch), 3))
        return cascade_actions(DecisionBatch(**{**batch.__dict__, "uniforms": uniforms}))


class ByPosition(Cascade):
    """Answers by where the trial sits in its batch."""

    def decide(self, batch):
        actions = cascade_actions(batch)
        nest = actions.action != int(Action.CONTINUE_SEARCH)
        nest &= actions.action != int(Action.RETURN_FOR_INFO)
        action = np.where(nest & (batch.trial == 0), int(Action.UNINFORMED_SEARCH), actions.action)
        return Actions(action=action, pheromone=actions.pheromone)


class Lax(Cascade):
    """Answers anything, even an unknown event (the bare cascade, without the policies' batch check)."""


class OffWhitelist(Cascade):
    def decide(self, batch):
        return Actions(action=np.full(len(batch), int(Action.CONTINUE_SEARCH)))


class ShortAnswer(Cascade):
    def decide(self, batch):
        return Actions(action=cascade_actions(batch).action[:-1])


def checked(policy_class):
    from llmforage.decisions import check_batch

    class Checked(policy_class):
        def decide(self, batch):
            check_batch(batch)
            return super().decide(batch)

    return Checked


@pytest.mark.parametrize(
    ("policy", "message"),
    [
        (checked(GlobalDice), "the same seeds twice"),
        (checked(ByPosition), "batched as"),
        (Lax, "unknown event code"),
        (checked(OffWhitelist), "allowed"),
        (checked(ShortAnswer), "answered"),
    ],
    ids=["nondeterministic", "batch-dependent", "accepts-bad-input", "off-whitelist", "too-few-answers"],
)
def test_check_policy_catches_a_broken_policy(policy, message):
    with pytest.raises(CheckFailed, match=message):
        check_policy(policy)


def test_check_policy_counts_fallbacks_against_the_allowed_rate():
    def babble(_request):
        return "no such action", "the model rambles"

    with pytest.raises(CheckFailed, match="fell back"):
        check_policy(lambda: LLMPolicy(ScriptedBackend(babble), probe=False))
    report = check_policy(lambda: LLMPolicy(ScriptedBackend(babble), probe=False), max_fallback_rate=1.0)
    assert set(report["fallbacks"]) == {"not_allowed"}


def test_check_backend_catches_a_shared_client():
    class Shared(Backend):
        name = "shared"

        def __init__(self) -> None:
            self.client = ScriptedBackend(reads_its_input)("tb0_0")

        def __call__(self, robot_id):
            return self.client

    with pytest.raises(CheckFailed, match="same client"):
        check_backend(Shared())


def test_check_preset_refuses_an_unknown_name():
    with pytest.raises(ValueError, match="allowed: cpfa-example"):
        check_preset("no-such-preset")
