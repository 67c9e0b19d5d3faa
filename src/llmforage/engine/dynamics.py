"""Robots that push each other: the contact dynamics of ARGoS 3's dynamics2d engine, for the reference
controller's bodies (docs/reference-mechanics.md, "Contacts between robots").

A foot-bot in dynamics2d is a disc with mass, tied to an infinite-mass "control body" whose velocity is the
commanded wheel velocity by a pivot joint of bounded force (15 N, no position correction) and a gear joint
of 150 N m; two robots touch without bounce, with friction.  Chipmunk, the engine under dynamics2d, steps
it 10 times per 1/16 s tick with 10 sequential-impulse iterations per step.  This module does the same
for the bodies of one engine tick, with these equivalences:

- **mass**: the gripper's small body is pinned to the base by an unbounded joint, so the two move as one
  disc of their summed mass;
- **headings are kinematic**: the gear joint's 150 N m bounds an angular impulse 700 times what any contact
  can apply, so a body turns exactly as its wheels say (the movement layer, engine.motion_reference) and
  contact never changes a heading; a turning body's surface still drags what it touches (friction sees
  its angular velocity);
- **the servo**: each step the wheels' joint moves the body's velocity towards the command with an
  accumulated impulse whose 2-D length is clamped to ``drive_force * h`` (sideways too; never pulled back
  once displaced, as the joint has no position correction);
- **contacts**: a pair whose discs overlap has a normal impulse (>= 0, inelastic) and a friction impulse
  (|jt| <= mu jn) solved for zero relative velocity at the contact point; a contact keeps its accumulated
  impulses while it lasts and for ``PERSIST`` steps after (warm starting, as Chipmunk's arbiters); there is
  no penetration correction (dynamics2d's 0.1 m collision slop is never reached);
- **order of a step**: Chipmunk moves positions with the velocity of the previous step, then finds
  contacts and solves velocities.  Solving first and moving after, with the command of the previous step
  (the movement layer's pieces are already one physics step late: its ``lag``), is the same sequence.

Every step: contacts are found at the current positions; warm start (contacts, then servos); up to
``iters`` iterations of every contact then every servo, in index order; positions advance.  An island is
solved by one thread in index order, so the result does not depend on threads or batch.

Which robots this concerns is decided per tick (engine.bodies): robots whose start-of-tick distance leaves
no room to touch this tick are in different components; a component is solved only if two of its robots'
free paths (the movement layer's pieces) come within ``2 r + ramp_margin`` of each other, or one of its
robots is still moving otherwise than its wheels say (after a push).  Everyone else moves on its free path
(the movement layer's kinematics), which is what the solver would give a body that touches nothing, but
for the servo's ramp (velocity changes of at most ``drive_force / mass * h`` per step, so a body lags
its free path by at most ``ramp_margin``) that the free path leaves out.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from llmforage.engine.jit import NO_REFS, njit
from llmforage.engine.state import CONTACT_SLOTS, SEARCHING

#: Physics steps a contact that stopped touching keeps its impulses (Chipmunk's collisionPersistence).
PERSIST = 3
#: An iteration whose largest velocity change is below this (m/s) ends a step's solve early: the
#: remaining iterations would change no velocity by more than a nanometre per second.
CONVERGED = 1e-9
#: No contact: a pair's age.
NO_CONTACT = 1 << 30
#: A body whose velocity is this close (m/s) to its wheels' command at the end of a solve moves as they say.
SETTLED = 1e-9


@njit(inline="always", cache=True)
def last_velocity(pcs, npc, i):
    """The body velocity robot i's wheels command at the end of the tick (its last piece)."""
    k = npc[i] - 1
    return pcs[i, k, 1], pcs[i, k, 2]


@njit(**NO_REFS)
def min_gap2(pcs, npc, i, j, xi, yi, xj, yj):
    """The least squared distance between robots i and j over the tick when both follow their pieces from
    (xi, yi) and (xj, yj): piecewise straight motion, so a closest approach per common interval."""
    dx = xj - xi
    dy = yj - yi
    best = dx * dx + dy * dy
    ki = 0
    kj = 0
    ri = pcs[i, 0, 0]
    rj = pcs[j, 0, 0]
    while ki < npc[i] and kj < npc[j]:
        span = min(ri, rj)
        rvx = pcs[j, kj, 1] - pcs[i, ki, 1]
        rvy = pcs[j, kj, 2] - pcs[i, ki, 2]
        vv = rvx * rvx + rvy * rvy
        if vv > 0.0:
            s = min(max(-(dx * rvx + dy * rvy) / vv, 0.0), span)
            ex = dx + rvx * s
            ey = dy + rvy * s
            best = min(best, ex * ex + ey * ey)
        dx += rvx * span
        dy += rvy * span
        ri -= span
        rj -= span
        if ri <= 1e-12:
            ki += 1
            if ki < npc[i]:
                ri = pcs[i, ki, 0]
        if rj <= 1e-12:
            kj += 1
            if kj < npc[j]:
                rj = pcs[j, kj, 0]
    return min(best, dx * dx + dy * dy)


