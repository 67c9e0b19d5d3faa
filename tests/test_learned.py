"""The learned policy (policies.learned): the numpy forward pass, its masked argmax, the weights file, and
every bad weights file refused with one line naming the problem -- from the library, ``run`` and ``sweep``."""

from __future__ import annotations

import json
import sys
import zipfile

import numpy as np
import pytest
from typer.testing import CliRunner

from cli_checks import assert_refused
from llmforage.cli import app
from llmforage.config.errors import ConfigError
from llmforage.config.experiment import parse_experiment
from llmforage.decisions.features import INDEX, LAYOUT_ID, N_ACTIONS, N_FEATURES, feature_matrix
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import Action, Event
from llmforage.engine.trajectory import Trajectory
from llmforage.experiments.runner import run_trials
from llmforage.experiments.sweep import plan_check
from llmforage.policies import build, make_policy
from llmforage.policies.learned import (
    FORMAT,
    SHIPPED_WEIGHTS,
    LearnedPolicy,
    LearnedWeights,
    WeightsError,
    load_weights,
)
from llmforage.testing import check_config, check_policy
from needs import need_module

runner = CliRunner()
POST, ARRIVAL, STARVE = (
    Event.POST_DEPOSIT_DECISION,
    Event.CENTRAL_ZONE_ARRIVAL_DECISION,
    Event.SEARCH_STARVATION_DECISION,
)
SHORT = ("--robots", "4", "--arena", "6", "--trials", "2", "--seed", "5", "--duration", "120")


def invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def rule_network(whitelist: str = "paper") -> LearnedWeights:
    """A network without hidden layers whose logits spell a rule: site fidelity when a site is remembered,
    else pheromones when there are any, else an uninformed search; at starvation, return after 120 s of
    searching.  Normalisation: mean 0, variance 1 (features pass unscaled, but clipped at 1000)."""
    w = np.zeros((N_ACTIONS, N_FEATURES))
    b = np.zeros(N_ACTIONS)
    w[Action.USE_SITE_FIDELITY, INDEX["has_last_pickup"]] = 4.0
    w[Action.FOLLOW_PHEROMONE, INDEX["has_pheromone"]] = 2.0
    b[Action.UNINFORMED_SEARCH] = 1.0
    w[Action.RETURN_FOR_INFO, INDEX["elapsed_search_sec"]] = 1.0
    b[Action.CONTINUE_SEARCH] = 120.0
    meta = {
        "layout_id": LAYOUT_ID,
        "activation": "tanh",
        "whitelist": whitelist,
        "clip": 1000.0,
        "epsilon": 0.0,
    }
    return LearnedWeights(np.zeros(N_FEATURES), np.ones(N_FEATURES), [], (w, b), meta)


def two_layer_network(seed: int = 3, activation: str = "tanh") -> LearnedWeights:
    rng = np.random.default_rng(seed)
    hidden = [
        (rng.normal(size=(16, N_FEATURES)), rng.normal(size=16)),
        (rng.normal(size=(8, 16)), rng.normal(size=8)),
    ]
    action = (rng.normal(size=(N_ACTIONS, 8)), rng.normal(size=N_ACTIONS))
    mean, var = rng.normal(size=N_FEATURES) * 10, rng.uniform(0.5, 400.0, size=N_FEATURES)
    meta = {
        "layout_id": LAYOUT_ID,
        "activation": activation,
        "whitelist": "paper",
        "clip": 5.0,
        "epsilon": 1e-8,
    }
    return LearnedWeights(mean, var, hidden, action, meta)


ROWS = [
    {"event": POST},  # a site and pheromones
    {"event": POST, "has_site": False},
    {"event": ARRIVAL, "has_site": False, "pheromone_count": 0},
    {"event": STARVE, "search_elapsed": 119.0},
    {"event": STARVE, "search_elapsed": 121.0},
]


def test_the_forward_pass_decides_by_its_logits():
    actions = LearnedPolicy(rule_network()).decide(synthetic_batch(ROWS))
    assert [Action(a) for a in actions.action] == [
        Action.USE_SITE_FIDELITY,
        Action.FOLLOW_PHEROMONE,
        Action.UNINFORMED_SEARCH,
        Action.CONTINUE_SEARCH,
        Action.RETURN_FOR_INFO,
    ]
    assert np.all(actions.latency == 0.0)


