"""One tick of the reference controller's bodies for a whole trial: sense, move, touch (issue 11;
cpfa-reference-mechanics.md "Collision avoidance"; spec/cpfa.md "Arena").

Passes over the robots, every robot's work in a pass reading the others only through the poses at the
start of the tick (``px, py, pth``) or through the previous pass, so a pass may run its robots in any
order, on any number of threads, with the same result:

0. **gather**: the robots within ``cell_size`` of each robot's start pose (every query below reaches no
   further), from the 3 x 3 cells of the spatial hash (engine.neighbours), in a fixed order;
1. **move**: the proximity ring of 24 rays from the body edge, ``prox_range`` long, reads the other robots
   at their start-of-tick poses (CollisionDetection(), every robot, every state); avoidance reacts; the
   movement layer integrates the tick (engine.motion_reference); the move is cut by contact with the other
   robots at their start-of-tick poses: its component towards a robot within two radii is removed (it
   slides along), and if it still ends closer to one than it started, it does not translate.
2. **clash**: two robots that both moved may have ended overlapping and closer than they started (each
   was checked against the other's old pose); the one with the higher index is marked, as if the lower
   one had moved first.  Priority by index is what breaks the symmetric stand-offs of robots started on
   a symmetric grid, all heading for the origin: marking both would leave a mirror-image pair stuck.
3. **settle**: a marked robot does not translate this tick (its heading and timers keep what they did).

Every robot that keeps its move was checked against the start poses of all and the end poses of those
that moved before it in index order; a marked robot is back at its start pose, which every check allowed
for.  So no robot ends a tick closer to another than it started while overlapping it.  A tick costs
O(R) at any density: each robot looks at its gathered neighbours only.
"""

from __future__ import annotations

import math

import numpy as np
from numba.cpython.unsafe.numbers import trailing_zeros

from llmforage.engine.counters import credit
from llmforage.engine.jit import njit, prange
from llmforage.engine.motion_reference import (
    AVOID_CONE,
    EPS,
    N_RAYS,
    RAY_COS,
    RAY_SIN,
    avoid,
    integrate,
)
from llmforage.engine.neighbours import bucket, build
from llmforage.engine.physics import slide_off
from llmforage.engine.state import WAITING, WHEEL_ZERO


@njit(inline="always", cache=True)
def cell_size(c):
    """The reach of every query from a start-of-tick pose: the proximity ring (2 r + range) and a contact
    between two robots that both moved (2 r + twice the distance a tick can cover)."""
    return max(2.0 * c.radius + c.prox_range, 2.0 * c.radius + 2.0 * c.v * c.dt) * (1.0 + 1e-9) + 1e-12


@njit(inline="always", cache=True)
def _gather(i, px, py, cx, cy, start, order, spx, spy, mask, reach2, cand, ncand):
    """Robots other than i within sqrt(reach2) of i's start pose, into cand[i] (as many as fit, in bucket
    order); their true number into ncand[i].

    Each of the 9 buckets is scanned once (two cells may share one), and every robot in it is tested by
    distance alone: a robot of a cell outside the 3 x 3 block is at least a cell side away, so it fails
    the test.  The test is branch-free (the slot is written either way and kept only by the count): in a
    crowd about half the scanned robots pass, which a branch would mispredict."""
    room = cand.shape[1] - 1  # the last column takes the writes of robots that are not kept
    count = 0
    xi = px[i]
    yi = py[i]
    seen0 = seen1 = seen2 = seen3 = seen4 = seen5 = seen6 = seen7 = -1
    q = 0
    for dy in range(-1, 2):
        for dx in range(-1, 2):
            kb = bucket(cx[i] + dx, cy[i] + dy, mask)
            if kb in (seen0, seen1, seen2, seen3, seen4, seen5, seen6, seen7):
                q += 1
                continue
            if q == 0:
                seen0 = kb
            elif q == 1:
                seen1 = kb
            elif q == 2:
                seen2 = kb
            elif q == 3:
                seen3 = kb
            elif q == 4:
                seen4 = kb
            elif q == 5:
                seen5 = kb
            elif q == 6:
                seen6 = kb
            elif q == 7:
                seen7 = kb
            q += 1
            for m in range(start[kb], start[kb + 1]):
                j = order[m]
                d2 = (spx[m] - xi) ** 2 + (spy[m] - yi) ** 2
                cand[i, min(count, room)] = j
                count += (d2 < reach2) & (j != i)
    ncand[i] = count


