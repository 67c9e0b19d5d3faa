"""ForagingAECEnv: one LLM-Foraging trial as a PettingZoo environment whose agents are the robots
(docs/envs.md, "The environments").

AEC, not Parallel: a robot decides only at its own decision points, which come one robot at a time and at
times of their own (a deposit, an empty-handed return, a fruitless search), and most ticks no robot
decides at all.  AEC's ``agent_selection`` is exactly "the robot whose decision is due"; a Parallel step
would ask every robot for an action each step and need a no-op for the robots that have nothing to decide,
which the engine does not have.  Robots that reach their decision points at the same tick are selected
one after the other in robot order and their answers are applied together, as ``Simulation.run`` does.

Agents ``tb0_<k>`` (the prompt's robot ids).  ``observe(agent)`` is a Dict: ``observation`` the robot's
latest decision (decisions.features; zeros before its first) and ``action_mask`` the actions it may take
now (all 0 unless it is ``agent_selection``).  Rewards: ``team`` gives every robot the trial's deposits of
each step, ``robot`` each robot the deposits it made itself; over the episode they sum to the trial's
deposits (team, for every robot) or to each robot's own deposits.  The trial's end truncates every agent.

``env(...)`` is ``raw_env(...)`` inside PettingZoo's OrderEnforcingWrapper, as PettingZoo's own
environments are built.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from llmforage.config.models import SimConfig
from llmforage.config.presets import paper_training_cell
from llmforage.decisions.features import N_ACTIONS, N_FEATURES
from llmforage.decisions.observation import robot_id
from llmforage.envs.core import MISSING_EXTRA, StreamEnv
from llmforage.envs.vector import observation_space as features_space

try:
    from gymnasium import spaces
    from pettingzoo import AECEnv
    from pettingzoo.utils import wrappers
except ImportError as error:  # the optional extra
    raise ImportError(MISSING_EXTRA) from error

#: Reward variants: every robot gets the trial's deposits, or each robot its own.
REWARDS = ("team", "robot")


class ForagingAECEnv(StreamEnv, AECEnv):
    """The robots of one trial of ``config`` as AEC agents; see the module docstring.

    ``reset(seed=s)`` runs the trial of seed s; each later unseeded reset takes the next seed; an unseeded
    first reset uses the constructor's ``seed`` or draws one.  ``step(action)``: the action code of
    ``agent_selection``'s decision, one its ``action_mask`` allows; one it rules out raises ValueError
    naming it and the allowed ones (``masked_action="raise"``) or is replaced by the CPFA's choice
    (``"fallback"``).  ``reset`` accepts ``options`` and uses none (PettingZoo's api_test passes some).
    """

    metadata: ClassVar[dict] = {
        "name": "llmforage_foraging_v0",
        "render_modes": [],
        "is_parallelizable": False,
    }
    REWARDS = REWARDS

    def __init__(
        self,
        config: SimConfig,
        *,
        seed: int | None = None,
        reward: str = "team",
        whitelist: str = "paper",
        masked_action: str = "raise",
    ) -> None:
        AECEnv.__init__(self)
        self._setup(config, 1, seed, reward, whitelist, masked_action)
        robots = self._stream.robots
        self.possible_agents = [robot_id(k) for k in range(robots)]
        self._index = {agent: k for k, agent in enumerate(self.possible_agents)}
        # one space object per agent (PettingZoo seeds each agent's own)
        self.observation_spaces = {
            agent: spaces.Dict(
                {
                    "observation": features_space(),
                    "action_mask": spaces.Box(0, 1, (N_ACTIONS,), np.int8),
                }
            )
            for agent in self.possible_agents
        }
        self.action_spaces = {agent: spaces.Discrete(N_ACTIONS) for agent in self.possible_agents}
        self.agents: list[str] = []
        self._latest = np.zeros((robots, N_FEATURES), dtype=np.float32)

    def observation_space(self, agent: str) -> spaces.Dict:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        self._stream.start(seed)
        self._over = False
        self._latest[:] = 0.0
        self._note_pause()
        self.agents = list(self.possible_agents)
        self.rewards = dict.fromkeys(self.agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0.0)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        self.infos = self._infos()
        self.agent_selection = self._selected()

    def observe(self, agent: str) -> dict[str, np.ndarray]:
        mask = np.zeros(N_ACTIONS, dtype=np.int8)
        if not self._over and agent == self.agent_selection:
            mask[:] = self._stream.current()[1][0]
        return {"observation": self._latest[self._index[agent]].copy(), "action_mask": mask}

    def step(self, action: int | None) -> None:
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        if action is None:
            raise ValueError(f"action = None for {agent}, which has a decision to take")
        stream = self._stream
        row = stream.row[0]
        before = int(stream.cursor[row])
        ended, _ = stream.answer(stream.one_action(action), "action")
        self._cumulative_rewards[agent] = 0.0
        team, own = stream.credit()
        if self.reward == "team":
            self.rewards = dict.fromkeys(self.agents, float(team[0]))
        else:
            self.rewards = {name: float(own[0, self._index[name]]) for name in self.agents}
        if ended[0]:
            self._over = True
            self.truncations = dict.fromkeys(self.agents, True)
            self.agent_selection = self.agents[0]
        else:
            if int(stream.cursor[row]) <= before:  # a new pause began
                self._note_pause()
            self.agent_selection = self._selected()
        self.infos = self._infos()
        self._accumulate_rewards()

    def close(self) -> None:
        self._stream.sim = None

    # --- helpers -------------------------------------------------------------------------------------
    def _note_pause(self) -> None:
        """The robots of the pause just begun: their decision is now their latest observation."""
        stream = self._stream
        row = stream.row[0]
        n = int(stream.pending[row])
        self._latest[stream.robot[row, :n]] = stream.obs[row, :n]

    def _selected(self) -> str:
        return self.possible_agents[int(self._stream.shown()[0][0])]

    def _infos(self) -> dict[str, dict]:
        stream = self._stream
        seed = int(stream.trial_seeds()[0])
        team = int(stream.deposited()[0])
        own = stream.sim.robots["deposits"][stream.row[0]]
        return {
            agent: {"trial_seed": seed, "deposited": int(own[self._index[agent]]), "team_deposited": team}
            for agent in self.agents
        }


def raw_env(config: SimConfig | None = None, **kwargs) -> ForagingAECEnv:
    """The environment itself; ``config`` defaults to the paper's training cell (6 robots, 8 x 8 m, 128
    powerlaw, 720 s)."""
    return ForagingAECEnv(paper_training_cell() if config is None else config, **kwargs)


def env(config: SimConfig | None = None, **kwargs) -> wrappers.OrderEnforcingWrapper:
    """``raw_env`` in PettingZoo's OrderEnforcingWrapper (no step or observe before reset)."""
    return wrappers.OrderEnforcingWrapper(raw_env(config, **kwargs))


__all__ = ["REWARDS", "ForagingAECEnv", "env", "raw_env"]
