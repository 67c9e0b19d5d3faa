"""Training the learned policy for real (tuning.rl, tuning.sb3_vec): sb3-contrib's MaskablePPO on the
decision environment, a few hundred steps, exported to numpy weights that the learned policy loads and
runs, deciding as the trained torch network does; the SB3 adapter's episodes and masks; ``learn`` end to
end."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from llmforage.cli import app
from llmforage.decisions.features import LAYOUT_ID, N_ACTIONS, N_FEATURES
from llmforage.experiments.runner import run_trials
from llmforage.policies.learned import LearnedPolicy, load_weights
from llmforage.testing import check_config
from needs import interruptible, need_module, stop_when

need_module("sb3_contrib", "the rl extra (pip install 'llmforage[rl]')")
need_module("llmforage.envs.vector", "the decision environment")

import torch  # noqa: E402

from llmforage.envs.vector import DecisionVectorEnv  # noqa: E402
from llmforage.tuning.rl import LearnSettings, train, training_config  # noqa: E402
from llmforage.tuning.sb3_vec import DecisionSB3VecEnv  # noqa: E402

runner = CliRunner()
SRC = Path(__file__).resolve().parents[1] / "src"
#: a tiny run: 4 envs x 32 decisions per rollout, 2 rollouts, 300 s trials
TINY = LearnSettings(
    timesteps=256, envs=4, n_steps=32, batch_size=64, n_epochs=2, duration=300.0, eval_trials=2,
    hidden=(16, 16), checkpoint_every=1, torch_threads=1,
)  # fmt: skip


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("learned")
    return train(TINY, out, plot=None), out


def test_the_adapter_ends_episodes_with_their_final_observation_and_masks():
    cfg = training_config(120.0)
    env = DecisionVectorEnv(cfg, 3, whitelist="feasible")
    adapter = DecisionSB3VecEnv(env, seed=40)
    obs = adapter.reset()
    assert obs.shape == (3, N_FEATURES) and obs.dtype == np.float32
    masks = np.stack(adapter.env_method("action_masks"))
    assert masks.shape == (3, N_ACTIONS) and masks.dtype == bool and masks.any(axis=1).all()
    assert adapter.has_attr("action_masks")
    ended = []
    rng = np.random.default_rng(0)
    for _ in range(2000):
        masks = adapter.action_masks()
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in masks])
        obs, rewards, dones, infos = adapter.step(actions)
        assert obs.shape == (3, N_FEATURES) and rewards.shape == (3,)
        for i in np.flatnonzero(dones):
            info = infos[i]
            assert info["terminal_observation"].shape == (N_FEATURES,)
            assert info["TimeLimit.truncated"] is False  # the horizon is in the state: a termination
            ended.append(info["episode"])
        if len(ended) >= 4:
            break
    assert len(ended) >= 4
    seeds = [f["trial_seed"] for f in adapter.finished]
    assert len(set(seeds)) == len(seeds) and set(seeds[:3]) == {40, 41, 42}
    # an episode's rewards sum to its trial's deposits (the team reward)
    for finished in adapter.finished:
        assert finished["reward"] == pytest.approx(finished["deposited"])
    adapter.close()


def test_training_writes_weights_curve_and_checkpoint(trained):
    result, out = trained
    assert result.complete and result.timesteps >= TINY.timesteps
    rows = list(csv.DictReader((out / "learning_curve.csv").open()))
    assert len(rows) == len(result.curve_rows) >= 2
    assert [int(r["timesteps"]) for r in rows] == sorted(int(r["timesteps"]) for r in rows)
    assert (out / "checkpoint" / "model.zip").is_file() and (out / "checkpoint" / "weights.npz").is_file()
    net = load_weights(out / "weights.npz")
    assert net.layout_id == LAYOUT_ID and [w.shape for w, _ in net.hidden] == [(16, N_FEATURES), (16, 16)]
    provenance = net.provenance
    assert provenance["complete"] and provenance["timesteps"] == result.timesteps
    assert provenance["timesteps_trained"] == int(rows[-1]["timesteps"])
    assert provenance["learning_curve"]["rollouts"] == len(rows)
    assert provenance["learning_curve"]["last"]["trials"] > 0
    assert provenance["seed"] == 0 and provenance["torch_version"] == torch.__version__
    assert provenance["training"]["trial"]["duration"] == 300.0
    assert provenance["evaluation"]["trials"] == 2
    assert len(provenance["evaluation"]["learned"]["deposited"]) == 2


def test_the_exported_network_decides_as_the_trained_one(trained):
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import VecNormalize

    _result, out = trained
    net = load_weights(out / "checkpoint" / "weights.npz")
    model = MaskablePPO.load(out / "checkpoint" / "model.zip", device="cpu")
    env = DecisionVectorEnv(training_config(300.0), 4, whitelist="feasible")
    normaliser = VecNormalize.load(str(out / "checkpoint" / "vecnormalize.pkl"), DecisionSB3VecEnv(env, 7))
    normaliser.training = False
    rng = np.random.default_rng(1)
    raw = normaliser.venv.reset()
    seen = 0
    for _ in range(60):
        masks = normaliser.venv.action_masks()
        scaled = normaliser.normalize_obs(raw)
        torch_actions, _ = model.predict(scaled, action_masks=masks, deterministic=True)
        logits = np.where(masks, net.logits(raw), -np.inf)
        np.testing.assert_array_equal(np.argmax(logits, axis=1), torch_actions)
        seen += len(raw)
        actions = np.array([rng.choice(np.flatnonzero(m)) for m in masks])
        raw, *_ = normaliser.venv.step(actions)
    assert seen == 240
    normaliser.close()


def test_the_trained_weights_run_as_a_policy(trained):
    _result, out = trained
    policy = LearnedPolicy(out / "weights.npz")
    first = run_trials(check_config(120.0), policy, 2, base_seed=9)
    again = run_trials(check_config(120.0), LearnedPolicy(out / "weights.npz"), 2, base_seed=9)
    assert first.deposited == again.deposited
    res = runner.invoke(
        app,
        ["run", "--policy", "learned", "--weights", str(out / "weights.npz"), "--robots", "4", "--arena", "6",
         "--duration", "120", "--trials", "2", "--seed", "9", "--json"],
        catch_exceptions=False,
    )  # fmt: skip
    assert res.exit_code == 0, res.output


def test_learn_command_end_to_end(tmp_path):
    out = tmp_path / "run"
    res = runner.invoke(
        app,
        ["learn", "--out", str(out), "--timesteps", "64", "--envs", "2", "--n-steps", "32", "--duration",
         "120", "--eval-trials", "1", "--threads", "1"],
        catch_exceptions=False,
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    for name in ("weights.npz", "learning_curve.csv", "learning_curve.png"):
        assert (out / name).is_file(), name
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "held-out seeds 0..0" in res.stdout
    assert load_weights(out / "weights.npz").provenance["settings"]["envs"] == 2


@pytest.mark.slow
def test_a_stopped_learn_keeps_its_checkpoint_and_the_weights_so_far(tmp_path):
    """``learn`` stopped (SIGINT) after its first checkpoint: it says so (exit 130) and writes the network
    as it was, marked incomplete, beside the checkpoint."""
    out = tmp_path / "run"
    command = [sys.executable, "-c", "from llmforage.cli import main; main()"]
    args = ["learn", "--out", str(out), "--timesteps", "100000000", "--envs", "2", "--n-steps", "16"]
    args += ["--duration", "120", "--threads", "1"]
    path = os.environ.get("PYTHONPATH", "")
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{path}" if path else str(SRC)}
    learn = subprocess.Popen(
        [*command, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        preexec_fn=interruptible,
    )  # fmt: skip
    checkpoint = out / "checkpoint" / "weights.npz"
    _stdout, stderr = stop_when(learn, checkpoint.exists, signal.SIGINT, "learn")
    assert learn.returncode == 130, stderr
    assert "training stopped after" in stderr
    net = load_weights(out / "weights.npz")
    assert net.provenance["complete"] is False and net.provenance["timesteps"] >= 32
    assert load_weights(checkpoint).provenance["complete"] is False


def test_training_is_deterministic_per_seed(trained, tmp_path):
    result, _out = trained
    again = train(TINY, tmp_path / "again")
    other = train(TINY.model_copy(update={"seed": 1}), tmp_path / "other")
    first, second, third = (load_weights(r.weights).arrays() for r in (result, again, other))
    assert all(np.array_equal(first[k], second[k]) for k in first)
    assert not all(np.array_equal(first[k], third[k]) for k in first)
