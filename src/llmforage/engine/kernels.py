"""Numba step kernels of the batched CPFA swarm (spec/cpfa.md "State machine", "Arena, robots, motion").

State is a struct of arrays over (trial, robot): ``fs`` floats and ``ints`` integers indexed by the field
constants below, one splitmix64 stream per robot (``rng``), items per trial with a static cell grid for
pickup and density queries, and a fixed-capacity pheromone list per trial whose weights are evaluated
lazily, w(t) = exp(-lambda_d (t - t_laid)) — exactly the per-tick decay w <- w exp(-lambda_d dt), at no cost
per tick.

Every trial keeps its own clock (``tick[b]``) and ``advance`` runs each trial, in parallel over trials,
until one of its robots reaches a decision point or its stop tick: a trial's evolution depends on nothing
but its own arrays, so a result never depends on what else is in the batch.

Per tick and robot: (1) decision logic, on the 0.5 s check for the CPFA choices; (2) motion towards the
target under the preset's limits (continuous drive, or turn-then-go), pairwise yield, walls, and a hard
no-overlap constraint; (3) arrivals (search target, nest: deposit, pheromone laying, decision request).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# --- float fields of fs[b, r, :] -------------------------------------------------------------------
X, Y, TH, TX, TY, SH, SITE_X, SITE_Y, SEARCH_EL, NEXT_STARVE, PICKUP_T, WAIT_UNTIL = range(12)
U0, U1, U2, REQ_T = 12, 13, 14, 15
NF = 16
# --- int fields of ints[b, r, :] --------------------------------------------------------------------
STATE, CARRY, INFORMED, FIDELITY, HAS_SITE, DENSITY, STEPS, PEND_ACT, PEND_PHER, PEND_EVENT = range(10)
REQ, STARVE_N, DEPOSITS, STUCK = 10, 11, 12, 13
NI = 14
# REQ values: a request that is new (not yet handed out), handed out and awaiting its answer.
REQ_NONE, REQ_NEW, REQ_OUT = 0, 1, 2
# --- per-trial floats tf[b, :] and ints ti[b, :] ----------------------------------------------------
FORAGE, WALL, GRID_ORIGIN, CELL = range(4)
NTF = 4
N_ITEMS, N_ROBOTS, DEPOSITED, LEFT, PHER_DROPPED, INFEASIBLE, NCX, N_REQ, LAID = range(9)
NTI = 9
# --- params tp[b, :] (PARAM_NAMES order) ------------------------------------------------------------
P_S, P_R, RHO_U, LAMBDA_I, LAMBDA_SF, LAMBDA_LP, LAMBDA_D = range(7)
# --- preset / run scalars pr[:] ---------------------------------------------------------------------
V, W, RAD, PICK_R, DENS_R, NEST_R, STEP, MOTION, SAFETY, TOL, K_HEAD, TURN_TOL = range(12)
DT, CHECK_EVERY, T_S, T_Q, STARVATION, PHER_THRESH = 12, 13, 14, 15, 16, 17
NPR = 18
# --- robot states, events, actions (mirror engine.codes) --------------------------------------------
DEPARTING, SEARCHING, RETURNING, WAITING = 0, 1, 2, 3
EV_POST_DEPOSIT, EV_ARRIVAL, EV_STARVATION = 0, 1, 2
A_SITE, A_PHER, A_UNINFORMED, A_CONTINUE, A_RETURN = 0, 1, 2, 3, 4
# --- event log kinds ---------------------------------------------------------------------------------
LOG_PICKUP, LOG_DEPOSIT, LOG_PHEROMONE, LOG_REQUEST, LOG_ACTION, LOG_GIVE_UP, LOG_SEARCH = range(7)
LOG_FIELDS = 6  # time, robot, kind, a, b, c

TWO_PI = 2.0 * math.pi
YIELD_CONE = math.pi / 3.0  # +-60 degrees ahead
STUCK_S = 3.0  # seconds without moving before a robot detours


@njit(inline="always", cache=True)
def _uniform(rng, b, r):
    # splitmix64: one 64-bit state per robot, a statistically sound and trivially splittable stream.
    s = rng[b, r] + np.uint64(0x9E3779B97F4A7C15)
    rng[b, r] = s
    z = s
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(inline="always", cache=True)
def _normal(rng, b, r):
    u1 = 1.0 - _uniform(rng, b, r)
    u2 = _uniform(rng, b, r)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(TWO_PI * u2)


@njit(inline="always", cache=True)
def _wrap(a):
    return (a + math.pi) % TWO_PI - math.pi


@njit(cache=True)
def poisson_cdf(k, lam):
    """CDF_Pois(k; lam) = e^-lam sum_{i<=floor k} lam^i / i!."""
    if k < 0:
        return 0.0
    term = math.exp(-lam)
    total = term
    for i in range(1, int(k) + 1):
        term *= lam / i
        total += term
    return min(total, 1.0)


@njit(inline="always", cache=True)
def _log(ev, ev_n, b, t, r, kind, a, bb, c):
    n = ev_n[b]
    if n < ev.shape[1]:
        ev[b, n, 0] = t
        ev[b, n, 1] = r
        ev[b, n, 2] = kind
        ev[b, n, 3] = a
        ev[b, n, 4] = bb
        ev[b, n, 5] = c
    ev_n[b] = n + 1


@njit(inline="always", cache=True)
def _random_edge_target(fs, rng, tf, b, r):
    # A uniform point on one of the four edges of the forage range, each edge with probability 1/4.
    f = tf[b, FORAGE]
    edge = int(_uniform(rng, b, r) * 4.0)
    along = (2.0 * _uniform(rng, b, r) - 1.0) * f
    if edge == 0:
        fs[b, r, TX] = along
        fs[b, r, TY] = f
    elif edge == 1:
        fs[b, r, TX] = along
        fs[b, r, TY] = -f
    elif edge == 2:
        fs[b, r, TX] = f
        fs[b, r, TY] = along
    else:
        fs[b, r, TX] = -f
        fs[b, r, TY] = along


@njit(cache=True)
def pheromone_weight(t_laid, t, lambda_d):
    if t_laid < -1e299:
        return 0.0
    return math.exp(-lambda_d * (t - t_laid))


@njit(cache=True)
def roulette(pher, tp, pr, b, t, u):
    """The pheromone slot a CPFA roulette wheel picks with uniform u (-1 if none is active)."""
    total = 0.0
    n = pher.shape[1]
    for k in range(n):
        w = pheromone_weight(pher[b, k, 2], t, tp[b, LAMBDA_D])
        if w > pr[PHER_THRESH]:
            total += w
    if total <= 0.0:
        return -1
    target = u * total
    acc = 0.0
    last = -1
    for k in range(n):
        w = pheromone_weight(pher[b, k, 2], t, tp[b, LAMBDA_D])
        if w > pr[PHER_THRESH]:
            acc += w
            last = k
            if acc >= target:
                return k
    return last


@njit(inline="always", cache=True)
def _lay_pheromone(pher, ti, tp, pr, b, x, y, t):
    # Reuse an expired slot; when full, replace the oldest, which is also the weakest since every
    # pheromone starts at weight 1 and decays at the same rate.
    n = pher.shape[1]
    oldest = 0
    oldest_t = 1e300
    for k in range(n):
        w = pheromone_weight(pher[b, k, 2], t, tp[b, LAMBDA_D])
        if w <= pr[PHER_THRESH]:
            oldest = k
            oldest_t = -1e301
            break
        if pher[b, k, 2] < oldest_t:
            oldest_t = pher[b, k, 2]
            oldest = k
    if oldest_t > -1e300:
        ti[b, PHER_DROPPED] += 1
    pher[b, oldest, 0] = x
    pher[b, oldest, 1] = y
    pher[b, oldest, 2] = t
    ti[b, LAID] += 1


@njit(inline="always", cache=True)
def _count_near(items, ialive, cstart, citems, tf, ti, b, x, y, radius, exclude):
    """(count of alive items within radius of (x, y), nearest alive item index or -1)."""
    cell = tf[b, CELL]
    origin = tf[b, GRID_ORIGIN]
    ncx = ti[b, NCX]
    cx = int((x - origin) / cell)
    cy = int((y - origin) / cell)
    reach = int(math.ceil(radius / cell))
    r2 = radius * radius
    count = 0
    best = -1
    best_d2 = 1e300
    for gx in range(max(cx - reach, 0), min(cx + reach, ncx - 1) + 1):
        for gy in range(max(cy - reach, 0), min(cy + reach, ncx - 1) + 1):
            c = gx * ncx + gy
            for s in range(cstart[b, c], cstart[b, c + 1]):
                i = citems[b, s]
                if i == exclude or ialive[b, i] == 0:
                    continue
                dx = items[b, i, 0] - x
                dy = items[b, i, 1] - y
                d2 = dx * dx + dy * dy
                if d2 <= r2:
                    count += 1
                    if d2 < best_d2:
                        best_d2 = d2
                        best = i
    return count, best


@njit(inline="always", cache=True)
def _start_search(fs, ints, b, r, informed):
    ints[b, r, STATE] = SEARCHING
    ints[b, r, INFORMED] = informed
    ints[b, r, STEPS] = 0
    fs[b, r, SH] = fs[b, r, TH]
    fs[b, r, TX] = fs[b, r, X]
    fs[b, r, TY] = fs[b, r, Y]


@njit(inline="always", cache=True)
def _search_step(fs, ints, rng, tp, tf, pr, b, r):
    # Correlated random walk: heading += N(0, omega) uninformed, N(0, sigma(t)) informed with
    # sigma(t) = omega + (4 pi - omega) exp(-lambda_i t), t = informed steps taken.
    omega = tp[b, RHO_U]
    if ints[b, r, INFORMED] == 1:
        sigma = omega + (2.0 * TWO_PI - omega) * math.exp(-tp[b, LAMBDA_I] * ints[b, r, STEPS])
        ints[b, r, STEPS] += 1
    else:
        sigma = omega
    h = _wrap(fs[b, r, SH] + sigma * _normal(rng, b, r))
    f = tf[b, FORAGE]
    step = pr[STEP]
    nx = fs[b, r, X] + step * math.cos(h)
    ny = fs[b, r, Y] + step * math.sin(h)
    # A step that would leave the forage range is turned back inside by reflecting the heading.
    if nx > f or nx < -f:
        h = _wrap(math.pi - h)
        nx = fs[b, r, X] + step * math.cos(h)
    if ny > f or ny < -f:
        h = _wrap(-h)
        ny = fs[b, r, Y] + step * math.sin(h)
    fs[b, r, SH] = h
    fs[b, r, TX] = min(max(nx, -f), f)
    fs[b, r, TY] = min(max(ny, -f), f)


@njit(inline="always", cache=True)
def _give_up(fs, ints, b, r, t, by_decision, ev, ev_n, log):
    # Back to the nest empty-handed; giving up clears the fidelity flag (l_f itself is kept, spec CHOICE).
    ints[b, r, STATE] = RETURNING
    ints[b, r, FIDELITY] = 0
    fs[b, r, TX] = 0.0
    fs[b, r, TY] = 0.0
    if log:
        _log(ev, ev_n, b, t, r, LOG_GIVE_UP, by_decision, 0.0, 0.0)


@njit(cache=True)
def execute_action(fs, ints, rng, tp, tf, ti, pher, pr, b, r, t, ev, ev_n, log):
    """Carry out robot (b, r)'s pending action at time t (spec/llm-foraging.md; infeasible -> uninformed)."""
    a = ints[b, r, PEND_ACT]
    ints[b, r, PEND_ACT] = -1
    if log:
        _log(ev, ev_n, b, t, r, LOG_ACTION, a, ints[b, r, PEND_EVENT], ints[b, r, PEND_PHER])
    if a == A_CONTINUE:
        ints[b, r, STATE] = SEARCHING
        fs[b, r, NEXT_STARVE] += pr[T_Q]
        fs[b, r, TX] = fs[b, r, X]
        fs[b, r, TY] = fs[b, r, Y]
        return
    if a == A_RETURN:
        _give_up(fs, ints, b, r, t, 1.0, ev, ev_n, log)
        return
    ints[b, r, STATE] = DEPARTING
    ints[b, r, STARVE_N] = 0
    if a == A_SITE:
        if ints[b, r, HAS_SITE] == 1:
            ints[b, r, INFORMED] = 1
            fs[b, r, TX] = fs[b, r, SITE_X]
            fs[b, r, TY] = fs[b, r, SITE_Y]
            return
        ti[b, INFEASIBLE] += 1
    elif a == A_PHER:
        k = ints[b, r, PEND_PHER]
        if k < 0:
            k = roulette(pher, tp, pr, b, t, fs[b, r, U2])
        if k >= 0 and pheromone_weight(pher[b, k, 2], t, tp[b, LAMBDA_D]) > pr[PHER_THRESH]:
            ints[b, r, INFORMED] = 1
            fs[b, r, TX] = pher[b, k, 0]
            fs[b, r, TY] = pher[b, k, 1]
            return
        ti[b, INFEASIBLE] += 1
    ints[b, r, INFORMED] = 0
    _random_edge_target(fs, rng, tf, b, r)


