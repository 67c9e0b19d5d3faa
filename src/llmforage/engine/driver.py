"""The trial driver: runs every trial of a batch on its own clock until a decision point (docs/design.md, "The
one loop"; engine.sim is the Python side).

One engine tick of trial b at time t = tick * dt:

1. the controller's decision logic at t (checks every 0.5 s); if it raised decision requests, the trial
   pauses here and returns them, and resumes after the policy's answers with the rest of the tick (a
   trial whose robot's release time has come before its answer, with a pipelined policy, pauses before
   this logic until the answer is there);
2. the tick's frame is recorded;
3. every robot senses, moves through [t, t + dt) and touches the others (engine.bodies for the reference
   controller: three passes that read the others only at their start-of-tick poses).

The nest measures (engine.nest) are counted here, in the trial's serial code around the logic and the
bodies' tick: the deposits of step 1, and the queue, the robot-time and the avoidance by distance from the
nest of step 3.  Dynamic depots (engine.depots) move before step 1 and take their new targets right after
it, in the same serial code.

Every kernel here takes the batch's arrays as one state.Batch (engine.sim.Simulation makes it), and the
per-call choices (the stop ticks, whether to stop on requests, ``intra``) beside it.

A trial's evolution depends on nothing but its own arrays, so its result never depends on its batch:
trials run in parallel (numba prange) for large batches, and the robots of a big trial run in parallel
inside each pass (``intra``) when the batch has fewer trials than threads; both give the same result as a
single thread.  With ``intra`` the logic runs in parallel too, for the robots whose logic this tick touches
nothing but their own record and random stream, before the others' in index order
(controller_reference.logic_parallel).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from llmforage.engine import controller_continuous, controller_reference
from llmforage.engine.bodies import NEIGHBOUR_ROOM, make_scratch, tick_parallel, tick_serial, with_room
from llmforage.engine.cpfa_logic import random_edge_target
from llmforage.engine.depots import depot_targets, depots_tick, nearest_nest
from llmforage.engine.jit import NO_REFS, njit, prange
from llmforage.engine.motion_reference import end_tick_delays
from llmforage.engine.nest import after_tick, before_tick, count_deposits
from llmforage.engine.state import (
    CONTINUOUS,
    DEPARTING,
    NEVER,
    REFERENCE,
    REQ_OUT,
    RULE_MPFA,
    TRIP_INITIAL,
    WAITING,
)

#: Scratch of a trial's tick outside the bodies (arrays over its robots, made by advance_trial): each
#: robot's distance band and avoidance counters at the tick's start (engine.nest.before_tick), and the
#: robots whose logic runs after the quiet ones' (``intra``, controller_reference.logic_parallel).
Marks = namedtuple("Marks", "band trigger0 active0 deferred")


@njit(cache=True)
def init_robots(batch):
    """Start-up of ``batch`` (state.Batch): every robot DEPARTING, uninformed, on its initial trip, serving
    the nest nearest its start.  The reference controller heads for that nest first (p_s is off until its
    first edge target), unless the trial starts on edge targets (trial.start = "edge", a CHOICE for swarms
    that would queue for the nest centre); the continuous one for a random search location drawn from the
    robot's own stream."""
    robots = batch.robots
    rng = batch.rng
    trials = batch.trials
    nests = batch.nests
    c = batch.consts[0]
    for b in range(robots.shape[0]):
        tr = trials[b]
        tr.goal_t = NEVER
        for r in range(tr.n_robots):
            rob = robots[b, r]
            rob.home = nearest_nest(nests, b, tr.n_nests, rob.x, rob.y)
            rob.hx = nests[b, rob.home].x
            rob.hy = nests[b, rob.home].y
            rob.state = DEPARTING
            rob.informed = 0
            rob.pend_act = -1
            rob.pickup_t = -1.0
            rob.in_trip = 1
            rob.trip_type = TRIP_INITIAL
            rob.trips_started[TRIP_INITIAL] += 1
            rob.dwell_since = -1.0
            rob.first_pickup_t = NEVER
            rob.first_search_t = NEVER
            rob.first_exit_t = NEVER
            rob.first_edge_t = NEVER
            rob.sh = rob.th
            for q in range(rob.c_with.shape[0]):
                rob.c_with[q] = -1
            if c.controller == REFERENCE and tr.start_edge == 0:
                rob.tx = rob.hx
                rob.ty = rob.hy
            else:
                random_edge_target(rob, rng, tr, b, r, 0.0)


@njit(inline="always", cache=True)
def _record(batch, rb, tr, b, f):
    fr_pose = batch.fr_pose
    fr_int = batch.fr_int
    fr_trial = batch.fr_trial
    if f < fr_pose.shape[0]:
        for r in range(tr.n_robots):
            fr_pose[f, b, r, 0] = rb[r].x
            fr_pose[f, b, r, 1] = rb[r].y
            fr_pose[f, b, r, 2] = rb[r].th
            fr_int[f, b, r, 0] = rb[r].state
            fr_int[f, b, r, 1] = rb[r].carrying
        fr_trial[f, b, 0] = tr.deposited
        fr_trial[f, b, 1] = tr.left
        fr_nest = batch.fr_nest
        for k in range(tr.n_nests):
            fr_nest[f, b, k, 0] = batch.nests[b, k].x
            fr_nest[f, b, k, 1] = batch.nests[b, k].y


