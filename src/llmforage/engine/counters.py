"""Per-robot counters of the behaviour profile: where each robot's time and path go.

Both controllers credit every slice of simulated time, exactly (sub-tick for the reference controller's
segments), to the robot's state and wheel command, so the profile (engine.profile) is computed from these
counters and the event log, never from sub-sampled frames.  Definitions follow
docs/reference-mechanics.md, "Measured behaviour".
"""

from __future__ import annotations

from llmforage.engine.jit import njit
from llmforage.engine.state import SEARCHING, WHEEL_ZERO


@njit(inline="always", cache=True)
def credit(rob, wheel, seconds, distance):
    """Credit ``seconds`` with ``wheel`` command and ``distance`` travelled to the robot's current state."""
    st = rob.state
    rob.t_state[st] += seconds
    rob.t_wheel[st, wheel] += seconds
    rob.path[st] += distance
    if rob.avoiding == 1:
        rob.t_avoid[st] += seconds
    if wheel == WHEEL_ZERO and rob.idle == 1:
        rob.t_idle[st] += seconds
    if rob.in_trip == 1:
        rob.trip_t[st] += seconds
    if st == SEARCHING:
        rob.search_el += seconds
        rob.t_search[rob.informed] += seconds
        rob.path_search[rob.informed] += distance
