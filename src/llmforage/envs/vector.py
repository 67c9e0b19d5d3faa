"""DecisionVectorEnv: ``num_envs`` LLM-Foraging trials of one Simulation as a Gymnasium vector environment
(docs/envs.md, "The environments").

One controller decides for whichever robot of a trial is at a decision point (the shared-parameter
view): sub-environment i is trial i, and each step answers the decision it shows.  The trials step
together in one engine call, each on its own clock; a trial whose pause is fully answered advances to its
next decision point while the others wait at theirs.

Autoreset is Gymnasium's **same-step** mode (``metadata["autoreset_mode"] = AutoresetMode.SAME_STEP``,
docs/envs.md, "Autoreset"): in the step where trial i reaches its end, ``truncations[i]`` is True,
``rewards[i]`` is the ended episode's last reward, the observation is the first decision of the next
episode (a fresh trial of the next unused seed, put into row i while the others go on), and
``infos["final_obs"][i]`` (also ``infos["final_observation"]``) and ``infos["final_info"]`` describe the
end of the episode.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from llmforage.config.models import SimConfig
from llmforage.decisions.features import N_ACTIONS, N_FEATURES
from llmforage.engine.requests import DecisionBatch
from llmforage.envs.core import MISSING_EXTRA, DecisionStream, SeedPlan, check_choice

try:
    from gymnasium import spaces
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError as error:  # the optional extra
    raise ImportError(MISSING_EXTRA) from error

#: Reward variants of the single-stream environments: the trial's deposits.  Per-robot credit needs one
#: stream per robot: the multi-agent environment's ``reward="robot"`` (llmforage.envs.pettingzoo).
REWARDS = ("team",)
_REWARD_HINT = " (per-robot rewards: llmforage.envs.pettingzoo, reward='robot')"
#: The info keys every step and reset gives, one value per sub-environment.
INFO_KEYS = ("trial_seed", "robot", "event", "time", "deposited", "masked_out")


def observation_space() -> spaces.Box:
    """One decision's observation: the 22 features of decisions.features, float32."""
    return spaces.Box(-np.inf, np.inf, (N_FEATURES,), np.float32)


