"""The vanilla CPFA policy: the Poisson-CDF cascade at the nest (docs/cpfa.md, "Next trip").

p_r runs inside the engine on every 0.5 s check, so this policy never sees a starvation event unless the
configuration turns starvation on; then it answers with the vanilla give-up odds over the window.
"""

from __future__ import annotations

from llmforage.decisions.observation import check_batch
from llmforage.engine.cascade import cascade_actions
from llmforage.engine.requests import Actions, DecisionBatch


class CPFAPolicy:
    name = "cpfa"
    uses_starvation = False

    def decide(self, batch: DecisionBatch) -> Actions:
        check_batch(batch)
        return cascade_actions(batch)
