"""The environments of llmforage.envs (docs/envs.md) against the engine and the LLM prompt, and the engine
support they stand on (Simulation.reset_trials, a frozen trial under advance(until=now)).

Driven by the rules policy (through ``pending_decisions``) an environment must give exactly the deposits of
``Simulation.run`` with RulesPolicy on the same seeds, show the same observations the prompt of each
decision shows, and pay out rewards that sum to the deposits.
"""

from __future__ import annotations

import sys
from collections import defaultdict

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, seed_test

from llmforage.config import paper_training_cell
from llmforage.decisions import observations_from_batch
from llmforage.decisions.features import INDEX, N_ACTIONS, action_masks
from llmforage.engine.codes import Action
from llmforage.engine.sim import Simulation
from llmforage.envs.core import decision_config
from llmforage.envs.pettingzoo import ForagingAECEnv, env, raw_env
from llmforage.envs.single import DecisionEnv
from llmforage.envs.vector import DecisionVectorEnv
from llmforage.policies.cpfa import CPFAPolicy
from llmforage.policies.rules import RulesPolicy
from test_features import _prompt_values

DURATION = 300.0
#: the per-trial arrays of a Simulation's batch
TRIAL_ARRAYS = (
    "robots", "rng", "trials", "items", "ialive", "cstart", "citems", "pher", "tick", "nest_dep",
    "nest_queue", "nest_band",
)  # fmt: skip


def short_cell(duration: float = DURATION):
    return decision_config(paper_training_cell(duration=duration))


class Recorder:
    """RulesPolicy, keeping every decision's prompt body per trial, in the order the engine asked."""

    name = "rules"
    uses_starvation = True

    def __init__(self, whitelist: str = "paper") -> None:
        self.rules = RulesPolicy()
        self.whitelist = whitelist
        self.prompts: dict[int, list[dict]] = defaultdict(list)

    def decide(self, batch):
        for observation in observations_from_batch(batch, self.whitelist):
            self.prompts[observation.trial].append(observation.prompt_dict())
        return self.rules.decide(batch)


def assert_rows_equal(left: Simulation, b: int, right: Simulation, c: int) -> None:
    for name in TRIAL_ARRAYS:
        x, y = getattr(left, name)[b], getattr(right, name)[c]
        if x.dtype.names:
            for field in x.dtype.names:
                assert np.array_equal(x[field], y[field], equal_nan=True), (name, field)
        else:
            assert np.array_equal(x, y, equal_nan=True), name


def rules_loop(sim: Simulation, until: float | None = None) -> None:
    policy = RulesPolicy()
    while True:
        batch = sim.advance(until)
        stop = sim.n_ticks if until is None else min(sim.n_ticks, round(until / sim.dt))
        if len(batch):
            sim.apply(batch, policy.decide(batch))
        elif np.all((sim.tick >= stop) & (sim.trials["logic_done"] == 1)):
            return


# --- engine support -------------------------------------------------------------------------------
def test_a_reset_trial_evolves_like_its_seed_alone():
    cfg = short_cell()
    sim = Simulation([cfg] * 3, [5, 6, 7])
    rules_loop(sim, until=120.0)
    assert np.all(sim.tick == 1200) and sim.trials["deposited"].sum() > 0
    sim.reset_trials([1], [42])
    assert sim.tick[1] == 0 and sim.trials["deposited"][1] == 0
    rules_loop(sim)
    alone = Simulation([cfg], [42])
    alone_results = alone.run(RulesPolicy())
    assert sim.results()[1].as_dict() == alone_results[0].as_dict()
    assert sim.results()[1].seed == 42
    assert_rows_equal(sim, 1, alone, 0)
    # the trials beside it went on as if nothing happened
    others = Simulation([cfg] * 2, [5, 7])
    others.run(RulesPolicy())
    for b, c in ((0, 0), (2, 1)):
        assert_rows_equal(sim, b, others, c)


def test_reset_trials_refuses_bad_rows():
    sim = Simulation([short_cell()] * 2, [1, 2])
    with pytest.raises(ValueError, match="distinct rows"):
        sim.reset_trials([0, 0], [3, 4])
    with pytest.raises(ValueError, match="distinct rows"):
        sim.reset_trials([2], [3])
    with pytest.raises(ValueError, match="1 indices for 2 seeds"):
        sim.reset_trials([0], [3, 4])


