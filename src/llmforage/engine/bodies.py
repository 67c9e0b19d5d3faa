"""One tick of the reference controller's bodies for a whole trial: sense, move, touch
(docs/reference-mechanics.md, "Collision avoidance", "Contacts between robots").

The tick is cut into spans at the controller instants (the reference's 16 Hz, whatever the engine's
tick) and at its end.  Passes over the robots, every robot's work in a pass reading the others only
through their poses at the start of the span (``px, py, pth``) or through the previous pass, so a pass may
run its robots in any order, on any number of threads, with the same result:

0. **gather** (once per tick): the robots within ``cell_size`` of each robot's start-of-tick pose (every
   query of the tick reaches no further), from the 3 x 3 cells of the spatial hash (engine.neighbours) or,
   in a small trial, from all robots, in a fixed order; a robot that gathers nobody and whose body moves as
   its wheels say is **alone**: it reads nothing at any instant of the tick and touches nobody, so its
   movement layer runs the whole tick at once and every pass below skips it;
1. **move** (every span): at a controller instant the proximity ring of 24 rays from the body edge,
   ``prox_range`` long, reads the other robots (their bodies and the bump at their front) at their poses
   of that instant (CollisionDetection(), every robot, every state) and avoidance reacts; the movement
   layer runs the span as if nothing touched the robot (engine.motion_reference), which gives its free
   path and the velocities its wheels command.

Then, with ``contact = "dynamics"`` (engine.dynamics):

2. **screen**: a pair that starts closer than ``contact_reach`` could touch within the span; it does touch
   if their free paths come within two radii (plus ``ramp_margin``), or may if one of them is still moving
   otherwise than its wheels say (it was pushed);
3. **components** (serial, O(pairs)): the robots linked by pairs that could touch, labelled by their lowest
   index; a component with a pair that touches, or a robot that was pushed, is solved;
4. **solve**: every such component through the span's physics steps, one component per thread, its
   robots in index order;
5. **free**: every other robot takes its free path (its wheels' velocity, no contacts).

With ``contact = "geometric"`` (the idealised model, kept for comparison): the move is cut by contact with
the other robots at their poses at the start of the span: its component towards a robot within two radii
is removed (it slides along), and if it still ends closer to one than it started, it does not translate;
then

2. **clash**: two robots that both moved may have ended overlapping and closer than they started; the one
   with the higher index is marked, as if the lower one had moved first (index priority breaks the
   symmetric stand-offs of a symmetric start grid);
3. **settle**: a marked robot does not translate this span.  Nobody is ever pushed.

A tick costs O(R) at any density: each robot looks at its gathered neighbours only.  A jammed crowd is one
component, though, solved by one thread.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba.cpython.unsafe.numbers import trailing_zeros

from llmforage.engine.counters import credit
from llmforage.engine.dynamics import PA, PB, go_free, make_work, min_gap2, solve, work_with_room
from llmforage.engine.jit import NO_REFS, njit, prange
from llmforage.engine.motion_reference import (
    AVOID_CONE,
    EPS,
    N_RAYS,
    RAY_COS,
    RAY_SIN,
    add_piece,
    avoid,
    integrate,
)
from llmforage.engine.neighbours import bucket, build, table_mask
from llmforage.engine.physics import slide_off
from llmforage.engine.rng import wrap
from llmforage.engine.state import GEOMETRIC, PROX_FOOTBOT, WAITING, WHEEL_ZERO

#: Trials of at most this many robots gather their neighbours from all robots: below it the spatial hash
#: costs more than the distances it saves.
BRUTE_FORCE_MAX = 48
#: |vy| / vx of a reading vector beyond which its bearing is outside the avoidance cone for certain (a
#: relative margin of 1e-6 over the cone's tangent covers atan2's rounding).
CONE_SLOPE = math.tan(AVOID_CONE + EPS) * (1.0 + 1e-6)
#: Neighbours kept per robot at first; a denser crowd grows the room.
NEIGHBOUR_ROOM = 16

#: Scratch of a trial's bodies (arrays over its robots, reused tick after tick; see make_scratch).
Scratch = namedtuple(
    "Scratch",
    "px py pth cx cy start fill order spx spy mask cand ncand best moved clash pcs npc hot parent root "
    "count first members slot alone work",
)


@njit(inline="always", cache=True)
def pieces_room(c):
    """Pieces a robot's tick can need: a command change at most twice per controller period (a phase end
    and the lag's end), with room to spare."""
    return 2 * int(math.ceil(c.dt / c.q)) + 8