#: Columns of the solver's per-body workspace (``wb``, one row per robot of the trial).
X, Y, VX, VY, SX, SY, PATH, FREE, TOUCH = range(9)
#: Columns of the solver's per-pair workspaces: ``wp`` (int) and ``wf`` (float).
PA, PB, AGE, ACTIVE = range(4)
JN, JT, NX, NY = range(4)


#: The solver's workspace for the robots of one trial (see solve): ``wb`` (per robot, the columns above),
#: ``wcmd`` (per robot and physics step, its command), ``wlast`` (per robot, its last step in contact),
#: ``wp`` and ``wf`` (per pair that could touch: room for every robot's neighbours).
Work = namedtuple("Work", "wb wcmd wlast wp wf")


@njit(inline="always", cache=True)
def steps_room(c):
    """Physics steps a solve can need (the rows of ``wcmd`` per robot): a span is never longer than the
    tick or the controller period."""
    return int(math.ceil(max(c.dt, c.q) / c.h - 1e-9)) + 1


@njit(cache=True)
def make_work(n, room, c):
    """The workspace for n robots with room for ``room`` neighbours each."""
    return Work(np.empty((n, 9)), np.empty((n, steps_room(c), 3)), np.empty(n, np.int64),
                np.empty((n * (room + 1), 4), np.int64), np.empty((n * (room + 1), 4)))  # fmt: skip


@njit(cache=True)
def work_with_room(w, room):
    """``w`` with pair rows for ``room`` neighbours per robot."""
    n = w.wb.shape[0]
    return Work(w.wb, w.wcmd, w.wlast, np.empty((n * (room + 1), 4), np.int64), np.empty((n * (room + 1), 4)))


@njit(inline="always", cache=True)
def _commands(pcs, npc, i, n_sub, h, wcmd):
    """wcmd[i, s] = robot i's commanded (vx, vy, w) over physics step s, the time average of its pieces
    (a piece boundary lies on a step boundary when the tick and the controller period are whole steps)."""
    k = 0
    left = pcs[i, 0, 0]
    for s in range(n_sub):
        need = h
        vx = 0.0
        vy = 0.0
        w = 0.0
        while need > 1e-15 and k < npc[i]:
            take = min(need, left)
            vx += pcs[i, k, 1] * take
            vy += pcs[i, k, 2] * take
            w += pcs[i, k, 3] * take
            need -= take
            left -= take
            if left <= 1e-15:
                k += 1
                if k < npc[i]:
                    left = pcs[i, k, 0]
        done = h - need
        if done > 0.0:
            wcmd[i, s, 0] = vx / done
            wcmd[i, s, 1] = vy / done
            wcmd[i, s, 2] = w / done
        else:  # past the last piece (rounding): the last command goes on
            wcmd[i, s, 0] = wcmd[i, s - 1, 0] if s > 0 else 0.0
            wcmd[i, s, 1] = wcmd[i, s - 1, 1] if s > 0 else 0.0
            wcmd[i, s, 2] = wcmd[i, s - 1, 2] if s > 0 else 0.0


@njit(inline="always", cache=True)
def _servo(i, wcmd, s, wb, mass, jmax):
    """One iteration of body i's wheel joint at step s; returns the largest velocity change."""
    jx = wb[i, SX] + mass * (wcmd[i, s, 0] - wb[i, VX])
    jy = wb[i, SY] + mass * (wcmd[i, s, 1] - wb[i, VY])
    length2 = jx * jx + jy * jy
    if length2 > jmax * jmax:
        scale = jmax / math.sqrt(length2)
        jx *= scale
        jy *= scale
    dvx = (jx - wb[i, SX]) / mass
    dvy = (jy - wb[i, SY]) / mass
    wb[i, SX] = jx
    wb[i, SY] = jy
    wb[i, VX] += dvx
    wb[i, VY] += dvy
    return max(abs(dvx), abs(dvy))


