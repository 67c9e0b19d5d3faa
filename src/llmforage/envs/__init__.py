"""Reinforcement-learning environments over LLM-Foraging's three decision points (docs/envs.md).

- :class:`~llmforage.envs.vector.DecisionVectorEnv`: a Gymnasium vector environment of ``num_envs`` trials
  in one Simulation, same-step autoreset, ``action_masks()``;
- :class:`~llmforage.envs.single.DecisionEnv`: a Gymnasium environment of one trial;
- :class:`~llmforage.envs.pettingzoo.ForagingAECEnv` (``env()``, ``raw_env()``): a PettingZoo AEC
  environment whose agents are the robots.

Each decision's observation is the robot's local state that the LLM prompt shows, as the 22 numbers of
:mod:`llmforage.decisions.features`, and its action mask is the prompt's ``allowed_actions``; an action is an
:class:`~llmforage.engine.codes.Action` code.  This layer imports config, world, engine and decisions only
(docs/design.md, "Layers"), and needs the optional extra ``env`` (gymnasium, pettingzoo): the classes are
imported on first use, and a missing extra raises one ImportError naming ``pip install 'llmforage[env]'``.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "DecisionVectorEnv": "llmforage.envs.vector",
    "DecisionEnv": "llmforage.envs.single",
    "ForagingAECEnv": "llmforage.envs.pettingzoo",
    "env": "llmforage.envs.pettingzoo",
    "raw_env": "llmforage.envs.pettingzoo",
}


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'llmforage.envs' has no attribute {name!r}")


__all__ = sorted(_EXPORTS)
