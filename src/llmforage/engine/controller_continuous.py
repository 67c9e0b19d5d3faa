"""The idealised continuous-drive controller (``controller = "continuous"``), kept for comparison.

This was the engine's only controller before the reference controller (engine.controller_reference) was
built; it forages about twice as well as CPFA-ARGoS because it never stops to plan, survey or avoid.
Per tick and robot: the CPFA logic on the 0.5 s check (p_s, pickup of the NEAREST item within the pickup
radius with the item's position remembered as the site, p_r, a search step of the search heading plus
N(0, omega) or N(0, sigma(t)), reflected at the forage range); motion towards the target under the preset's
limits (continuous drive, or turn-then-go), a pairwise yield to robots that rank higher (carrying, then the
lower id) within the safety distance and +-60 deg ahead, a detour after 3 s stuck; then arrivals.  The logic
of a trial takes the batch's arrays as one state.Batch and trial b.
"""

from __future__ import annotations

import math

from llmforage.engine.counters import credit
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
from llmforage.engine.jit import NO_REFS, njit
from llmforage.engine.physics import resolve_contact
from llmforage.engine.rng import normal, uniform, wrap
from llmforage.engine.state import (
    DEPARTING,
    ENTRY_NONE,
    EV_STARVATION,
    REQ_NONE,
    RETURNING,
    SEARCHING,
    TRIP_SITE,
    TWO_PI,
    WAITING,
    WHEEL_FORWARD,
    WHEEL_TURN,
    WHEEL_ZERO,
)

YIELD_CONE = math.pi / 3.0  # +-60 degrees ahead
STUCK_S = 3.0  # seconds without moving before a robot detours


@njit(inline="always", cache=True)
def _start_search(rob, c, informed, t, b, r, ev, ev_n, log):
    begin_search(rob, c, informed, t, b, r, ev, ev_n, log)
    rob.sh = rob.th
    rob.tx = rob.x
    rob.ty = rob.y


@njit(inline="always", cache=True)
def _search_step(rob, rng, tr, c, b, r):
    # Correlated random walk: heading += N(0, omega) uninformed, N(0, sigma(t)) informed with
    # sigma(t) = omega + (4 pi - omega) exp(-lambda_i t), t = informed steps taken.
    omega = tr.rho_u
    if rob.informed == 1:
        sigma = omega + (2.0 * TWO_PI - omega) * math.exp(-tr.lambda_i * rob.steps)
        rob.steps += 1
    else:
        sigma = omega
    rob.steps_search[rob.informed] += 1
    h = wrap(rob.sh + sigma * normal(rng, b, r))
    f = tr.forage
    nx = rob.x + c.step * math.cos(h)
    ny = rob.y + c.step * math.sin(h)
    # A step that would leave the forage range is turned back inside by reflecting the heading.
    if nx > f or nx < -f:
        h = wrap(math.pi - h)
        nx = rob.x + c.step * math.cos(h)
    if ny > f or ny < -f:
        h = wrap(-h)
        ny = rob.y + c.step * math.sin(h)
    rob.sh = h
    rob.tx = min(max(nx, -f), f)
    rob.ty = min(max(ny, -f), f)


@njit(inline="always", cache=True)
def _occupied(rb, n, r, x, y, occ2):
    # Another robot sits on the target point, so it can never be reached closer than two radii.
    for j in range(n):  # noqa: SIM110 (numba compiles no generator expressions)
        if j != r and (rb[j].x - x) ** 2 + (rb[j].y - y) ** 2 < occ2:
            return True
    return False


@njit(inline="always", cache=True)
def _arrivals(rb, rng, tr, c, pher, nests, b, t, ev, ev_n, log):
    n = tr.n_robots
    tol2 = c.tol * c.tol
    nest2 = c.arrive_r2
    safety2 = c.safety * c.safety
    occ2 = (2.0 * c.radius + c.tol) ** 2
    for r in range(n):
        rob = rb[r]
        if rob.state == DEPARTING:
            dx = rob.tx - rob.x
            dy = rob.ty - rob.y
            d2 = dx * dx + dy * dy
            if d2 <= tol2 or (d2 < safety2 and _occupied(rb, n, r, rob.tx, rob.ty, occ2)):
                if rob.informed == 1:
                    if rob.trip_type == TRIP_SITE:
                        rob.entry = ENTRY_NONE  # the site is reached: its entry leaves the fidelity table
                    _start_search(rob, c, 1, t, b, r, ev, ev_n, log)
                else:
                    random_edge_target(rob, rng, tr, b, r, t)
        elif rob.state == RETURNING:
            if c.dynamic == 1:
                follow_home(rob, nests, b, c)
                rob.tx = rob.hx
                rob.ty = rob.hy
            hx = rob.x - rob.hx
            hy = rob.y - rob.hy
            if hx * hx + hy * hy <= nest2:
                nest_arrival(rob, rng, tr, c, pher, nests, b, r, t, ev, ev_n, log)


@njit(inline="always", cache=True)
def _robot_logic(rob, rng, tr, c, items, ialive, cstart, citems, nests, b, r, t, check, ev, ev_n, log):
    if not check:
        return
    if rob.state == DEPARTING:
        if rob.informed == 0 and uniform(rng, b, r) < tr.p_s:
            _start_search(rob, c, 0, t, b, r, ev, ev_n, log)
            _search_step(rob, rng, tr, c, b, r)
    elif rob.state == SEARCHING:
        _count, item, _first = near(items, ialive, cstart, citems, tr, b, rob.x, rob.y, c.pick_r, True)
        if item >= 0:
            ialive[b, item] = 0
            around, _n, _f = near(items, ialive, cstart, citems, tr, b, rob.x, rob.y, c.dens_r, True)
            ix = items[b, item, 0]
            iy = items[b, item, 1]
            take_item(rob, nests, tr, b, r, item, 1 + around, ix, iy, t, ev, ev_n, log)
            rob.state = RETURNING
            rob.tx = rob.hx
            rob.ty = rob.hy
            return
        if c.starvation == 1:
            if rob.search_el >= rob.next_starve - 1e-9:
                rob.starve_n += 1
                request(rob, rng, tr, b, r, EV_STARVATION, t, ev, ev_n, log)
                return
        elif uniform(rng, b, r) < tr.p_r:
            give_up(rob, nests, tr, c, b, r, t, 0.0, ev, ev_n, log)
            return
        _search_step(rob, rng, tr, c, b, r)


