"""Contact between bodies: robots never overlap each other, nor leave the walls (docs/cpfa.md, "Arena, robots,
motion").

A move that would bring a robot within two radii of another loses its component towards that robot, so it
slides along instead of pushing (or stopping dead, which deadlocks two robots that turn against each other);
if it still overlaps, it does not translate.  The continuous controller uses ``resolve_contact`` after its
own motion (against the others' current poses); the reference controller's bodies (engine.bodies) apply
the same ``slide_off`` against the others' start-of-tick poses.
"""

from __future__ import annotations

import math

from llmforage.engine.jit import njit


@njit(inline="always", cache=True)
def slide_off(nx, ny, x0, y0, ox, oy, two_r2):
    """A move from (x0, y0) to (nx, ny) that would end within two radii of a robot at offset (ox, oy) from
    its start loses its component towards that robot (when it has one)."""
    if (nx - x0 - ox) ** 2 + (ny - y0 - oy) ** 2 < two_r2:
        od = math.sqrt(ox * ox + oy * oy)
        if od > 1e-12:
            ux = ox / od
            uy = oy / od
            push = (nx - x0) * ux + (ny - y0) * uy
            if push > 0.0:
                nx -= push * ux
                ny -= push * uy
    return nx, ny


@njit(inline="always", cache=True)
def resolve_contact(rb, n, i, x0, y0, x1, y1, wall, radius):
    """The admissible end of robot i's move from (x0, y0) to (x1, y1) given the others' current poses."""
    two_r2 = 4.0 * radius * radius
    nx = min(max(x1, -wall), wall)
    ny = min(max(y1, -wall), wall)
    if nx == x0 and ny == y0:
        return nx, ny
    for j in range(n):
        if j == i:
            continue
        nx, ny = slide_off(nx, ny, x0, y0, rb[j].x - x0, rb[j].y - y0, two_r2)
    # the slide may have carried the robot back past a wall
    nx = min(max(nx, -wall), wall)
    ny = min(max(ny, -wall), wall)
    for j in range(n):
        if j == i:
            continue
        ox = rb[j].x
        oy = rb[j].y
        nd2 = (nx - ox) ** 2 + (ny - oy) ** 2
        if nd2 < two_r2 and nd2 < (x0 - ox) ** 2 + (y0 - oy) ** 2:
            return x0, y0
    return nx, ny
