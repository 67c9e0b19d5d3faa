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

import numpy as np

from llmforage.engine.jit import njit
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


@njit(cache=True)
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


@njit(inline="always", cache=True)
def _commands(pcs, npc, i, n_sub, h, cmd, a):
    """cmd[a, s] = robot i's commanded (vx, vy, w) over physics step s, the time average of its pieces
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
            cmd[a, s, 0] = vx / done
            cmd[a, s, 1] = vy / done
            cmd[a, s, 2] = w / done
        else:  # past the last piece (rounding): the last command goes on
            cmd[a, s, 0] = cmd[a, s - 1, 0] if s > 0 else 0.0
            cmd[a, s, 1] = cmd[a, s - 1, 1] if s > 0 else 0.0
            cmd[a, s, 2] = cmd[a, s - 1, 2] if s > 0 else 0.0


@njit(inline="always", cache=True)
def _servo(a, cmd, s, vx, vy, sx, sy, mass, jmax):
    """One iteration of body a's wheel joint at step s; returns the largest velocity change."""
    jx = sx[a] + mass * (cmd[a, s, 0] - vx[a])
    jy = sy[a] + mass * (cmd[a, s, 1] - vy[a])
    length2 = jx * jx + jy * jy
    if length2 > jmax * jmax:
        scale = jmax / math.sqrt(length2)
        jx *= scale
        jy *= scale
    dvx = (jx - sx[a]) / mass
    dvy = (jy - sy[a]) / mass
    sx[a] = jx
    sy[a] = jy
    vx[a] += dvx
    vy[a] += dvy
    return max(abs(dvx), abs(dvy))