def test_the_argmax_keeps_to_the_whitelist_mask():
    w, b = np.zeros((N_ACTIONS, N_FEATURES)), np.zeros(N_ACTIONS)
    b[:] = [5.0, 4.0, 3.0, 2.0, 1.0]  # site fidelity first, even where it is not allowed
    meta = {"layout_id": LAYOUT_ID, "activation": "relu", "whitelist": "paper"}
    net = LearnedWeights(np.zeros(N_FEATURES), np.ones(N_FEATURES), [], (w, b), meta)
    batch = synthetic_batch(ROWS)
    paper = LearnedPolicy(net).decide(batch).action
    assert [Action(a) for a in paper] == [Action.USE_SITE_FIDELITY] * 3 + [Action.CONTINUE_SEARCH] * 2
    feasible = LearnedPolicy(net, whitelist="feasible").decide(batch).action
    assert [Action(a) for a in feasible] == [
        Action.USE_SITE_FIDELITY,
        Action.FOLLOW_PHEROMONE,  # no site: the next best allowed
        Action.UNINFORMED_SEARCH,  # neither a site nor pheromones
        Action.CONTINUE_SEARCH,
        Action.CONTINUE_SEARCH,
    ]


def test_logits_are_the_layers_applied_in_order():
    net = two_layer_network()
    batch = synthetic_batch([*ROWS, {"event": POST, "time": 1100.0, "x": -3.0}])
    h = np.clip((feature_matrix(batch) - net.obs_mean) / np.sqrt(net.obs_var + 1e-8), -5.0, 5.0)
    for w, b in net.hidden:  # (out x in) weights, the bias before the activation
        h = np.tanh(np.einsum("ij,kj->ki", w, h) + b)
    expected = np.einsum("ij,kj->ki", net.action[0], h) + net.action[1]
    np.testing.assert_allclose(net.logits(feature_matrix(batch)), expected, rtol=1e-5, atol=1e-5)
    relu = two_layer_network(activation="relu")
    assert not np.allclose(relu.logits(feature_matrix(batch)), net.logits(feature_matrix(batch)))


def test_a_saved_network_loads_to_the_same_decisions(tmp_path):
    net = two_layer_network()
    net.meta["provenance"] = {"seed": 3, "timesteps": 0}
    path = net.save(tmp_path / "w.npz")
    assert not (tmp_path / "w.npz.partial").exists()
    loaded = load_weights(path)
    assert loaded.provenance == {"seed": 3, "timesteps": 0} and loaded.activation == "tanh"
    batch = synthetic_batch(ROWS)
    np.testing.assert_array_equal(loaded.logits(feature_matrix(batch)), net.logits(feature_matrix(batch)))
    with zipfile.ZipFile(path) as archive:  # plain arrays: nothing needs pickle
        assert "meta.npy" in archive.namelist() and "format.npy" in archive.namelist()


def test_a_learned_policy_runs_trials_deterministically(tmp_path):
    path = rule_network("feasible").save(tmp_path / "rule.npz")
    policy = build({"kind": "learned", "weights": str(path)})
    assert policy.uses_starvation and policy.whitelist == "feasible"
    first = run_trials(check_config(), policy, 3, base_seed=21)
    again = run_trials(check_config(), build({"kind": "learned", "weights": str(path)}), 3, base_seed=21)
    assert [t.deposited for t in first.trials] == [t.deposited for t in again.trials]
    assert sum(t.deposited for t in first.trials) > 0
    assert first.config.decisions.starvation  # LLM-Foraging's three decision points
    assert all(t.infeasible == 0 for t in first.trials)  # the feasible mask offers nothing infeasible


def test_the_learned_policy_passes_the_policy_checks(tmp_path):
    path = two_layer_network().save(tmp_path / "w.npz")
    report = check_policy(lambda: make_policy("learned", weights=str(path)))
    assert report["decisions"] > 20 and report["fallbacks"] == {}


