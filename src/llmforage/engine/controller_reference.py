"""The reference CPFA controller's decision logic (CPFA-ARGoS source/CPFA/CPFA_controller.cpp, as
docs/reference-mechanics.md describes it; docs/cpfa.md, "Parameters").

Per engine tick, for every robot, before it moves:

- DEPARTING, on the 0.5 s check, uninformed: with probability p_s (never while the target is still the
  origin, which every robot heads for at start-up) stop and start SEARCHING where it stands; else, within
  0.05 m of its edge target, pick a new random search location.  Informed (site fidelity, pheromone):
  within 0.05 m of the target, every tick, start SEARCHING.
- SEARCHING, on the check only: pick up the FIRST item (placement order) within the pickup radius,
  remember the robot's own position as the site, count the density, go SURVEYING; otherwise, once
  "reached" (squared distance < 0.05, i.e. within 0.224 m, true on every check of an uninformed walk),
  give up with probability p_r, or issue the next step from the robot's ACTUAL heading: uninformed
  heading + N(0, omega) on every check, whether or not the last step was finished (the running segment
  is not interrupted, so about every other step is absorbed); informed only after a real arrival (within
  0.05 m), heading + N(0, sigma(t)) bounded to [-pi, pi], the step counter t advancing only on taken steps.
  With starvation decisions (LLM mode) p_r is off and SEARCH_STARVATION_DECISION fires instead.
- RETURNING, every tick: inside the nest (r < nest radius) deposit, maybe lay a pheromone, ask for the
  next trip, with no stop: the segment towards the centre is not cancelled, so the robot drives on.
- SURVEYING runs inside the movement layer (engine.motion_reference.survey_instant).

With several nests (docs/mpfa.md) "the nest" is the one the robot serves (engine.depots); with dynamic
depots every robot reads its depot's position each tick and a returning one re-aims at it.  The MPFA code's
mechanics (config.MechanicsConfig, docs/mpfa.md, "The MPFA controller") test p_s and p_r only every
``switch_every`` / ``giveup_every`` ticks of the trial's clock and turn informed steps by the spiral
r + (2 pi - r) e^(-lambda_i t), r ~ N(0, omega).

The logic of a trial (logic, logic_parallel) takes the batch's arrays as one state.Batch and trial b.
"""

from __future__ import annotations

import math

from llmforage.engine.cpfa_logic import (
    begin_search,
    execute_action,
    give_up,
    nest_arrival,
    nest_bookkeeping,
    random_edge_target,
    request,
    take_item,
)
from llmforage.engine.depots import follow_home
from llmforage.engine.items import near
from llmforage.engine.jit import NO_REFS, njit, prange
from llmforage.engine.motion_reference import SEARCH_REACHED_SQ, TARGET_TOL, set_target, stop
from llmforage.engine.rng import normal, peek_uniform, uniform
from llmforage.engine.state import (
    DEPARTING,
    ENTRY_NONE,
    EV_STARVATION,
    REQ_NONE,
    RETURNING,
    RULE_MPFA,
    SEARCHING,
    SURVEYING,
    TRIP_SITE,
    TWO_PI,
    WAITING,
)


@njit(inline="always", cache=True)
def _bound(a):
    # CPFA_controller::GetBound: roll a value into [-pi, pi] by whole turns.
    while a < -math.pi:
        a += TWO_PI
    while a > math.pi:
        a -= TWO_PI
    return a


@njit(inline="always", cache=True)
def _due(t, c, every):
    # A test made every ``every`` ticks of the trial's clock (on the 0.5 s checks by default: always then).
    if every <= c.check_every:
        return True
    return int(t / c.dt + 0.5) % every == 0


@njit(inline="always", cache=True)
def _step(rob, tr, c, turn):
    h = rob.th + turn
    set_target(rob, tr, c, rob.x + c.step * math.cos(h), rob.y + c.step * math.sin(h))


@njit(inline="always", cache=True)
def uninformed_step(rob, rng, tr, c, b, r):
    rob.steps_search[0] += 1
    _step(rob, tr, c, tr.rho_u * normal(rng, b, r))