@njit(inline="always", cache=True)
def _answer_due(rb, tr, t):
    # A pipelined policy's robot whose release time has come while its answer is still in flight.
    for r in range(tr.n_robots):
        rob = rb[r]
        if rob.state == WAITING and rob.req == REQ_OUT and rob.rel_known == 1 and t >= rob.wait_until - 1e-9:
            return True
    return False


@njit(cache=True)
def advance_trial(batch, stop_tick, stop_on_request, b, intra):
    """Run trial b of ``batch`` (state.Batch) from tick[b] to stop_tick[b] or its next pause (a decision
    request, a full log): the scratch is made here, the ticks run in _ticks (which allocates nothing), and a
    crowd denser than the scratch's neighbour room gets a bigger one and the same tick again."""
    c = batch.consts[0]
    # scratch of the bodies' passes (engine.bodies): start-of-tick poses, the spatial hash, pass results
    n = max(batch.trials[b].n_robots, 1)
    scratch = make_scratch(n, NEIGHBOUR_ROOM, c)
    marks = Marks(np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n, np.uint8))
    resume = False
    while True:
        need = _ticks(batch, stop_tick, stop_on_request, b, intra, scratch, marks, resume)
        if need == 0:
            return
        scratch = with_room(scratch, need + NEIGHBOUR_ROOM)
        resume = True


@njit(inline="always", cache=True)
def _logic(batch, b, i, stop_on_request, intra, deferred):
    """Step 1 of tick i: the controller's decision logic.  True: the trial pauses (an answer it waits
    for, or the requests it raised)."""
    rb = batch.robots[b]
    tr = batch.trials[b]
    c = batch.consts[0]
    t = i * c.dt
    if _answer_due(rb, tr, t):
        tr.awaiting = 1
        return True
    tr.awaiting = 0
    before = tr.n_req
    deposited = tr.deposited
    check = i % c.check_every == 0
    if c.dynamic == 1:
        depots_tick(batch.nests, batch.nest_rng, tr, c, b, t)
    if c.controller == REFERENCE and intra:
        controller_reference.logic_parallel(batch, b, t, check, deferred)
    elif c.controller == REFERENCE:
        controller_reference.logic(batch, b, t, check)
    else:
        controller_continuous.logic(batch, b, t, check)
    if tr.depot_due == 1 and check:
        depot_targets(batch.nests, batch.pher, rb, tr, c, b, t)
    tr.logic_done = 1
    count_deposits(batch.nest_dep, b, i, c, tr.deposited - deposited)
    return stop_on_request and tr.n_req > before


@njit(**NO_REFS)
def _ticks(batch, stop_tick, stop_on_request, b, intra, scratch, marks, resume):
    """The ticks of advance_trial.  Returns 0 at a pause or the stop tick, or the neighbour room the
    bodies' scratch lacks (nothing of the tick moved yet: with ``resume`` the tick goes on from its
    bodies)."""
    rb = batch.robots[b]
    tr = batch.trials[b]
    c = batch.consts[0]
    tick = batch.tick
    record_every = batch.record_every
    dt = c.dt
    while True:
        i = tick[b]
        t = i * dt
        if not resume:
            if tr.logic_done == 0:
                if _logic(batch, b, i, stop_on_request, intra, marks.deferred):
                    return 0
            if record_every > 0 and i % record_every == 0:
                _record(batch, rb, tr, b, i // record_every)
            if i >= stop_tick[b]:
                return 0
            if batch.log and batch.ev_n[b] >= batch.ev.shape[1] - 8 * tr.n_robots:
                return 0
            before_tick(rb, tr, c, batch.nest_queue, batch.nest_band, b, i, marks.band, marks.trigger0,
                        marks.active0)  # fmt: skip
        resume = False
        if c.controller == REFERENCE:
            if intra:
                need = tick_parallel(rb, batch.trials, b, batch.consts, scratch, t)
            else:
                need = tick_serial(rb, batch.trials, b, batch.consts, scratch, t)
            if need > 0:  # a denser crowd than the room was made for
                return need
        else:
            controller_continuous.move(rb, tr, c)
        if c.avoid_rule == RULE_MPFA:
            end_tick_delays(rb, tr.n_robots)
        after_tick(rb, tr, batch.nest_band, b, marks.band, marks.trigger0, marks.active0)
        tick[b] = i + 1
        tr.logic_done = 0


@njit(parallel=True, cache=True)
def advance_parallel(batch, stop_tick, stop_on_request):
    """Run every trial b of ``batch`` (state.Batch) from tick[b] to stop_tick[b] (its logic included), or
    until it raises decision requests (when stop_on_request); trials in parallel."""
    for b in prange(batch.tick.shape[0]):
        advance_trial(batch, stop_tick, stop_on_request, b, False)


@njit(cache=True)
def advance_serial(batch, stop_tick, stop_on_request, intra):
    """As advance_parallel, one trial after another: for small batches, where waking a thread pool on
    every call costs more than it saves; with ``intra`` each big trial's robots run in parallel."""
    for b in range(batch.tick.shape[0]):
        advance_trial(batch, stop_tick, stop_on_request, b, intra)


__all__ = ["CONTINUOUS", "REFERENCE", "advance_parallel", "advance_serial", "init_robots"]