class DecisionVectorEnv(VectorEnv):
    """``num_envs`` trials of ``config`` stepping together; see the module docstring.

    - ``reset(seed=s)``: trial i gets seed s + i; later episodes (autoresets, unseeded resets) take the
      next unused seeds s + num_envs, s + num_envs + 1, ... in order of sub-environment.  An unseeded
      first reset uses the constructor's ``seed``, or draws one from fresh entropy; every episode's seed
      is in ``infos["trial_seed"]``.
    - ``step(actions)``: one action code (engine.codes.Action) per sub-environment, allowed by its
      ``action_masks()`` row; an action the mask rules out raises ValueError naming it and the allowed
      ones (``masked_action="raise"``), or is replaced by the CPFA's choice for that decision and
      flagged in ``infos["masked_out"]`` (``masked_action="fallback"``).
    - reward: the trial's deposits credited from the previous observation of that sub-environment (the
      start of its trial, for its first step) to the next one; over an episode they sum to the trial's
      deposits.  ``terminations`` are always False; the trial's end is a time limit (``truncations``).
    """

    metadata: ClassVar[dict] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        config: SimConfig,
        num_envs: int,
        *,
        seed: int | None = None,
        reward: str = "team",
        whitelist: str = "paper",
        masked_action: str = "raise",
    ) -> None:
        self.reward = check_choice("reward", reward, REWARDS, _REWARD_HINT)
        self._stream = DecisionStream(config, num_envs, whitelist, masked_action)
        self._seeds = SeedPlan(seed)
        self.config = self._stream.config
        self.whitelist = whitelist
        self.masked_action = masked_action
        self.num_envs = self._stream.n
        self.single_observation_space = observation_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.action_space = spaces.MultiDiscrete([N_ACTIONS] * self.num_envs)
        self.render_mode = None
        self._true = np.ones(self.num_envs, dtype=bool)

    # --- the Gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        if options:
            raise ValueError(f"options = {options!r}: DecisionVectorEnv takes no reset options")
        super().reset(seed=seed)
        self._stream.start(self._seeds.take(self.num_envs, seed))
        return self._observe(np.zeros(self.num_envs, dtype=bool))

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        stream = self._stream
        if stream.sim is None:
            raise RuntimeError("DecisionVectorEnv: call reset() before step()")
        actions = stream.check_actions(actions, "actions")
        ended, masked_out = stream.answer(actions)
        team, _ = stream.credit()
        rewards = team.astype(np.float32)
        truncations = ended.copy()
        final = None
        if ended.any():
            final = self._final(ended)
            rows = np.flatnonzero(ended)
            # a new episode's deposits before its first decision are credited in its first step
            stream.restart(rows, self._seeds.take(len(rows)))
        obs, infos = self._observe(masked_out)
        if final is not None:
            infos.update(final)
        return obs, rewards, np.zeros(self.num_envs, dtype=bool), truncations, infos

    def action_masks(self) -> np.ndarray:
        """(num_envs, 5) bool: the actions each sub-environment's current decision allows (MaskablePPO's
        convention)."""
        self._check_started()
        return self._stream.current()[1]

    def pending_decisions(self) -> DecisionBatch:
        """Row i: sub-environment i's current decision as the engine's DecisionBatch row, which any policy
        of llmforage.policies answers (``RulesPolicy().decide(env.pending_decisions()).action``)."""
        self._check_started()
        return self._stream.pending_decisions()

    @property
    def simulation(self):
        """The engine's Simulation of the current trials (read it; do not step it)."""
        return self._stream.sim

    def close_extras(self, **kwargs) -> None:
        self._stream.sim = None

    # --- helpers -------------------------------------------------------------------------------------
    def _check_started(self) -> None:
        if self._stream.sim is None:
            raise RuntimeError("DecisionVectorEnv: call reset() first")

    def _observe(self, masked_out: np.ndarray) -> tuple[np.ndarray, dict]:
        stream = self._stream
        rows, cursor = stream._rows, stream.cursor
        obs = stream.obs[rows, cursor]
        infos = {
            "trial_seed": stream.sim._seed_array.copy(),
            "robot": stream.robot[rows, cursor],
            "event": stream.event[rows, cursor],
            "time": stream.time[rows, cursor],
            "deposited": stream.sim.trials["deposited"].copy(),
            "masked_out": masked_out,
        }
        for key in INFO_KEYS:
            infos[f"_{key}"] = self._true.copy()
        return obs, infos

    def _final(self, ended: np.ndarray) -> dict:
        """The ended episodes' last observation (the decision just answered: no decision follows the end
        of a trial) and their totals, in Gymnasium's same-step form."""
        stream = self._stream
        rows = np.flatnonzero(ended)
        final_obs = np.empty(self.num_envs, dtype=object)
        for row, slot in zip(rows.tolist(), stream.answered[rows].tolist(), strict=True):
            final_obs[row] = stream.obs[row, slot].copy()
        final_info = {
            "trial_seed": np.where(ended, stream.sim._seed_array, 0),
            "deposited": np.where(ended, stream.sim.trials["deposited"], 0),
            "decisions": np.where(ended, stream.decisions, 0),
            "time": np.where(ended, stream.sim.times, 0.0),
        }
        for key in list(final_info):
            final_info[f"_{key}"] = ended.copy()
        return {
            "final_obs": final_obs,
            "_final_obs": ended.copy(),
            "final_observation": final_obs,
            "_final_observation": ended.copy(),
            "final_info": final_info,
            "_final_info": ended.copy(),
        }


__all__ = ["INFO_KEYS", "REWARDS", "DecisionVectorEnv", "observation_space"]
