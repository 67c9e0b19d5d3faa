"""RulesPolicy: each documented rule, using only the observation."""

from __future__ import annotations

import dataclasses

import pytest

from llmforage.config import paper_cell
from llmforage.decisions import observations_from_batch
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import ALLOWED, Action, Event
from llmforage.experiments.runner import run_trials
from llmforage.policies.rules import RulesPolicy

POST, ARRIVAL, STARVE = (
    Event.POST_DEPOSIT_DECISION,
    Event.CENTRAL_ZONE_ARRIVAL_DECISION,
    Event.SEARCH_STARVATION_DECISION,
)


@pytest.mark.parametrize(
    ("row", "expected"),
    [
        # rule 1: a rich remembered site
        ({"event": POST, "density": 2}, Action.USE_SITE_FIDELITY),
        ({"event": POST, "density": 1}, Action.FOLLOW_PHEROMONE),  # rule 2
        ({"event": POST, "density": 1, "pheromone_count": 0}, Action.UNINFORMED_SEARCH),  # rule 3
        ({"event": POST, "has_site": False, "density": 5}, Action.FOLLOW_PHEROMONE),
        # after an empty-handed return the site must also be fresh
        ({"event": ARRIVAL, "density": 4, "since_pickup": 100.0}, Action.USE_SITE_FIDELITY),
        ({"event": ARRIVAL, "density": 4, "since_pickup": 400.0}, Action.FOLLOW_PHEROMONE),
        (
            {"event": ARRIVAL, "density": 4, "since_pickup": 400.0, "pheromone_count": 0},
            Action.UNINFORMED_SEARCH,
        ),
        # rule 4: give up after 120 s when there is information at the nest, after 600 s anyway
        ({"event": STARVE, "search_elapsed": 121.0}, Action.RETURN_FOR_INFO),
        ({"event": STARVE, "search_elapsed": 119.0}, Action.CONTINUE_SEARCH),  # rule 5
        ({"event": STARVE, "search_elapsed": 300.0, "pheromone_count": 0}, Action.CONTINUE_SEARCH),
        ({"event": STARVE, "search_elapsed": 601.0, "pheromone_count": 0}, Action.RETURN_FOR_INFO),
    ],
)
def test_each_rule(row, expected):
    policy = RulesPolicy()
    actions = policy.decide(synthetic_batch([row]))
    assert Action(actions.action[0]) is expected
    assert actions.latency[0] == 0.0


def test_rules_only_ever_answer_allowed_and_feasible_actions():
    rows = [
        {
            "event": e,
            "density": d,
            "has_site": s,
            "pheromone_count": p,
            "search_elapsed": t,
            "since_pickup": t,
        }
        for e in Event
        for d in (0, 1, 2, 8)
        for s in (False, True)
        for p in (0, 3)
        for t in (60.0, 200.0, 900.0)
    ]
    batch = synthetic_batch(rows)
    actions = RulesPolicy().decide(batch)
    for row, action in zip(rows, actions.action, strict=True):
        action = Action(action)
        assert action in ALLOWED[Event(row["event"])]
        assert not (action is Action.FOLLOW_PHEROMONE and row["pheromone_count"] == 0)
        assert not (action is Action.USE_SITE_FIDELITY and not row["has_site"])
    assert actions.pheromone.tolist() == batch.pheromone_pick.tolist()


def test_rules_read_only_the_observation():
    observation = observations_from_batch(synthetic_batch([{"event": POST, "density": 1}]))[0]
    policy = RulesPolicy(fidelity_density=1)
    assert policy.choose(observation) is Action.USE_SITE_FIDELITY
    assert policy.choose(dataclasses.replace(observation, resource_density=0.0)) is Action.FOLLOW_PHEROMONE


def test_in_a_trial_the_rules_answer_the_starvation_event_that_replaces_p_r():
    """The engine fires SEARCH_STARVATION_DECISION for the rules (as for LLM-Foraging), and a give-up then
    happens only when rule 4 says RETURN_FOR_INFO."""
    seen: list[tuple[int, int]] = []

    class Watched(RulesPolicy):
        def decide(self, batch):
            actions = super().decide(batch)
            seen.extend(zip(batch.event.tolist(), actions.action.tolist(), strict=True))
            return actions

    cfg = paper_cell(4, 8.0, "random", duration=900.0)
    result = run_trials(cfg, Watched(), 2, base_seed=4)
    starving = [Action(a) for e, a in seen if e == Event.SEARCH_STARVATION_DECISION]
    assert starving and {Action.CONTINUE_SEARCH, Action.RETURN_FOR_INFO} >= set(starving)
    assert result.config.decisions.starvation  # p_r is off for it
    assert sum(t.requests for t in result.trials) == len(seen)