@njit(inline="always", cache=True)
def _request(fs, ints, rng, ti, b, r, event, t, ev, ev_n, log):
    ints[b, r, STATE] = WAITING
    ints[b, r, REQ] = REQ_NEW
    ints[b, r, PEND_EVENT] = event
    ints[b, r, PEND_ACT] = -1
    fs[b, r, WAIT_UNTIL] = 1e300
    fs[b, r, REQ_T] = t
    fs[b, r, U0] = _uniform(rng, b, r)
    fs[b, r, U1] = _uniform(rng, b, r)
    fs[b, r, U2] = _uniform(rng, b, r)
    ti[b, N_REQ] += 1
    if log:
        _log(ev, ev_n, b, t, r, LOG_REQUEST, event, fs[b, r, X], fs[b, r, Y])


@njit(inline="always", cache=True)
def _logic(fs, ints, rng, tp, tf, ti, items, ialive, cstart, citems, pher, pr, b, r, t, check, ev, ev_n, log):
    state = ints[b, r, STATE]
    if state == SEARCHING:
        # Unsuccessful search time: every tick that starts in SEARCHING (waits for an answer do not count).
        fs[b, r, SEARCH_EL] += pr[DT]
    if state == WAITING:
        if ints[b, r, REQ] == REQ_NONE and t >= fs[b, r, WAIT_UNTIL] - 1e-9:
            execute_action(fs, ints, rng, tp, tf, ti, pher, pr, b, r, t, ev, ev_n, log)
        return
    if not check:
        return
    if state == DEPARTING:
        if ints[b, r, INFORMED] == 0 and _uniform(rng, b, r) < tp[b, P_S]:
            _start_search(fs, ints, b, r, 0)
            fs[b, r, SEARCH_EL] = 0.0
            fs[b, r, NEXT_STARVE] = pr[T_S]
            if log:
                _log(ev, ev_n, b, t, r, LOG_SEARCH, 0.0, fs[b, r, X], fs[b, r, Y])
            _search_step(fs, ints, rng, tp, tf, pr, b, r)
    elif state == SEARCHING:
        x = fs[b, r, X]
        y = fs[b, r, Y]
        _n, item = _count_near(items, ialive, cstart, citems, tf, ti, b, x, y, pr[PICK_R], -1)
        if item >= 0:
            ialive[b, item] = 0
            ti[b, LEFT] -= 1
            near, _best = _count_near(items, ialive, cstart, citems, tf, ti, b, x, y, pr[DENS_R], -1)
            ints[b, r, DENSITY] = 1 + near
            ints[b, r, CARRY] = 1
            ints[b, r, FIDELITY] = 1
            ints[b, r, HAS_SITE] = 1
            ints[b, r, STATE] = RETURNING
            ints[b, r, STARVE_N] = 0
            fs[b, r, SITE_X] = items[b, item, 0]
            fs[b, r, SITE_Y] = items[b, item, 1]
            fs[b, r, PICKUP_T] = t
            fs[b, r, TX] = 0.0
            fs[b, r, TY] = 0.0
            if log:
                _log(ev, ev_n, b, t, r, LOG_PICKUP, item, 1 + near, 0.0)
            return
        if pr[STARVATION] > 0.5:
            if fs[b, r, SEARCH_EL] >= fs[b, r, NEXT_STARVE] - 1e-9:
                ints[b, r, STARVE_N] += 1
                _request(fs, ints, rng, ti, b, r, EV_STARVATION, t, ev, ev_n, log)
                return
        elif _uniform(rng, b, r) < tp[b, P_R]:
            _give_up(fs, ints, b, r, t, 0.0, ev, ev_n, log)
            return
        _search_step(fs, ints, rng, tp, tf, pr, b, r)