def test_a_paused_trial_does_not_move_when_its_stop_is_its_current_time():
    """One trial at a time gets its answers and advances; the others, paused at their requests with
    ``until`` = their own time, stay exactly as they were; the results are those of Simulation.run."""
    cfg = short_cell()
    seeds = [21, 22, 23]
    sim = Simulation([cfg] * 3, seeds)
    policy = RulesPolicy()
    waiting = {}
    batch = sim.advance()
    frozen_checks = 0
    while True:
        for b in np.unique(batch.trial).tolist():
            waiting[b] = batch.select(batch.trial == b)
        if not waiting:
            assert sim.done
            break
        b = min(waiting)
        part = waiting.pop(b)
        sim.apply(part, policy.decide(part))
        before = {k: (sim.robots[k].copy(), int(sim.tick[k])) for k in waiting}
        batch = sim.advance(np.where(np.arange(3) == b, DURATION, sim.times))
        assert set(np.unique(batch.trial).tolist()) <= {b}
        for k, (robots, tick) in before.items():
            assert sim.tick[k] == tick
            assert sim.robots[k].tobytes() == robots.tobytes()
            frozen_checks += 1
    assert frozen_checks > 50
    plain = Simulation([cfg] * 3, seeds)
    expected = plain.run(RulesPolicy())
    assert [r.as_dict() for r in sim.results()] == [r.as_dict() for r in expected]


# --- the vector environment -----------------------------------------------------------------------
def first_episodes(env, policy=None, whitelist: str = "paper"):
    """Drive ``env`` (vector) with RulesPolicy until every sub-environment ended its first episode;
    returns per sub-env the observations, masks, infos rows and rewards of that episode, its final info
    and the seeds the autoresets drew."""
    policy = policy or RulesPolicy()
    n = env.num_envs
    obs, info = env.reset()
    episode = [defaultdict(list) for _ in range(n)]
    done = np.zeros(n, dtype=bool)
    final = [None] * n
    new_seeds = []
    while not done.all():
        masks = env.action_masks()
        for i in np.flatnonzero(~done):
            episode[i]["obs"].append(obs[i].copy())
            episode[i]["mask"].append(masks[i].copy())
            episode[i]["robot"].append(int(info["robot"][i]))
            episode[i]["time"].append(float(info["time"][i]))
        actions = policy.decide(env.pending_decisions()).action.astype(np.int64)
        obs, rewards, terminations, truncations, info = env.step(actions)
        assert not terminations.any()
        for i in np.flatnonzero(~done):
            episode[i]["reward"].append(float(rewards[i]))
        for i in np.flatnonzero(truncations):
            assert info["_final_obs"][i] and info["final_observation"][i] is info["final_obs"][i]
            if not done[i]:
                final[i] = {k: info["final_info"][k][i] for k in ("trial_seed", "deposited", "decisions")}
                done[i] = True
            new_seeds.append(int(info["trial_seed"][i]))
    return episode, final, new_seeds


def test_vector_env_with_the_rules_gives_the_deposits_and_prompts_of_simulation_run():
    cfg = short_cell()
    seeds = [100, 101, 102, 103]
    recorder = Recorder()
    expected = Simulation([cfg] * 4, seeds).run(recorder)
    env = DecisionVectorEnv(cfg, 4, seed=100)
    episode, final, new_seeds = first_episodes(env)
    for i, result in enumerate(expected):
        assert final[i]["trial_seed"] == seeds[i]
        assert final[i]["deposited"] == result.deposited
        assert sum(episode[i]["reward"]) == result.deposited
        prompts = recorder.prompts[i]
        assert final[i]["decisions"] == len(prompts) == len(episode[i]["obs"])
        for obs, mask, robot, time, body in zip(
            episode[i]["obs"], episode[i]["mask"], episode[i]["robot"], episode[i]["time"], prompts,
            strict=True,
        ):  # fmt: skip
            for name, value in _prompt_values(body).items():
                assert obs[INDEX[name]] == pytest.approx(float(value), abs=0.0051), (name, body)
            assert {Action(k).name for k in np.flatnonzero(mask)} == set(body["allowed_actions"])
            assert body["robot_id"] == f"tb0_{robot}"
            assert round(time, 2) == body["sim_time_sec"]
    assert all(r.deposited > 0 for r in expected)
    # autoresets take the next unused seeds, in order of sub-environment within a step
    assert len(new_seeds) >= 4 and new_seeds == list(range(104, 104 + len(new_seeds)))


def test_vector_env_feasible_whitelist_masks_equal_the_feasible_prompt():
    cfg = short_cell(200.0)
    recorder = Recorder("feasible")
    expected = Simulation([cfg] * 2, [7, 8]).run(recorder)
    env = DecisionVectorEnv(cfg, 2, seed=7, whitelist="feasible")
    episode, final, _ = first_episodes(env)
    for i in range(2):
        assert final[i]["deposited"] == expected[i].deposited
        for mask, body in zip(episode[i]["mask"], recorder.prompts[i], strict=True):
            assert {Action(k).name for k in np.flatnonzero(mask)} == set(body["allowed_actions"])


