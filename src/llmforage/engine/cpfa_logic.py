"""CPFA logic shared by both controllers (docs/cpfa.md, "State machine", "Pickup", "Pheromones",
"Next trip"; docs/llm-foraging.md, "Three decision points" for decision requests and actions; docs/mpfa.md,
"Which nest a robot serves" for several nests: a robot returns to, deposits at and reads the nest it
serves, engine.depots).

Random search locations, picking an item up, giving up, the nest arrival (deposit, pheromone laying, the
decision request), carrying out an action (apply_actions: a policy's answers into a state.Batch), the event
log (rows by column name, state.COL_*) and the trip bookkeeping of the behaviour profile.
How a robot moves and searches lives in the controllers (controller_reference, controller_continuous).
"""

from __future__ import annotations

import math

from llmforage.engine.depots import credit_arrival, serve_nearest
from llmforage.engine.jit import NO_REFS, njit
from llmforage.engine.motion_reference import set_target
from llmforage.engine.pheromones import is_active, lay, roulette
from llmforage.engine.rng import uniform
from llmforage.engine.state import (
    A_CONTINUE,
    A_PHER,
    A_RETURN,
    A_SITE,
    COL_A,
    COL_B,
    COL_C,
    COL_D,
    COL_KIND,
    COL_ROBOT,
    COL_TIME,
    CONTINUOUS,
    DEPARTING,
    ENTRY_DENSITY,
    ENTRY_NONE,
    ENTRY_SITE,
    EV_ARRIVAL,
    EV_POST_DEPOSIT,
    LOG_ACTION,
    LOG_DEPOSIT,
    LOG_GIVE_UP,
    LOG_PHEROMONE,
    LOG_PICKUP,
    LOG_REQUEST,
    LOG_SEARCH,
    N_STATES,
    NEVER,
    REFERENCE,
    REQ_NEW,
    REQ_NONE,
    RETURNING,
    SEARCHING,
    TRIP_PHER,
    TRIP_SITE,
    TRIP_UNINFORMED,
    WAITING,
)


@njit(**NO_REFS)
def poisson_cdf(k, lam):
    """CDF_Pois(k; lam) = e^-lam sum_{i <= floor k} lam^i / i! (0 for k < 0)."""
    if k < 0:
        return 0.0
    term = math.exp(-lam)
    total = term
    for i in range(1, int(k) + 1):
        term *= lam / i
        total += term
    return min(total, 1.0)


@njit(inline="always", cache=True)
def log_event(ev, ev_n, b, t, r, kind, a, bb, cc, d):
    """Row ev_n[b] of trial b's event log: time, robot, kind and the kind's payload a-d (codes.LogColumn
    names them by kind).  A full log only counts the row (the driver pauses before it can be full)."""
    n = ev_n[b]
    if n < ev.shape[1]:
        row = ev[b, n]
        row[COL_TIME] = t
        row[COL_ROBOT] = r
        row[COL_KIND] = kind
        row[COL_A] = a
        row[COL_B] = bb
        row[COL_C] = cc
        row[COL_D] = d
    ev_n[b] = n + 1


@njit(inline="always", cache=True)
def random_edge_target(rob, rng, tr, b, r, t):
    """A uniform point on one of the four edges of the forage range, each edge with probability 1/4."""
    f = tr.forage
    edge = int(uniform(rng, b, r) * 4.0)
    along = (2.0 * uniform(rng, b, r) - 1.0) * f
    if edge == 0:
        rob.tx = along
        rob.ty = f
    elif edge == 1:
        rob.tx = along
        rob.ty = -f
    elif edge == 2:
        rob.tx = f
        rob.ty = along
    else:
        rob.tx = -f
        rob.ty = along
    if rob.first_edge_t == NEVER:
        rob.first_edge_t = t


@njit(inline="always", cache=True)
def begin_search(rob, c, informed, t, b, r, ev, ev_n, log):
    rob.state = SEARCHING
    rob.informed = informed
    rob.steps = 0
    rob.search_el = 0.0
    rob.next_starve = c.t_s
    if rob.first_search_t == NEVER:
        rob.first_search_t = t
    if log:
        log_event(ev, ev_n, b, t, r, LOG_SEARCH, float(informed), rob.x, rob.y, 0.0)


