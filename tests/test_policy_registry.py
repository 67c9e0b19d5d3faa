"""One policy registry: every command builds its policy from a spec through llmforage.policies.build, so a
policy registered once runs through ``run`` and ``sweep`` alike, and ``replay`` works in a sweep."""

from __future__ import annotations

import json
from typing import ClassVar

import numpy as np
import pytest
from typer.testing import CliRunner

from llm_server import LoopbackLLMServer
from llmforage import policies
from llmforage.cli import app
from llmforage.config import experiment as experiment_config
from llmforage.config.errors import ConfigError
from llmforage.config.experiment import parse_experiment
from llmforage.engine.requests import Actions, DecisionBatch
from llmforage.experiments.store import ResultsStore
from llmforage.policies.cpfa import CPFAPolicy

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


class TinyPolicy:
    """The CPFA's answers, counting the batches it is asked; ``boost`` is a setting it must receive."""

    name = "tiny"
    built: ClassVar[list[TinyPolicy]] = []  # every instance, in the order they were built

    def __init__(self, boost: int = 1) -> None:
        self.boost = boost
        self.batches = 0
        self._cpfa = CPFAPolicy()
        TinyPolicy.built.append(self)

    def decide(self, batch: DecisionBatch) -> Actions:
        self.batches += 1
        return self._cpfa.decide(batch)


@pytest.fixture
def tiny(monkeypatch):
    """``tiny`` registered for this test only."""
    monkeypatch.setattr(policies, "POLICIES", dict(policies.POLICIES))
    monkeypatch.setattr(policies, "FROM_SPEC", dict(policies.FROM_SPEC))
    monkeypatch.setattr(experiment_config, "REGISTERED_KINDS", set())
    TinyPolicy.built.clear()
    policies.register_policy("tiny", TinyPolicy)
    return TinyPolicy


EXPERIMENT = """
[experiment]
name = "registry"
trials = 2
duration = 60.0
base_seed = 5

[grid]
robots = [4]
arenas = [6.0]
distributions = ["random"]
"""
POLICY = '\n[[policies]]\nname = "{name}"\nkind = "{kind}"\n'


def sweep_rows(tmp_path, text: str) -> list[dict]:
    exp = tmp_path / "exp.toml"
    exp.write_text(text)
    store = tmp_path / "s.sqlite"
    res = invoke("sweep", str(exp), "--store", str(store), "--executor", "inline", "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["trials_failed"] == 0
    with ResultsStore.open_existing(store) as results:
        return results.trial_rows()


def test_every_built_in_kind_builds_from_its_spec():
    assert policies.kinds() == ["cpfa", "learned", "llm", "replay", "rules"]
    assert isinstance(policies.build({"kind": "cpfa"}), CPFAPolicy)
    learned = {"kind": "learned", "name": "L", "params": "shipped", "weights": "shipped"}
    assert policies.build(learned).name == "learned"
    assert isinstance(policies.build({"kind": "cpfa-per-config", "params_dir": "x"}), CPFAPolicy)
    assert policies.build({"kind": "rules", "name": "R", "params": "shipped"}).name == "rules"
    with pytest.raises(ValueError, match="policy = 'oracle'; allowed"):
        policies.build({"kind": "oracle"})


def test_a_policy_registered_once_runs_through_run_and_sweep(tiny, tmp_path):
    res = invoke("run", "--policy", "tiny", "--robots", "4", "--arena", "6", "--distribution", "random",
                 "--trials", "2", "--seed", "5", "--duration", "60", "--json")  # fmt: skip
    assert res.exit_code == 0, res.output
    ran = json.loads(res.stdout)
    assert ran["policy"] == "tiny" and len(tiny.built) == 1 and tiny.built[0].batches > 0
    text = EXPERIMENT + POLICY.format(name="mine", kind="tiny") + "settings = { boost = 3 }\n"
    rows = sweep_rows(tmp_path, text)
    assert len(tiny.built) == 2 and tiny.built[1].boost == 3 and tiny.built[1].batches > 0
    # the CPFA's answers on the same seeds and configuration: the same deposits from both paths
    assert [r["deposited"] for r in rows] == [t["deposited"] for t in ran["trials"]]
    assert {r["policy"] for r in rows} == {"mine"}


def test_an_experiment_naming_an_unregistered_kind_is_refused():
    with pytest.raises(ConfigError, match=r"policies\.0.*kind = 'tiny' is no registered policy"):
        parse_experiment(EXPERIMENT + POLICY.format(name="mine", kind="tiny"), "exp.toml")


def test_a_replay_in_a_sweep_repeats_the_recorded_llm_run(tmp_path):
    log = tmp_path / "llm.jsonl"
    with LoopbackLLMServer() as server:
        res = invoke("run", "--policy", "llm", "--backend", "openai-compatible", "--model", "m",
                     "--base-url", server.base_url, "--robots", "4", "--arena", "6", "--distribution",
                     "random", "--trials", "2", "--seed", "5", "--duration", "60", "--decisions", str(log),
                     "--json")  # fmt: skip
    assert res.exit_code == 0, res.output
    recorded = json.loads(res.stdout)
    assert recorded["llm"]["decisions"] > 0 and recorded["llm"]["fallbacks_total"] == 0
    rows = sweep_rows(
        tmp_path, EXPERIMENT + POLICY.format(name="replayed", kind="replay") + 'log = "llm.jsonl"\n'
    )
    assert [r["deposited"] for r in rows] == [t["deposited"] for t in recorded["trials"]]
    assert np.sum([t["requests"] for t in recorded["trials"]]) > 0


def test_a_replay_in_a_sweep_without_its_log_is_refused_before_any_trial(tmp_path):
    exp = tmp_path / "exp.toml"
    exp.write_text(EXPERIMENT + POLICY.format(name="replayed", kind="replay") + 'log = "none.jsonl"\n')
    store = tmp_path / "s.sqlite"
    res = invoke("sweep", str(exp), "--store", str(store), "--executor", "inline")
    assert res.exit_code == 2 and "policy 'replayed': log" in res.stderr and "none.jsonl" in res.stderr
    assert not store.exists()