def test_vector_env_reset_seeds_infos_and_spaces():
    cfg = short_cell(200.0)
    env = DecisionVectorEnv(cfg, 3)
    obs, info = env.reset(seed=50)
    assert obs.shape == (3, 22) and obs.dtype == np.float32 and obs in env.observation_space
    assert info["trial_seed"].tolist() == [50, 51, 52] and info["_trial_seed"].all()
    assert env.action_masks().shape == (3, N_ACTIONS) and env.action_masks().dtype == bool
    assert env.action_space.nvec.tolist() == [N_ACTIONS] * 3
    # an unseeded reset goes on with unused seeds; a seeded one repeats exactly
    _, info = env.reset()
    assert info["trial_seed"].tolist() == [53, 54, 55]
    again, info = env.reset(seed=50)
    assert np.array_equal(again, obs) and info["trial_seed"].tolist() == [50, 51, 52]
    # unseeded from the start: a drawn base seed, recorded
    drawn = DecisionVectorEnv(cfg, 2)
    _, info = drawn.reset()
    first = int(info["trial_seed"][0])
    assert info["trial_seed"].tolist() == [first, first + 1]
    assert DecisionVectorEnv(cfg, 1, seed=9).reset()[1]["trial_seed"].tolist() == [9]


def test_masked_action_fallback_is_the_cpfa_choice():
    """Every action masked out: ``masked_action="fallback"`` carries out the CPFA's choice, so the trials
    are those of Simulation.run with the CPFA policy (starvation on)."""
    cfg = short_cell(200.0)
    expected = Simulation([cfg] * 2, [3, 4]).run(CPFAPolicy())
    env = DecisionVectorEnv(cfg, 2, seed=3, masked_action="fallback")
    env.reset()
    done = np.zeros(2, dtype=bool)
    deposited = [0, 0]
    while not done.all():
        masks = env.action_masks()
        wrong = np.argmin(masks, axis=1)  # an action each decision rules out
        _, _, _, truncations, info = env.step(wrong)
        assert info["masked_out"].all()
        for i in np.flatnonzero(truncations & ~done):
            deposited[i] = int(info["final_info"]["deposited"][i])
            done[i] = True
    assert deposited == [r.deposited for r in expected]


# --- the single environment -----------------------------------------------------------------------
def test_single_env_with_the_rules_gives_the_deposits_of_simulation_run():
    cfg = short_cell()
    expected = Simulation([cfg], [31]).run(RulesPolicy())[0]
    env = DecisionEnv(cfg, seed=31)
    obs, info = env.reset()
    assert info["trial_seed"] == 31 and obs.shape == (22,)
    rewards = []
    truncated = False
    while not truncated:
        action = int(RulesPolicy().decide(env.pending_decisions()).action[0])
        assert env.action_masks()[action]
        obs, reward, terminated, truncated, info = env.step(action)
        assert terminated is False
        rewards.append(reward)
    assert sum(rewards) == expected.deposited == info["deposited"]
    assert info["decisions"] == len(rewards) == expected.requests
    assert not env.action_masks().any()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    assert env.reset()[1]["trial_seed"] == 32


def test_single_env_passes_gymnasium_check_env():
    """check_env steps with actions drawn without the mask (one before a reset), which the default
    ``masked_action="raise"`` refuses by design; ``fallback`` gives every action a meaning."""
    check_env(DecisionEnv(short_cell(150.0), masked_action="fallback"), skip_render_check=True)


# --- the PettingZoo environment -------------------------------------------------------------------
def test_pettingzoo_api_test_and_seed_test():
    api_test(env(short_cell(200.0)), num_cycles=1000)
    seed_test(lambda: env(short_cell(200.0)), num_cycles=500)
    seed_test(lambda: env(short_cell(200.0), reward="robot"), num_cycles=500)


@pytest.mark.parametrize("reward", ["team", "robot"])
def test_pettingzoo_with_the_rules_gives_the_deposits_and_the_rewards_sum_to_them(reward):
    cfg = short_cell()
    expected = Simulation([cfg], [61]).run(RulesPolicy())[0]
    aec = raw_env(cfg, seed=61, reward=reward)
    aec.reset()
    totals = defaultdict(float)
    decisions = 0
    for agent in aec.agent_iter():
        observation, reward_so_far, terminated, truncated, info = aec.last()
        totals[agent] += reward_so_far
        assert info["trial_seed"] == 61
        if terminated or truncated:
            assert not observation["action_mask"].any()
            aec.step(None)
            continue
        decision = aec.pending_decisions()
        assert agent == f"tb0_{int(decision.robot[0])}"
        assert np.array_equal(observation["action_mask"], action_masks(decision)[0])
        # only the selected robot may act
        others = [a for a in aec.agents if a != agent]
        assert not any(aec.observe(a)["action_mask"].any() for a in others)
        aec.step(int(RulesPolicy().decide(decision).action[0]))
        decisions += 1
    assert decisions == expected.requests
    if reward == "team":
        assert set(totals.values()) == {float(expected.deposited)}
    else:
        assert [totals[f"tb0_{k}"] for k in range(6)] == [float(d) for d in expected.deposits_by_robot]
        assert sum(totals.values()) == expected.deposited


