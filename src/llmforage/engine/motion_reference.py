"""The reference controller's movement layer, in seconds (docs/reference-mechanics.md, "Motion", "Collision
avoidance", "Forage range, start-up, nest"; CPFA-ARGoS source/Base/BaseController.cpp).

A robot moves by a stack of open-loop, timed segments.  At a STOP instant with nothing stacked it plans ONE
segment from its pose to its target: at the target (< 0.05 m) it stays; with a heading error above 0.1 rad
a turn in place by exactly that error; otherwise one forward segment of the full distance.  Planning and
popping a segment cost one controller period each, so a planned segment starts 2 periods after the plan.
Segments are timed, never steered, and a new target never interrupts one; the controller's own arithmetic
is modelled in seconds, independent of the engine tick:

- a segment commanded for x lasts (ceil(x / per_period) + 1) controller periods: its length in whole
  periods (rounded up) plus the period in which the last wheel command still acts;
- turns are commanded at ``turn_s_per_rad`` but executed at the real yaw rate, so large turns under-rotate
  (about 14 % for the foot-bot) and small ones overshoot; a turn-then-go typically takes 2-3 turn segments.

Interruptions at an engine tick: the CPFA logic's ``stop`` (the p_s switch); a target outside the forage
range is replaced by the robot's own position and a 37.5 deg right turn starts at once; collision
avoidance (every robot, every tick, every state) clears the stack, pushes a forward of one search step
and turns away at once by 37.5 deg plus the obstacle's bearing, restarting every tick while the obstacle
stays in the +-37.5 deg cone.  Proximity is sensed by a ring of 24 rays from the body edge, ``prox_range``
long; only robots are obstacles (the ring and the bodies' contacts: engine.bodies).

The MPFA code's avoidance (``avoid_rule``, docs/mpfa.md, "The MPFA controller") turns RIGHT by the
obstacle's bearing (not at all at bearing 0) and, after every trigger, draws floor(U x controller rate)
periods in which the wheels of any turn drive forward at full speed instead (the turn's time still passes),
unless the reaction fires again in that period.

SURVEYING (after every pickup) runs at every controller instant, as the reference's Surveying() does at
every tick: it aims at the absolute headings 0, pi/2, pi, 3 pi/2, 2 pi in turn (the reference's 3.14/2
steps) and counts each when within 0.1 rad, even mid-turn; the plan at an instant uses the target set
before that instant's count, which is why a turn that only enters the window in its last period is
followed by a short forward, as in the reference.
"""

from __future__ import annotations

import math

import numpy as np

from llmforage.engine.counters import credit
from llmforage.engine.jit import NO_REFS, njit
from llmforage.engine.rng import uniform_own, wrap
from llmforage.engine.state import (
    RETURNING,
    RULE_MPFA,
    SURVEYING,
    WHEEL_FORWARD,
    WHEEL_TURN,
    WHEEL_ZERO,
)

# Controller settings of CPFAExample.xml (TargetDistanceTolerance, TargetAngleTolerance) and BaseController.
TARGET_TOL = 0.05  # m: "at the target"
ANGLE_TOL = 0.1  # rad: turn first when the heading error exceeds this; survey headings count within it
SEARCH_REACHED_SQ = 0.05  # m^2: SEARCHING compares a SQUARED distance with the 0.05 tolerance
AVOID_CONE = math.radians(37.5)
BOUNDARY_TURN = math.radians(37.5)
N_RAYS = 24
_RAY_ANGLES = math.radians(7.5) + np.arange(N_RAYS) * (2.0 * math.pi / N_RAYS)
RAY_COS = np.cos(_RAY_ANGLES)
RAY_SIN = np.sin(_RAY_ANGLES)
SURVEY_QUARTER = 3.14 / 2.0  # the reference turns by 3.14 / 2, not pi / 2
SURVEY_HEADINGS = 5  # 0, 1.57, 3.14, 4.71, 6.28
EPS = 1e-9

# phases of the movement layer
PH_STOP, PH_DELAY, PH_TURN, PH_FORWARD = 0, 1, 2, 3
# stacked segments
SEG_NONE, SEG_STOP, SEG_TURN, SEG_FORWARD = 0, 1, 2, 3


@njit(inline="always", cache=True)
def turn_duration(angle, c):
    n = math.ceil(abs(angle) * c.turn_s_per_rad / c.q - EPS)
    return (n + 1) * c.q if n > 0 else 0.0


@njit(inline="always", cache=True)
def forward_duration(distance, c):
    n = math.ceil(distance / (c.v * c.q) - EPS)
    return (n + 1) * c.q if n > 0 else 0.0


@njit(inline="always", cache=True)
def _end_current(rob):
    # The running movement ends or is replaced; if it was avoidance's forward, the episode is over unless
    # a new avoidance forward is already stacked.
    if rob.cur_avoid == 1:
        rob.cur_avoid = 0
        if rob.stack_avoid == 0:
            rob.avoiding = 0


@njit(inline="always", cache=True)
def stop(rob):
    """BaseController::Stop() from the CPFA logic: the running segment ends now and the next STOP
    instant is now; a stacked segment survives (it is popped at that instant)."""
    if rob.phase != PH_STOP:
        _end_current(rob)
    rob.phase = PH_STOP
    rob.phase_left = 0.0