@njit(cache=True)
def make_scratch(n, room, c):
    n = max(n, 1)
    mask = table_mask(n)
    return Scratch(
        np.empty(n), np.empty(n), np.empty(n),
        np.empty(n, np.int64), np.empty(n, np.int64),
        np.empty(mask + 2, np.int64), np.empty(mask + 1, np.int64),
        np.empty(n, np.int64), np.empty(n), np.empty(n), mask,
        np.empty((n, room + 1), np.int32), np.empty(n, np.int32), np.empty((n, N_RAYS)),
        np.empty(n, np.uint8), np.empty(n, np.uint8),
        np.empty((n, pieces_room(c), 4)), np.zeros(n, np.int64), np.empty(n, np.uint8),
        np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n + 1, np.int64), np.empty(n + 1, np.int64),
        np.empty(n, np.int64), np.empty(n, np.int64), np.zeros(n, np.uint8), make_work(n, room, c),
    )  # fmt: skip


@njit(cache=True)
def with_room(s, room):
    """``s`` with room for ``room`` neighbours per robot."""
    n = s.px.shape[0]
    return Scratch(
        s.px, s.py, s.pth, s.cx, s.cy, s.start, s.fill, s.order, s.spx, s.spy, s.mask,
        np.empty((n, room + 1), np.int32), s.ncand, s.best, s.moved, s.clash, s.pcs, s.npc, s.hot,
        s.parent, s.root, s.count, s.first, s.members, s.slot, s.alone, work_with_room(s.work, room),
    )  # fmt: skip


@njit(inline="always", cache=True)
def sensing_reach(c):
    """How far (centre to centre) another robot can be seen: the ray's range beyond this body, and the
    other's body or its bump."""
    return c.radius + c.prox_range + c.radius + 2.0 * c.bump_r


@njit(inline="always", cache=True)
def contact_reach(c, span):
    """Two robots that start ``span`` seconds farther apart than this cannot touch in them: neither moves
    faster than ``v_reach``."""
    return 2.0 * c.radius + 2.0 * c.v_reach * span


@njit(inline="always", cache=True)
def cell_size(c):
    """The reach of every query from a start-of-tick pose: the proximity ring at any instant of the tick
    (both robots may have moved since its start), a contact between two robots that both move, and
    (geometric) the clash of two robots that both moved."""
    reach = max(sensing_reach(c) + 2.0 * c.v_reach * c.dt, contact_reach(c, c.dt))
    return reach * (1.0 + 1e-9) + 1e-12


@njit(inline="always", cache=True)
def first_sensing(t0, c):
    """The first controller instant (a multiple of the controller period ``q``, the reference's 16 Hz
    tick) at or after t0: the ring is read at these instants, whatever the engine's tick."""
    return math.ceil(t0 / c.q - 1e-6) * c.q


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
def _gather_all(i, n, px, py, reach2, cand, ncand):
    """As _gather, over every robot of a small trial, in index order."""
    room = cand.shape[1] - 1
    count = 0
    xi = px[i]
    yi = py[i]
    for j in range(n):
        d2 = (px[j] - xi) ** 2 + (py[j] - yi) ** 2
        cand[i, min(count, room)] = j
        count += (d2 < reach2) & (j != i)
    ncand[i] = count


@njit(inline="always", cache=True)
def _rays(lx, ly, r2, body, prox, row):
    """Each ray's distance from the body edge to a disc of squared radius r2 centred at (lx, ly) in the
    robot's frame, where it is nearer than what row holds; branch-free, so the 24 rays vectorise: a ray
    that misses the disc, or meets it only behind the body edge or beyond the range, leaves row as it is."""
    inside = lx * lx + ly * ly - r2
    for k in range(N_RAYS):
        bproj = RAY_COS[k] * lx + RAY_SIN[k] * ly
        disc = bproj * bproj - inside
        root = math.sqrt(max(disc, 0.0))
        s = max(bproj - root, body) - body
        hit = (disc >= 0.0) & (bproj + root >= body) & (s <= prox)
        row[k] = min(row[k], s if hit else np.inf)


