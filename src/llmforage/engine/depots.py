"""Several nests and dynamic depots: the Multiple-Place Foraging Algorithm (docs/mpfa.md, "Nests", "Which
nest a robot serves", "Dynamic depots").

A trial has ``n_nests`` nests (state.NEST, ``batch.nests[b, n]``).  A robot serves one of them (``home``):
the nest nearest to it when it picks an item up or gives up (ties to the lower index).  It returns there,
deposits there, lays its pheromones on that nest's list and reads only that list; its site-fidelity
entry (``entry``) belongs to that nest.  With one nest at the origin this is the CPFA, bit for bit.

Dynamic depots (``consts.dynamic``), in the trial's serial code:

- before each tick's logic (depots_tick, O(nests)): each depot moves towards its target by at most
  ``depot_step``; a depot nobody has reached since ``idle_min`` whole minutes drifts to a uniform point
  within +-``drift`` per axis, redrawn until it lies ``drift_margin`` inside the forage range;
- after the logic of the first 0.5 s check since robots deposited at it (depot_targets, O(robots +
  pheromones) per such check, for all due nests at once): its target becomes the density-weighted
  centroid of its active pheromones and of its robots' density entries, pulled back ``pullback`` towards
  the depot, and one more ``pullback`` for every waypoint or fidelity site within ``clearance`` of the
  target so far (pheromones in slot order, then robots in index order).

CHOICES where the reference is degenerate or order-dependent: a depot stops at its target (the reference
jitters by 1 mm around it forever); a centroid target is clamped ``drift_margin`` inside the forage range
(the reference leaves it unbounded, and robots then spin at an unreachable depot); the target is computed
after the logic of the next 0.5 s check rather than inside the depositor's own step (at most 0.5 s later,
in which a depot moves 16 mm), so it reads every robot's state at one instant, is the same whether the
logic ran serially or in parallel, and costs one pass over the robots per check instead of per deposit;
each nest's drift draws from a stream of its own (the reference uses the loop functions' shared
generator).
"""

from __future__ import annotations

import math

from llmforage.engine.jit import NO_REFS, njit
from llmforage.engine.pheromones import weight
from llmforage.engine.rng import uniform
from llmforage.engine.state import ENTRY_DENSITY, ENTRY_NONE, ENTRY_SITE

#: Draws of a drift target before it is clamped into the allowed box (never reached with the reference's
#: constants: the box always covers most of the drift square).
DRIFT_TRIES = 1000


@njit(inline="always", cache=True)
def nearest_nest(nests, b, n, x, y):
    """Index of the nest of trial b nearest (x, y); ties go to the lower index."""
    best = 0
    best_d2 = math.inf
    for k in range(n):
        dx = nests[b, k].x - x
        dy = nests[b, k].y - y
        d2 = dx * dx + dy * dy
        if d2 < best_d2:
            best_d2 = d2
            best = k
    return best


@njit(inline="always", cache=True)
def serve_nearest(rob, nests, tr, b):
    """The reference's SetClosestNest, at a pickup and a give-up: the robot serves the nearest nest; a change
    of nest erases its fidelity entry from the old one."""
    k = nearest_nest(nests, b, tr.n_nests, rob.x, rob.y) if tr.n_nests > 1 else 0
    if k != rob.home:
        rob.entry = ENTRY_NONE
    rob.home = k
    rob.hx = nests[b, k].x
    rob.hy = nests[b, k].y


@njit(inline="always", cache=True)
def follow_home(rob, nests, b, c):
    """A robot reads where its (moving) depot is now (every tick with dynamic depots; a returning robot then
    re-aims at it, as the reference re-targets RETURNING robots every tick)."""
    rob.hx = nests[b, rob.home].x
    rob.hy = nests[b, rob.home].y


@njit(inline="always", cache=True)
def credit_arrival(rob, nests, tr, c, b, t, deposited):
    """A robot has arrived at the nest it serves (with an item when ``deposited``): the nest's visit time
    (whole minutes, as the reference stores it), its deposits, and a dynamic depot's target falls due."""
    nest = nests[b, rob.home]
    nest.visited = int(math.floor(t / 60.0 + 1e-9))
    if deposited:
        nest.deposits += 1
        if c.dynamic == 1:
            nest.due = 1
            tr.depot_due = 1


@njit(inline="always", cache=True)
def _inside(v, lim):
    return min(max(v, -lim), lim)


