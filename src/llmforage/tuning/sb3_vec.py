"""The decision environment as a stable-baselines3 VecEnv, for training the learned policy
(docs/llm-foraging.md, "Learned policy"); imports stable-baselines3, so only :mod:`llmforage.tuning.rl`
imports it, and only when it trains.

:class:`~llmforage.envs.vector.DecisionVectorEnv` is a gymnasium VectorEnv whose sub-envs reset
themselves in the same step (gymnasium's same-step autoreset): the observation a finished sub-env returns
is already its next trial's first decision and the finished trial's last one is in the step's infos.  SB3
wants that last observation as ``infos[i]["terminal_observation"]`` and a list of per-env info dicts; this
adapter gives them, with SB3's ``"episode"`` entry (the trial's summed reward -- its team deposits -- and
its number of decisions), and answers sb3-contrib's MaskablePPO, which reads the masks with
``env_method("action_masks")``.

A trial that reaches its duration ends the episode as a *termination*, not a time-limit truncation, unless
``bootstrap_time_limit``: the observation carries ``sim_time_sec``, so the horizon is part of the state and
nothing is earned after the trial's end (bootstrapping the value of its last observation would credit
deposits that cannot happen).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

#: Where gymnasium's same-step autoreset puts a finished sub-env's last observation (1.x, then 0.29).
FINAL_OBS_KEYS = ("final_obs", "final_observation")
FINAL_INFO_KEYS = ("final_info",)


def _row(value: Any, i: int) -> Any:
    if isinstance(value, np.ndarray) and value.ndim >= 1:
        return value[i]
    if isinstance(value, list | tuple):
        return value[i]
    return value


def _sub_info(infos: dict[str, Any], i: int) -> dict[str, Any]:
    """Sub-env ``i``'s entries of a gymnasium vector info dict (the keys its ``_key`` mask marks)."""
    out: dict[str, Any] = {}
    for key, value in infos.items():
        if key.startswith("_") or key in FINAL_OBS_KEYS or key in FINAL_INFO_KEYS:
            continue
        present = infos.get(f"_{key}")
        if present is not None and not bool(_row(present, i)):
            continue
        out[key] = _row(value, i)
    return out


class DecisionSB3VecEnv(VecEnv):
    """``env`` (a DecisionVectorEnv) as an SB3 VecEnv; ``seed``: the first reset's base trial seed."""

    def __init__(self, env: Any, seed: int, bootstrap_time_limit: bool = False) -> None:
        self.env = env
        mode = getattr(env, "metadata", {}).get("autoreset_mode")
        if mode is not None and getattr(mode, "name", str(mode)).upper() not in ("SAME_STEP", "SAME-STEP"):
            raise ValueError(f"the decision env's autoreset mode is {mode}; this adapter needs same-step")
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self.base_seed = int(seed)
        self.bootstrap_time_limit = bool(bootstrap_time_limit)
        self._actions: np.ndarray | None = None
        self._resets = 0
        self._returns = np.zeros(self.num_envs, dtype=np.float64)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._started = time.perf_counter()
        #: Every finished trial: its seed, the deposits the episode's rewards summed to, its decisions.
        self.finished: list[dict[str, Any]] = []

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is not None:
            self.base_seed = int(seed)
        return [self.base_seed + i for i in range(self.num_envs)]

    def reset(self) -> np.ndarray:
        # a later reset (a second learn()) starts from seeds far beyond any the first could have drawn
        seed = self.base_seed + self._resets * 1_000_000_000
        self._resets += 1
        obs, infos = self.env.reset(seed=seed)
        self._returns[:] = 0.0
        self._lengths[:] = 0
        self.reset_infos = [_sub_info(infos, i) for i in range(self.num_envs)]
        return np.asarray(obs, dtype=np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)

    def step_wait(self):
        obs, rewards, terminations, truncations, infos = self.env.step(self._actions)
        rewards = np.asarray(rewards, dtype=np.float32)
        dones = np.asarray(terminations, dtype=bool) | np.asarray(truncations, dtype=bool)
        self._returns += rewards
        self._lengths += 1
        final_obs = next((infos[k] for k in FINAL_OBS_KEYS if k in infos), None)
        final_info = next((infos[k] for k in FINAL_INFO_KEYS if k in infos), None)
        out: list[dict[str, Any]] = []
        for i in range(self.num_envs):
            info = _sub_info(infos, i)
            if dones[i]:
                if final_obs is None:
                    raise ValueError("the decision env ended a trial without its final observation")
                ended = _sub_info(final_info, i) if isinstance(final_info, dict) else {}
                info["terminal_observation"] = np.asarray(final_obs[i], dtype=np.float32)
                info["TimeLimit.truncated"] = bool(
                    self.bootstrap_time_limit and truncations[i] and not terminations[i]
                )
                episode = {
                    "r": float(self._returns[i]),
                    "l": int(self._lengths[i]),
                    "t": round(time.perf_counter() - self._started, 6),
                }
                info["episode"] = episode
                self.finished.append(
                    {
                        "trial_seed": int(ended.get("trial_seed", -1)),
                        "deposited": int(ended.get("deposited", round(self._returns[i]))),
                        "reward": episode["r"],
                        "decisions": episode["l"],
                    }
                )
                self._returns[i] = 0.0
                self._lengths[i] = 0
            out.append(info)
        return np.asarray(obs, dtype=np.float32), rewards, dones, out

    def action_masks(self) -> np.ndarray:
        return np.asarray(self.env.action_masks(), dtype=bool)

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self, attr_name) if attr_name == "action_masks" else getattr(self.env, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"the decision env's {attr_name!r} is not set per sub-env")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs):
        rows = list(self._get_indices(indices))
        if method_name == "action_masks":
            masks = self.action_masks()
            return [masks[i] for i in rows]
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result for _ in rows]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