# --- bad input ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda c: DecisionVectorEnv(c, 2, reward="robot"), r"reward = 'robot'; allowed: team .*pettingzoo"),
        (lambda c: DecisionVectorEnv(c, 2, reward="deposits"), "reward = 'deposits'; allowed: team"),
        (lambda c: DecisionEnv(c, reward="nope"), "reward = 'nope'; allowed: team"),
        (lambda c: ForagingAECEnv(c, reward="nope"), "reward = 'nope'; allowed: team, robot"),
        (
            lambda c: DecisionVectorEnv(c, 2, whitelist="everything"),
            "whitelist = 'everything'; allowed: paper",
        ),
        (lambda c: ForagingAECEnv(c, whitelist="all"), "whitelist = 'all'; allowed: paper, feasible"),
        (lambda c: DecisionVectorEnv(c, 0), "num_envs = 0; allowed: an integer >= 1"),
        (lambda c: DecisionVectorEnv(c, -3), "num_envs = -3"),
        (lambda c: DecisionVectorEnv(c, 2.0), "num_envs = 2.0"),
        (
            lambda c: DecisionVectorEnv(c, 2, masked_action="ignore"),
            "masked_action = 'ignore'; allowed: raise",
        ),
        (lambda c: DecisionVectorEnv(c, 2, seed=-1), r"seed = -1; allowed: an integer in \[0, 2\*\*62\]"),
        (lambda c: DecisionEnv(c, seed=1.5), "seed = 1.5"),
        (lambda c: DecisionVectorEnv({"robots": 6}, 2), "config: expected a llmforage.config.SimConfig"),
    ],
)
def test_bad_construction_is_refused_naming_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make(short_cell(100.0))


def test_bad_actions_are_refused_naming_the_field():
    vec = DecisionVectorEnv(short_cell(200.0), 3, seed=1)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros(3, dtype=np.int64))
    vec.reset()
    masks = vec.action_masks()
    good = np.argmax(masks, axis=1)
    with pytest.raises(ValueError, match=r"actions: expected shape \(3,\).*got \(2,\)"):
        vec.step(good[:2])
    with pytest.raises(ValueError, match=r"integer action codes 0\.\.4, got dtype float64"):
        vec.step(good.astype(np.float64))
    with pytest.raises(
        ValueError, match=r"actions\[1\] = 7: not an action code; allowed: 0 USE_SITE_FIDELITY"
    ):
        vec.step(np.array([good[0], 7, good[2]]))
    bad = good.copy()
    bad[2] = int(np.argmin(masks[2]))
    allowed = ", ".join(f"{k} {Action(k).name}" for k in np.flatnonzero(masks[2]))
    with pytest.raises(
        ValueError, match=rf"actions\[2\] = {bad[2]} \({Action(bad[2]).name}\) is masked out: "
    ):
        vec.step(bad)
    with pytest.raises(ValueError, match=f"allows {allowed} "):
        vec.step(bad)
    # a refused step changed nothing
    assert np.array_equal(vec.action_masks(), masks)
    vec.step(good)
    with pytest.raises(ValueError, match="no reset options"):
        vec.reset(options={"seeds": [1]})

    single = DecisionEnv(short_cell(200.0), seed=1)
    single.reset()
    wrong = int(np.argmin(single.action_masks()))
    with pytest.raises(ValueError, match=rf"^action = {wrong} \({Action(wrong).name}\) is masked out"):
        single.step(wrong)
    with pytest.raises(ValueError, match="one action code, got shape"):
        single.step([0, 1])

    aec = env(short_cell(200.0), seed=1)
    aec.reset()
    wrong = int(np.argmin(aec.observe(aec.agent_selection)["action_mask"]))
    with pytest.raises(ValueError, match=rf"action = {wrong} .*is masked out: {aec.agent_selection}'s"):
        aec.step(wrong)
    with pytest.raises(ValueError, match="action = None"):
        aec.step(None)


def test_a_trial_too_short_for_any_decision_is_refused():
    with pytest.raises(ValueError, match=r"trial.duration = 5 s: the trial of seed 0 ends before any robot"):
        DecisionEnv(short_cell(5.0), seed=0).reset()


def test_a_missing_extra_names_the_install_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "gymnasium", None)
    monkeypatch.delitem(sys.modules, "llmforage.envs.vector")
    with pytest.raises(ImportError, match=r"pip install 'llmforage\[env\]'"):
        import llmforage.envs.vector  # noqa: F401