@njit(**NO_REFS)
def depots_tick(nests, nest_rng, tr, c, b, t):
    """Before the logic at time t: every dynamic depot moves towards its target, and an idle one drifts."""
    minute = int(math.floor(t / 60.0 + 1e-9))
    lim = tr.forage - c.drift_margin
    for k in range(tr.n_nests):
        nest = nests[b, k]
        dx = nest.tx - nest.x
        dy = nest.ty - nest.y
        if dx != 0.0 or dy != 0.0:
            d = math.sqrt(dx * dx + dy * dy)
            if d <= c.depot_step:
                nest.x = nest.tx
                nest.y = nest.ty
            else:
                nest.x += c.depot_step * dx / d
                nest.y += c.depot_step * dy / d
            nest.moving_s += c.dt
        if minute - nest.visited >= c.idle_min:
            x = nest.x
            y = nest.y
            for _ in range(DRIFT_TRIES):
                x = nest.x + (2.0 * uniform(nest_rng, b, k) - 1.0) * c.drift
                y = nest.y + (2.0 * uniform(nest_rng, b, k) - 1.0) * c.drift
                if abs(x) <= lim and abs(y) <= lim:
                    break
            nest.tx = _inside(x, lim)
            nest.ty = _inside(y, lim)
            nest.visited = minute


@njit(**NO_REFS)
def depot_targets(nests, pher, rb, tr, c, b, t):
    """After the logic at time t: the new target of every depot whose robots deposited (``due``)."""
    n = tr.n_nests
    for k in range(n):
        nest = nests[b, k]
        if nest.due == 1:
            nest.sx = 0.0
            nest.sy = 0.0
            nest.sw = 0.0
    slots = pher.shape[1]
    for s in range(slots):
        p = pher[b, s]
        # the nest's flag first: a weight costs an exponential, and most slots belong to other nests
        if nests[b, p.nest].due == 1 and weight(p, t, tr.lambda_d, c.pher_clock) > c.pher_thresh:
            nest = nests[b, p.nest]
            nest.sx += p.dens * p.x
            nest.sy += p.dens * p.y
            nest.sw += p.dens
    for r in range(tr.n_robots):
        rob = rb[r]
        if rob.entry == ENTRY_DENSITY and nests[b, rob.home].due == 1:
            nest = nests[b, rob.home]
            nest.sx += rob.density * rob.site_x
            nest.sy += rob.density * rob.site_y
            nest.sw += rob.density
    for k in range(n):
        nest = nests[b, k]
        if nest.due == 1:
            nest.ux = 0.0
            nest.uy = 0.0
            if nest.sw > 0.0:
                cx = nest.sx / nest.sw
                cy = nest.sy / nest.sw
                dx = cx - nest.x
                dy = cy - nest.y
                d = math.sqrt(dx * dx + dy * dy)
                if d > 0.0:
                    nest.ux = dx / d
                    nest.uy = dy / d
                # the running target T lives in (sx, sy) through the pull-backs
                nest.sx = cx - c.pullback * nest.ux
                nest.sy = cy - c.pullback * nest.uy
            else:
                nest.sx = nest.tx
                nest.sy = nest.ty
    for s in range(slots):
        p = pher[b, s]
        if nests[b, p.nest].due == 1 and weight(p, t, tr.lambda_d, c.pher_clock) > c.pher_thresh:
            nest = nests[b, p.nest]
            if (nest.sx - p.x) ** 2 + (nest.sy - p.y) ** 2 <= c.clear_r2:
                nest.sx -= c.pullback * nest.ux
                nest.sy -= c.pullback * nest.uy
    for r in range(tr.n_robots):
        rob = rb[r]
        if rob.entry >= ENTRY_SITE and nests[b, rob.home].due == 1:
            nest = nests[b, rob.home]
            if (nest.sx - rob.site_x) ** 2 + (nest.sy - rob.site_y) ** 2 <= c.clear_r2:
                nest.sx -= c.pullback * nest.ux
                nest.sy -= c.pullback * nest.uy
    lim = tr.forage - c.drift_margin
    for k in range(n):
        nest = nests[b, k]
        if nest.due == 1:
            nest.tx = _inside(nest.sx, lim)
            nest.ty = _inside(nest.sy, lim)
            nest.due = 0
    tr.depot_due = 0


__all__ = ["credit_arrival", "depot_targets", "depots_tick", "follow_home", "nearest_nest", "serve_nearest"]
