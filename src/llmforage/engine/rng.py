"""Per-robot random streams of the kernels: splitmix64, one 64-bit state per robot.

Each robot's stream is seeded from its trial's seed (engine.sim.TrialSeeds), so a trial's randomness never
depends on the other trials of its batch, nor on the order in which robots are processed.
"""

from __future__ import annotations

import math

import numpy as np

from llmforage.engine.jit import njit
from llmforage.engine.state import TWO_PI


@njit(inline="always", cache=True)
def _draw(s):
    # splitmix64's output for state s, as a U[0, 1) of 53 bits
    z = s
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(inline="always", cache=True)
def uniform(rng, b, r):
    """U[0, 1) from robot (b, r)'s splitmix64 stream."""
    s = rng[b, r] + np.uint64(0x9E3779B97F4A7C15)
    rng[b, r] = s
    return _draw(s)


@njit(inline="always", cache=True)
def uniform_own(rob):
    """U[0, 1) from the splitmix64 stream a robot record carries (``arng``: draws made inside the bodies'
    passes, which do not hold the batch's streams)."""
    s = rob.arng + np.uint64(0x9E3779B97F4A7C15)
    rob.arng = s
    return _draw(s)


#: ``arng`` starts at the robot's own stream state xor this (a far point of the same 2^64 cycle).
OWN_STREAM_SALT = 0xD1B54A32D192ED03


@njit(inline="always", cache=True)
def peek_uniform(rng, b, r):
    """The U[0, 1) that the next ``uniform(rng, b, r)`` will return, without drawing it."""
    return _draw(rng[b, r] + np.uint64(0x9E3779B97F4A7C15))


@njit(inline="always", cache=True)
def normal(rng, b, r):
    """N(0, 1) by Box-Muller from two uniforms of the same stream."""
    u1 = 1.0 - uniform(rng, b, r)
    u2 = uniform(rng, b, r)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(TWO_PI * u2)


@njit(inline="always", cache=True)
def wrap(a):
    """An angle in [-pi, pi): ``(a + pi) % 2 pi - pi``, without the division where ``a + pi`` is within one
    turn of the range, the case of nearly every call (a heading after one tick's turn).  Bit for bit the
    same: fmod is exact, so Python's modulo of such an x is x itself or x + 2 pi."""
    x = a + math.pi
    if 0.0 < x < TWO_PI:
        return x - math.pi
    if -TWO_PI < x < 0.0:
        return (x + TWO_PI) - math.pi
    return x % TWO_PI - math.pi
