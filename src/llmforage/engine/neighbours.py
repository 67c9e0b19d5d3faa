"""Robot-robot neighbourhoods at O(1) per robot: a spatial hash of the robots' grid cells.

Every robot-robot query of the reference controller (the proximity ring, contacts, the contact conflict
pass) reaches at most ``cell_size`` from a robot's pose at the start of the tick, so the robots it can
concern lie in the 3 x 3 cells around it.  Cells are squares of side ``cell_size`` on the unbounded plane
(robots without walls may leave the arena); a cell (cx, cy) lives in bucket ``hash(cx, cy) & mask`` of a
table of ``2^k >= 2 R`` buckets, filled by a counting sort, so building costs O(R) per tick whatever the
arena's size, and a query checks each robot's own cell so that a bucket shared by two cells never yields
a robot twice.

Order is part of the result: robots of a cell are kept in index order and the 9 cells are visited in a
fixed order, so a query visits the same robots in the same order whatever the thread count or the batch.
"""

from __future__ import annotations

import math

from llmforage.engine.jit import NO_REFS, njit

_HX = 73856093
_HY = 19349663


@njit(**NO_REFS)
def table_mask(n_robots):
    """Buckets - 1 for ``n_robots``: the power of two at or above 2 R, at least 16."""
    size = 16
    while size < 2 * n_robots:
        size *= 2
    return size - 1


@njit(inline="always", cache=True)
def bucket(cx, cy, mask):
    return ((cx * _HX) ^ (cy * _HY)) & mask


@njit(**NO_REFS)
def build(px, py, n, inv_h, cx, cy, start, fill, order, mask):
    """Bin robots 0..n-1 at (px, py) into cells of side 1 / inv_h: ``order[start[k]:start[k + 1]]`` are
    the robots of bucket k in index order (``fill``: scratch of mask + 1 entries)."""
    n_buckets = mask + 1
    for k in range(n_buckets + 1):
        start[k] = 0
    for i in range(n):
        cx[i] = int(math.floor(px[i] * inv_h))
        cy[i] = int(math.floor(py[i] * inv_h))
        start[bucket(cx[i], cy[i], mask) + 1] += 1
    for k in range(n_buckets):
        start[k + 1] += start[k]
    for k in range(n_buckets):
        fill[k] = start[k]
    for i in range(n):
        k = bucket(cx[i], cy[i], mask)
        order[fill[k]] = i
        fill[k] += 1