@njit(inline="always", cache=True)
def reading(s, curve):
    """What a proximity ray reads with an obstacle at distance s from the body edge: the foot-bot sensor's
    curve (footbot_proximity_default_sensor.cpp: 1 below 9.9 mm, then 0.0100527 / (s + 0.000163144), 0.1 at
    the 0.1 m range) or ARGoS's generic exp(-s)."""
    if curve == PROX_FOOTBOT:
        return 1.0 if s < 0.009889556 else 0.0100527 / (s + 0.000163144)
    return math.exp(-s)


@njit(inline="always", cache=True)
def _bearing(i, px, py, pth, cand, ncand, best, c):
    """The proximity ring of robot i with the robots at poses (px, py, pth): the bearing (rad) of the mean
    reading vector of the 24 rays, each reading the first robot body or front bump it hits within range
    (or 0); nan when nothing is, or when the vector points outside the avoidance cone by a margin (the
    only use of the bearing is to test it against the cone: most readings are of robots beside or behind,
    and their atan2 is skipped)."""
    xi = px[i]
    yi = py[i]
    ci = 0.0
    si = 0.0
    body = c.radius
    reach = sensing_reach(c)
    reach2 = reach * reach
    r2 = body * body
    bump2 = c.bump_r * c.bump_r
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
            ci = math.cos(pth[i])
            si = math.sin(pth[i])
        near += 1
        # the other robot's centre, and its bump's, in this robot's frame
        lx = ox * ci + oy * si
        ly = -ox * si + oy * ci
        _rays(lx, ly, r2, body, c.prox_range, row)
        if c.bump_r > 0.0:
            bx = ox + body * math.cos(pth[j])
            by = oy + body * math.sin(pth[j])
            _rays(bx * ci + by * si, -bx * si + by * ci, bump2, body, c.prox_range, row)
    if near == 0:
        return np.nan
    # the rays that hit, as bits (branch-free), then one reading per hit ray in ray order: a test per ray
    # would mispredict about half the time in a crowd
    hits = 0
    for k in range(N_RAYS):
        hits |= np.int64(row[k] < np.inf) << k
    vx = 0.0
    vy = 0.0
    while hits != 0:
        k = trailing_zeros(hits)
        hits &= hits - 1
        value = reading(row[k], c.prox_curve)
        vx += value * RAY_COS[k]
        vy += value * RAY_SIN[k]
    if vx == 0.0 and vy == 0.0:
        return np.nan
    if vx <= 0.0 or abs(vy) > CONE_SLOPE * vx:  # |atan2(vy, vx)| is beyond the cone for certain
        return np.nan
    return math.atan2(vy, vx)


@njit(inline="always", cache=True)
def _contact(i, x0, y0, x1, y1, px, py, cand, ncand, wall, radius):
    """Geometric contact: the admissible end of robot i's move from (x0, y0) to (x1, y1) against the
    others' start poses."""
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
def _sense_one(rb, i, c, px, py, pth, cand, ncand, best):
    """Robot i's CollisionDetection() at a controller instant, the others at their poses of that instant
    (px, py, pth): avoidance reacts to an obstacle within the cone."""
    rob = rb[i]
    if rob.state == WAITING:
        return
    bearing = _bearing(i, px, py, pth, cand, ncand, best, c)
    if not np.isnan(bearing) and abs(bearing) <= AVOID_CONE + EPS:
        avoid(rob, c, bearing)
        rob.avoid_trigger_t += c.q


@njit(inline="always", cache=True)
def _advance_one(rb, i, tr, c, span, px, py, cand, ncand, pcs, npc, moved):
    """Robot i's movement layer through the next ``span`` seconds, free of contacts: its free path and
    its pieces for the span; with the geometric model, the move cut by contact."""
    rob = rb[i]
    moved[i] = 0
    if rob.state == WAITING:
        credit(rob, WHEEL_ZERO, span, 0.0)
        npc[i] = 0
        add_piece(pcs, npc, i, span, 0.0, 0.0, 0.0)  # a waiting robot's wheels hold it still
        return
    integrate(rob, tr, c, span, pcs, npc, i)
    x0 = px[i]
    y0 = py[i]
    if c.contact == GEOMETRIC and (rob.x != x0 or rob.y != y0):
        rob.x, rob.y = _contact(i, x0, y0, rob.x, rob.y, px, py, cand, ncand, tr.wall, c.radius)
    moved[i] = 1 if (rob.x != x0 or rob.y != y0) else 0