@njit(inline="always", cache=True)
def take_item(rob, nests, tr, b, r, item, density, site_x, site_y, t, ev, ev_n, log):
    """Robot r has picked item ``item`` up (the caller marked it gone): it serves the nearest nest from now
    on, density c, the fidelity flag f and the remembered site l_f are set (its entry in that nest's
    fidelity table)."""
    serve_nearest(rob, nests, tr, b)
    rob.entry = ENTRY_DENSITY
    tr.left -= 1
    rob.density = density
    rob.carrying = 1
    rob.fidelity = 1
    rob.has_site = 1
    rob.site_x = site_x
    rob.site_y = site_y
    rob.pickup_t = t
    rob.starve_n = 0
    rob.trip_food = 1
    rob.pickups += 1
    rob.density_sum += density
    hx = rob.x - rob.hx
    hy = rob.y - rob.hy
    rob.pickup_dist_sum += math.sqrt(hx * hx + hy * hy)
    if rob.first_pickup_t == NEVER:
        rob.first_pickup_t = t
    if log:
        log_event(ev, ev_n, b, t, r, LOG_PICKUP, float(item), float(density), site_x, site_y)


@njit(inline="always", cache=True)
def give_up(rob, nests, tr, c, b, r, t, by_decision, ev, ev_n, log):
    """Back to the nearest nest empty-handed; giving up clears the fidelity flag (l_f itself is kept, a
    CHOICE) and the robot's entry in its nest's fidelity table."""
    rob.state = RETURNING
    rob.fidelity = 0
    rob.give_ups += 1
    serve_nearest(rob, nests, tr, b)
    rob.entry = ENTRY_NONE
    if c.controller == REFERENCE:
        set_target(rob, tr, c, rob.hx, rob.hy)
    else:
        rob.tx = rob.hx
        rob.ty = rob.hy
    if log:
        log_event(ev, ev_n, b, t, r, LOG_GIVE_UP, by_decision, rob.x, rob.y, 0.0)


@njit(inline="always", cache=True)
def request(rob, rng, tr, b, r, event, t, ev, ev_n, log):
    """Stop at a decision point (WAITING) with three uniforms of the robot's own stream for the policy."""
    rob.state = WAITING
    rob.req = REQ_NEW
    rob.pend_event = event
    rob.pend_act = -1
    rob.wait_until = 1e300
    rob.rel_known = 0
    rob.req_t = t
    rob.u[0] = uniform(rng, b, r)
    rob.u[1] = uniform(rng, b, r)
    rob.u[2] = uniform(rng, b, r)
    tr.n_req += 1
    if log:
        log_event(ev, ev_n, b, t, r, LOG_REQUEST, float(event), rob.x, rob.y, 0.0)


@njit(inline="always", cache=True)
def _end_trip(rob):
    k = rob.trip_type
    rob.trips[k] += 1
    rob.trips_food[k] += rob.trip_food
    for s in range(N_STATES):
        rob.trips_time[k, s] += rob.trip_t[s]
        rob.trip_t[s] = 0.0
    rob.trip_food = 0
    rob.in_trip = 0


@njit(inline="always", cache=True)
def nest_arrival(rob, rng, tr, c, pher, nests, b, r, t, ev, ev_n, log):
    """Inside the nest it serves: deposit what is carried, maybe lay a pheromone at l_f on that nest's list,
    then ask for the next trip."""
    _end_trip(rob)
    rob.dwell_since = t
    event = EV_ARRIVAL
    credit_arrival(rob, nests, tr, c, b, t, rob.carrying == 1)
    if rob.carrying == 1:
        rob.carrying = 0
        rob.deposits += 1
        tr.deposited += 1
        if tr.deposited == tr.goal:
            tr.goal_t = t
        event = EV_POST_DEPOSIT
        if log:
            log_event(ev, ev_n, b, t, r, LOG_DEPOSIT, float(tr.deposited), rob.x, rob.y, 0.0)
        if rob.fidelity == 1 and poisson_cdf(rob.density, tr.lambda_lp) > uniform(rng, b, r):
            # Dynamic_MPFA drops the depositor's density entry once its find is on the list
            if rob.entry == ENTRY_DENSITY:
                rob.entry = ENTRY_SITE
            stamp = lay(pher, tr, c, b, rob.site_x, rob.site_y, t, rob.home, float(rob.density))
            if log:
                log_event(ev, ev_n, b, t, r, LOG_PHEROMONE, rob.site_x, rob.site_y, stamp, float(rob.home))
    request(rob, rng, tr, b, r, event, t, ev, ev_n, log)