@njit(inline="always", cache=True)
def _bearing(i, px, py, pth, cand, ncand, best, c):
    """The proximity ring of robot i: the bearing (rad) of the mean reading vector of the 24 rays, each
    reading exp(-distance to the first robot it hits) or 0; nan when nothing is within range."""
    xi = px[i]
    yi = py[i]
    ci = math.cos(pth[i])
    si = math.sin(pth[i])
    body = c.radius
    reach = 2.0 * body + c.prox_range
    reach2 = reach * reach
    r2 = body * body
    row = best[i]
    near = 0
    for m in range(ncand[i]):
        j = cand[i, m]
        ox = px[j] - xi
        oy = py[j] - yi
        if ox * ox + oy * oy >= reach2:
            continue
        if near == 0:
            for k in range(N_RAYS):
                row[k] = np.inf
        near += 1
        # the other robot's centre in this robot's frame
        lx = ox * ci + oy * si
        ly = -ox * si + oy * ci
        inside = lx * lx + ly * ly - r2
        prox = c.prox_range
        for k in range(N_RAYS):
            # branch-free, so the 24 rays vectorise: a ray that misses the disc, or meets it only behind
            # the body edge or beyond the range, leaves best as it is
            bproj = RAY_COS[k] * lx + RAY_SIN[k] * ly
            disc = bproj * bproj - inside
            root = math.sqrt(max(disc, 0.0))
            s = max(bproj - root, body) - body
            hit = (disc >= 0.0) & (bproj + root >= body) & (s <= prox)
            row[k] = min(row[k], s if hit else np.inf)
    if near == 0:
        return np.nan
    # the rays that hit, as bits (branch-free), then one exp per hit ray in ray order: a test per ray
    # would mispredict about half the time in a crowd
    hits = 0
    for k in range(N_RAYS):
        hits |= np.int64(row[k] < np.inf) << k
    vx = 0.0
    vy = 0.0
    while hits != 0:
        k = trailing_zeros(hits)
        hits &= hits - 1
        reading = math.exp(-row[k])
        vx += reading * RAY_COS[k]
        vy += reading * RAY_SIN[k]
    if vx == 0.0 and vy == 0.0:
        return np.nan
    return math.atan2(vy, vx)


@njit(inline="always", cache=True)
def _contact(i, x0, y0, x1, y1, px, py, cand, ncand, wall, radius):
    """The admissible end of robot i's move from (x0, y0) to (x1, y1) against the others' start poses."""
    two_r2 = 4.0 * radius * radius
    nx = min(max(x1, -wall), wall)
    ny = min(max(y1, -wall), wall)
    if nx == x0 and ny == y0:
        return nx, ny
    for m in range(ncand[i]):
        j = cand[i, m]
        nx, ny = slide_off(nx, ny, x0, y0, px[j] - x0, py[j] - y0, two_r2)
    # the slide may have carried the robot back past a wall
    nx = min(max(nx, -wall), wall)
    ny = min(max(ny, -wall), wall)
    for m in range(ncand[i]):
        j = cand[i, m]
        nd2 = (nx - px[j]) ** 2 + (ny - py[j]) ** 2
        if nd2 < two_r2 and nd2 < (x0 - px[j]) ** 2 + (y0 - py[j]) ** 2:
            return x0, y0
    return nx, ny


@njit(inline="always", cache=True)
def _move_one(rb, i, tr, c, px, py, pth, cand, ncand, best, moved):
    rob = rb[i]
    if rob.state == WAITING:
        credit(rob, WHEEL_ZERO, c.dt, 0.0)
        moved[i] = 0
        return
    bearing = _bearing(i, px, py, pth, cand, ncand, best, c)
    if not np.isnan(bearing) and abs(bearing) <= AVOID_CONE + EPS:
        avoid(rob, c, bearing)
        rob.avoid_trigger_t += c.dt
    x0 = px[i]
    y0 = py[i]
    integrate(rob, tr, c, c.dt)
    if rob.x != x0 or rob.y != y0:
        rob.x, rob.y = _contact(i, x0, y0, rob.x, rob.y, px, py, cand, ncand, tr.wall, c.radius)
    moved[i] = 1 if (rob.x != x0 or rob.y != y0) else 0