@njit(inline="always", cache=True)
def _clash(rb, i, c, px, py, cand, ncand, moved):
    """Geometric: robot i moved and ended overlapping a lower-index robot that also moved, closer than they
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
def _screen(rb, i, c, span, px, py, cand, ncand, pcs, npc):
    """Dynamics: 1 if robot i was pushed (its body is not moving as its wheels say) or its free path comes
    within two radii (and the servo's ramp) of a higher-index robot's that could touch it in the span;
    2 if neither but some higher-index robot could touch it; else 0."""
    if rb[i].pushed == 1:
        return 1
    reach = contact_reach(c, span)
    reach2 = reach * reach
    touch = 2.0 * c.radius + c.ramp_margin
    touch2 = touch * touch
    near = 0
    for m in range(ncand[i]):
        j = cand[i, m]
        if j <= i:
            continue
        if (px[j] - px[i]) ** 2 + (py[j] - py[i]) ** 2 >= reach2:
            continue
        if min_gap2(pcs, npc, i, j, px[i], py[i], px[j], py[j]) < touch2:
            return 1
        near = 2
    return near


@njit(inline="always", cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(inline="always", cache=True)
def _components(n, c, span, px, py, cand, ncand, hot, parent, root, count, first, members, slot):
    """Label every robot with the lowest index of its component (``root``: pairs that could touch in the
    span link robots) and list the components to solve, those with a hot robot: the k-th, k < the count
    returned, is ``members[first[k]:first[k + 1]]`` (ascending); ``count[root]`` is k + 1 for its root and
    0 for the root of a component left free.  Serial, O(pairs that could touch); with no hot robot and
    no pair that could touch (most spans of a small team), nothing to do."""
    any_hot = False
    any_near = False
    for i in range(n):
        any_hot |= hot[i] == 1
        any_near |= hot[i] != 0
    if not any_hot:
        for i in range(n):
            root[i] = i
            count[i] = 0
        return 0
    for i in range(n):
        parent[i] = i
    reach = contact_reach(c, span)
    reach2 = reach * reach
    if any_near:
        for i in range(n):
            if hot[i] == 0:
                continue  # no higher-index robot within reach: its links come from the lower ones
            for m in range(ncand[i]):
                j = cand[i, m]
                if j <= i or (px[j] - px[i]) ** 2 + (py[j] - py[i]) ** 2 >= reach2:
                    continue
                a = _find(parent, i)
                b = _find(parent, j)
                if a != b:  # the lower index is the root
                    if a < b:
                        parent[b] = a
                    else:
                        parent[a] = b
    for i in range(n):
        root[i] = _find(parent, i)
        count[i] = 0
    for i in range(n):
        if hot[i] == 1:
            count[root[i]] = 1
    ncomp = 0
    for i in range(n):  # count[r] becomes the component's number + 1 for a solved root r
        if root[i] == i and count[i] == 1:
            ncomp += 1
            count[i] = ncomp
        elif root[i] == i:
            count[i] = 0
    for k in range(ncomp + 1):
        first[k] = 0
    for i in range(n):
        k = count[root[i]]
        if k > 0:
            first[k] += 1
    for k in range(ncomp):
        first[k + 1] += first[k]
    for k in range(ncomp):  # slot[k]: the next free place of component k
        slot[k] = first[k]
    for i in range(n):
        k = count[root[i]] - 1
        if k >= 0:
            members[slot[k]] = i
            slot[k] += 1
    return ncomp


@njit(inline="always", cache=True)
def _solve_component(rb, k, tr, c, span, px, py, cand, ncand, pcs, npc, root, first, members, work):
    """Component k's pairs that could touch (in index order of their lower robot), then its physics; its
    pairs take the rows of the workspace's ``wp`` from ``first[k] * room`` (room: the neighbours a robot
    can hold), so components solved at once use rows of their own."""
    wb, wcmd, wlast, wp, wf = work
    lo = first[k]
    size = first[k + 1] - lo
    group = members[lo : lo + size]
    p0 = lo * cand.shape[1]
    npairs = 0
    reach = contact_reach(c, span)
    reach2 = reach * reach
    for a in range(size):
        i = group[a]
        for m in range(ncand[i]):
            j = cand[i, m]
            if j <= i or root[j] != root[i]:
                continue
            if (px[j] - px[i]) ** 2 + (py[j] - py[i]) ** 2 >= reach2:
                continue
            wp[p0 + npairs, PA] = i
            wp[p0 + npairs, PB] = j
            npairs += 1
    solve(rb, group, size, wp, wf, p0, npairs, wb, wcmd, wlast, px, py, pcs, npc, c, tr.wall, span)


@njit(inline="always", cache=True)
def _prepare(rb, n, c, px, py, pth, cx, cy, start, fill, order, spx, spy, mask):
    for i in range(n):
        px[i] = rb[i].x
        py[i] = rb[i].y
        pth[i] = rb[i].th
    if n > BRUTE_FORCE_MAX:
        build(px, py, n, 1.0 / cell_size(c), cx, cy, start, fill, order, mask)
        for m in range(n):  # start poses in bucket order, so a bucket's scan reads memory in sequence
            spx[m] = px[order[m]]
            spy[m] = py[order[m]]


@njit(inline="always", cache=True)
def _gather_one(i, n, c, px, py, cx, cy, start, order, spx, spy, mask, cand, ncand):
    h = cell_size(c)
    if n > BRUTE_FORCE_MAX:
        _gather(i, px, py, cx, cy, start, order, spx, spy, mask, h * h, cand, ncand)
    else:
        _gather_all(i, n, px, py, h * h, cand, ncand)


@njit(inline="always", cache=True)
def _most(ncand, n):
    most = 0
    for i in range(n):
        most = max(most, ncand[i])
    return most


@njit(inline="always", cache=True)
def _spans(t, sense, end):
    """The span from t to the next controller instant or the tick's end, and whether it is the last."""
    upto = min(sense, end)
    last = upto >= end - 1e-9
    return (end if last else upto) - t, last


