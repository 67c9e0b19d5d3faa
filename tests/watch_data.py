"""A recorded LLM-Foraging run with its decision log, for the tests of the pictures and the viewer (helper).

The robots answer from a script (``llmforage.llm.scripted``): robot 0 gives a rationale that is an HTML
injection attempt, robot 1 answers nest events with an action they do not allow (so its decisions fall
back, reason ``not_allowed``), the others follow a pheromone at the nest (infeasible while none is laid)
and take the last allowed action elsewhere.
"""

from __future__ import annotations

from pathlib import Path

from llmforage.config.presets import paper_cell
from llmforage.decisions.log import save_decision_log
from llmforage.engine.sim import Simulation
from llmforage.experiments.runner import prepare_config
from llmforage.llm.scripted import ScriptedBackend
from llmforage.policies.llm import LLMPolicy

HOSTILE = '</script><script>window.__pwned = 1</script><img src=x onerror="window.__pwned = 2"> __DATA__'
SEEDS = (21, 22)


def answer(request):
    robot = request.user.split('"robot_id": "', 1)[1].split('"', 1)[0]
    if robot.endswith("_0"):
        return request.allowed[0], HOSTILE
    if robot.endswith("_1") and "USE_SITE_FIDELITY" in request.allowed:
        return "RETURN_FOR_INFO", "not allowed here"
    # At the nest, following a pheromone is allowed but infeasible while none is laid.
    action = "FOLLOW_PHEROMONE" if "FOLLOW_PHEROMONE" in request.allowed else request.allowed[-1]
    return action, f"robot {robot} takes {action.lower()}"


def record_run(folder: Path, seeds=SEEDS, duration: float = 150.0):
    """``(trajectory, records, recording path, log path)`` of one batch of trials with ``seeds``."""
    policy = LLMPolicy(ScriptedBackend(answer), latency="fixed:2")
    cfg = prepare_config(paper_cell(4, 6.0, "clustered", duration=duration), policy)
    sim = Simulation([cfg] * len(seeds), list(seeds), record_every=10)
    sim.run(policy)
    traj = sim.trajectory()
    recording = traj.save(Path(folder) / "run.npz")
    log = Path(folder) / "decisions.jsonl"
    save_decision_log(policy.records, log)
    return traj, list(policy.records), recording, log