@njit(inline="always", cache=True)
def _outranks(ints, b, i, j):
    # Yield priority: carrying beats not carrying, then the lower id.
    ci = ints[b, i, CARRY]
    cj = ints[b, j, CARRY]
    if ci != cj:
        return ci > cj
    return i < j


@njit(inline="always", cache=True)
def _motion(fs, ints, ti, tf, pr, b):
    nr = ti[b, N_ROBOTS]
    dt = pr[DT]
    vmax = pr[V]
    wmax = pr[W]
    wall = tf[b, WALL]
    two_r = 2.0 * pr[RAD]
    safety2 = pr[SAFETY] * pr[SAFETY]
    for i in range(nr):
        state = ints[b, i, STATE]
        if state == WAITING:
            continue
        x = fs[b, i, X]
        y = fs[b, i, Y]
        th = fs[b, i, TH]
        dx = fs[b, i, TX] - x
        dy = fs[b, i, TY] - y
        dist = math.sqrt(dx * dx + dy * dy)
        v = 0.0
        w = 0.0
        # A robot that has not moved for STUCK_S seconds detours to the left of its target for a while:
        # crowds at the nest can otherwise lock (every robot yielding to another).
        stuck_ticks = int(STUCK_S / dt)
        escaping = ints[b, i, STUCK] > stuck_ticks
        if ints[b, i, STUCK] > 2 * stuck_ticks:
            ints[b, i, STUCK] = 0
        if dist > 1e-9 and not (state == SEARCHING and dist < 1e-3):
            err = _wrap(math.atan2(dy, dx) - th + (0.5 * math.pi if escaping else 0.0))
            if pr[MOTION] < 0.5:
                # Continuous drive: turn towards the target while driving, slowing as the error grows.
                w = min(max(pr[K_HEAD] * err, -wmax), wmax)
                v = vmax * max(0.0, math.cos(err))
            else:
                # Turn-then-go (foot-bot): rotate in place until roughly aligned, then drive.
                w = min(max(err / dt, -wmax), wmax)
                v = vmax if abs(err) <= pr[TURN_TOL] else 0.0
            if abs(w) * dt > abs(err):
                w = err / dt
            v = min(v, dist / dt)
        # Pairwise yield: a robot within the safety distance and +-60 deg ahead of a robot that ranks
        # higher makes the lower one stop and turn away.
        for j in range(nr):
            if j == i:
                continue
            ox = fs[b, j, X] - x
            oy = fs[b, j, Y] - y
            d2 = ox * ox + oy * oy
            if d2 < safety2:
                bearing = _wrap(math.atan2(oy, ox) - th)
                if (
                    not escaping
                    and abs(bearing) < YIELD_CONE
                    and ints[b, j, STATE] != WAITING
                    and not _outranks(ints, b, i, j)
                ):
                    v = 0.0
                    w = -wmax if bearing >= 0.0 else wmax
                    break
        nth = _wrap(th + w * dt)
        mid = th + 0.5 * w * dt
        nx = x + v * math.cos(mid) * dt
        ny = y + v * math.sin(mid) * dt
        if nx > wall:
            nx = wall
        elif nx < -wall:
            nx = -wall
        if ny > wall:
            ny = wall
        elif ny < -wall:
            ny = -wall
        # Contact: a move that would bring the robot within two radii of another loses its component
        # towards that robot, so it slides along instead of pushing (or stopping dead, which deadlocks
        # two robots that turn against each other); if it still collides, it does not translate.
        if v > 0.0:
            for j in range(nr):
                if j == i:
                    continue
                ox = fs[b, j, X] - x
                oy = fs[b, j, Y] - y
                nd2 = (nx - x - ox) ** 2 + (ny - y - oy) ** 2
                if nd2 < two_r * two_r:
                    od = math.sqrt(ox * ox + oy * oy)
                    if od > 1e-12:
                        ux = ox / od
                        uy = oy / od
                        push = (nx - x) * ux + (ny - y) * uy
                        if push > 0.0:
                            nx -= push * ux
                            ny -= push * uy
            # the slide may have carried the robot back past a wall
            nx = min(max(nx, -wall), wall)
            ny = min(max(ny, -wall), wall)
            for j in range(nr):
                if j == i:
                    continue
                ox = fs[b, j, X]
                oy = fs[b, j, Y]
                nd2 = (nx - ox) ** 2 + (ny - oy) ** 2
                if nd2 < two_r * two_r and nd2 < (x - ox) ** 2 + (y - oy) ** 2:
                    nx = x
                    ny = y
                    break
        moved = (nx - x) ** 2 + (ny - y) ** 2
        if moved < (1e-3 * dt) ** 2 and dist > pr[TOL] and state != SEARCHING:
            ints[b, i, STUCK] += 1
        elif not escaping:
            ints[b, i, STUCK] = 0
        else:
            ints[b, i, STUCK] += 1
        fs[b, i, X] = nx
        fs[b, i, Y] = ny
        fs[b, i, TH] = nth


