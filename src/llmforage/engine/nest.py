"""What a crowd does to the nest: throughput, the queue near the nest, and where avoidance costs time
(docs/reference-mechanics.md, "Crowds", "Forage range, start-up, nest" and
"Collision avoidance").

Counted by the trial driver (engine.driver) on every tick, exactly, never from sub-sampled frames, in the
trial's own serial code (never inside the bodies' parallel passes), so they do not depend on the thread
count or on the batch:

- **throughput**: deposits, by the tick of the deposit, in bins of ``DEPOSIT_BIN_S`` (a deposit in the
  trial's very last logic, at t = duration, counts in the last bin);
- **queue**: robots whose centre is within ``QUEUE_RADIUS_M`` of the centre of the nest they serve (the
  origin with one nest; docs/mpfa.md for several) at the start of each tick, i.e. in the frame the tick
  records; its sum per bin of ``QUEUE_BIN_S`` and its maximum;
- **avoidance by distance**: per band of distance from the nest centre (``DISTANCE_BANDS``, the robot's
  start-of-tick position, where its proximity ring sensed), the robot-seconds spent there, the seconds in
  which the avoidance reaction was triggered there (``avoid_trigger_t``: the obstacle inside the +-37.5 deg
  cone, the turn restarted), and the seconds with avoidance active (engine.counters ``t_avoid``: from a
  trigger to the end of the 0.08 m forward it pushed).  The continuous controller never triggers the
  reference reaction; its yields count as avoidance active.

``trial_nest`` turns one trial's counters into plain, JSON-ready numbers (``TrialResult.nest``);
``nest_profile`` into the ratios of the behaviour profile (engine.profile, sections ``nest`` and
``nest_series``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from llmforage.engine.jit import njit

#: The queue counts robots whose centre is closer than this to the nest centre, m.
QUEUE_RADIUS_M = 1.0
#: Upper edges of the distance bands, m; the last band is open.
DISTANCE_EDGES_M = (1.0, 2.0, 4.0, 8.0)
DISTANCE_BANDS = ("0-1m", "1-2m", "2-4m", "4-8m", "8m+")
N_BANDS = len(DISTANCE_BANDS)
_EDGES_SQ = tuple(e * e for e in DISTANCE_EDGES_M)
#: Bin widths of the time series, s (multiples of the 0.5 s check, so every tick divides them).
DEPOSIT_BIN_S = 60.0
QUEUE_BIN_S = 10.0
#: Rows of the per-trial band array: robot-time, avoidance triggered, avoidance active (seconds).
BAND_TIME, BAND_TRIGGER, BAND_ACTIVE = 0, 1, 2


def bin_ticks(seconds: float, dt: float) -> int:
    return max(1, int(round(seconds / dt)))


def series_bins(n_ticks: int, ticks_per_bin: int) -> int:
    return max(1, -(-n_ticks // ticks_per_bin))


@njit(inline="always", cache=True)
def count_deposits(nest_dep, b, i, c, deposits):
    """``deposits`` made by the logic of tick i."""
    if deposits > 0:
        nest_dep[b, min(i // c.dep_bin, nest_dep.shape[1] - 1)] += deposits


@njit(inline="always", cache=True)
def before_tick(rb, tr, c, nest_queue, nest_band, b, i, band, trigger0, active0):
    """At the start of tick i (the poses its frame records): the queue, each robot's band and its
    robot-time there, and its avoidance counters so far."""
    dt = c.dt
    r2 = c.queue_r * c.queue_r
    queue = 0
    for r in range(tr.n_robots):
        rob = rb[r]
        hx = rob.x - rob.hx
        hy = rob.y - rob.hy
        d2 = hx * hx + hy * hy
        if d2 < r2:
            queue += 1
        k = 0
        for e2 in _EDGES_SQ:
            if d2 >= e2:
                k += 1
        band[r] = k
        nest_band[b, BAND_TIME, k] += dt
        trigger0[r] = rob.avoid_trigger_t
        active = 0.0
        for s in range(rob.t_avoid.shape[0]):
            active += rob.t_avoid[s]
        active0[r] = active
    nest_queue[b, min(i // c.queue_bin, nest_queue.shape[1] - 1)] += queue
    if queue > tr.queue_max:
        tr.queue_max = queue


@njit(inline="always", cache=True)
def after_tick(rb, tr, nest_band, b, band, trigger0, active0):
    """After the bodies' tick: the avoidance it cost each robot, to the band the robot started it in."""
    for r in range(tr.n_robots):
        rob = rb[r]
        if rob.avoid_trigger_t != trigger0[r]:
            nest_band[b, BAND_TRIGGER, band[r]] += rob.avoid_trigger_t - trigger0[r]
        active = 0.0
        for s in range(rob.t_avoid.shape[0]):
            active += rob.t_avoid[s]
        if active != active0[r]:
            nest_band[b, BAND_ACTIVE, band[r]] += active - active0[r]