@njit(inline="always", cache=True)
def _snapshot(rb, i, px, py, pth):
    # robot i's pose, where the next span starts from and the ring reads
    px[i] = rb[i].x
    py[i] = rb[i].y
    pth[i] = rb[i].th


@njit(inline="always", cache=True)
def _settle(rb, i, px, py, clash):
    # geometric: a marked robot does not translate this span
    if clash[i] == 1:
        rb[i].x = px[i]
        rb[i].y = py[i]


@njit(inline="always", cache=True)
def _free(rb, i, wall, root, count, pcs, npc):
    # a robot whose component is not solved takes its free path
    if count[root[i]] == 0:
        go_free(rb[i], pcs, npc, i, wall)


@njit(inline="always", cache=True)
def _alone(rb, i, ncand, alone, hot):
    """Robot i has nobody within reach of any query this tick and its body moves as its wheels say: its
    tick is its own, taken in one go (_whole_tick), and every pass of the spans skips it."""
    a = 1 if ncand[i] == 0 and rb[i].pushed == 0 else 0
    alone[i] = a
    hot[i] = 0
    return a


@njit(inline="always", cache=True)
def _whole_tick(rb, i, tr, c, px, py, cand, ncand, pcs, npc, moved):
    """A robot alone this tick: no ring reading at any instant (nothing within range), no contact, so its
    movement layer runs the whole tick at once (event by event, as the spans would) and the body follows
    it."""
    _advance_one(rb, i, tr, c, c.dt, px, py, cand, ncand, pcs, npc, moved)
    if c.contact != GEOMETRIC:
        go_free(rb[i], pcs, npc, i, tr.wall)


@njit(inline="always", cache=True)
def _touch_serial(rb, n, tr, c, span, px, py, cand, ncand, moved, clash, pcs, npc, hot, parent, root, count,
                  first, members, slot, alone, work):  # fmt: skip
    """After a span's move, one robot after another: the free paths (the robots' poses and pieces, from
    px, py) become where the bodies end the span; robots alone this tick are done already."""
    if c.contact == GEOMETRIC:
        for i in range(n):
            if alone[i] == 0:
                clash[i] = _clash(rb, i, c, px, py, cand, ncand, moved)
        for i in range(n):
            if alone[i] == 0:
                _settle(rb, i, px, py, clash)
        return
    for i in range(n):
        if alone[i] == 0:
            hot[i] = _screen(rb, i, c, span, px, py, cand, ncand, pcs, npc)
    ncomp = _components(n, c, span, px, py, cand, ncand, hot, parent, root, count, first, members, slot)
    for k in range(ncomp):
        _solve_component(rb, k, tr, c, span, px, py, cand, ncand, pcs, npc, root, first, members, work)
    for i in range(n):
        if alone[i] == 0:
            _free(rb, i, tr.wall, root, count, pcs, npc)


