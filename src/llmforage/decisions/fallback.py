"""Fallbacks by reason, and the infeasible-action rule (docs/llm-foraging.md, "Fallback").

On timeout (30 s), transport error, parse error, or an action outside the whitelist the robot takes the
CPFA parameter-driven choice for that event -- the cascade at the nest, the vanilla give-up odds
1 - (1 - p_r)^(T_q / 0.5 s) at starvation -- which is exactly :func:`llmforage.engine.cascade.cascade_actions`
for that row; every fallback is counted by its reason.  A client that fails in a way that is none of these
(an exception that is not a timeout or a transport failure: a backend bug, an unreadable SDK object) is
``backend_error``, counted apart so a broken backend is not mistaken for a flaky network.

An answer can also be *allowed but infeasible* (FOLLOW_PHEROMONE with no pheromone, USE_SITE_FIDELITY with no
remembered site; a CHOICE of docs/llm-foraging.md, "Three decision points"). The engine's ``apply``
degrades it to UNINFORMED_SEARCH; a policy only counts
it, with :func:`infeasible_mask`, and returns the model's action unchanged so the record shows what the model
really chose.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from llmforage.engine.cascade import cascade_actions
from llmforage.engine.codes import Action
from llmforage.engine.requests import Actions, DecisionBatch


class FallbackReason(StrEnum):
    """Why a decision did not take the model's answer; the values are the metric and log names."""

    TIMEOUT = "timeout"
    TRANSPORT = "transport"
    PARSE = "parse"
    NOT_ALLOWED = "not_allowed"
    BACKEND_ERROR = "backend_error"


#: Reasons that mean the call got no answer from the model at all (what the circuit breaker counts).
NO_ANSWER_REASONS = frozenset(
    {FallbackReason.TIMEOUT, FallbackReason.TRANSPORT, FallbackReason.BACKEND_ERROR}
)


def fallback_actions(batch: DecisionBatch) -> Actions:
    """The CPFA choice for every row; a policy uses the rows whose answer failed."""
    return cascade_actions(batch)


def infeasible_mask(batch: DecisionBatch, action: np.ndarray) -> np.ndarray:
    """Rows whose (allowed) action cannot be carried out and that the engine will degrade."""
    action = np.asarray(action)
    no_pheromone = (action == int(Action.FOLLOW_PHEROMONE)) & (batch.pheromone_count == 0)
    no_site = (action == int(Action.USE_SITE_FIDELITY)) & ~batch.has_site.astype(bool)
    return no_pheromone | no_site