@njit(cache=True)
def solve(rb, members, k, pa, pb, npairs, px, py, pcs, npc, c, wall, span):
    """Move the k robots ``members`` (global indices, ascending) of one component through the next
    ``span`` seconds from their poses (px, py) with contacts between the pairs (pa[p], pb[p]) (local
    indices, pa < pb), in whole physics steps no longer than ``c.h``: their positions, velocities, servo
    impulses, contact caches, contact time and path are updated."""
    n_sub = max(1, int(math.ceil(span / c.h - 1e-9)))
    h = span / n_sub
    mass = c.mass
    inv_m = 1.0 / mass
    pair_mass = 0.5 * mass  # 1 / (1/m + 1/m): normal and tangent alike, headings being kinematic
    jmax = c.drive_force * h
    mu = c.mu
    radius = c.radius
    four_r2 = 4.0 * radius * radius
    cmd = np.empty((k, n_sub, 3))
    x = np.empty(k)
    y = np.empty(k)
    vx = np.empty(k)
    vy = np.empty(k)
    sx = np.empty(k)
    sy = np.empty(k)
    path = np.zeros(k)
    free_path = np.zeros(k)
    touch = np.zeros(k)
    last_touch = np.full(k, -1, np.int64)
    for a in range(k):
        i = members[a]
        rob = rb[i]
        x[a] = px[i]
        y[a] = py[i]
        vx[a] = rob.vx
        vy[a] = rob.vy
        sx[a] = rob.sx
        sy[a] = rob.sy
        _commands(pcs, npc, i, n_sub, h, cmd, a)
        for q in range(npc[i]):
            free_path[a] += math.hypot(pcs[i, q, 1], pcs[i, q, 2]) * pcs[i, q, 0]
    # the pairs' accumulated impulses, from the lower robot's cache
    jn = np.zeros(npairs)
    jt = np.zeros(npairs)
    age = np.full(npairs, NO_CONTACT, np.int64)
    nx = np.empty(npairs)
    ny = np.empty(npairs)
    active = np.empty(npairs, np.int64)
    for p in range(npairs):
        lo = rb[members[pa[p]]]
        partner = members[pb[p]]
        for q in range(CONTACT_SLOTS):
            if lo.c_with[q] == partner:
                jn[p] = lo.c_jn[q]
                jt[p] = lo.c_jt[q]
                age[p] = lo.c_age[q]
    for s in range(n_sub):
        nact = 0
        for p in range(npairs):
            a = pa[p]
            b = pb[p]
            dx = x[b] - x[a]
            dy = y[b] - y[a]
            d2 = dx * dx + dy * dy
            if d2 < four_r2 and d2 > 0.0:
                d = math.sqrt(d2)
                nx[p] = dx / d
                ny[p] = dy / d
                if age[p] > PERSIST:  # a first contact starts from nothing
                    jn[p] = 0.0
                    jt[p] = 0.0
                age[p] = 0
                active[nact] = p
                nact += 1
            elif age[p] < NO_CONTACT:
                age[p] += 1
        if nact == 0:
            # no contact: each servo alone, which one iteration solves exactly (its warm start cancels)
            for a in range(k):
                sx[a] = 0.0
                sy[a] = 0.0
                _servo(a, cmd, s, vx, vy, sx, sy, mass, jmax)
        else:
            for m in range(nact):  # warm start: contacts, then servos
                p = active[m]
                a = pa[p]
                b = pb[p]
                ix = jn[p] * nx[p] - jt[p] * ny[p]
                iy = jn[p] * ny[p] + jt[p] * nx[p]
                vx[a] -= ix * inv_m
                vy[a] -= iy * inv_m
                vx[b] += ix * inv_m
                vy[b] += iy * inv_m
                for e in (a, b):
                    if last_touch[e] != s:
                        last_touch[e] = s
                        touch[e] += h
            for a in range(k):
                vx[a] += sx[a] * inv_m
                vy[a] += sy[a] * inv_m
            for _it in range(c.iters):
                most = 0.0
                for m in range(nact):
                    p = active[m]
                    a = pa[p]
                    b = pb[p]
                    rvx = vx[b] - vx[a]
                    rvy = vy[b] - vy[a]
                    vrn = rvx * nx[p] + rvy * ny[p]
                    # tangent (-ny, nx): each body's surface moves at w r across the contact
                    vrt = -rvx * ny[p] + rvy * nx[p] - radius * (cmd[a, s, 2] + cmd[b, s, 2])
                    old = jn[p]
                    jn[p] = max(old - vrn * pair_mass, 0.0)
                    dn = jn[p] - old
                    limit = mu * jn[p]
                    old = jt[p]
                    jt[p] = min(max(old - vrt * pair_mass, -limit), limit)
                    dt_ = jt[p] - old
                    ix = (dn * nx[p] - dt_ * ny[p]) * inv_m
                    iy = (dn * ny[p] + dt_ * nx[p]) * inv_m
                    vx[a] -= ix
                    vy[a] -= iy
                    vx[b] += ix
                    vy[b] += iy
                    most = max(most, abs(ix), abs(iy))
                for a in range(k):
                    most = max(most, _servo(a, cmd, s, vx, vy, sx, sy, mass, jmax))
                if most < CONVERGED:
                    break
        for a in range(k):
            x[a] += vx[a] * h
            y[a] += vy[a] * h
            if x[a] > wall or x[a] < -wall:  # a wall stops the body (turtlebot arenas)
                x[a] = min(max(x[a], -wall), wall)
                vx[a] = 0.0
            if y[a] > wall or y[a] < -wall:
                y[a] = min(max(y[a], -wall), wall)
                vy[a] = 0.0
            path[a] += math.hypot(vx[a], vy[a]) * h
    for a in range(k):
        rob = rb[members[a]]
        rob.x = x[a]
        rob.y = y[a]
        rob.vx = vx[a]
        rob.vy = vy[a]
        rob.sx = sx[a]
        rob.sy = sy[a]
        cx, cy = last_velocity(pcs, npc, members[a])
        rob.pushed = 1 if abs(vx[a] - cx) > SETTLED or abs(vy[a] - cy) > SETTLED else 0
        rob.t_contact += touch[a]
        # the movement layer credited the free path; the body went this far instead
        extra = path[a] - free_path[a]
        rob.path[rob.state] += extra
        if rob.state == SEARCHING:
            rob.path_search[rob.informed] += extra
        for q in range(CONTACT_SLOTS):
            rob.c_with[q] = -1
    for p in range(npairs):  # contacts that touch, or stopped touching a moment ago, keep their impulses
        if age[p] <= PERSIST:
            lo = rb[members[pa[p]]]
            for q in range(CONTACT_SLOTS):
                if lo.c_with[q] < 0:
                    lo.c_with[q] = members[pb[p]]
                    lo.c_jn[q] = jn[p]
                    lo.c_jt[q] = jt[p]
                    lo.c_age[q] = age[p]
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
