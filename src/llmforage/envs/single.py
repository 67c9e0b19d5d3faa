"""DecisionEnv: one LLM-Foraging trial as a Gymnasium environment (docs/envs.md, "The environments").

The vector environment's view with one trial: each step answers the decision one robot of the trial is
at (the shared-parameter view), and the episode is the trial.  There is no autoreset: after the step that
ends the trial (``truncated`` True) call ``reset()``.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from llmforage.config.models import SimConfig
from llmforage.decisions.features import N_ACTIONS
from llmforage.engine.requests import DecisionBatch
from llmforage.envs.core import MISSING_EXTRA, DecisionStream, SeedPlan, check_choice
from llmforage.envs.vector import _REWARD_HINT, REWARDS, observation_space

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as error:  # the optional extra
    raise ImportError(MISSING_EXTRA) from error


class DecisionEnv(gymnasium.Env):
    """One trial of ``config``; each step answers the decision shown.

    - ``reset(seed=s)``: the trial of seed s; each later unseeded reset takes the next seed (s + 1, ...).
      An unseeded first reset uses the constructor's ``seed`` or draws one from fresh entropy; the seed is
      ``info["trial_seed"]``.
    - ``step(action)``: an action code (engine.codes.Action) that ``action_masks()`` allows; one it rules
      out raises ValueError naming it and the allowed ones (``masked_action="raise"``), or is replaced by
      the CPFA's choice for that decision and flagged in ``info["masked_out"]`` (``"fallback"``).
    - reward: the trial's deposits credited since the previous observation (since the start, for the
      first step); they sum to the trial's deposits.  The trial's end is a time limit: ``truncated`` True,
      and the observation returned is the decision just answered (no decision follows the end).
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(
        self,
        config: SimConfig,
        *,
        seed: int | None = None,
        reward: str = "team",
        whitelist: str = "paper",
        masked_action: str = "raise",
    ) -> None:
        self.reward = check_choice("reward", reward, REWARDS, _REWARD_HINT)
        self._stream = DecisionStream(config, 1, whitelist, masked_action)
        self._seeds = SeedPlan(seed)
        self.config = self._stream.config
        self.whitelist = whitelist
        self.masked_action = masked_action
        self.observation_space = observation_space()
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.render_mode = None
        self._over = True

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        if options:
            raise ValueError(f"options = {options!r}: DecisionEnv takes no reset options")
        super().reset(seed=seed)
        self._stream.start(self._seeds.take(1, seed))
        self._over = False
        return self._observe(False)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        stream = self._stream
        if stream.sim is None:
            raise RuntimeError("DecisionEnv: call reset() before step()")
        if self._over:
            raise RuntimeError("DecisionEnv: the trial has ended; call reset()")
        a = np.asarray(action)
        if a.shape not in ((), (1,)):
            raise ValueError(f"action: expected one action code, got shape {a.shape}")
        ended, masked_out = stream.answer(stream.check_actions(a.reshape(1), "action"), "action")
        team, _ = stream.credit()
        self._over = bool(ended[0])
        obs, info = self._observe(bool(masked_out[0]))
        if self._over:
            info["decisions"] = int(stream.decisions[0])
        return obs, float(team[0]), False, self._over, info

    def action_masks(self) -> np.ndarray:
        """(5,) bool: the actions the current decision allows (all False once the trial has ended)."""
        if self._stream.sim is None:
            raise RuntimeError("DecisionEnv: call reset() first")
        if self._over:
            return np.zeros(N_ACTIONS, dtype=bool)
        return self._stream.current()[1][0]

    def pending_decisions(self) -> DecisionBatch:
        """The current decision as the engine's one-row DecisionBatch (any llmforage policy answers it)."""
        if self._stream.sim is None or self._over:
            raise RuntimeError("DecisionEnv: no decision is pending; call reset()")
        return self._stream.pending_decisions()

    @property
    def simulation(self):
        """The engine's Simulation of the current trial (read it; do not step it)."""
        return self._stream.sim

    def close(self) -> None:
        self._stream.sim = None
        self._over = True

    def _observe(self, masked_out: bool) -> tuple[np.ndarray, dict]:
        stream = self._stream
        # once the trial has ended, the decision just answered (its rows stay: no pause followed)
        c = int(stream.answered[0] if self._over else stream.cursor[0])
        info = {
            "trial_seed": int(stream.sim._seed_array[0]),
            "robot": int(stream.robot[0, c]),
            "event": int(stream.event[0, c]),
            "time": float(stream.time[0, c]),
            "deposited": int(stream.sim.trials["deposited"][0]),
            "masked_out": masked_out,
        }
        return stream.obs[0, c].copy(), info


__all__ = ["DecisionEnv"]
