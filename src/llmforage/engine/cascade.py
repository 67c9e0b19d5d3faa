"""The vanilla CPFA choices at decision points, vectorized over a DecisionBatch (docs/cpfa.md, "Next trip").

Next trip after a nest arrival (Hecker & Moses 2015; CPFA-ARGoS): (1) if the fidelity flag f is set and
CDF_Pois(c; lambda_sf) > U(0,1), site fidelity; (2) else, if any pheromone exists, follow one chosen by
roulette wheel in proportion to its current weight; (3) else a new uninformed search location.  After a
give-up f is false, so only (2)-(3) remain.

The starvation event does not exist in vanilla CPFA (p_r runs on every 0.5 s check instead); when a policy
must answer it the CPFA way (an LLM fallback), it returns with the vanilla give-up odds over the window,
1 - (1 - p_r)^(T_q / 0.5 s) (docs/llm-foraging.md, "Fallback").
"""

from __future__ import annotations

import numpy as np

from llmforage.engine.codes import Action, Event
from llmforage.engine.cpfa_logic import poisson_cdf as kernel_poisson_cdf
from llmforage.engine.requests import Actions, DecisionBatch


def poisson_cdf(k: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """CDF_Pois(k; lam) = e^-lam * sum_{i=0..floor(k)} lam^i / i!, elementwise; k < 0 gives 0.

    The engine's own kernel (the one pheromone laying uses) applied per element, so both rules share one
    definition."""
    k = np.asarray(k, dtype=np.float64)
    lam = np.broadcast_to(np.asarray(lam, dtype=np.float64), k.shape)
    out = np.zeros(k.shape, dtype=np.float64)
    for idx in np.ndindex(k.shape):
        out[idx] = kernel_poisson_cdf(float(np.floor(k[idx])), float(lam[idx]))
    return out


def cascade_actions(batch: DecisionBatch) -> Actions:
    """The CPFA answer for every row: the cascade at the nest, vanilla give-up odds at starvation."""
    k = len(batch)
    action = np.full(k, int(Action.UNINFORMED_SEARCH), dtype=np.int8)
    fidelity_p = poisson_cdf(batch.density, batch.lambda_sf)
    use_site = batch.fidelity & batch.has_site & (fidelity_p > batch.uniforms[:, 0])
    follow = ~use_site & (batch.pheromone_count > 0)
    action[use_site] = int(Action.USE_SITE_FIDELITY)
    action[follow] = int(Action.FOLLOW_PHEROMONE)
    starving = batch.event == int(Event.SEARCH_STARVATION_DECISION)
    if starving.any():
        checks = batch.t_q / batch.check_period
        give_up = 1.0 - (1.0 - batch.p_r) ** checks
        ret = give_up > batch.uniforms[:, 1]
        action[starving] = np.where(
            ret[starving], int(Action.RETURN_FOR_INFO), int(Action.CONTINUE_SEARCH)
        ).astype(np.int8)
    return Actions(action=action, pheromone=batch.pheromone_pick.copy())