@njit(inline="always", cache=True)
def logic(batch, b, t, check):
    """Arrivals at time t (the end of the last tick's motion), then the CPFA logic of every robot of trial b
    of ``batch`` (state.Batch).  Inlined into the driver's tick loop: a call would copy the whole Batch, some
    twenty arrays, by value every tick."""
    rb = batch.robots[b]
    tr = batch.trials[b]
    c = batch.consts[0]
    rng, pher, nests, log = batch.rng, batch.pher, batch.nests, batch.log
    items, ialive, cstart, citems = batch.items, batch.ialive, batch.cstart, batch.citems
    ev, ev_n = batch.ev, batch.ev_n
    _arrivals(rb, rng, tr, c, pher, nests, b, t, ev, ev_n, log)
    for r in range(tr.n_robots):
        rob = rb[r]
        if c.dynamic == 1:
            follow_home(rob, nests, b, c)
        nest_bookkeeping(rob, c, t, c.dt)
        if rob.state == WAITING:
            if rob.req == REQ_NONE and t >= rob.wait_until - 1e-9:
                execute_action(rob, rng, tr, c, pher, nests, b, r, t, ev, ev_n, log)
            continue
        _robot_logic(rob, rng, tr, c, items, ialive, cstart, citems, nests, b, r, t, check, ev, ev_n, log)


@njit(inline="always", cache=True)
def _outranks(rb, i, j):
    # Yield priority: carrying beats not carrying, then the lower id.
    ci = rb[i].carrying
    cj = rb[j].carrying
    if ci != cj:
        return ci > cj
    return i < j


@njit(**NO_REFS)
def move(rb, tr, c):
    """One tick of continuous-drive (or turn-then-go) motion for every robot of the trial."""
    n = tr.n_robots
    dt = c.dt
    vmax = c.v
    wmax = c.yaw
    safety2 = c.safety * c.safety
    stuck_ticks = int(STUCK_S / dt)
    for i in range(n):
        rob = rb[i]
        if rob.state == WAITING:
            credit(rob, WHEEL_ZERO, dt, 0.0)
            continue
        x = rob.x
        y = rob.y
        th = rob.th
        dx = rob.tx - x
        dy = rob.ty - y
        dist = math.sqrt(dx * dx + dy * dy)
        v = 0.0
        w = 0.0
        # A robot that has not moved for STUCK_S seconds detours to the left of its target for a while:
        # crowds at the nest can otherwise lock (every robot yielding to another).
        escaping = rob.stuck > stuck_ticks
        if rob.stuck > 2 * stuck_ticks:
            rob.stuck = 0
        if dist > 1e-9 and not (rob.state == SEARCHING and dist < 1e-3):
            err = wrap(math.atan2(dy, dx) - th + (0.5 * math.pi if escaping else 0.0))
            if c.motion == 0:
                # Continuous drive: turn towards the target while driving, slowing as the error grows.
                w = min(max(c.k_head * err, -wmax), wmax)
                v = vmax * max(0.0, math.cos(err))
            else:
                # Turn-then-go: rotate in place until roughly aligned, then drive.
                w = min(max(err / dt, -wmax), wmax)
                v = vmax if abs(err) <= c.turn_tol else 0.0
            if abs(w) * dt > abs(err):
                w = err / dt
            v = min(v, dist / dt)
        # Pairwise yield: a robot within the safety distance and +-60 deg ahead of a robot that ranks
        # higher makes the lower one stop and turn away.
        rob.avoiding = 0
        for j in range(n):
            if j == i:
                continue
            ox = rb[j].x - x
            oy = rb[j].y - y
            if ox * ox + oy * oy < safety2:
                bearing = wrap(math.atan2(oy, ox) - th)
                if (
                    not escaping
                    and abs(bearing) < YIELD_CONE
                    and rb[j].state != WAITING
                    and not _outranks(rb, i, j)
                ):
                    v = 0.0
                    w = -wmax if bearing >= 0.0 else wmax
                    rob.avoiding = 1
                    break
        nth = wrap(th + w * dt)
        mid = th + 0.5 * w * dt
        nx = x + v * math.cos(mid) * dt
        ny = y + v * math.sin(mid) * dt
        if v > 0.0:
            nx, ny = resolve_contact(rb, n, i, x, y, nx, ny, tr.wall, c.radius)
        else:
            nx = min(max(nx, -tr.wall), tr.wall)
            ny = min(max(ny, -tr.wall), tr.wall)
        moved2 = (nx - x) ** 2 + (ny - y) ** 2
        if moved2 < (1e-3 * dt) ** 2 and dist > c.tol and rob.state != SEARCHING:
            rob.stuck += 1
        elif not escaping:
            rob.stuck = 0
        else:
            rob.stuck += 1
        wheel = WHEEL_FORWARD if v > 0.0 else (WHEEL_TURN if w != 0.0 else WHEEL_ZERO)
        credit(rob, wheel, dt, math.sqrt(moved2))
        rob.x = nx
        rob.y = ny
        rob.th = nth
