"""Named engine state: one named tuple of a batch's arrays (Batch), numpy record dtypes over (trial,
robot), the event log's columns, and the integer codes the kernels use.

A batch of trials is one ``Batch``: the whole swarm is a structured array ``robots[b, r]`` (ROBOT), one
record per trial ``trials[b]`` (TRIAL, which also carries that trial's seven CPFA parameters), one record of
constants ``consts`` (CONSTS: the robot preset, the tick, the decision settings), beside the items, the
pheromones, the clocks and what the trials record.  The driver's kernels take the Batch and read its arrays
by name (``batch.pher``), and records by field (``rob.x``, ``tr.deposited``), as do Python and the tests
(``sim.robots["x"]``, ``sim.batch.robots``); docs/design.md asks for names instead of positions and integer
column indices, and numba compiles both to fixed offsets.  The event log's rows are read by column name too
(``COL_*`` here, ``codes.LogColumn`` in Python).

Integer codes are taken from ``engine.codes`` at import, so the kernels cannot drift from the enums that
policies, decisions and pictures use (numba freezes module globals as compile-time constants).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from llmforage.engine.codes import Action, Controller, Event, LogColumn, LogKind, RobotState, TripType

# --- codes (mirrors of engine.codes) ----------------------------------------------------------------
DEPARTING = int(RobotState.DEPARTING)
SEARCHING = int(RobotState.SEARCHING)
RETURNING = int(RobotState.RETURNING)
WAITING = int(RobotState.WAITING)
SURVEYING = int(RobotState.SURVEYING)
N_STATES = len(RobotState)

EV_POST_DEPOSIT = int(Event.POST_DEPOSIT_DECISION)
EV_ARRIVAL = int(Event.CENTRAL_ZONE_ARRIVAL_DECISION)
EV_STARVATION = int(Event.SEARCH_STARVATION_DECISION)

A_SITE = int(Action.USE_SITE_FIDELITY)
A_PHER = int(Action.FOLLOW_PHEROMONE)
A_UNINFORMED = int(Action.UNINFORMED_SEARCH)
A_CONTINUE = int(Action.CONTINUE_SEARCH)
A_RETURN = int(Action.RETURN_FOR_INFO)

TRIP_SITE = int(TripType.SITE_FIDELITY)
TRIP_PHER = int(TripType.PHEROMONE)
TRIP_UNINFORMED = int(TripType.UNINFORMED)
TRIP_INITIAL = int(TripType.INITIAL)
N_TRIPS = len(TripType)

REFERENCE = int(Controller.REFERENCE)
CONTINUOUS = int(Controller.CONTINUOUS)

# How the reference controller's bodies touch (config.CONTACT_MODELS).
DYNAMICS, GEOMETRIC = 0, 1
# Reading curve of the proximity ring (config.RobotPreset.proximity_curve).
PROX_FOOTBOT, PROX_EXPONENTIAL = 0, 1
#: Contact slots per robot: a disc touches at most six equal discs.
CONTACT_SLOTS = 6

LOG_PICKUP = int(LogKind.PICKUP)
LOG_DEPOSIT = int(LogKind.DEPOSIT)
LOG_PHEROMONE = int(LogKind.PHEROMONE)
LOG_REQUEST = int(LogKind.REQUEST)
LOG_ACTION = int(LogKind.ACTION)
LOG_GIVE_UP = int(LogKind.GIVE_UP)
LOG_SEARCH = int(LogKind.SEARCH)
# Columns of an event-log row (codes.LogColumn): time, robot, kind, then the kind's payload A-D.
COL_TIME = int(LogColumn.TIME)
COL_ROBOT = int(LogColumn.ROBOT)
COL_KIND = int(LogColumn.KIND)
COL_A = int(LogColumn.A)
COL_B = int(LogColumn.B)
COL_C = int(LogColumn.C)
COL_D = int(LogColumn.D)
LOG_FIELDS = len(LogColumn)  # 7: the aliases by kind are not columns of their own

# A request that is new (not yet handed out), or handed out and awaiting its answer.
REQ_NONE, REQ_NEW, REQ_OUT = 0, 1, 2

# Wheel command classes of the behaviour profile: stopped, turning in place, driving forward.
WHEEL_ZERO, WHEEL_TURN, WHEEL_FORWARD = 0, 1, 2
N_WHEELS = 3

TWO_PI = 2.0 * math.pi
NEVER = -1.0  # a "first time" that has not happened yet

_NS = (N_STATES,)
ROBOT = np.dtype(
    [
        # pose and current target
        ("x", "f8"),
        ("y", "f8"),
        ("th", "f8"),
        ("tx", "f8"),
        ("ty", "f8"),
        # CPFA state (docs/cpfa.md, "State machine")
        ("state", "i8"),
        ("carrying", "i8"),
        ("informed", "i8"),
        ("fidelity", "i8"),  # the flag f: set on pickup, cleared on give-up
        ("has_site", "i8"),
        ("density", "i8"),  # c at the last pickup
        ("steps", "i8"),  # informed search steps taken (t in sigma(t))
        ("site_x", "f8"),
        ("site_y", "f8"),
        ("search_el", "f8"),  # seconds SEARCHING in the current search
        ("next_starve", "f8"),
        ("pickup_t", "f8"),
        ("starve_n", "i8"),
        ("deposits", "i8"),
        # decision requests (engine.requests)
        ("req", "i8"),
        ("pend_act", "i8"),
        ("pend_pher", "i8"),
        ("pend_event", "i8"),
        ("wait_until", "f8"),
        ("rel_known", "i8"),  # wait_until is known before the answer (a pipelined, fixed-latency policy)
        ("req_t", "f8"),
        ("u", "f8", (3,)),
        # movement layer of the reference controller (engine.motion_reference)
        ("phase", "i8"),
        ("phase_left", "f8"),
        ("phase_el", "f8"),
        ("rate", "f8"),
        ("cur_kind", "i8"),
        ("cur_amount", "f8"),
        ("cur_avoid", "i8"),
        ("stack", "i8"),
        ("stack_amount", "f8"),
        ("stack_avoid", "i8"),
        ("avoiding", "i8"),
        ("idle", "i8"),
        ("survey_n", "i8"),
        ("cmd_kind", "i8"),  # the wheel command the body last followed (WHEEL_*), and its rate
        ("cmd_rate", "f8"),
        ("lag_kind", "i8"),  # the previous command, still acting for lag_left seconds (actuation lag)
        ("lag_rate", "f8"),
        ("lag_left", "f8"),
        # body dynamics of the reference controller (engine.dynamics): velocity, the wheels' servo impulse
        # of the last physics step, and the contacts this robot holds with higher-index robots (partner,
        # accumulated normal and friction impulses, physics steps since they last touched)
        ("vx", "f8"),
        ("vy", "f8"),
        ("sx", "f8"),
        ("sy", "f8"),
        ("pushed", "i8"),  # 1: the body does not move as its wheels say (it was pushed and is still sliding)
        ("c_with", "i8", (CONTACT_SLOTS,)),
        ("c_jn", "f8", (CONTACT_SLOTS,)),
        ("c_jt", "f8", (CONTACT_SLOTS,)),
        ("c_age", "i8", (CONTACT_SLOTS,)),
        # continuous controller (engine.controller_continuous)
        ("sh", "f8"),
        ("stuck", "i8"),
        # behaviour profile counters (engine.profile): seconds, metres, counts
        ("t_state", "f8", _NS),
        ("t_wheel", "f8", (N_STATES, N_WHEELS)),
        ("t_avoid", "f8", _NS),
        ("t_idle", "f8", _NS),
        ("path", "f8", _NS),
        ("t_search", "f8", (2,)),  # uninformed, informed
        ("path_search", "f8", (2,)),
        ("steps_search", "i8", (2,)),
        ("in_trip", "i8"),
        ("trip_type", "i8"),
        ("trip_food", "i8"),
        ("trip_t", "f8", _NS),
        ("trips", "i8", (N_TRIPS,)),
        ("trips_food", "i8", (N_TRIPS,)),
        ("trips_time", "f8", (N_TRIPS, N_STATES)),
        ("trips_started", "i8", (N_TRIPS,)),
        ("pickups", "i8"),
        ("density_sum", "f8"),
        ("pickup_dist_sum", "f8"),
        ("give_ups", "i8"),
        ("avoid_episodes", "i8"),
        ("t_contact", "f8"),  # seconds touching another robot (engine.dynamics)
        ("avoid_trigger_t", "f8"),
        ("boundary_events", "i8"),
        ("dwell_since", "f8"),
        ("dwell_total", "f8"),
        ("dwell_n", "i8"),
        ("t_in_nest", "f8"),
        ("first_pickup_t", "f8"),
        ("first_search_t", "f8"),
        ("first_exit_t", "f8"),
        ("first_edge_t", "f8"),
        # nests (engine.depots; docs/mpfa.md): the nest the robot serves, its position as the robot last
        # read it, and the robot's entry in that nest's fidelity table (ENTRY_*), which a dynamic depot's
        # target reads
        ("home", "i8"),
        ("hx", "f8"),
        ("hy", "f8"),
        ("entry", "i8"),
        # the MPFA's avoidance (mechanics.avoidance = "mpfa"): ticks left in which turns drive forward, the
        # reaction fired this tick, and the stream its delays are drawn from
        ("fwd_n", "i8"),
        ("trig", "i8"),
        ("arng", "u8"),
    ],
    align=True,
)

TRIAL = np.dtype(
    [
        ("forage", "f8"),  # forage range half-width, m
        ("wall", "f8"),  # robots' centres stay inside +-wall (1e9: no walls)
        ("grid_origin", "f8"),
        ("cell", "f8"),
        ("ncx", "i8"),
        ("n_items", "i8"),
        ("n_robots", "i8"),
        ("start_edge", "i8"),  # 1: the reference controller's robots start on an edge target (trial.start)
        ("deposited", "i8"),
        ("left", "i8"),
        ("laid", "i8"),
        ("pher_dropped", "i8"),
        ("infeasible", "i8"),
        ("n_req", "i8"),
        ("logic_done", "i8"),  # the logic of the current tick has run (a trial may pause after it)
        ("awaiting", "i8"),  # paused before this tick's logic: a robot's release time came, not its answer
        ("queue_max", "i8"),  # most robots near the nest at once so far (engine.nest)
        ("n_nests", "i8"),
        ("depot_due", "i8"),  # some dynamic depot's target is due after this tick's logic (engine.depots)
        ("goal", "i8"),  # deposits whose time is recorded (0: none)
        ("goal_t", "f8"),  # when the goal-th deposit was made (NEVER: not yet)
        # the seven CPFA parameters (config.models.PARAM_NAMES)
        ("p_s", "f8"),
        ("p_r", "f8"),
        ("rho_u", "f8"),
        ("lambda_i", "f8"),
        ("lambda_sf", "f8"),
        ("lambda_lp", "f8"),
        ("lambda_d", "f8"),
    ],
    align=True,
)

CONSTS = np.dtype(
    [
        ("controller", "i8"),
        ("dt", "f8"),
        ("check_every", "i8"),
        # robot preset
        ("v", "f8"),  # forward speed, m/s
        ("yaw", "f8"),  # turn rate, rad/s
        ("radius", "f8"),
        ("pick_r", "f8"),
        ("dens_r", "f8"),
        ("nest_r", "f8"),
        ("step", "f8"),
        ("q", "f8"),  # reference controller period, s
        ("turn_s_per_rad", "f8"),  # how long the reference commands a turn per radian
        ("lag", "f8"),  # the body follows the wheel command this much later, s
        ("prox_range", "f8"),
        ("prox_curve", "i8"),  # PROX_*
        ("bump_r", "f8"),  # radius of the bump at the front edge of the body (0: none)
        # contact dynamics (engine.dynamics)
        ("contact", "i8"),  # DYNAMICS or GEOMETRIC
        ("mass", "f8"),
        ("drive_force", "f8"),
        ("mu", "f8"),
        ("h", "f8"),  # longest physics step, s
        ("iters", "i8"),
        ("v_reach", "f8"),  # no body moves faster than this, m/s
        ("ramp_margin", "f8"),  # most a servoed body lags its free (kinematic) path, m
        # continuous controller
        ("motion", "i8"),  # 0 continuous drive, 1 turn-then-go
        ("safety", "f8"),
        ("tol", "f8"),
        ("k_head", "f8"),
        ("turn_tol", "f8"),
        # decisions and pheromones
        ("t_s", "f8"),
        ("t_q", "f8"),
        ("starvation", "i8"),
        ("pher_thresh", "f8"),
        ("pher_clock", "i8"),  # 0: continuous decay; 1: reference (whole-second laying, 0.5 s updates)
        # nest measures (engine.nest): ticks per bin of the deposit and queue series, the queue's radius
        ("dep_bin", "i8"),
        ("queue_bin", "i8"),
        ("queue_r", "f8"),
        # nests and depots (engine.depots, docs/mpfa.md)
        ("arrive_r2", "f8"),  # a returning robot has arrived within this squared distance of its nest
        ("dynamic", "i8"),
        ("depot_step", "f8"),  # m a depot moves per tick
        ("pullback", "f8"),
        ("clear_r2", "f8"),
        ("idle_min", "i8"),
        ("drift", "f8"),
        ("drift_margin", "f8"),
        # the MPFA controller's mechanics (config.MechanicsConfig)
        ("switch_every", "i8"),  # ticks between p_s tests
        ("giveup_every", "i8"),  # ticks between p_r tests
        ("informed_rule", "i8"),  # RULE_*
        ("avoid_rule", "i8"),
    ],
    align=True,
)

# Which rule (config.MechanicsConfig): CPFA-ARGoS's or the MPFA code's.
RULE_CPFA, RULE_MPFA = 0, 1
# A robot's entry in its nest's fidelity table: none, its site only, its site and its density count.
ENTRY_NONE, ENTRY_SITE, ENTRY_DENSITY = 0, 1, 2

#: One nest of a trial (engine.depots): where it is, where a dynamic depot heads, the whole minute it was
#: last visited, the deposits made at it, the seconds it moved, and the scratch of its target's update.
NEST = np.dtype(
    [
        ("x", "f8"),
        ("y", "f8"),
        ("tx", "f8"),
        ("ty", "f8"),
        ("visited", "i8"),
        ("deposits", "i8"),
        ("moving_s", "f8"),
        ("due", "i8"),
        ("sx", "f8"),
        ("sy", "f8"),
        ("sw", "f8"),
        ("ux", "f8"),
        ("uy", "f8"),
    ],
    align=True,
)

# t: the time its decay counts from; t_laid: when it was laid (they differ under the reference clock).
# nest: the nest whose list it is on; dens: the density count c of the find it marks.
PHEROMONE = np.dtype(
    [("x", "f8"), ("y", "f8"), ("t", "f8"), ("t_laid", "f8"), ("nest", "i8"), ("dens", "f8")], align=True
)
EMPTY_SLOT = -1e300  # laying time of a free pheromone slot

PARAM_FIELDS = ("p_s", "p_r", "rho_u", "lambda_i", "lambda_sf", "lambda_lp", "lambda_d")

#: A batch's arrays over its B trials, the one argument of the driver's kernels (engine.sim.Simulation
#: makes it; ``sim.robots`` is ``sim.batch.robots``).  The world: ``robots[b, r]`` (ROBOT), ``rng[b, r]``
#: (each robot's random stream, engine.rng), ``trials[b]`` (TRIAL), ``consts`` (one CONSTS record),
#: ``items[b, i]`` (x, y) and ``ialive[b, i]`` (1: still in the arena), the items' spatial hash (the items of
#: cell k are ``citems[b, cstart[b, k]:cstart[b, k + 1]]``, engine.items), ``pher[b, slot]`` (PHEROMONE) and
#: ``tick[b]``.  What the trials record: every ``record_every`` ticks (0: never) a frame, ``fr_pose[f, b, r]``
#: (x, y, heading), ``fr_int[f, b, r]`` (state, carrying) and ``fr_trial[f, b]`` (deposited, left); when
#: ``log``, the event log ``ev[b, n]`` (LOG_FIELDS columns, COL_*) with ``ev_n[b]`` rows written; the nest
#: measures (engine.nest) ``nest_dep[b]``, ``nest_queue[b]`` and ``nest_band[b]``; the nests ``nests[b, n]``
#: (NEST), each nest's random stream ``nest_rng[b, n]`` (a dynamic depot's drift) and, when recording, the
#: nests' positions in each frame ``fr_nest[f, b, n]`` (x, y).
Batch = namedtuple(
    "Batch",
    "robots rng trials consts items ialive cstart citems pher tick "
    "fr_pose fr_int fr_trial record_every ev ev_n log nest_dep nest_queue nest_band nests nest_rng fr_nest",
)