@njit(**NO_REFS)
def tick_serial(rb, trials, b, consts, s, t0):
    """Sense, move and touch every robot of trial b through the tick [t0, t0 + dt), one robot after
    another: the ring is read at every controller instant of the tick (the reference's 16 Hz), and the
    bodies move and touch from one instant to the next.  Returns 0, or (touching nothing) the neighbour
    room ``s.cand`` needs when it is too small.

    Compiled without reference counting (jit.NO_REFS), as every pass below: it allocates nothing, and the
    counts numba would make for every view of an array cost more than the passes' own work."""
    px, py, pth, cx, cy, start, fill, order, spx, spy, mask = s[:11]
    cand, ncand, best, moved, clash, pcs, npc, hot, parent, root, count, first, members, slot = s[11:25]
    alone = s.alone
    work = s.work  # the solver's (engine.dynamics)
    tr = trials[b]
    c = consts[0]
    n = tr.n_robots
    _prepare(rb, n, c, px, py, pth, cx, cy, start, fill, order, spx, spy, mask)
    for i in range(n):
        _gather_one(i, n, c, px, py, cx, cy, start, order, spx, spy, mask, cand, ncand)
    most = _most(ncand, n)
    if most > cand.shape[1] - 1:
        return most
    together = 0
    for i in range(n):
        if _alone(rb, i, ncand, alone, hot) == 1:
            _whole_tick(rb, i, tr, c, px, py, cand, ncand, pcs, npc, moved)
        else:
            together += 1
    if together == 0:
        return 0
    t = t0
    end = t0 + c.dt
    sense = first_sensing(t0, c)
    while True:
        if sense <= t + 1e-9:
            for i in range(n):
                if alone[i] == 0:
                    _sense_one(rb, i, c, px, py, pth, cand, ncand, best)
            sense += c.q
        span, last = _spans(t, sense, end)
        for i in range(n):
            if alone[i] == 0:
                _advance_one(rb, i, tr, c, span, px, py, cand, ncand, pcs, npc, moved)
        _touch_serial(rb, n, tr, c, span, px, py, cand, ncand, moved, clash, pcs, npc, hot, parent, root,
                      count, first, members, slot, alone, work)  # fmt: skip
        if last:
            return 0
        t += span
        for i in range(n):
            if alone[i] == 0:
                _snapshot(rb, i, px, py, pth)


#: Robots per call of a parallel pass: a call per robot would cost about what its work does (the call
#: passes some twenty arrays, and the parallel loop's scheduling is per iteration).
CHUNK = 64


@njit(inline="always", cache=True)
def _chunk(k, n):
    return k * CHUNK, min((k + 1) * CHUNK, n)


# Each parallel loop below calls a function of its own on a chunk of robots (never inlined): numba's
# parfor pass can drop, as dead, writes made in a loop body into arrays it reached through a record (see
# _advance_chunk), and it cannot look inside a call.


@njit(**NO_REFS)
def _gather_chunk(k, n, consts, px, py, cx, cy, start, order, spx, spy, mask, cand, ncand):
    lo, hi = _chunk(k, n)
    for i in range(lo, hi):
        _gather_one(i, n, consts[0], px, py, cx, cy, start, order, spx, spy, mask, cand, ncand)


@njit(**NO_REFS)
def _sense_chunk(rb, k, n, consts, px, py, pth, cand, ncand, best, alone):
    lo, hi = _chunk(k, n)
    for i in range(lo, hi):
        if alone[i] == 0:
            _sense_one(rb, i, consts[0], px, py, pth, cand, ncand, best)


@njit(**NO_REFS)
def _advance_chunk(rb, k, n, trials, b, consts, span, px, py, cand, ncand, pcs, npc, moved, alone):
    """_advance_one over a chunk, compiled as a function of its own for the parallel loop to call (not
    inlined): numba's parfor pass removes as dead the writes into a record's array fields
    (``rob.t_state[s] += ...``) made in a loop body when its alias analysis, one pass over the body's
    blocks in their stored order, meets the array before it has seen that the record is one of the
    robots.  Whether it does depends on that order, so any edit of the inlined code may flip it; it cannot
    look inside a call."""
    lo, hi = _chunk(k, n)
    for i in range(lo, hi):
        if alone[i] == 0:
            _advance_one(rb, i, trials[b], consts[0], span, px, py, cand, ncand, pcs, npc, moved)


@njit(**NO_REFS)
def _alone_chunk(rb, k, n, trials, b, consts, px, py, cand, ncand, pcs, npc, moved, alone, hot):
    lo, hi = _chunk(k, n)
    together = 0
    for i in range(lo, hi):
        if _alone(rb, i, ncand, alone, hot) == 1:
            _whole_tick(rb, i, trials[b], consts[0], px, py, cand, ncand, pcs, npc, moved)
        else:
            together += 1
    return together