@njit(inline="always", cache=True)
def informed_step(rob, rng, tr, c, b, r):
    omega = tr.rho_u
    decay = math.exp(-tr.lambda_i * rob.steps)
    rob.steps += 1
    rob.steps_search[1] += 1
    if c.informed_rule == RULE_MPFA:
        # the MPFA code's GetExponentialDecay(r, t): a turn sweeping from 0 through +-pi back towards r
        rand = omega * normal(rng, b, r)
        _step(rob, tr, c, _bound(rand + (TWO_PI - rand) * decay))
        return
    sigma = omega + (2.0 * TWO_PI - omega) * decay
    _step(rob, tr, c, _bound(sigma * normal(rng, b, r)))


@njit(inline="always", cache=True)
def decide(batch, rb, tr, c, b, r, t, check, quiet_only):
    """Robot r's decision logic at time t, after its nest bookkeeping (``batch``: state.Batch; ``rb``, ``tr``
    and ``c``: its trial's robots, its trial's record and the constants, taken from it).

    With ``quiet_only`` the robot acts only where its logic reads and writes nothing but its own record
    and random stream, and the trial's constants (a quiet robot; returns False).  Anywhere else it stops
    before touching anything and returns True (deferred): the items it would pick up, the pheromones, the
    trial's counters, the event log or a decision request.  Such guards sit right before each of those
    actions (with the event log on, a random draw that decides whether the robot logs is peeked first).

    No robot's logic reads another robot's record or stream, so a quiet robot's logic does not depend on
    the others' logic of the same tick, nor theirs on its: the quiet ones may run in any order before the
    deferred ones run in index order (logic_parallel), with the result of all in index order.  The one
    shared thing a quiet robot reads is ``ialive``, when its pickup query finds nothing: items only
    disappear within a tick, so the robots before it in index order could not have made it find one."""
    rng, pher, nests, log = batch.rng, batch.pher, batch.nests, batch.log
    items, ialive, cstart, citems = batch.items, batch.ialive, batch.cstart, batch.citems
    ev, ev_n = batch.ev, batch.ev_n
    rob = rb[r]
    state = rob.state
    if state == WAITING:
        if rob.req == REQ_NONE and t >= rob.wait_until - 1e-9:
            if quiet_only:
                return True  # the action logs, may read pheromones and count an infeasible one
            execute_action(rob, rng, tr, c, pher, nests, b, r, t, ev, ev_n, log)
        return False
    if state == DEPARTING:
        dx = rob.tx - rob.x
        dy = rob.ty - rob.y
        dist = math.sqrt(dx * dx + dy * dy)
        if rob.informed == 0:
            if check:
                # p_s is off while the robot still heads for its nest at start-up
                away = not (rob.tx == rob.hx and rob.ty == rob.hy) and _due(t, c, c.switch_every)
                if quiet_only and log and away and peek_uniform(rng, b, r) < tr.p_s:
                    return True  # begin_search logs
                if away and uniform(rng, b, r) < tr.p_s:
                    stop(rob)
                    begin_search(rob, c, 0, t, b, r, ev, ev_n, log)
                    uninformed_step(rob, rng, tr, c, b, r)
                elif dist < TARGET_TOL:
                    random_edge_target(rob, rng, tr, b, r, t)
        elif dist < TARGET_TOL:
            if quiet_only and log:
                return True  # begin_search logs
            if rob.trip_type == TRIP_SITE:
                rob.entry = ENTRY_NONE  # the site is reached: its entry leaves the nest's fidelity table
            begin_search(rob, c, 1, t, b, r, ev, ev_n, log)
    elif state == SEARCHING:
        if not check:
            return False
        _count, _nearest, item = near(items, ialive, cstart, citems, tr, b, rob.x, rob.y, c.pick_r, False)
        if item >= 0:
            if quiet_only:
                return True  # a pickup: the items, the trial's count, the log
            ialive[b, item] = 0
            around, _n, _f = near(items, ialive, cstart, citems, tr, b, rob.x, rob.y, c.dens_r, False)
            take_item(rob, nests, tr, b, r, item, 1 + around, rob.x, rob.y, t, ev, ev_n, log)
            rob.state = SURVEYING
            rob.survey_n = 0
            set_target(rob, tr, c, rob.hx, rob.hy)
            return False
        if c.starvation == 1:
            if rob.search_el >= rob.next_starve - 1e-9:
                if quiet_only:
                    return True  # a decision request
                rob.starve_n += 1
                request(rob, rng, tr, b, r, EV_STARVATION, t, ev, ev_n, log)
                return False
        dx = rob.tx - rob.x
        dy = rob.ty - rob.y
        d2 = dx * dx + dy * dy
        if d2 < SEARCH_REACHED_SQ:
            test = c.starvation == 0 and _due(t, c, c.giveup_every)
            if quiet_only and log and test and peek_uniform(rng, b, r) < tr.p_r:
                return True  # give_up logs
            if test and uniform(rng, b, r) < tr.p_r:
                give_up(rob, nests, tr, c, b, r, t, 0.0, ev, ev_n, log)
                return False
            if rob.informed == 0:
                uninformed_step(rob, rng, tr, c, b, r)
            elif d2 < TARGET_TOL * TARGET_TOL:
                informed_step(rob, rng, tr, c, b, r)
    elif state == RETURNING:
        hx = rob.x - rob.hx
        hy = rob.y - rob.hy
        if hx * hx + hy * hy < c.arrive_r2:
            if quiet_only:
                return True  # a deposit, a pheromone, a decision request
            nest_arrival(rob, rng, tr, c, pher, nests, b, r, t, ev, ev_n, log)
    return False