@njit(cache=True)
def _move_apart(rb, i, trials, b, consts, px, py, pth, cand, ncand, best, moved):
    """_move_one compiled as a function of its own, for the parallel loop to call (not inlined): numba's
    parfor pass removes as dead the writes into a record's array fields (``rob.t_state[s] += ...``) made
    in a loop body when its alias analysis, one pass over the body's blocks in their stored order, meets
    the array before it has seen that the record is one of the robots.  Whether it does depends on that
    order, so any edit of the inlined code may flip it; it cannot look inside a call."""
    _move_one(rb, i, trials[b], consts[0], px, py, pth, cand, ncand, best, moved)


@njit(inline="always", cache=True)
def _clash(rb, i, c, px, py, cand, ncand, moved):
    """Robot i moved and ended overlapping a lower-index robot that also moved, closer than they
    started."""
    if moved[i] == 0:
        return 0
    two_r2 = 4.0 * c.radius * c.radius
    xi = rb[i].x
    yi = rb[i].y
    for m in range(ncand[i]):
        j = cand[i, m]
        if j >= i or moved[j] == 0:
            continue
        nd2 = (xi - rb[j].x) ** 2 + (yi - rb[j].y) ** 2
        if nd2 < two_r2 and nd2 < (px[i] - px[j]) ** 2 + (py[i] - py[j]) ** 2:
            return 1
    return 0


@njit(inline="always", cache=True)
def _prepare(rb, n, c, px, py, pth, cx, cy, start, fill, order, spx, spy, mask):
    for i in range(n):
        px[i] = rb[i].x
        py[i] = rb[i].y
        pth[i] = rb[i].th
    build(px, py, n, 1.0 / cell_size(c), cx, cy, start, fill, order, mask)
    for m in range(n):  # start poses in bucket order, so a bucket's scan reads memory in sequence
        spx[m] = px[order[m]]
        spy[m] = py[order[m]]


@njit(inline="always", cache=True)
def _most(ncand, n):
    most = 0
    for i in range(n):
        most = max(most, ncand[i])
    return most


@njit(cache=True)
def tick_serial(rb, trials, b, consts, px, py, pth, cx, cy, start, fill, order, spx, spy, mask, cand, ncand,
                best, moved, clash):  # fmt: skip
    """Sense, move and touch every robot of trial b through one tick, one robot after another.  Returns
    0, or (touching nothing) the neighbour room ``cand`` needs when it is too small."""
    n = trials[b].n_robots
    c = consts[0]
    _prepare(rb, n, c, px, py, pth, cx, cy, start, fill, order, spx, spy, mask)
    h = cell_size(c)
    for i in range(n):
        _gather(i, px, py, cx, cy, start, order, spx, spy, mask, h * h, cand, ncand)
    most = _most(ncand, n)
    if most > cand.shape[1] - 1:
        return most
    for i in range(n):
        _move_one(rb, i, trials[b], c, px, py, pth, cand, ncand, best, moved)
    for i in range(n):
        clash[i] = _clash(rb, i, c, px, py, cand, ncand, moved)
    for i in range(n):
        if clash[i] == 1:
            rb[i].x = px[i]
            rb[i].y = py[i]
    return 0


@njit(parallel=True, cache=True)
def tick_parallel(rb, trials, b, consts, px, py, pth, cx, cy, start, fill, order, spx, spy, mask, cand,
                  ncand, best, moved, clash):  # fmt: skip
    """As tick_serial, the robots of each pass spread over numba's threads (the same result).  Records
    are taken from their arrays inside the loops: numba cannot pass a record into a parallel loop."""
    n = trials[b].n_robots
    _prepare(rb, n, consts[0], px, py, pth, cx, cy, start, fill, order, spx, spy, mask)
    h = cell_size(consts[0])
    for i in prange(n):
        _gather(i, px, py, cx, cy, start, order, spx, spy, mask, h * h, cand, ncand)
    most = _most(ncand, n)
    if most > cand.shape[1] - 1:
        return most
    for i in prange(n):
        _move_apart(rb, i, trials, b, consts, px, py, pth, cand, ncand, best, moved)
    for i in prange(n):
        clash[i] = _clash(rb, i, consts[0], px, py, cand, ncand, moved)
    for i in prange(n):
        if clash[i] == 1:
            rb[i].x = px[i]
            rb[i].y = py[i]
    return 0