@njit(inline="always", cache=True)
def _occupied(fs, ti, b, r, x, y, occ2):
    # Another robot sits on the target point, so it can never be reached closer than two radii.
    for j in range(ti[b, N_ROBOTS]):
        if j != r and (fs[b, j, X] - x) ** 2 + (fs[b, j, Y] - y) ** 2 < occ2:
            return True
    return False


@njit(inline="always", cache=True)
def _arrivals(fs, ints, rng, tp, tf, ti, pher, pr, b, t, ev, ev_n, log):
    nr = ti[b, N_ROBOTS]
    tol2 = pr[TOL] * pr[TOL]
    nest2 = pr[NEST_R] * pr[NEST_R]
    safety2 = pr[SAFETY] * pr[SAFETY]
    occ2 = (2.0 * pr[RAD] + pr[TOL]) ** 2
    for r in range(nr):
        state = ints[b, r, STATE]
        x = fs[b, r, X]
        y = fs[b, r, Y]
        if state == DEPARTING:
            dx = fs[b, r, TX] - x
            dy = fs[b, r, TY] - y
            d2 = dx * dx + dy * dy
            if d2 <= tol2 or (d2 < safety2 and _occupied(fs, ti, b, r, fs[b, r, TX], fs[b, r, TY], occ2)):
                if ints[b, r, INFORMED] == 1:
                    _start_search(fs, ints, b, r, 1)
                    fs[b, r, SEARCH_EL] = 0.0
                    fs[b, r, NEXT_STARVE] = pr[T_S]
                    if log:
                        _log(ev, ev_n, b, t, r, LOG_SEARCH, 1.0, x, y)
                else:
                    _random_edge_target(fs, rng, tf, b, r)
        elif state == RETURNING:
            if x * x + y * y <= nest2:
                event = EV_ARRIVAL
                if ints[b, r, CARRY] == 1:
                    ints[b, r, CARRY] = 0
                    ints[b, r, DEPOSITS] += 1
                    ti[b, DEPOSITED] += 1
                    event = EV_POST_DEPOSIT
                    if log:
                        _log(ev, ev_n, b, t, r, LOG_DEPOSIT, ti[b, DEPOSITED], 0.0, 0.0)
                    if ints[b, r, FIDELITY] == 1:
                        if poisson_cdf(ints[b, r, DENSITY], tp[b, LAMBDA_LP]) > _uniform(rng, b, r):
                            _lay_pheromone(pher, ti, tp, pr, b, fs[b, r, SITE_X], fs[b, r, SITE_Y], t)
                            if log:
                                sx = fs[b, r, SITE_X]
                                sy = fs[b, r, SITE_Y]
                                _log(ev, ev_n, b, t, r, LOG_PHEROMONE, sx, sy, 0.0)
                _request(fs, ints, rng, ti, b, r, event, t, ev, ev_n, log)