@njit(inline="always", cache=True)
def _home(batch, rob, tr, c, b):
    # With dynamic depots a robot reads where its depot is now; a returning one re-aims at it.
    if c.dynamic == 1:
        follow_home(rob, batch.nests, b, c)
        if rob.state == RETURNING:
            set_target(rob, tr, c, rob.hx, rob.hy)


@njit(inline="always", cache=True)
def robot_logic(batch, rb, tr, c, b, r, t, check):
    _home(batch, rb[r], tr, c, b)
    nest_bookkeeping(rb[r], c, t, c.dt)
    decide(batch, rb, tr, c, b, r, t, check, False)


@njit(inline="always", cache=True)
def logic(batch, b, t, check):
    """The decision logic of every robot of trial b of ``batch`` (state.Batch) at time t (``check``: a 0.5 s
    check).  Inlined into the driver's tick loop: a call would copy the whole Batch, some twenty arrays, by
    value every tick."""
    rb = batch.robots[b]
    tr = batch.trials[b]
    c = batch.consts[0]
    for r in range(tr.n_robots):
        robot_logic(batch, rb, tr, c, b, r, t, check)


@njit(**NO_REFS)
def _quiet_apart(batch, b, r, t, check):
    # Robot r's nest bookkeeping and, if it is quiet, its decision (True: deferred).  A function of its own
    # for the parallel loop to call, not inlined: see engine.bodies._advance_apart.
    rb = batch.robots[b]
    c = batch.consts[0]
    tr = batch.trials[b]
    _home(batch, rb[r], tr, c, b)
    nest_bookkeeping(rb[r], c, t, c.dt)
    return decide(batch, rb, tr, c, b, r, t, check, True)


@njit(parallel=True, cache=True)
def logic_parallel(batch, b, t, check, deferred):
    """As logic (the same result): every robot's nest bookkeeping and the quiet robots' decisions spread
    over numba's threads, then the deferred robots' decisions one after another in index order
    (``deferred``: scratch of n_robots entries; see decide).  A deferred robot's bookkeeping runs before the
    decisions of the robots before it instead of after them: it touches only its own record, which theirs
    never read.  Records are taken from their arrays inside the loop: numba cannot pass a record into a
    parallel loop."""
    n = batch.trials[b].n_robots
    for r in prange(n):
        deferred[r] = _quiet_apart(batch, b, r, t, check)
    _deferred_apart(batch, b, t, check, deferred)


@njit(**NO_REFS)
def _deferred_apart(batch, b, t, check, deferred):
    # The deferred robots' decisions in index order, compiled apart from the parallel function: inlined
    # into it, numba's parallel transforms lost a random draw of a deferred robot's decision.
    rb = batch.robots[b]
    tr = batch.trials[b]
    c = batch.consts[0]
    for r in range(tr.n_robots):
        if deferred[r]:
            decide(batch, rb, tr, c, b, r, t, check, False)