@njit(inline="always", cache=True)
def start_turn(rob, c, angle):
    """A turn by ``angle`` (rad, counter-clockwise positive) that starts at once."""
    _end_current(rob)
    rob.idle = 0
    rob.phase_left = turn_duration(angle, c)
    rob.phase_el = 0.0
    rob.rate = c.yaw if angle > 0.0 else -c.yaw
    rob.phase = PH_TURN if rob.phase_left > 0.0 else PH_STOP


@njit(inline="always", cache=True)
def set_target(rob, tr, c, x, y):
    """BaseController::SetTarget: a target outside the forage range becomes the robot's own position and
    a 37.5 deg right turn starts at once."""
    f = tr.forage
    if x > f or x < -f or y > f or y < -f:
        x = rob.x
        y = rob.y
        start_turn(rob, c, -BOUNDARY_TURN)
        rob.boundary_events += 1
    rob.tx = x
    rob.ty = y


@njit(inline="always", cache=True)
def avoid(rob, c, bearing):
    """Collision avoidance: clear the stack, push one search step forward, turn away at once."""
    rob.stack = SEG_FORWARD
    rob.stack_amount = c.step
    rob.stack_avoid = 1
    if rob.avoiding == 0:
        rob.avoid_episodes += 1
    rob.avoiding = 1
    if c.avoid_rule == RULE_MPFA:
        start_turn(rob, c, -abs(bearing))
        rob.trig = 1
        rob.fwd_n = int(math.floor(uniform_own(rob) / c.q))
        return
    if bearing <= 0.0:
        start_turn(rob, c, AVOID_CONE - bearing)
    else:
        start_turn(rob, c, -(AVOID_CONE + bearing))


@njit(inline="always", cache=True)
def _plan(rob):
    dx = rob.tx - rob.x
    dy = rob.ty - rob.y
    d = math.sqrt(dx * dx + dy * dy)
    rob.stack_avoid = 0
    if d < TARGET_TOL:
        rob.stack = SEG_STOP
        rob.idle = 1
        return
    rob.idle = 0
    err = wrap(rob.th - math.atan2(dy, dx))
    if err > ANGLE_TOL or err < -ANGLE_TOL:
        rob.stack = SEG_TURN
        rob.stack_amount = -err
    else:
        rob.stack = SEG_FORWARD
        rob.stack_amount = d


@njit(inline="always", cache=True)
def _stop_instant(rob, c):
    # The reference's STOP case: plan onto an empty stack, or pop what is stacked.
    if rob.stack == SEG_NONE:
        _plan(rob)
        rob.phase_left = c.q
    elif rob.stack == SEG_STOP:
        rob.stack = SEG_NONE
        rob.phase_left = c.q
    else:
        rob.phase = PH_DELAY
        rob.phase_left = c.q
        rob.phase_el = 0.0
        rob.cur_kind = rob.stack
        rob.cur_amount = rob.stack_amount
        rob.cur_avoid = rob.stack_avoid
        rob.stack = SEG_NONE
        rob.stack_avoid = 0


@njit(inline="always", cache=True)
def _end_phase(rob, c):
    if rob.phase == PH_DELAY:
        rob.phase_el = 0.0
        if rob.cur_kind == SEG_TURN:
            rob.phase = PH_TURN
            rob.phase_left = turn_duration(rob.cur_amount, c)
            rob.rate = c.yaw if rob.cur_amount > 0.0 else -c.yaw
        else:
            rob.phase = PH_FORWARD
            rob.phase_left = forward_duration(rob.cur_amount, c)
            rob.rate = c.v
        if rob.phase_left <= 0.0:
            _end_current(rob)
            rob.phase = PH_STOP
            rob.phase_left = 0.0
    else:
        _end_current(rob)
        rob.phase = PH_STOP
        rob.phase_left = 0.0


@njit(inline="always", cache=True)
def survey_instant(rob, tr, c):
    """CPFA_controller::Surveying() at one controller instant."""
    if rob.survey_n >= SURVEY_HEADINGS:
        rob.state = RETURNING
        rob.survey_n = 0
        set_target(rob, tr, c, rob.hx, rob.hy)
        return
    rot = rob.survey_n * SURVEY_QUARTER
    set_target(rob, tr, c, rob.x + c.step * math.cos(rot), rob.y + c.step * math.sin(rot))
    if abs(wrap(rob.th - wrap(rot))) < ANGLE_TOL:
        rob.survey_n += 1


@njit(inline="always", cache=True)
def add_piece(pcs, npc, i, seconds, vx, vy, w):
    """Append ``seconds`` of body velocity (vx, vy, w) to robot i's pieces of this tick (engine.dynamics
    reads them as the velocity the wheels servo the body to); a piece with the same velocity as the last
    one extends it, and a full buffer folds the new piece into its last one, time-weighted (the same
    displacement)."""
    k = npc[i]
    if k > 0:
        last = pcs[i, k - 1]
        if last[1] == vx and last[2] == vy and last[3] == w:
            last[0] += seconds
            return
        if k == pcs.shape[1]:
            total = last[0] + seconds
            last[1] = (last[1] * last[0] + vx * seconds) / total
            last[2] = (last[2] * last[0] + vy * seconds) / total
            last[3] = (last[3] * last[0] + w * seconds) / total
            last[0] = total
            return
    row = pcs[i, k]
    row[0] = seconds
    row[1] = vx
    row[2] = vy
    row[3] = w
    npc[i] = k + 1