@njit(inline="always", cache=True)
def _record(fr_pose, fr_int, fr_trial, fs, ints, ti, b, f):
    if f < fr_pose.shape[0]:
        for r in range(ti[b, N_ROBOTS]):
            fr_pose[f, b, r, 0] = fs[b, r, X]
            fr_pose[f, b, r, 1] = fs[b, r, Y]
            fr_pose[f, b, r, 2] = fs[b, r, TH]
            fr_int[f, b, r, 0] = ints[b, r, STATE]
            fr_int[f, b, r, 1] = ints[b, r, CARRY]
        fr_trial[f, b, 0] = ti[b, DEPOSITED]
        fr_trial[f, b, 1] = ti[b, LEFT]


@njit(cache=True)
def _advance_trial(
    fs, ints, rng, tp, tf, ti, items, ialive, cstart, citems, pher, pr,
    tick, stop_tick, stop_on_request, fr_pose, fr_int, fr_trial, record_every, ev, ev_n, log, b,
):  # fmt: skip
    check_every = int(pr[CHECK_EVERY])
    dt = pr[DT]
    while tick[b] < stop_tick[b]:
        i = tick[b]
        t = i * dt
        if record_every > 0 and i % record_every == 0:
            _record(fr_pose, fr_int, fr_trial, fs, ints, ti, b, i // record_every)
        check = i % check_every == 0
        before = ti[b, N_REQ]
        for r in range(ti[b, N_ROBOTS]):
            _logic(fs, ints, rng, tp, tf, ti, items, ialive, cstart, citems, pher, pr, b, r, t, check,
                   ev, ev_n, log)  # fmt: skip
        _motion(fs, ints, ti, tf, pr, b)
        _arrivals(fs, ints, rng, tp, tf, ti, pher, pr, b, t + dt, ev, ev_n, log)
        tick[b] = i + 1
        if record_every > 0 and tick[b] % record_every == 0 and tick[b] == stop_tick[b]:
            _record(fr_pose, fr_int, fr_trial, fs, ints, ti, b, tick[b] // record_every)
        if stop_on_request and ti[b, N_REQ] > before:
            break
        if log and ev_n[b] >= ev.shape[1] - 8 * ti[b, N_ROBOTS]:
            break


@njit(parallel=True, cache=True)
def advance_parallel(
    fs, ints, rng, tp, tf, ti, items, ialive, cstart, citems, pher, pr,
    tick, stop_tick, stop_on_request, fr_pose, fr_int, fr_trial, record_every, ev, ev_n, log,
):  # fmt: skip
    """Run every trial b from tick[b] until stop_tick[b], or until the end of the first tick in which one
    of its robots made a decision request (when stop_on_request); trials in parallel."""
    for b in prange(fs.shape[0]):
        _advance_trial(fs, ints, rng, tp, tf, ti, items, ialive, cstart, citems, pher, pr, tick,
                       stop_tick, stop_on_request, fr_pose, fr_int, fr_trial, record_every, ev, ev_n, log,
                       b)  # fmt: skip


@njit(cache=True)
def advance_serial(
    fs, ints, rng, tp, tf, ti, items, ialive, cstart, citems, pher, pr,
    tick, stop_tick, stop_on_request, fr_pose, fr_int, fr_trial, record_every, ev, ev_n, log,
):  # fmt: skip
    """As advance_parallel, one trial after another: for small batches, where waking a thread pool on
    every call costs more than it saves."""
    for b in range(fs.shape[0]):
        _advance_trial(fs, ints, rng, tp, tf, ti, items, ialive, cstart, citems, pher, pr, tick,
                       stop_tick, stop_on_request, fr_pose, fr_int, fr_trial, record_every, ev, ev_n, log,
                       b)  # fmt: skip


@njit(cache=True)
def apply_actions(fs, ints, rng, tp, tf, ti, pher, pr, trials, robots, actions, slots, release, now,
                  ev, ev_n, log):  # fmt: skip
    """Give each (trial, robot) its action; one whose release time has come acts at once."""
    for k in range(trials.shape[0]):
        b = trials[k]
        r = robots[k]
        ints[b, r, PEND_ACT] = actions[k]
        ints[b, r, PEND_PHER] = slots[k]
        ints[b, r, REQ] = REQ_NONE
        fs[b, r, WAIT_UNTIL] = release[k]
        if release[k] <= now[k] + 1e-9:
            execute_action(fs, ints, rng, tp, tf, ti, pher, pr, b, r, now[k], ev, ev_n, log)


@njit(cache=True)
def pheromone_summary(pher, tp, pr, b, t, x, y):
    """(active count, nearest distance, strongest weight, strongest x, strongest y) at the nest."""
    count = 0
    nearest = np.inf
    strongest = 0.0
    sx = np.nan
    sy = np.nan
    for k in range(pher.shape[1]):
        w = pheromone_weight(pher[b, k, 2], t, tp[b, LAMBDA_D])
        if w > pr[PHER_THRESH]:
            count += 1
            d = math.hypot(pher[b, k, 0] - x, pher[b, k, 1] - y)
            nearest = min(nearest, d)
            if w > strongest:
                strongest = w
                sx = pher[b, k, 0]
                sy = pher[b, k, 1]
    if count == 0:
        nearest = np.nan
    return count, nearest, strongest, sx, sy


@njit(cache=True)
def pheromone_fields(pher, tp, pr, trials, times, xs, ys, u2):
    """Per request: the pheromone summary a robot sees at the nest and its roulette-wheel pick."""
    k = trials.shape[0]
    count = np.zeros(k, dtype=np.int64)
    nearest = np.empty(k)
    strongest = np.empty(k)
    sx = np.empty(k)
    sy = np.empty(k)
    pick = np.empty(k, dtype=np.int64)
    for q in range(k):
        b = trials[q]
        c, n, s, x, y = pheromone_summary(pher, tp, pr, b, times[q], xs[q], ys[q])
        count[q] = c
        nearest[q] = n
        strongest[q] = s
        sx[q] = x
        sy[q] = y
        pick[q] = roulette(pher, tp, pr, b, times[q], u2[q])
    return count, nearest, strongest, sx, sy, pick