@njit(**NO_REFS)
def solve(rb, members, k, wp, wf, p0, npairs, wb, wcmd, wlast, px, py, pcs, npc, c, wall, span):
    """Move the k robots ``members`` (indices, ascending) of one component through the next ``span``
    seconds from their poses (px, py) with contacts between the pairs ``wp[p0 + p, PA]``, ``wp[p0 + p,
    PB]`` (robot indices, the first the lower), p < npairs, in whole physics steps no longer than
    ``c.h``: their positions, velocities, servo impulses, contact caches, contact time and path are
    updated.  ``wb``, ``wcmd``, ``wlast`` are the workspace of each robot, in its own rows, and ``wp``,
    ``wf`` the pairs', from row p0: components solved at once use disjoint rows."""
    n_sub = max(1, int(math.ceil(span / c.h - 1e-9)))
    if n_sub > wcmd.shape[1]:
        raise ValueError("solve: a span of more physics steps than the workspace has room for")
    h = span / n_sub
    mass = c.mass
    inv_m = 1.0 / mass
    pair_mass = 0.5 * mass  # 1 / (1/m + 1/m): normal and tangent alike, headings being kinematic
    jmax = c.drive_force * h
    mu = c.mu
    radius = c.radius
    four_r2 = 4.0 * radius * radius
    for a in range(k):
        i = members[a]
        rob = rb[i]
        wb[i, X] = px[i]
        wb[i, Y] = py[i]
        wb[i, VX] = rob.vx
        wb[i, VY] = rob.vy
        wb[i, SX] = rob.sx
        wb[i, SY] = rob.sy
        wb[i, PATH] = 0.0
        wb[i, TOUCH] = 0.0
        wlast[i] = -1
        _commands(pcs, npc, i, n_sub, h, wcmd)
        free_path = 0.0
        for q in range(npc[i]):
            free_path += math.hypot(pcs[i, q, 1], pcs[i, q, 2]) * pcs[i, q, 0]
        wb[i, FREE] = free_path
    # the pairs' accumulated impulses, from the lower robot's cache
    for p in range(p0, p0 + npairs):
        wf[p, JN] = 0.0
        wf[p, JT] = 0.0
        wp[p, AGE] = NO_CONTACT
        lo = rb[wp[p, PA]]
        partner = wp[p, PB]
        for q in range(CONTACT_SLOTS):
            if lo.c_with[q] == partner:
                wf[p, JN] = lo.c_jn[q]
                wf[p, JT] = lo.c_jt[q]
                wp[p, AGE] = lo.c_age[q]
    for s in range(n_sub):
        nact = 0
        for p in range(p0, p0 + npairs):
            a = wp[p, PA]
            b = wp[p, PB]
            dx = wb[b, X] - wb[a, X]
            dy = wb[b, Y] - wb[a, Y]
            d2 = dx * dx + dy * dy
            if d2 < four_r2 and d2 > 0.0:
                d = math.sqrt(d2)
                wf[p, NX] = dx / d
                wf[p, NY] = dy / d
                if wp[p, AGE] > PERSIST:  # a first contact starts from nothing
                    wf[p, JN] = 0.0
                    wf[p, JT] = 0.0
                wp[p, AGE] = 0
                wp[p0 + nact, ACTIVE] = p
                nact += 1
            elif wp[p, AGE] < NO_CONTACT:
                wp[p, AGE] += 1
        if nact == 0:
            # no contact: each servo alone, which one iteration solves exactly (its warm start cancels)
            for a in range(k):
                i = members[a]
                wb[i, SX] = 0.0
                wb[i, SY] = 0.0
                _servo(i, wcmd, s, wb, mass, jmax)
        else:
            for m in range(nact):  # warm start: contacts, then servos
                p = wp[p0 + m, ACTIVE]
                a = wp[p, PA]
                b = wp[p, PB]
                jn = wf[p, JN]
                jt = wf[p, JT]
                nx = wf[p, NX]
                ny = wf[p, NY]
                ix = jn * nx - jt * ny
                iy = jn * ny + jt * nx
                wb[a, VX] -= ix * inv_m
                wb[a, VY] -= iy * inv_m
                wb[b, VX] += ix * inv_m
                wb[b, VY] += iy * inv_m
                for e in (a, b):
                    if wlast[e] != s:
                        wlast[e] = s
                        wb[e, TOUCH] += h
            for a in range(k):
                i = members[a]
                wb[i, VX] += wb[i, SX] * inv_m
                wb[i, VY] += wb[i, SY] * inv_m
            for _it in range(c.iters):
                most = 0.0
                for m in range(nact):
                    p = wp[p0 + m, ACTIVE]
                    a = wp[p, PA]
                    b = wp[p, PB]
                    nx = wf[p, NX]
                    ny = wf[p, NY]
                    rvx = wb[b, VX] - wb[a, VX]
                    rvy = wb[b, VY] - wb[a, VY]
                    vrn = rvx * nx + rvy * ny
                    # tangent (-ny, nx): each body's surface moves at w r across the contact
                    vrt = -rvx * ny + rvy * nx - radius * (wcmd[a, s, 2] + wcmd[b, s, 2])
                    old = wf[p, JN]
                    jn = max(old - vrn * pair_mass, 0.0)
                    wf[p, JN] = jn
                    dn = jn - old
                    limit = mu * jn
                    old = wf[p, JT]
                    jt = min(max(old - vrt * pair_mass, -limit), limit)
                    wf[p, JT] = jt
                    dt_ = jt - old
                    ix = (dn * nx - dt_ * ny) * inv_m
                    iy = (dn * ny + dt_ * nx) * inv_m
                    wb[a, VX] -= ix
                    wb[a, VY] -= iy
                    wb[b, VX] += ix
                    wb[b, VY] += iy
                    most = max(most, abs(ix), abs(iy))
                for a in range(k):
                    most = max(most, _servo(members[a], wcmd, s, wb, mass, jmax))
                if most < CONVERGED:
                    break
        for a in range(k):
            i = members[a]
            wb[i, X] += wb[i, VX] * h
            wb[i, Y] += wb[i, VY] * h
            if wb[i, X] > wall or wb[i, X] < -wall:  # a wall stops the body (turtlebot arenas)
                wb[i, X] = min(max(wb[i, X], -wall), wall)
                wb[i, VX] = 0.0
            if wb[i, Y] > wall or wb[i, Y] < -wall:
                wb[i, Y] = min(max(wb[i, Y], -wall), wall)
                wb[i, VY] = 0.0
            wb[i, PATH] += math.hypot(wb[i, VX], wb[i, VY]) * h
    for a in range(k):
        i = members[a]
        rob = rb[i]
        rob.x = wb[i, X]
        rob.y = wb[i, Y]
        rob.vx = wb[i, VX]
        rob.vy = wb[i, VY]
        rob.sx = wb[i, SX]
        rob.sy = wb[i, SY]
        cx, cy = last_velocity(pcs, npc, i)
        rob.pushed = 1 if abs(rob.vx - cx) > SETTLED or abs(rob.vy - cy) > SETTLED else 0
        rob.t_contact += wb[i, TOUCH]
        # the movement layer credited the free path; the body went this far instead
        extra = wb[i, PATH] - wb[i, FREE]
        rob.path[rob.state] += extra
        if rob.state == SEARCHING:
            rob.path_search[rob.informed] += extra
        for q in range(CONTACT_SLOTS):
            rob.c_with[q] = -1
    for p in range(p0, p0 + npairs):  # contacts that touch, or stopped touching a moment ago, keep them
        if wp[p, AGE] <= PERSIST:
            lo = rb[wp[p, PA]]
            for q in range(CONTACT_SLOTS):
                if lo.c_with[q] < 0:
                    lo.c_with[q] = wp[p, PB]
                    lo.c_jn[q] = wf[p, JN]
                    lo.c_jt[q] = wf[p, JT]
                    lo.c_age[q] = wp[p, AGE]
                    break


@njit(inline="always", cache=True)
def go_free(rob, pcs, npc, i, wall):
    """Robot i moved on its free path: its body now moves as its wheels say, holding no contact."""
    rob.vx, rob.vy = last_velocity(pcs, npc, i)
    rob.sx = 0.0
    rob.sy = 0.0
    rob.pushed = 0
    if rob.c_with[0] >= 0:
        for q in range(CONTACT_SLOTS):
            rob.c_with[q] = -1
    if rob.x > wall or rob.x < -wall:
        rob.x = min(max(rob.x, -wall), wall)
    if rob.y > wall or rob.y < -wall:
        rob.y = min(max(rob.y, -wall), wall)