@njit(**NO_REFS)
def _clash_chunk(rb, k, n, consts, px, py, cand, ncand, moved, clash, alone):
    lo, hi = _chunk(k, n)
    for i in range(lo, hi):
        if alone[i] == 0:
            clash[i] = _clash(rb, i, consts[0], px, py, cand, ncand, moved)


@njit(**NO_REFS)
def _settle_chunk(rb, k, n, px, py, clash, alone):
    lo, hi = _chunk(k, n)
    for i in range(lo, hi):
        if alone[i] == 0:
            _settle(rb, i, px, py, clash)


@njit(**NO_REFS)
def _screen_chunk(rb, k, n, consts, span, px, py, cand, ncand, pcs, npc, hot, alone):
    lo, hi = _chunk(k, n)
    for i in range(lo, hi):
        if alone[i] == 0:
            hot[i] = _screen(rb, i, consts[0], span, px, py, cand, ncand, pcs, npc)


@njit(**NO_REFS)
def _components_apart(n, consts, span, px, py, cand, ncand, hot, parent, root, count, first, members, slot):
    return _components(n, consts[0], span, px, py, cand, ncand, hot, parent, root, count, first, members,
                       slot)  # fmt: skip


@njit(**NO_REFS)
def _solve_apart(rb, k, trials, b, consts, span, px, py, cand, ncand, pcs, npc, root, first, members, wb,
                 wcmd, wlast, wp, wf):  # fmt: skip
    _solve_component(rb, k, trials[b], consts[0], span, px, py, cand, ncand, pcs, npc, root, first, members,
                     (wb, wcmd, wlast, wp, wf))  # fmt: skip


@njit(**NO_REFS)
def _free_chunk(rb, k, n, trials, b, root, count, pcs, npc, alone):
    lo, hi = _chunk(k, n)
    for i in range(lo, hi):
        if alone[i] == 0:
            _free(rb, i, trials[b].wall, root, count, pcs, npc)


@njit(**NO_REFS)
def _snapshot_chunk(rb, k, n, px, py, pth, alone):
    lo, hi = _chunk(k, n)
    for i in range(lo, hi):
        if alone[i] == 0:
            _snapshot(rb, i, px, py, pth)


@njit(**NO_REFS)
def _prepare_apart(rb, n, consts, px, py, pth, cx, cy, start, fill, order, spx, spy, mask):
    _prepare(rb, n, consts[0], px, py, pth, cx, cy, start, fill, order, spx, spy, mask)


@njit(parallel=True, cache=True)
def tick_parallel(rb, trials, b, consts, s, t0):
    """As tick_serial, the robots of each pass (in chunks of CHUNK) and the components of the solve spread
    over numba's threads (the same result).  Records are taken from their arrays inside the loops: numba
    cannot pass a record into a parallel loop."""
    px, py, pth, cx, cy, start, fill, order, spx, spy, mask = s[:11]
    cand, ncand, best, moved, clash, pcs, npc, hot, parent, root, count, first, members, slot = s[11:25]
    alone = s.alone
    wb, wcmd, wlast, wp, wf = s.work  # the solver's (engine.dynamics), apart: numba's parallel loops
    # cannot take a tuple read out of a tuple
    n = trials[b].n_robots
    chunks = (n + CHUNK - 1) // CHUNK
    _prepare_apart(rb, n, consts, px, py, pth, cx, cy, start, fill, order, spx, spy, mask)
    for k in prange(chunks):
        _gather_chunk(k, n, consts, px, py, cx, cy, start, order, spx, spy, mask, cand, ncand)
    most = _most(ncand, n)
    if most > cand.shape[1] - 1:
        return most
    together = 0
    for k in prange(chunks):
        together += _alone_chunk(
            rb, k, n, trials, b, consts, px, py, cand, ncand, pcs, npc, moved, alone, hot
        )
    if together == 0:
        return 0
    t = t0
    end = t0 + consts[0].dt
    sense = first_sensing(t0, consts[0])
    while True:
        if sense <= t + 1e-9:
            for k in prange(chunks):
                _sense_chunk(rb, k, n, consts, px, py, pth, cand, ncand, best, alone)
            sense += consts[0].q
        span, last = _spans(t, sense, end)
        for k in prange(chunks):
            _advance_chunk(rb, k, n, trials, b, consts, span, px, py, cand, ncand, pcs, npc, moved, alone)
        if consts[0].contact == GEOMETRIC:
            for k in prange(chunks):
                _clash_chunk(rb, k, n, consts, px, py, cand, ncand, moved, clash, alone)
            for k in prange(chunks):
                _settle_chunk(rb, k, n, px, py, clash, alone)
        else:
            for k in prange(chunks):
                _screen_chunk(rb, k, n, consts, span, px, py, cand, ncand, pcs, npc, hot, alone)
            ncomp = _components_apart(n, consts, span, px, py, cand, ncand, hot, parent, root, count, first,
                                      members, slot)  # fmt: skip
            for k in prange(ncomp):
                _solve_apart(rb, k, trials, b, consts, span, px, py, cand, ncand, pcs, npc, root, first,
                             members, wb, wcmd, wlast, wp, wf)  # fmt: skip
            for k in prange(chunks):
                _free_chunk(rb, k, n, trials, b, root, count, pcs, npc, alone)
        if last:
            return 0
        t += span
        for k in prange(chunks):
            _snapshot_chunk(rb, k, n, px, py, pth, alone)