# -- bad weights: one line naming the problem ------------------------------------------------------------
def other_layout(path):
    """A weights file as another observation layout's llmforage would write it."""
    net = two_layer_network()
    arrays = net.arrays()
    meta = {**net.meta, "layout_id": "obs-v0-0badc0de", "hidden_layers": len(net.hidden)}
    np.savez(path, format=np.array(FORMAT), meta=np.array(json.dumps(meta)), **arrays)
    return path


def bad_files(tmp_path):
    text = tmp_path / "notes.npz"
    text.write_text("not an archive")
    recording = tmp_path / "recording.npz"
    np.savez(recording, poses=np.zeros((3, 2)))
    truncated = tmp_path / "truncated.npz"
    two_layer_network().save(truncated)
    with zipfile.ZipFile(truncated) as archive, zipfile.ZipFile(tmp_path / "cut.npz", "w") as cut:
        for name in archive.namelist():
            if name != "action_bias.npy":
                cut.writestr(name, archive.read(name))
    return {
        "missing": (tmp_path / "none.npz", "no such file"),
        "text": (text, "not a learned-policy weights file (not an .npz archive)"),
        "other npz": (recording, "not a learned-policy weights file (no format"),
        "truncated": (tmp_path / "cut.npz", "not a readable learned-policy weights file (KeyError"),
        "other layout": (
            other_layout(tmp_path / "old.npz"),
            f"made for observation layout obs-v0-0badc0de, this llmforage's is {LAYOUT_ID}",
        ),
    }


CASES = ["missing", "text", "other npz", "truncated", "other layout"]


@pytest.mark.parametrize("case", CASES)
def test_a_bad_weights_file_is_refused_naming_the_problem(case, tmp_path):
    path, needle = bad_files(tmp_path)[case]
    with pytest.raises(WeightsError, match="weights ") as caught:
        load_weights(path)
    assert needle in str(caught.value) and str(path) in str(caught.value)
    assert isinstance(caught.value, ConfigError)  # a user error: the command line exits 2


@pytest.mark.parametrize("case", CASES)
def test_run_refuses_bad_weights_and_writes_nothing(case, tmp_path):
    path, needle = bad_files(tmp_path)[case]
    record = tmp_path / "out" / "trial.npz"
    res = invoke("run", "--policy", "learned", "--weights", str(path), *SHORT, "--record", str(record))
    assert_refused(res, needle, record, tmp_path / "out")


def test_run_refuses_weights_for_another_policy(tmp_path):
    res = invoke("run", "--policy", "rules", "--weights", "shipped", *SHORT)
    assert_refused(res, "--policy rules takes no --weights (only learned does)")


@pytest.mark.parametrize("case", ["missing", "other layout"])
def test_sweep_refuses_bad_weights_before_any_work(case, tmp_path):
    path, needle = bad_files(tmp_path)[case]
    experiment = tmp_path / "exp.toml"
    experiment.write_text(EXPERIMENT.format(weights=path.name))
    store = tmp_path / "runs" / "s.sqlite"
    res = invoke("sweep", str(experiment), "--store", str(store), "--executor", "inline")
    assert_refused(res, f"policy 'learned': weights {path}: {needle}", store, tmp_path / "runs")


EXPERIMENT = """
[experiment]
name = "learned"
trials = 2
duration = 120.0
base_seed = 3

[grid]
robots = [4]
arenas = [6.0]
distributions = ["powerlaw"]

[[policies]]
name = "rules"
kind = "rules"

[[policies]]
name = "learned"
kind = "learned"
weights = "{weights}"
"""


def test_an_experiment_file_names_weights_relative_to_itself(tmp_path):
    (tmp_path / "nets").mkdir()
    rule_network().save(tmp_path / "nets" / "rule.npz")
    loaded = parse_experiment(EXPERIMENT.format(weights="nets/rule.npz"), "exp.toml", str(tmp_path))
    plan_check(loaded)  # loads the weights
    store = tmp_path / "s.sqlite"
    experiment = tmp_path / "exp.toml"
    experiment.write_text(loaded.text)
    res = invoke("sweep", str(experiment), "--store", str(store), "--executor", "inline")
    assert res.exit_code == 0, res.output
    import sqlite3

    with sqlite3.connect(store) as db:
        rows = db.execute("SELECT policy, seed, deposited FROM trials ORDER BY policy, seed").fetchall()
    assert [(p, s) for p, s, _ in rows] == [("learned", 3), ("learned", 4), ("rules", 3), ("rules", 4)]
    learned = {s: d for p, s, d in rows if p == "learned"}
    direct = run_trials(loaded_config(loaded), LearnedPolicy(tmp_path / "nets" / "rule.npz"), 2, base_seed=3)
    assert learned == {t.seed: t.deposited for t in direct.trials}