@njit(inline="always", cache=True)
def _depart(rob, tr, c, x, y, informed, trip):
    rob.informed = informed
    rob.trip_type = trip
    rob.trips_started[trip] += 1
    rob.in_trip = 1
    if c.controller == REFERENCE:
        set_target(rob, tr, c, x, y)
    else:
        rob.tx = x
        rob.ty = y


@njit(cache=True)
def execute_action(rob, rng, tr, c, pher, nests, b, r, t, ev, ev_n, log):
    """Carry out robot (b, r)'s pending action at time t (docs/llm-foraging.md; infeasible -> uninformed)."""
    a = rob.pend_act
    rob.pend_act = -1
    if log:
        log_event(ev, ev_n, b, t, r, LOG_ACTION, float(a), float(rob.pend_event), float(rob.pend_pher), 0.0)
    if a == A_CONTINUE:
        rob.state = SEARCHING
        rob.next_starve += c.t_q
        if c.controller == CONTINUOUS:
            rob.tx = rob.x
            rob.ty = rob.y
        return
    if a == A_RETURN:
        give_up(rob, nests, tr, c, b, r, t, 1.0, ev, ev_n, log)
        return
    rob.state = DEPARTING
    rob.starve_n = 0
    if a == A_SITE:
        if rob.has_site == 1:
            _depart(rob, tr, c, rob.site_x, rob.site_y, 1, TRIP_SITE)
            return
        tr.infeasible += 1
    elif a == A_PHER:
        k = rob.pend_pher
        if k < 0:
            k = roulette(pher, tr, c, b, t, rob.u[2], rob.home)
        if is_active(pher, tr, c, b, k, t) and pher[b, k].nest == rob.home:
            _depart(rob, tr, c, pher[b, k].x, pher[b, k].y, 1, TRIP_PHER)
            return
        tr.infeasible += 1
    random_edge_target(rob, rng, tr, b, r, t)
    _depart(rob, tr, c, rob.tx, rob.ty, 0, TRIP_UNINFORMED)


@njit(cache=True)
def apply_actions(batch, rows, robot_idx, actions, slots, release, now, execute_due):
    """Give each (trial, robot) of ``batch`` (state.Batch) its action; one whose release time has come acts
    at once (when ``execute_due``; else at its trial's next logic, which has not run yet for this tick)."""
    robots = batch.robots
    c = batch.consts[0]
    for k in range(rows.shape[0]):
        b = rows[k]
        r = robot_idx[k]
        rob = robots[b, r]
        rob.pend_act = actions[k]
        rob.pend_pher = slots[k]
        rob.req = REQ_NONE
        rob.rel_known = 0
        rob.wait_until = release[k]
        if execute_due and release[k] <= now[k] + 1e-9:
            execute_action(rob, batch.rng, batch.trials[b], c, batch.pher, batch.nests, b, r, now[k],
                           batch.ev, batch.ev_n, batch.log)  # fmt: skip


@njit(inline="always", cache=True)
def nest_bookkeeping(rob, c, t, dt):
    """Per tick: time in the zone of the nest it serves, the first exit from it, and the dwell after each
    arrival."""
    hx = rob.x - rob.hx
    hy = rob.y - rob.hy
    inside = hx * hx + hy * hy < c.nest_r * c.nest_r
    if inside:
        rob.t_in_nest += dt
    else:
        if rob.first_exit_t == NEVER:
            rob.first_exit_t = t
        if rob.dwell_since >= 0.0:
            rob.dwell_total += t - rob.dwell_since
            rob.dwell_n += 1
            rob.dwell_since = -1.0