def _ticks_in_bins(ticks_done: int, ticks_per_bin: int, bins: int) -> list[int]:
    """Ticks run so far in each of the first ``bins`` bins."""
    return [max(0, min(ticks_per_bin, ticks_done - k * ticks_per_bin)) for k in range(bins)]


def trial_nest(
    deposits_by_bin: np.ndarray,
    queue_by_bin: np.ndarray,
    bands: np.ndarray,
    queue_max: int,
    ticks_done: int,
    dt: float,
    deposit_bin: int,
    queue_bin: int,
) -> dict[str, Any]:
    """One trial's nest counters as plain numbers (no NaN).  The deposit series runs to the bin of the
    tick whose logic ran last (tick ``ticks_done``, clamped to the last bin); the queue series over the
    bins of the ticks run."""
    dep_n = min(ticks_done // deposit_bin + 1, len(deposits_by_bin))
    dep_ticks = _ticks_in_bins(ticks_done, deposit_bin, dep_n)
    q_ticks = _ticks_in_bins(ticks_done, queue_bin, min(-(-ticks_done // queue_bin), len(queue_by_bin)))
    seconds = ticks_done * dt
    return {
        "seconds": seconds,
        "deposit_bin_s": deposit_bin * dt,
        "deposits_by_bin": [int(v) for v in deposits_by_bin[:dep_n]],
        "deposit_bin_seconds": [n * dt for n in dep_ticks],
        "queue_bin_s": queue_bin * dt,
        "queue_within_1m_by_bin": [float(queue_by_bin[k]) / n for k, n in enumerate(q_ticks)],
        "queue_within_1m_mean": float(queue_by_bin.sum()) / ticks_done if ticks_done else 0.0,
        "queue_within_1m_max": int(queue_max),
        "robot_s_by_distance": [float(v) for v in bands[BAND_TIME]],
        "avoidance_trigger_s_by_distance": [float(v) for v in bands[BAND_TRIGGER]],
        "avoidance_active_s_by_distance": [float(v) for v in bands[BAND_ACTIVE]],
    }


def _ratio(num: float, den: float) -> float:
    return float(num) / float(den) if den > 0 else math.nan


def _by_band(values: list[float]) -> dict[str, float]:
    return dict(zip(DISTANCE_BANDS, (float(v) for v in values), strict=True))


def nest_profile(nest: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The ``nest`` and ``nest_series`` sections of one trial's behaviour profile (engine.profile):

    - ``deposits_per_minute``: deposits over the simulated minutes;
    - ``queue_within_1m_mean`` / ``_max``: robots within 1 m of the nest centre, mean over ticks and most;
    - ``robot_time_frac_by_distance``: share of robot-time spent in each distance band;
    - ``avoidance_{trigger,active}_s_by_distance``: robot-seconds of avoidance in each band (trial total);
    - ``avoidance_{trigger,active}_frac_by_distance``: that over the robot-time spent in the band;
    - ``avoidance_{trigger,active}_share_by_distance``: that over all the trial's avoidance time;
    - series: ``deposits_per_minute`` per ``deposit_bin_s`` bin, ``queue_within_1m`` (mean) per
      ``queue_bin_s`` bin."""
    time_by_band = nest["robot_s_by_distance"]
    robot_time = sum(time_by_band)
    section: dict[str, Any] = {
        "deposits_per_minute": _ratio(sum(nest["deposits_by_bin"]), nest["seconds"] / 60.0),
        "queue_within_1m_mean": nest["queue_within_1m_mean"],
        "queue_within_1m_max": nest["queue_within_1m_max"],
        "robot_time_frac_by_distance": _by_band([_ratio(t, robot_time) for t in time_by_band]),
    }
    for kind in ("trigger", "active"):
        seconds = nest[f"avoidance_{kind}_s_by_distance"]
        total = sum(seconds)
        section[f"avoidance_{kind}_s_by_distance"] = _by_band(seconds)
        section[f"avoidance_{kind}_frac_by_distance"] = _by_band(
            [_ratio(s, t) for s, t in zip(seconds, time_by_band, strict=True)]
        )
        section[f"avoidance_{kind}_share_by_distance"] = _by_band([_ratio(s, total) for s in seconds])
    series = {
        "deposit_bin_s": nest["deposit_bin_s"],
        "deposits_per_minute": [
            _ratio(n, s / 60.0)
            for n, s in zip(nest["deposits_by_bin"], nest["deposit_bin_seconds"], strict=True)
        ],
        "queue_bin_s": nest["queue_bin_s"],
        "queue_within_1m": list(nest["queue_within_1m_by_bin"]),
    }
    return section, series


__all__ = [
    "DEPOSIT_BIN_S",
    "DISTANCE_BANDS",
    "DISTANCE_EDGES_M",
    "QUEUE_BIN_S",
    "QUEUE_RADIUS_M",
    "nest_profile",
    "trial_nest",
]