def loaded_config(loaded):
    from llmforage.config import SHIPPED_PARAMS, load_params
    from llmforage.experiments.sweep import experiment_cells

    cell = experiment_cells(loaded)[0]
    return cell.config.model_copy(update={"params": load_params(SHIPPED_PARAMS)})


def test_an_experiment_refuses_an_unknown_setting_of_a_learned_policy():
    text = EXPERIMENT.format(weights="shipped").replace(
        'weights = "shipped"', 'weights = "shipped"\nlayers = 3'
    )
    with pytest.raises(ConfigError, match=r"policies\.1\.learned\.layers"):
        parse_experiment(text)


# -- the shipped weights ----------------------------------------------------------------------------------
def test_the_shipped_weights_load_with_their_provenance():
    net = load_weights("shipped")
    assert SHIPPED_WEIGHTS.stat().st_size < 100_000
    assert net.layout_id == LAYOUT_ID
    provenance = net.provenance
    for key in ("llmforage_version", "torch_version", "stable_baselines3_version", "seed", "timesteps"):
        assert key in provenance, key
    assert provenance["training"]["trial"]["robots"] == 6
    assert provenance["evaluation"]["trials"] >= 10


def test_run_with_the_shipped_weights(tmp_path):
    res = invoke("run", "--policy", "learned", *SHORT, "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["policy"] == "learned" and len(out["trials"]) == 2
    again = invoke("run", "--policy", "learned", "--weights", "shipped", *SHORT, "--json")
    assert json.loads(again.stdout)["trials"] == out["trials"]


# -- learn: the rl extra and its options ----------------------------------------------------------------
@pytest.mark.parametrize("module", ["stable_baselines3", "sb3_contrib", "torch", "gymnasium"])
def test_learn_without_the_rl_extra_names_the_extra(module, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, module, None)  # an import of it fails as if it were not installed
    out = tmp_path / "out"
    res = invoke("learn", "--out", str(out), "--timesteps", "10")
    assert_refused(res, "needs the rl extra: pip install 'llmforage[rl]'", out)
    assert f"{module} is not installed" in res.stderr


@pytest.mark.parametrize(
    ("option", "value", "needle"),
    [
        ("--envs", "0", "--envs = 0; allowed [1, 4096]"),
        ("--timesteps", "0", "--timesteps = 0; allowed [1, 1000000000]"),
        ("--duration", "-5", "--duration = -5; allowed (0, 100000] s"),
        ("--whitelist", "all", "--whitelist = 'all'; allowed: feasible, paper"),
    ],
)
def test_learn_refuses_bad_options_and_writes_nothing(option, value, needle, tmp_path):
    need_module("sb3_contrib", "the rl extra")  # without it, that is the message (the test above)
    out = tmp_path / "out"
    res = invoke("learn", "--out", str(out), option, value)
    assert_refused(res, needle, out)


def test_a_learned_run_records_a_trajectory_the_viewer_shows(tmp_path):
    record, page = tmp_path / "learned.npz", tmp_path / "learned.html"
    res = invoke("run", "--policy", "learned", *SHORT, "--record", str(record))
    assert res.exit_code == 0, res.output
    shown = invoke("view", str(record), "--out", str(page))
    assert shown.exit_code == 0, shown.output
    assert page.stat().st_size > 10_000
    traj = Trajectory.load(record)
    deposits = [len(traj.events_of(trial, "deposit")) for trial in range(traj.n_trials)]
    ran = json.loads(invoke("run", "--policy", "learned", *SHORT, "--json").stdout)
    assert deposits == [trial["deposited"] for trial in ran["trials"]] and sum(deposits) > 0
    assert all(json.loads(c)["decisions"]["starvation"] for c in traj.configs)  # its three decision points