@njit(cache=True)
def drive_wheels(rb, trials, consts, commands, n_ticks, out, speeds):
    """The bodies of one trial (``rb``, ``trials[0]``) driven by fixed commands (n, 2: forward speed, turn
    rate) for n_ticks ticks, with no controller (engine.wheels): the poses after every tick into ``out``
    (ticks + 1, n, 3), the speeds at the end into ``speeds``."""
    tr = trials[0]
    c = consts[0]
    n = tr.n_robots
    s = make_scratch(n, NEIGHBOUR_ROOM, c)
    px, py, pth, cx, cy, start, fill, order, spx, spy, mask = s[:11]
    cand, ncand, _best, moved, clash, pcs, npc, hot, parent, root, count, first, members, slot = s[11:25]
    alone = s.alone  # all 0: every robot goes through the tick's spans
    work = s.work  # the solver's (engine.dynamics)
    dt = c.dt
    lag = min(c.lag, dt)
    for r in range(n):
        out[0, r, 0] = rb[r].x
        out[0, r, 1] = rb[r].y
        out[0, r, 2] = rb[r].th
    for t in range(n_ticks):
        _prepare(rb, n, c, px, py, pth, cx, cy, start, fill, order, spx, spy, mask)
        for i in range(n):
            _gather_one(i, n, c, px, py, cx, cy, start, order, spx, spy, mask, cand, ncand)
        if _most(ncand, n) > cand.shape[1] - 1:
            raise ValueError("drive_wheels: more neighbours than its room")
        for r in range(n):
            rob = rb[r]
            v = commands[r, 0]
            w = commands[r, 1]
            ux = math.cos(rob.th)
            uy = math.sin(rob.th)
            npc[r] = 0
            if t == 0:  # the command before t = 0 is standing still
                add_piece(pcs, npc, r, lag, 0.0, 0.0, 0.0)
                rest = dt - lag
            else:
                rest = dt
            add_piece(pcs, npc, r, rest, v * ux, v * uy, w)
            rob.x += v * ux * rest
            rob.y += v * uy * rest
            rob.th = wrap(rob.th + w * rest)
            if c.contact == GEOMETRIC:
                rob.x, rob.y = _contact(r, px[r], py[r], rob.x, rob.y, px, py, cand, ncand, tr.wall, c.radius)
            moved[r] = 1 if (rob.x != px[r] or rob.y != py[r]) else 0
        _touch_serial(rb, n, tr, c, dt, px, py, cand, ncand, moved, clash, pcs, npc, hot, parent, root, count,
                      first, members, slot, alone, work)  # fmt: skip
        for r in range(n):
            out[t + 1, r, 0] = rb[r].x
            out[t + 1, r, 1] = rb[r].y
            out[t + 1, r, 2] = rb[r].th
    for r in range(n):
        if c.contact == GEOMETRIC:  # no body velocity: the last tick's displacement
            speeds[r] = math.hypot(out[n_ticks, r, 0] - out[n_ticks - 1, r, 0],
                                   out[n_ticks, r, 1] - out[n_ticks - 1, r, 1]) / dt  # fmt: skip
        else:
            speeds[r] = math.hypot(rb[r].vx, rb[r].vy)
