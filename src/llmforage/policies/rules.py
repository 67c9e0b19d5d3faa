"""A deterministic rule policy over the same observation an LLM sees (a transparent LLM-Foraging baseline).

It answers from :class:`~llmforage.decisions.Observation` fields only -- the robot's local state and the
nest's pheromone summary -- so it faces exactly the LLM's information, and a comparison isolates what a
model adds beyond simple rules. Its rules (thresholds are constructor arguments):

At the nest (POST_DEPOSIT_DECISION, CENTRAL_ZONE_ARRIVAL_DECISION):

1. USE_SITE_FIDELITY when a last pickup location is known and ``resource_density >= fidelity_density``
   (default 2: the site had food left). After an empty-handed return (CENTRAL_ZONE_ARRIVAL_DECISION) the
   site must also be fresh: picked at most ``fidelity_max_age_s`` ago (default 300 s), since the failed
   search suggests it may be spent.
2. otherwise FOLLOW_PHEROMONE when ``active_pheromone_count > 0``;
3. otherwise UNINFORMED_SEARCH.

During a search (SEARCH_STARVATION_DECISION):

4. RETURN_FOR_INFO when ``elapsed_search_sec > return_after_s`` (default 120 s) and pheromones exist (there
   is information to collect at the nest), or when ``elapsed_search_sec > give_up_after_s`` (default 600 s)
   even without (a long fruitless search is better restarted from the nest);
5. otherwise CONTINUE_SEARCH.

Every decision takes no time (latency 0) and follows the engine's roulette pick for pheromones.
"""

from __future__ import annotations

import numpy as np

from llmforage.decisions import Observation, observations_from_batch
from llmforage.engine.codes import Action, Event
from llmforage.engine.requests import Actions, DecisionBatch


class RulesPolicy:
    name = "rules"
    #: LLM-Foraging's starvation event replaces the per-check p_r give-up
    #: (docs/llm-foraging.md, "Three decision points").
    uses_starvation = True

    def __init__(
        self,
        fidelity_density: float = 2.0,
        fidelity_max_age_s: float = 300.0,
        return_after_s: float = 120.0,
        give_up_after_s: float = 600.0,
    ) -> None:
        self.fidelity_density = float(fidelity_density)
        self.fidelity_max_age_s = float(fidelity_max_age_s)
        self.return_after_s = float(return_after_s)
        self.give_up_after_s = float(give_up_after_s)

    def choose(self, observation: Observation) -> Action:
        """The rule's action for one observation (the docstring's rules 1-5)."""
        if observation.event_type is Event.SEARCH_STARVATION_DECISION:
            searched = observation.elapsed_search_sec or 0.0
            has_info = observation.active_pheromone_count > 0
            if (searched > self.return_after_s and has_info) or searched > self.give_up_after_s:
                return Action.RETURN_FOR_INFO
            return Action.CONTINUE_SEARCH
        site_known = observation.last_pickup_location is not None
        rich_site = site_known and observation.resource_density >= self.fidelity_density
        if observation.event_type is Event.CENTRAL_ZONE_ARRIVAL_DECISION:
            rich_site = rich_site and observation.seconds_since_last_pickup <= self.fidelity_max_age_s
        if rich_site:
            return Action.USE_SITE_FIDELITY
        if observation.active_pheromone_count > 0:
            return Action.FOLLOW_PHEROMONE
        return Action.UNINFORMED_SEARCH

    def decide(self, batch: DecisionBatch) -> Actions:
        actions = [self.choose(observation) for observation in observations_from_batch(batch)]
        return Actions(
            action=np.asarray([int(a) for a in actions], dtype=np.int8), pheromone=batch.pheromone_pick.copy()
        )
