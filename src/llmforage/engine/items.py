"""Resource items of a trial and their static cell grid (docs/cpfa.md, "Pickup").

Items never move, so each trial's items are bucketed once into square cells (``cstart``/``citems``, a CSR
layout built by engine.sim); a query visits only the cells within reach of its radius.  Picked items stay in
place with ``ialive = 0``.
"""

from __future__ import annotations

import math

from llmforage.engine.jit import njit


@njit(inline="always", cache=True)
def near(items, ialive, cstart, citems, tr, b, x, y, radius, inclusive):
    """Alive items within ``radius`` of (x, y) (distance <= radius if inclusive, else < radius):
    (count, index of the nearest or -1, lowest index or -1).

    The lowest index is the reference's "first item in list order": CPFA-ARGoS scans its food list in
    placement order, removing picked items, so the first match is the alive item placed earliest."""
    cell = tr.cell
    origin = tr.grid_origin
    ncx = tr.ncx
    cx = int((x - origin) / cell)
    cy = int((y - origin) / cell)
    reach = int(math.ceil(radius / cell))
    r2 = radius * radius
    count = 0
    nearest = -1
    nearest_d2 = 1e300
    first = -1
    for gx in range(max(cx - reach, 0), min(cx + reach, ncx - 1) + 1):
        for gy in range(max(cy - reach, 0), min(cy + reach, ncx - 1) + 1):
            c = gx * ncx + gy
            for s in range(cstart[b, c], cstart[b, c + 1]):
                i = citems[b, s]
                if ialive[b, i] == 0:
                    continue
                dx = items[b, i, 0] - x
                dy = items[b, i, 1] - y
                d2 = dx * dx + dy * dy
                if d2 < r2 or (inclusive and d2 == r2):
                    count += 1
                    if d2 < nearest_d2:
                        nearest_d2 = d2
                        nearest = i
                    if first < 0 or i < first:
                        first = i
    return count, nearest, first