@njit(inline="always", cache=True)
def _follow(rob, kind, rate, seconds, pcs, npc, i):
    # The body follows wheel command (kind, rate) for ``seconds``, free of contacts; credited to the
    # robot's state and kept as a piece of its commanded velocity.
    if kind == WHEEL_TURN:
        rob.th = wrap(rob.th + rate * seconds)
        credit(rob, WHEEL_TURN, seconds, 0.0)
        add_piece(pcs, npc, i, seconds, 0.0, 0.0, rate)
    elif kind == WHEEL_FORWARD:
        d = rate * seconds
        ux = math.cos(rob.th)
        uy = math.sin(rob.th)
        rob.x += d * ux
        rob.y += d * uy
        credit(rob, WHEEL_FORWARD, seconds, d)
        add_piece(pcs, npc, i, seconds, rate * ux, rate * uy, 0.0)
    else:
        credit(rob, WHEEL_ZERO, seconds, 0.0)
        add_piece(pcs, npc, i, seconds, 0.0, 0.0, 0.0)


@njit(inline="always", cache=True)
def _slice(rob, c, seconds, pcs, npc, i):
    # One slice of the running phase.  The body follows the wheel command ``c.lag`` seconds late (one
    # physics sub-step in ARGoS's dynamics2d): after every change of command the previous one still acts
    # for ``lag``, so a pose read at the end of a segment lacks its last ``lag`` of motion.  This is what
    # lets a 3-period correction turn (0.214 rad for the foot-bot) settle inside the 0.1 rad tolerance
    # instead of overshooting back and forth.
    kind = WHEEL_ZERO
    rate = 0.0
    if rob.phase == PH_TURN:
        kind = WHEEL_TURN
        rate = rob.rate
        if rob.fwd_n > 0 and rob.trig == 0:  # the MPFA's collision delay: the turn drives forward
            kind = WHEEL_FORWARD
            rate = c.v
    elif rob.phase == PH_FORWARD:
        kind = WHEEL_FORWARD
        rate = rob.rate
    if kind != rob.cmd_kind or rate != rob.cmd_rate:
        rob.lag_kind = rob.cmd_kind
        rob.lag_rate = rob.cmd_rate
        rob.lag_left = c.lag
        rob.cmd_kind = kind
        rob.cmd_rate = rate
    if rob.lag_left > 0.0:
        late = min(rob.lag_left, seconds)
        _follow(rob, rob.lag_kind, rob.lag_rate, late, pcs, npc, i)
        rob.lag_left -= late
        seconds -= late
    if seconds > 0.0:
        _follow(rob, kind, rate, seconds, pcs, npc, i)


@njit(inline="always", cache=True)
def end_tick_delays(rb, n):
    """After a tick of the MPFA's avoidance: one period of every running collision delay has passed, except
    for a robot whose reaction fired in it."""
    for r in range(n):
        rob = rb[r]
        if rob.trig == 1:
            rob.trig = 0
        elif rob.fwd_n > 0:
            rob.fwd_n -= 1


@njit(**NO_REFS)
def integrate(rob, tr, c, dt, pcs, npc, i):
    """Run robot ``rob`` (index i)'s movement layer through the next ``dt`` seconds, exactly, event by
    event, as if nothing touched it; the body velocities it followed are robot i's pieces (``pcs[i]``, as
    many as ``npc[i]``), from which engine.dynamics moves the bodies that touch."""
    npc[i] = 0
    tau = 0.0
    for _guard in range(100_000):
        if rob.phase == PH_STOP and rob.phase_left <= EPS:
            if tau >= dt - EPS:
                return
            if rob.state == SURVEYING:
                survey_instant(rob, tr, c)
                if rob.phase != PH_STOP:
                    continue
            _stop_instant(rob, c)
            continue
        w = dt - tau
        if w <= EPS:
            return
        if rob.phase_left < w:
            w = rob.phase_left
        surveying = rob.state == SURVEYING and rob.phase != PH_STOP
        if surveying:
            # Surveying runs at every controller instant of the running phase.
            to_instant = (math.floor(rob.phase_el / c.q + EPS) + 1.0) * c.q - rob.phase_el
            if to_instant < w:
                w = to_instant
        _slice(rob, c, w, pcs, npc, i)
        rob.phase_left -= w
        rob.phase_el += w
        tau += w
        if rob.phase_left <= EPS:
            was_delay = rob.phase == PH_DELAY
            _end_phase(rob, c)
            if was_delay and rob.state == SURVEYING and rob.phase != PH_STOP:
                survey_instant(rob, tr, c)
        elif surveying:
            survey_instant(rob, tr, c)
