"""The pheromone list kept at the nest: laying, decay, roulette-wheel choice (docs/cpfa.md, "Pheromones";
docs/mpfa.md, "Which nest a robot serves" for the per-nest lists).

Each trial has a fixed-capacity list of waypoints (x, y, t), each on the list of one nest (``nest``, with
the density count of its find, ``dens``): a robot lays on and reads only the list of the nest it serves.
Weights are evaluated lazily from the laying time, so decay costs nothing per tick:

- ``pher_clock = 0`` (continuous): w(t) = exp(-lambda_d (t - t_laid)).
- ``pher_clock = 1`` (CPFA-ARGoS): a pheromone is stamped with the whole second it was laid in and keeps
  weight 1 until the loop functions' next 0.5 s update; after that w = exp(-lambda_d (t_u - stamp)) at the
  latest update t_u (docs/reference-mechanics.md, "Cadence").

A pheromone is gone at w <= threshold (lifetime about ln(1000) / lambda_d).  When the list is full the
oldest one, which is also the weakest, is replaced.
"""

from __future__ import annotations

import math

import numpy as np

from llmforage.engine.jit import NO_REFS, njit
from llmforage.engine.state import EMPTY_SLOT

CHECK_PERIOD = 0.5  # the loop functions update pheromone weights every 0.5 s


@njit(inline="always", cache=True)
def weight(p, now, lambda_d, clock):
    """Current weight of pheromone record p (0 for a free slot)."""
    if p.t < -1e299:
        return 0.0
    if clock == 0:
        return math.exp(-lambda_d * (now - p.t))
    updated = math.floor(now / CHECK_PERIOD + 1e-9) * CHECK_PERIOD
    if updated <= p.t_laid + 1e-9:
        return 1.0
    return math.exp(-lambda_d * (updated - p.t))


@njit(**NO_REFS)
def roulette(pher, tr, c, b, now, u, nest):
    """The slot a CPFA roulette wheel over nest ``nest``'s list picks with uniform u, in proportion to current
    weight (-1: none)."""
    total = 0.0
    n = pher.shape[1]
    for k in range(n):
        w = weight(pher[b, k], now, tr.lambda_d, c.pher_clock)
        if w > c.pher_thresh and pher[b, k].nest == nest:
            total += w
    if total <= 0.0:
        return -1
    target = u * total
    acc = 0.0
    last = -1
    for k in range(n):
        w = weight(pher[b, k], now, tr.lambda_d, c.pher_clock)
        if w > c.pher_thresh and pher[b, k].nest == nest:
            acc += w
            last = k
            if acc >= target:
                return k
    return last


@njit(inline="always", cache=True)
def is_active(pher, tr, c, b, k, now):
    return k >= 0 and weight(pher[b, k], now, tr.lambda_d, c.pher_clock) > c.pher_thresh


@njit(inline="always", cache=True)
def lay(pher, tr, c, b, x, y, now, nest, dens):
    """Lay a pheromone at (x, y) on nest ``nest``'s list, marking a find of density ``dens``; returns the
    stamp it decays from."""
    n = pher.shape[1]
    slot = 0
    oldest = 1e300
    free = False
    for k in range(n):
        if weight(pher[b, k], now, tr.lambda_d, c.pher_clock) <= c.pher_thresh:
            slot = k
            free = True
            break
        if pher[b, k].t_laid < oldest:
            oldest = pher[b, k].t_laid
            slot = k
    if not free:
        tr.pher_dropped += 1
    stamp = now if c.pher_clock == 0 else math.floor(now + 1e-9)
    pher[b, slot].x = x
    pher[b, slot].y = y
    pher[b, slot].t = stamp
    pher[b, slot].t_laid = now
    pher[b, slot].nest = nest
    pher[b, slot].dens = dens
    tr.laid += 1
    return stamp


@njit(**NO_REFS)
def summary(pher, tr, c, b, now, x, y, nest):
    """(active count, nearest distance, strongest weight, strongest x, strongest y) of nest ``nest``'s list,
    seen from (x, y)."""
    count = 0
    nearest = np.inf
    strongest = 0.0
    sx = np.nan
    sy = np.nan
    for k in range(pher.shape[1]):
        w = weight(pher[b, k], now, tr.lambda_d, c.pher_clock)
        if w > c.pher_thresh and pher[b, k].nest == nest:
            count += 1
            nearest = min(nearest, math.hypot(pher[b, k].x - x, pher[b, k].y - y))
            if w > strongest:
                strongest = w
                sx = pher[b, k].x
                sy = pher[b, k].y
    if count == 0:
        nearest = np.nan
    return count, nearest, strongest, sx, sy


@njit(cache=True)
def request_fields(pher, trials, c, rows, times, xs, ys, u2, homes):
    """Per request: the pheromone summary its robot sees at its nest (``homes``) and its roulette-wheel
    pick."""
    k = rows.shape[0]
    count = np.zeros(k, dtype=np.int64)
    nearest = np.empty(k)
    strongest = np.empty(k)
    sx = np.empty(k)
    sy = np.empty(k)
    pick = np.empty(k, dtype=np.int64)
    for q in range(k):
        b = rows[q]
        n, d, s, x, y = summary(pher, trials[b], c, b, times[q], xs[q], ys[q], homes[q])
        count[q] = n
        nearest[q] = d
        strongest[q] = s
        sx[q] = x
        sy[q] = y
        pick[q] = roulette(pher, trials[b], c, b, times[q], u2[q], homes[q])
    return count, nearest, strongest, sx, sy, pick


__all__ = ["EMPTY_SLOT", "is_active", "lay", "request_fields", "roulette", "summary", "weight"]
