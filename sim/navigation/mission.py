"""The mission state machine: take off, fly the legs, dwell over each target, land.

Phases, in order::

    PREFLIGHT  motors off until the estimator has aligned (on the ground, still) and its
               position estimate has settled for ``preflight_settle_s`` more
    TAKEOFF    vertical trapezoidal leg from where the vehicle believes it is (the estimate
               at arming) up to the cruise altitude; the first leg starts at its top
    LEG        trapezoidal leg to the next waypoint (speed and acceleration limited)
    DWELL      hold over the target for ``dwell_s`` (the reconnaissance)
    ... LEG / DWELL for each target; with return_home a last LEG back over home ...
    DESCENT    vertical trapezoidal leg down to ``land_height_m`` above the ground
    FINAL      constant descent at ``land_speed_m_s`` until the land detector says landed
    LANDED     motors off (disarmed): the mission is over
    FAILSAFE   the position-loss failsafe (from TAKEOFF, LEG or DWELL): the mission abandoned,
               the altitude held, then a descent in place at ``land_speed_m_s`` until the
               land detector says landed (see "Position-loss failsafe" below)

Sequencing is on the ESTIMATE, as on a real vehicle: the top of the climb and a target are
reached when the estimated position comes within ``acceptance_radius_m`` of the waypoint;
the dwell begins once the leg's setpoint has also arrived there, and the next leg after
the dwell. A target the estimate has not reached ``reach_timeout_s`` after the setpoint
arrived is given up (missed). Scoring is on the TRUTH: each target keeps its true closest
approach (``TARGET_DTYPE.miss_m``, from the start of its leg to the end of its dwell),
which the summary counts against the acceptance radius.

Touchdown and disarm: the land detector (:func:`land_detector`), PX4's multicopter one
(``MulticopterLandDetector``) on the estimate and the commanded thrust, in its three
stages, each held for a third of ``land_trigger_time_s`` (``LNDMC_TRIG_TIME``) on top of
the one before:

* ground contact: landing (DESCENT or FINAL), estimated vertical speed within
  ``land_z_vel_max_m_s`` (``LNDMC_Z_VEL_MAX``), horizontal within
  ``land_xy_vel_max_m_s`` (``LNDMC_XY_VEL_MAX``), collective thrust command at most
  :data:`GROUND_CONTACT_THRUST_FRACTION` of the way from the controller's lowest thrust to
  the hover thrust; then, as PX4 with ground contact, no corrections: the horizontal
  reference is the estimate itself, the controller's integrators are reset and the
  lowest thrust is asked for;
* maybe landed: ground contact, the thrust at most :data:`MAYBE_LANDED_THRUST_FRACTION` of
  that range, the estimated roll/pitch rate within ``land_rot_max_deg_s``
  (``LNDMC_ROT_MAX``); while it holds, the speed and rate limits are
  :data:`MAYBE_LANDED_WIDENING` times wider;
* landed: maybe landed held: the motors stop.

MuJoCo's contacts only score: the first true contact while landing is the touchdown
whose sink rate the summary reports (faster than ``MAX_TOUCHDOWN_SPEED_M_S``: crashed);
ground contact while airborne outside the landing is a crash, and so is a disarm with no
ground contact (the detector fooled in the air).

Position-loss failsafe (:func:`_position_loss`, PX4's commander and its Descend mode). The
flight writes the estimator's own figures into the record before each tick
(``pos_eph_m``, its horizontal standard deviation, PX4's ``eph``; ``pos_unaided_s``, the
time since a GPS position or velocity was last fused): never the truth. In TAKEOFF, LEG or
DWELL, an ``eph`` above 2.5 x ``COM_POS_FS_EPH`` or no aiding for longer than
``EKF2_NOAID_TOUT``, either held for ``COM_POS_FS_DELAY``
(:class:`sim.scenario.FailsafeConfig`), abandons the mission: a FAILSAFE event says what
tripped, its value against the limit, and when. The vehicle then holds the estimated
velocity at zero horizontally (the position reference is the estimate itself, so a
drifting or resetting position estimate commands nothing) and keeps its heading; it
holds the altitude of the (barometer-aided) vertical estimate at the trip for ``hold_s``,
then descends at ``land_speed_m_s`` (PX4 ``MPC_LAND_SPEED``) with the land detector as in
FINAL. Why velocity, not PX4's level attitude: in PX4's Descend the velocity is assumed
lost too; here it is dead-reckoned from the same attitude, so holding it at zero flies
level on the estimated attitude once stopped, and also brakes the motion (up to the
cruise speed) that the estimate knew at the trip, which a level attitude would coast on.
GPS that returns does not resume the mission (PX4 neither): the landing goes on. Only
the height is held to the setpoint in FAILSAFE: the ``max_deviation_m`` test is vertical
there (a horizontal setpoint no longer exists). Landed so, the mission ends
FAILSAFE_LANDED; the failsafe is not armed in DESCENT and FINAL (the vehicle is landing).

Other failures end the mission with a :class:`Status` and a message: a true position
more than ``max_deviation_m`` from the setpoint, a non-finite state or a tilt beyond
``MAX_TILT_DEG`` (diverged), the time limit (timeout). No MuJoCo here: the caller passes
the true values in.

One implementation: the machine is a set of numba functions over named records (the
mission :data:`MISSION_DTYPE`, its targets, segments and event queue), which the flight's
compiled loop calls at every navigator tick (:func:`navigator_tick`) and :class:`Mission`
wraps for Python: it holds the records and turns the queued events into
:class:`MissionEvent` with their messages. With ``NUMBA_DISABLE_JIT=1`` the same
functions run in the interpreter.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

import controllers.cascade as cascade_module
import sim.plant.energy as energy_module
import sim.navigation.trajectory as trajectory_module
from core import pymath, rotations
from core.jit import njit_cached
from core.pymath import hypot2, py_max, py_min
from core.rotations import quat_yaw, rotation_rows
from sim.plant.energy import induced_power_sum
from sim.navigation.plan import FlightPlan
from sim.scenario import FailsafeConfig, MissionConfig
from sim.navigation.trajectory import LEG_DTYPE, REF_ACC, REF_POS, REF_VEL, leg_init, leg_sample, reference_hold

# The functions compile in the setpoint's layout and the legs', and numba keys its cache on one file.
_kernel = njit_cached(pymath, rotations, trajectory_module, energy_module, cascade_module)

# The land detector's low-thrust tests, as PX4's MulticopterLandDetector: the collective
# thrust command at most this fraction of the way from the controller's lowest thrust
# (PX4's MPC_THR_MIN) to the hover thrust (MPC_THR_HOVER); PX4 hard-codes 0.3 for ground
# contact (without a hover-thrust estimate; here the hover thrust is the known weight)
# and 0.1 for maybe landed.
GROUND_CONTACT_THRUST_FRACTION = 0.3
MAYBE_LANDED_THRUST_FRACTION = 0.1
# PX4 widens the vertical-speed and rotation limits by this factor while maybe landed
# (the estimate's noise on the ground, the motors spinning down).
MAYBE_LANDED_WIDENING = 2.5
# The vertical acceleration feed-forward asked for on the ground, m/s^2: PX4's "high
# downwards acceleration to make sure there's no thrust" (100 m/s^2 down), which the
# controller's limits cut to its lowest thrust.
_NO_THRUST_ACC_M_S2 = -100.0
# A touchdown faster than this breaks a light landing gear: a crash, m/s (about the
# impact of a drop from 0.2 m; the default final descent touches down at 0.7 m/s).
MAX_TOUCHDOWN_SPEED_M_S = 2.0
# Tilt beyond which the attitude counts as lost, deg (the controller never asks for
# more than its tilt limit, 35 deg by default).
MAX_TILT_DEG = 80.0
_COS_MAX_TILT = math.cos(math.radians(MAX_TILT_DEG))
# Height above the landed position at which the vehicle counts as lifted off, m.
LIFTOFF_HEIGHT_M = 0.3
# The longest mission the sim flies, s of estimated mission time: an hour, twice the
# endurance of a small quadrotor's battery. Longer (targets hundreds of km apart) is
# refused before the flight (:func:`refusal`), not simulated for hours.
MAX_MISSION_TIME_S = 3600.0
# Slack on the ends of legs, dwells and the land confirmation, s (the clock is a sum of
# float timesteps).
_EPS_DONE_S = 1e-9
# A leg shorter than this horizontally keeps the heading, m.
_MIN_HEADING_LEG_M = 1e-6
# Mission events one tick can raise at most is a handful; the queue is drained after
# every tick that raised one.
EVENT_CAPACITY = 32


class MissionRefused(Exception):
    """A mission that cannot be flown, refused before the flight (one-line reason)."""


class Phase(enum.StrEnum):
    """Where the mission is (see the module docstring)."""

    PREFLIGHT = "preflight"
    TAKEOFF = "takeoff"
    LEG = "leg"
    DWELL = "dwell"
    DESCENT = "descent"
    FINAL = "final"
    LANDED = "landed"
    FAILSAFE = "failsafe"


class Status(enum.StrEnum):
    """How the mission ended (``RUNNING`` while it has not).

    COMPLETED: every target reached, landed. INCOMPLETE: landed, but a target was missed.
    CRASHED, DIVERGED, TIMEOUT: failures (see the module docstring). INTERRUPTED: the
    run was stopped (Ctrl-C, SIGTERM). FAILSAFE_LANDED: the position-loss failsafe
    abandoned the mission and the vehicle landed in place.
    """

    RUNNING = "running"
    COMPLETED = "completed"
    INCOMPLETE = "incomplete"
    CRASHED = "crashed"
    DIVERGED = "diverged"
    TIMEOUT = "timeout"
    INTERRUPTED = "interrupted"
    FAILSAFE_LANDED = "failsafe_landed"

    @property
    def succeeded(self) -> bool:
        return self is Status.COMPLETED


class EventKind(enum.StrEnum):
    """What a mission event reports."""

    ARMED = "armed"
    LIFTOFF = "liftoff"
    CRUISE_ALTITUDE = "cruise_altitude"
    REACHED = "reached"
    DWELL_DONE = "dwell_done"
    MISSED = "missed"
    HOME = "home"
    LANDING = "landing"
    TOUCHDOWN = "touchdown"
    GROUND_CONTACT = "ground_contact"
    LANDED = "landed"
    END = "end"
    # Noted from outside the mission (Mission.note), never queued by the machine.
    SENSOR = "sensor"
    FAULT = "fault"
    # Queued by the machine's position-loss failsafe.
    FAILSAFE = "failsafe"


# The enums' codes in the records: their index in declaration order.
PHASES, STATUSES, KINDS = tuple(Phase), tuple(Status), tuple(EventKind)
PREFLIGHT, TAKEOFF, LEG, DWELL, DESCENT, FINAL, LANDED = range(7)
RUNNING, COMPLETED, INCOMPLETE, CRASHED, DIVERGED, TIMEOUT, INTERRUPTED = range(7)
(EV_ARMED, EV_LIFTOFF, EV_CRUISE_ALTITUDE, EV_REACHED, EV_DWELL_DONE, EV_MISSED, EV_HOME, EV_LANDING, EV_TOUCHDOWN,
 EV_GROUND_CONTACT, EV_LANDED, EV_END) = range(12)
# Why an END event ended the mission (EVENT_DTYPE.reason), for its message.
(END_NOT_FINITE, END_TIME_LIMIT, END_TILT, END_DEVIATION, END_GROUND_CONTACT, END_HARD_TOUCHDOWN, END_LANDED,
 END_DISARMED_IN_AIR) = range(8)
# The position-loss failsafe's codes (appended: the ones above keep theirs).
FAILSAFE = PHASES.index(Phase.FAILSAFE)
FAILSAFE_LANDED = STATUSES.index(Status.FAILSAFE_LANDED)
EV_FAILSAFE = KINDS.index(EventKind.FAILSAFE)
END_FAILSAFE_LANDED = 8
# What tripped it (MISSION_DTYPE.fs_trigger, the FAILSAFE event's reason).
FS_EPH, FS_NO_AIDING = 0, 1
# PX4 invalidates a position that was valid when its eph exceeds this many times
# COM_POS_FS_EPH (commander, EstimatorChecks::checkPosVelValidity: the 2.5 hysteresis).
EPH_INVALIDATION_FACTOR = 2.5

# The MissionConfig fields the machine reads, copied into its record: m, s, m/s, m/s^2.
_CONFIG_FIELDS = ("preflight_settle_s", "acceptance_radius_m", "dwell_s", "reach_timeout_s", "max_deviation_m",
                  "speed_m_s", "accel_m_s2",
                  "climb_rate_m_s", "descent_rate_m_s", "land_speed_m_s", "land_z_vel_max_m_s",
                  "land_xy_vel_max_m_s", "land_trigger_time_s")
# The record's times of what has not happened yet, NaN until it has, s (and the touchdown's speed, m/s).
_NOT_YET = ("end_time_s", "aligned_s", "armed_s", "touchdown_s", "landed_s", "touchdown_speed_m_s", "reached_s",
            "arrived_s",
            "ground_contact_s", "contact_since_s", "maybe_since_s", "landed_since_s")

# The constant part of a mission and its state: one record (np.recarray of one element).
MISSION_DTYPE = np.dtype([
    *[(name, "f8") for name in _CONFIG_FIELDS],
    ("fixed_heading", "b1"),  # MissionConfig.heading_deg is set: the yaw never follows the legs
    ("time_limit_s", "f8"),
    ("landed_z_m", "f8"),  # height of the body origin when landed, ENU z, m
    ("top_enu_m", "f8", (3,)),  # the top of the climb over home (the take-off leg starts under it)
    ("land_point_enu_m", "f8", (3,)),  # where the vehicle lands (on the ground)
    ("descent_end_enu_m", "f8", (3,)),  # land_height_m above it: the final descent starts here
    ("planned_total_m", "f8"),
    ("period_s", "f8"),  # the navigator's tick period (the metrics' integration step), s
    ("air_density_kg_m3", "f8"),  # for the induced power
    ("disk_area_m2", "f8"),  # 0: no energy figure
    ("land_rot_max_rad_s", "f8"),  # the land detector's roll/pitch rate limit (LNDMC_ROT_MAX), rad/s
    ("land_thrust_contact_n", "f8"),  # its low thrust for ground contact, N
    ("land_thrust_maybe_n", "f8"),  # and for maybe landed, N
    # -- the machine --
    ("phase", "i8"),  # PHASES index
    ("status", "i8"),  # STATUSES index
    ("end_time_s", "f8"),  # NaN while running
    ("aligned_s", "f8"),  # the estimator aligned, NaN: not yet
    ("armed_s", "f8"),  # NaN: not yet
    ("touchdown_s", "f8"),  # the first TRUE ground contact while landing (scoring)
    ("landed_s", "f8"),  # the land detector's landed: disarmed
    ("touchdown_speed_m_s", "f8"),  # true sink rate at touchdown
    # -- the land detector (on the estimate and the thrust command) --
    ("ground_contact_s", "f8"),  # its first ground contact, NaN: none yet
    ("contact_since_s", "f8"),  # since when its ground-contact conditions hold, NaN: they do not
    ("maybe_since_s", "f8"),  # the maybe-landed ones
    ("landed_since_s", "f8"),  # maybe landed
    ("ground_contact", "b1"),  # the stages now
    ("maybe_landed", "b1"),
    ("reset_controller", "b1"),  # ground contact began: the flight resets the controller (then clears it)
    ("airborne", "b1"),
    ("k", "i8"),  # index into the targets of the current leg or dwell
    ("seg", "i8"),  # index into the segments of the piece flown
    ("leg", LEG_DTYPE),  # the current leg
    ("t0_s", "f8"),  # start of the leg, the dwell or the final descent
    ("reached_s", "f8"),  # NaN: the target of the leg not reached yet (by the estimate)
    ("arrived_s", "f8"),  # NaN: the leg's setpoint not arrived yet
    ("yaw_rad", "f8"),  # the heading asked for, rad, counter-clockwise from east
    ("final_z0_m", "f8"),  # height the final descent starts from
    ("has_guidance", "b1"),
    ("guidance", "f8", (3, 3)),  # the latest reference (rows REF_POS, REF_VEL, REF_ACC), ENU
    ("setpoint_shown_enu_m", "f8", (3,)),  # what the recording shows: NaN until the first guidance
    ("n_visits", "i8"),
    ("n_missed", "i8"),
    ("n_events", "i8"),  # events queued, not yet drained
    # -- the tick's grid --
    ("next_tick_s", "f8"),
    # -- metrics, at the tick rate from arming to the end --
    ("has_prev", "b1"),
    ("prev_enu_m", "f8", (3,)),  # the last armed tick's true position
    *[(name, "f8") for name in ("flown_m", "cross_track_m", "cross_track_max_m", "cross_track_sq_m2",
                                "nav_error_max_h_m", "nav_error_sq_m2", "energy_j")],
    ("tilt_cos_min", "f8"),  # cosine of the largest true tilt (body z against world up)
    ("alt_deficit_max_m", "f8"),  # largest height of the setpoint over the true position in the cruise, m
    ("alt_deficit_est_max_m", "f8"),  # over the estimated position (the control's part), m
    ("n_metric", "i8"),
    # -- the position-loss failsafe (_position_loss; sim.scenario.FailsafeConfig) --
    ("fs_eph_limit_m", "f8"),  # eph beyond which the position is lost: 2.5 x COM_POS_FS_EPH (inf: off), m
    ("fs_noaid_timeout_s", "f8"),  # EKF2_NOAID_TOUT, s
    ("fs_delay_s", "f8"),  # COM_POS_FS_DELAY, s
    ("fs_hold_s", "f8"),  # the altitude held this long before the descent, s
    ("pos_eph_m", "f8"),  # INPUT, written by the flight before each tick: the estimator's eph, m (0 on truth)
    ("pos_unaided_s", "f8"),  # INPUT: time since a GPS position or velocity was last fused, s (0 on truth)
    ("fs_eph_since_s", "f8"),  # since when eph is beyond its limit (NaN: it is not)
    ("fs_noaid_since_s", "f8"),  # since when the aiding has timed out (NaN: it has not)
    ("failsafe_s", "f8"),  # when the failsafe tripped, NaN: never
    ("fs_trigger", "i8"),  # FS_EPH or FS_NO_AIDING
    ("fs_value", "f8"),  # the tripping value then (m or s) ...
    ("fs_limit", "f8"),  # ... and its limit
    ("fs_phase", "i8"),  # the phase it abandoned
    ("fs_z_m", "f8"),  # the altitude held: the estimate's at the trip, m
], align=True)

# One target (waypoint) of the mission; the way back over home is a target without a name.
TARGET_DTYPE = np.dtype([
    ("pos_enu_m", "f8", (3,)),
    ("named", "b1"),
    ("visited", "b1"),  # dwell done
    ("missed", "b1"),
    ("reached_s", "f8"),  # when the estimate came within the acceptance radius, NaN: never
    ("miss_m", "f8"),  # TRUE closest approach, from the start of its leg to the end of its dwell (inf: not flown to)
], align=True)

# A straight piece of the planned path: start, end, its length and the length before it.
SEGMENT_DTYPE = np.dtype([
    ("start_enu_m", "f8", (3,)),
    ("end_enu_m", "f8", (3,)),
    ("offset_m", "f8"),
    ("length_m", "f8"),
], align=True)

# A queued event, turned into a MissionEvent (with its message) by Mission.
EVENT_DTYPE = np.dtype([
    ("time_s", "f8"),
    ("kind", "i8"),  # KINDS index
    ("target", "i8"),  # index into the targets, -1 for none
    ("value", "f8"),  # the number of the message (a distance, a speed)
    ("count", "i8"),  # REACHED: targets done, this one included
    ("status", "i8"),  # END: the status
    ("reason", "i8"),  # END: END_*
    ("phase", "i8"),  # the phase when it happened
], align=True)


@dataclass(frozen=True)
class MissionEvent:
    """Something that happened, at a simulated time.

    Attributes:
        time_s: simulated time, s.
        kind: what.
        message: one line for people.
        level: ``"info"``, ``"warn"`` or ``"error"``.
        target: the target's name, for target events.
    """

    time_s: float
    kind: EventKind
    message: str
    level: str = "info"
    target: str | None = None


@dataclass(frozen=True)
class Visit:
    """A target reached.

    Attributes:
        name: the target.
        t_s: when the estimate first came within the acceptance radius, s.
        miss_m: the closest the TRUE position came to its waypoint, from the start of its
            leg to the end of the dwell, m.
    """

    name: str
    t_s: float
    miss_m: float


@dataclass(frozen=True)
class FailsafeTrip:
    """The position-loss failsafe tripped (the summary's ``failsafe``).

    Attributes:
        trigger: ``"eph"`` (the horizontal position's standard deviation) or
            ``"no_aiding"`` (time without a GPS position or velocity fused).
        time_s: when it tripped, s.
        value: the tripping value then (m for eph, s for no aiding) ...
        limit: ... and its limit (2.5 x ``COM_POS_FS_EPH``; ``EKF2_NOAID_TOUT``).
        unit: ``"m"`` or ``"s"``.
        px4: the PX4 parameter of the limit.
        phase: the phase abandoned.
    """

    trigger: str
    time_s: float
    value: float
    limit: float
    unit: str
    px4: str
    phase: Phase

    def to_json(self) -> dict:
        return {"trigger": self.trigger, "t_s": self.time_s, "value": self.value, "limit": self.limit,
                "unit": self.unit, "px4": self.px4, "phase": str(self.phase)}


# -- the one implementation (numba; plain Python with NUMBA_DISABLE_JIT=1) ----------------


@_kernel
def distance(px, py, pz, b):
    """Distance from ``(px, py, pz)`` to the point ``b`` (3,), m."""
    dx, dy, dz = px - b[0], py - b[1], pz - b[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@_kernel
def distance_to_segment(px, py, pz, a, b):
    """Distance from ``(px, py, pz)`` to the segment ``[a, b]`` (3,), m."""
    ax, ay, az = a[0], a[1], a[2]
    abx, aby, abz = b[0] - ax, b[1] - ay, b[2] - az
    denom = abx * abx + aby * aby + abz * abz
    u = 0.0
    if denom != 0.0:
        u = py_min(py_max(((px - ax) * abx + (py - ay) * aby + (pz - az) * abz) / denom, 0.0), 1.0)
    dx, dy, dz = px - (ax + u * abx), py - (ay + u * aby), pz - (az + u * abz)
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@_kernel
def is_armed(m):
    """Whether the motors run (``m``: a mission record)."""
    return m.status == RUNNING and m.phase != PREFLIGHT and m.phase != LANDED


@_kernel
def _event(m, events, time_s, kind, target, value):
    n = m.n_events
    if n >= events.shape[0]:
        raise RuntimeError("mission event queue full: drain it after every tick")
    e = events[n]
    e.time_s, e.kind, e.target, e.value = time_s, kind, target, value
    e.count, e.status, e.reason, e.phase = 0, m.status, 0, m.phase
    m.n_events = n + 1
    return e


@_kernel
def end_mission(m, events, time_s, status, reason, value):
    """End the mission with ``status`` (an END event with its reason and number)."""
    m.status, m.end_time_s = status, time_s
    e = _event(m, events, time_s, EV_END, -1, value)
    e.reason = reason
    m.has_guidance = False


@_kernel
def _leg_done(m, time_s):
    return time_s - m.t0_s >= m.leg.duration_s - _EPS_DONE_S


@_kernel
def _start_leg(m, phase, time_s, segment):
    """The current leg (already planned into ``m.leg``) starts now."""
    m.phase, m.t0_s, m.seg = phase, time_s, segment
    leg = m.leg
    dx, dy = leg.end_enu_m[0] - leg.start_enu_m[0], leg.end_enu_m[1] - leg.start_enu_m[1]
    if not m.fixed_heading and hypot2(dx, dy) > _MIN_HEADING_LEG_M:
        m.yaw_rad = math.atan2(dy, dx)


@_kernel
def _next_leg(m, targets, segments, events, time_s):
    """Start the leg to the next target, the way home, or the descent. True if a leg to a
    target started (it may be reached at once: the caller flies it)."""
    end = m.leg.end_enu_m
    sx, sy, sz = end[0], end[1], end[2]
    start = np.array([sx, sy, sz])
    m.k += 1
    m.reached_s, m.arrived_s = math.nan, math.nan
    if m.k < targets.shape[0]:
        leg_init(m.leg, start, targets[m.k].pos_enu_m, m.speed_m_s, m.accel_m_s2)
        _start_leg(m, LEG, time_s, m.k + 1)
        return True
    leg_init(m.leg, start, m.descent_end_enu_m, m.descent_rate_m_s, m.accel_m_s2)
    _start_leg(m, DESCENT, time_s, segments.shape[0] - 1)
    _event(m, events, time_s, EV_LANDING, -1, 0.0)
    return False


@_kernel
def _fly_leg(m, targets, events, time_s, px, py, pz, est):
    """The leg to target ``m.k``: reached (by the estimate ``est``), arrived, missed; the
    true closest approach (``px, py, pz``). True when the next leg is due."""
    k = m.k
    target = targets[k]
    target.miss_m = py_min(target.miss_m, distance(px, py, pz, target.pos_enu_m))
    est_pos = est[0].pos_enu_m
    d = distance(est_pos[0], est_pos[1], est_pos[2], target.pos_enu_m)
    if math.isnan(m.reached_s) and d <= m.acceptance_radius_m:
        m.reached_s = time_s
        target.reached_s = time_s
        if not target.named:
            _event(m, events, time_s, EV_HOME, -1, d)
        else:
            e = _event(m, events, time_s, EV_REACHED, k, d)
            e.count = m.n_visits + m.n_missed + 1
    if not _leg_done(m, time_s):
        return False
    if math.isnan(m.arrived_s):
        m.arrived_s = time_s
    if not math.isnan(m.reached_s):
        if not target.named:
            return True
        m.phase, m.t0_s = DWELL, time_s
    elif time_s - m.arrived_s >= m.reach_timeout_s:
        if target.named:
            target.missed = True
            m.n_missed += 1
        _event(m, events, time_s, EV_MISSED, k if target.named else -1, d)
        return True
    return False


@_kernel
def _advance(m, targets, segments, events, time_s, px, py, pz, est):
    """The next leg, and every leg after it that is over at once (zero-length legs)."""
    while _next_leg(m, targets, segments, events, time_s) and _fly_leg(m, targets, events, time_s, px, py, pz, est):
        pass


@_kernel
def _held(since_s, condition, time_s, hold_s):
    """A hysteresis timer (PX4's ``systemlib::Hysteresis`` from false to true): the start of
    the current run of ``condition`` (NaN while it is false) and whether it has held
    ``hold_s``; it drops at once when the condition does."""
    if not condition:
        return math.nan, False
    if math.isnan(since_s):
        since_s = time_s
    return since_s, time_s - since_s >= hold_s - _EPS_DONE_S


@_kernel
def land_detector(m, time_s, est, thrust_n):
    """PX4's multicopter land detector, one tick (see the module docstring): the stages
    ground contact and maybe landed into ``m``, on the estimate ``est`` (its ``est`` record)
    and the collective thrust command ``thrust_n``, N. Runs while landing (the setpoint
    descends, PX4's ``in_descend``). Returns whether the vehicle is landed."""
    hold = m.land_trigger_time_s / 3.0
    widen = MAYBE_LANDED_WIDENING if m.maybe_landed else 1.0
    e = est[0]
    vz = e.vel_enu_m_s[2]
    v_xy = hypot2(e.vel_enu_m_s[0], e.vel_enu_m_s[1])
    w_xy = hypot2(e.omega_body_rad_s[0], e.omega_body_rad_s[1])
    contact = (abs(vz) <= m.land_z_vel_max_m_s * widen and v_xy <= m.land_xy_vel_max_m_s
               and thrust_n <= m.land_thrust_contact_n)
    was = m.ground_contact
    m.contact_since_s, m.ground_contact = _held(m.contact_since_s, contact, time_s, hold)
    if m.ground_contact and not was:
        m.reset_controller = True
    maybe = m.ground_contact and thrust_n <= m.land_thrust_maybe_n and w_xy <= m.land_rot_max_rad_s * widen
    m.maybe_since_s, m.maybe_landed = _held(m.maybe_since_s, maybe, time_s, hold)
    m.landed_since_s, landed = _held(m.landed_since_s, m.maybe_landed, time_s, hold)
    return landed


@_kernel
def _touchdown(m, events, time_s, vel_up_m_s):
    """The first TRUE ground contact while landing: scored (its sink rate), never sequenced on."""
    m.touchdown_s = time_s
    m.touchdown_speed_m_s = -vel_up_m_s
    _event(m, events, time_s, EV_TOUCHDOWN, -1, -vel_up_m_s)
    if -vel_up_m_s > MAX_TOUCHDOWN_SPEED_M_S:
        end_mission(m, events, time_s, CRASHED, END_HARD_TOUCHDOWN, -vel_up_m_s)


@_kernel
def _final(m, time_s, z0_m):
    """The final descent begins now, from the height ``z0_m``."""
    m.phase = FINAL
    m.t0_s = time_s
    m.final_z0_m = z0_m


@_kernel
def _land(m, events, time_s, pz, in_contact):
    """The land detector says landed: disarm. A disarm without TRUE ground contact is a crash."""
    m.phase = LANDED
    m.landed_s = time_s
    _event(m, events, time_s, EV_LANDED, -1, 0.0)
    if not in_contact:
        end_mission(m, events, time_s, CRASHED, END_DISARMED_IN_AIR, pz - m.landed_z_m)
        return
    if not math.isnan(m.failsafe_s):  # landed by the position-loss failsafe
        end_mission(m, events, time_s, FAILSAFE_LANDED, END_FAILSAFE_LANDED, 0.0)
        return
    end_mission(m, events, time_s, INCOMPLETE if m.n_missed > 0 else COMPLETED, END_LANDED, 0.0)


@_kernel
def _position_loss(m, events, time_s, est):
    """The position-loss failsafe's test, one tick (TAKEOFF, LEG, DWELL): on the estimator's
    figures the flight wrote into ``m`` (``pos_eph_m``, ``pos_unaided_s``), each condition
    held for ``fs_delay_s``; once tripped, the FAILSAFE phase from now, the altitude of the
    estimate ``est`` held and its heading kept, and a FAILSAFE event. True if it tripped."""
    m.fs_eph_since_s, eph_lost = _held(m.fs_eph_since_s, m.pos_eph_m > m.fs_eph_limit_m, time_s, m.fs_delay_s)
    m.fs_noaid_since_s, unaided = _held(m.fs_noaid_since_s, m.pos_unaided_s > m.fs_noaid_timeout_s, time_s,
                                        m.fs_delay_s)
    if not (eph_lost or unaided):
        return False
    if unaided:
        m.fs_trigger, m.fs_value, m.fs_limit = FS_NO_AIDING, m.pos_unaided_s, m.fs_noaid_timeout_s
    else:
        m.fs_trigger, m.fs_value, m.fs_limit = FS_EPH, m.pos_eph_m, m.fs_eph_limit_m
    m.failsafe_s, m.fs_phase = time_s, m.phase
    e = est[0]
    m.fs_z_m = e.pos_enu_m[2]
    q = e.quat_wxyz
    m.yaw_rad = quat_yaw(q[0], q[1], q[2], q[3])  # keep the heading (PX4's Descend)
    m.phase, m.t0_s = FAILSAFE, time_s
    ev = _event(m, events, time_s, EV_FAILSAFE, -1, m.fs_value)
    ev.reason = m.fs_trigger
    return True


@_kernel
def _failsafe_guidance(m, time_s, est, g):
    """FAILSAFE's reference into ``g``: horizontally the estimate itself with no velocity (the
    controller holds the estimated velocity at zero); vertically the altitude held for
    ``fs_hold_s``, then a descent at ``land_speed_m_s`` through the ground until the land
    detector says landed; with ground contact, as in FINAL, no corrections and the lowest
    thrust."""
    e = est[0]
    reference_hold(g, e.pos_enu_m)
    g[REF_POS, 2] = m.fs_z_m
    sink_s = time_s - m.t0_s - m.fs_hold_s
    if sink_s > 0.0:
        v = m.land_speed_m_s
        g[REF_POS, 2] = m.fs_z_m - v * sink_s
        g[REF_VEL, 2] = -v
    if m.ground_contact:
        for i in range(2):
            g[REF_VEL, i] = e.vel_enu_m_s[i]
        g[REF_ACC, 2] = _NO_THRUST_ACC_M_S2


@_kernel
def _guidance(m, time_s, est):
    """The reference of the current (armed) phase into ``m.guidance``."""
    phase = m.phase
    g = m.guidance
    if phase == TAKEOFF or phase == LEG or phase == DESCENT:
        if _leg_done(m, time_s):
            reference_hold(g, m.leg.end_enu_m)
        else:
            leg_sample(m.leg, time_s - m.t0_s, g)
    elif phase == DWELL:
        reference_hold(g, m.leg.end_enu_m)
    elif phase == FAILSAFE:
        _failsafe_guidance(m, time_s, est, g)
    else:
        # FINAL: sink at the land speed, with its velocity as feed-forward, through the
        # ground until the land detector says landed; horizontally, once it has ground
        # contact, where the vehicle believes it is (no horizontal thrust on the ground).
        v = m.land_speed_m_s
        reference_hold(g, m.land_point_enu_m)
        g[REF_POS, 2] = m.final_z0_m - v * (time_s - m.t0_s)
        g[REF_VEL, 2] = -v
        if m.ground_contact:
            # PX4's "flying but ground contact": no corrections (the reference is the
            # estimate itself, the integrators reset) and the lowest thrust.
            for i in range(2):
                g[REF_POS, i], g[REF_VEL, i] = est[0].pos_enu_m[i], est[0].vel_enu_m_s[i]
            g[REF_ACC, 2] = _NO_THRUST_ACC_M_S2
    m.has_guidance = True


@_kernel
def mission_update(mission, targets, segments, events, time_s, px, py, pz, vel_up_m_s, tilt_cos, est, thrust_n,
                   in_contact, aligned):
    """Advance the mission one tick (the machine of :func:`navigator_tick`): sequenced on
    the estimate, scored and failed on the truth.

    Args:
        mission: the mission record (one element of :data:`MISSION_DTYPE`).
        targets, segments, events: its targets, segments and event queue.
        time_s: simulated time, s.
        px, py, pz: the TRUE position of the body origin, ENU, m.
        vel_up_m_s: true vertical velocity, m/s.
        tilt_cos: cosine of the true tilt (body z against world up).
        est: the estimated state, its ``est`` record (``controllers.cascade``).
        thrust_n: the collective thrust command, N (the land detector's).
        in_contact: whether the vehicle TRULY touches the ground (MuJoCo's contacts).
        aligned: whether the estimator can be flown on.

    Returns:
        Whether there is guidance (``mission.guidance``); False for motors off.
    """
    m = mission[0]
    if m.status != RUNNING:
        return False
    if not (math.isfinite(px + py + pz) and math.isfinite(vel_up_m_s) and math.isfinite(tilt_cos)):
        end_mission(m, events, time_s, DIVERGED, END_NOT_FINITE, 0.0)
        return False
    if time_s > m.time_limit_s:
        end_mission(m, events, time_s, TIMEOUT, END_TIME_LIMIT, 0.0)
        return False
    if is_armed(m):
        if tilt_cos < _COS_MAX_TILT:
            end_mission(m, events, time_s, DIVERGED, END_TILT, 0.0)
            return False
        if m.has_guidance:
            # In FAILSAFE only the height has a setpoint (the horizontal one is the estimate).
            dev = abs(pz - m.guidance[REF_POS, 2]) if m.phase == FAILSAFE else distance(px, py, pz, m.guidance[REF_POS])
            if dev > m.max_deviation_m:
                end_mission(m, events, time_s, DIVERGED, END_DEVIATION, dev)
                return False
        if in_contact and m.airborne and m.phase != DESCENT and m.phase != FINAL and m.phase != FAILSAFE:
            end_mission(m, events, time_s, CRASHED, END_GROUND_CONTACT, 0.0)
            return False
        if m.phase == TAKEOFF or m.phase == LEG or m.phase == DWELL:
            _position_loss(m, events, time_s, est)

    phase = m.phase
    if phase == PREFLIGHT:
        if aligned and math.isnan(m.aligned_s):
            m.aligned_s = time_s
        if aligned and time_s - m.aligned_s >= m.preflight_settle_s - _EPS_DONE_S:
            m.armed_s = time_s
            _event(m, events, time_s, EV_ARMED, -1, 0.0)
            # Straight up from where the vehicle believes it is to the cruise altitude (the
            # first leg starts from there).
            est_pos = est[0].pos_enu_m
            top = np.array([est_pos[0], est_pos[1], m.top_enu_m[2]])
            leg_init(m.leg, np.array([est_pos[0], est_pos[1], est_pos[2]]), top, m.climb_rate_m_s, m.accel_m_s2)
            _start_leg(m, TAKEOFF, time_s, 0)
    elif phase == TAKEOFF:
        if not m.airborne and not in_contact and pz > m.landed_z_m + LIFTOFF_HEIGHT_M:
            m.airborne = True
            _event(m, events, time_s, EV_LIFTOFF, -1, 0.0)
        est_pos = est[0].pos_enu_m
        d_top = distance(est_pos[0], est_pos[1], est_pos[2], m.leg.end_enu_m)
        if _leg_done(m, time_s) and d_top <= m.acceptance_radius_m:
            _event(m, events, time_s, EV_CRUISE_ALTITUDE, -1, 0.0)
            _advance(m, targets, segments, events, time_s, px, py, pz, est)
    elif phase == LEG:
        if _fly_leg(m, targets, events, time_s, px, py, pz, est):
            _advance(m, targets, segments, events, time_s, px, py, pz, est)
    elif phase == DWELL:
        target = targets[m.k]
        target.miss_m = py_min(target.miss_m, distance(px, py, pz, target.pos_enu_m))
        if time_s - m.t0_s >= m.dwell_s - _EPS_DONE_S:
            target.visited = True
            m.n_visits += 1
            _event(m, events, time_s, EV_DWELL_DONE, m.k, target.miss_m)
            _advance(m, targets, segments, events, time_s, px, py, pz, est)
    if m.phase == DESCENT or m.phase == FINAL or m.phase == FAILSAFE:
        if in_contact and math.isnan(m.touchdown_s):
            _touchdown(m, events, time_s, vel_up_m_s)
            if m.status != RUNNING:
                return False
        landed = land_detector(m, time_s, est, thrust_n)
        if m.ground_contact and math.isnan(m.ground_contact_s):
            m.ground_contact_s = time_s
            _event(m, events, time_s, EV_GROUND_CONTACT, -1, -est[0].vel_enu_m_s[2])
        if m.phase == DESCENT and m.ground_contact:
            # The ground met on the way down (the estimated height was high): the final
            # descent from the setpoint's height now.
            _final(m, time_s, m.guidance[REF_POS, 2] if m.has_guidance else m.leg.end_enu_m[2])
        elif m.phase == DESCENT and _leg_done(m, time_s):
            _final(m, time_s, m.leg.end_enu_m[2])
        if landed:
            _land(m, events, time_s, pz, in_contact)
            m.has_guidance = False
            return False
    if not is_armed(m):
        m.has_guidance = False
        return False
    _guidance(m, time_s, est)
    return True


@_kernel
def planned_so_far_m(mission, segments):
    """Length of the planned path behind the setpoint, m (climb, cruise, descent)."""
    m = mission[0]
    if m.phase == LANDED:
        return m.planned_total_m
    if m.phase == PREFLIGHT or not m.has_guidance:
        return 0.0
    s = segments[m.seg]
    g = m.guidance[REF_POS]
    return s.offset_m + py_min(distance(g[0], g[1], g[2], s.start_enu_m), s.length_m)


@_kernel
def tick_due(mission, time_s, due_tolerance):
    """Whether the navigator's tick is due at ``time_s`` (within ``due_tolerance`` periods)."""
    m = mission[0]
    return time_s >= m.next_tick_s - due_tolerance * m.period_s


@_kernel
def navigator_tick(mission, targets, segments, events, time_s, qpos, qvel, est, thrust_n, thrust_cmd_n, in_contact,
                   aligned, setpoint):
    """The navigator's tick: its grid, the mission (:func:`mission_update`: sequenced on the
    estimate, scored on the TRUE state ``qpos``, ``qvel``: MuJoCo's free joint, ENU
    position and w x y z attitude, velocity), the metrics, and the controller's setpoint.

    Args:
        est: the estimated state, its ``est`` record (``controllers.cascade``).
        thrust_n: the rotors' thrusts, N (the induced power).
        thrust_cmd_n: the rotors' thrust commands, N (the land detector's collective).
        setpoint: the controller's setpoint, its ``sp`` record (``controllers.cascade``): written when
            the mission guides.

    Returns:
        Whether the mission guides (the setpoint was written).
    """
    m = mission[0]
    # The grid; restarted from now if ticks were skipped.
    nxt = m.next_tick_s + m.period_s
    m.next_tick_s = nxt if nxt > time_s else time_s + m.period_s
    px, py, pz = qpos[0], qpos[1], qpos[2]
    tilt_cos = rotation_rows(qpos[3], qpos[4], qpos[5], qpos[6])[8]  # R22: body z against world up
    prev = m.prev_enu_m
    if m.has_prev:  # the way from the last armed tick
        m.flown_m += distance(px, py, pz, prev)
        prev[0], prev[1], prev[2] = px, py, pz
    collective = 0.0
    for i in range(thrust_cmd_n.shape[0]):
        collective += thrust_cmd_n[i]
    guided = mission_update(mission, targets, segments, events, time_s, px, py, pz, qvel[2], tilt_cos, est,
                            collective, in_contact, aligned)
    if is_armed(m):
        if not m.has_prev:
            prev[0], prev[1], prev[2], m.has_prev = px, py, pz, True
        s = segments[m.seg]
        ct = distance_to_segment(px, py, pz, s.start_enu_m, s.end_enu_m)
        m.cross_track_m = ct
        m.cross_track_max_m = py_max(m.cross_track_max_m, ct)
        m.cross_track_sq_m2 += ct * ct
        est_pos = est[0].pos_enu_m
        nav_h = hypot2(est_pos[0] - px, est_pos[1] - py)
        m.nav_error_max_h_m = py_max(m.nav_error_max_h_m, nav_h)
        m.nav_error_sq_m2 += nav_h * nav_h
        if m.disk_area_m2 > 0.0:
            m.energy_j += induced_power_sum(thrust_n, m.air_density_kg_m3, m.disk_area_m2) * m.period_s
        m.tilt_cos_min = py_min(m.tilt_cos_min, tilt_cos)
        if guided and (m.phase == LEG or m.phase == DWELL):  # the cruise
            m.alt_deficit_max_m = py_max(m.alt_deficit_max_m, m.guidance[REF_POS, 2] - pz)
            m.alt_deficit_est_max_m = py_max(m.alt_deficit_est_max_m, m.guidance[REF_POS, 2] - est_pos[2])
        m.n_metric += 1
    if guided:
        g = m.guidance
        sp = setpoint[0]
        for i in range(3):
            sp.pos_enu_m[i] = g[REF_POS, i]
            sp.vel_ff_enu_m_s[i] = g[REF_VEL, i]
            sp.acc_ff_enu_m_s2[i] = g[REF_ACC, i]
            m.setpoint_shown_enu_m[i] = g[REF_POS, i]
        sp.yaw_rad = m.yaw_rad
    return guided


# -- the readable API ----------------------------------------------------------------------


def _interpreted(function):
    """A compiled function's Python source (itself with NUMBA_DISABLE_JIT=1)."""
    return getattr(function, "py_func", function)


def _record(dtype: np.dtype, n: int | None = None) -> np.recarray:
    """A zeroed record array: ``n`` elements, or one for ``None``."""
    return np.zeros(1 if n is None else n, dtype).view(np.recarray)


class Mission:
    """The mission's records (:attr:`record`, :attr:`targets`, :attr:`segments`, the event queue
    :attr:`queue`), which the flight advances with :func:`navigator_tick`, and what Python reads
    of them: the events with their messages (:meth:`drain`), the figures of the summary.

    Args:
        plan: what to fly.
        config: how.
        landed_height_m: height of the body origin above the ground when landed, m.
        time_limit_s: simulated-time limit, s; None for ``config.time_limit_s`` or, if
            that is None too, 1.5 x :attr:`estimated_duration_s` + 60 s.
        align_time_s: expected duration of the preflight alignment, s (for the estimate).
        period_s: the navigator's tick period, s (the metrics' step); by default PX4's
            position-control rate, 50 Hz, as ``controllers/gains.yaml``'s.
        air_density_kg_m3: for the induced power of the energy figure, kg/m^3 (by default
            the ISA sea-level density).
        disk_area_m2: one rotor's disk area, m^2 (``sim.plant.energy.rotor_disk_area_m2``
            of the model); None: no energy figure.
        thrust_range_n: the controller's lowest collective thrust command and the hover
            thrust, N (PX4's ``MPC_THR_MIN`` and ``MPC_THR_HOVER``): the land detector's
            low-thrust tests lie between them.
        failsafe: the position-loss failsafe's limits (PX4's defaults when None).
    """

    def __init__(
        self,
        plan: FlightPlan,
        config: MissionConfig,
        landed_height_m: float,
        *,
        time_limit_s: float | None = None,
        align_time_s: float = 1.0,
        period_s: float = 1.0 / 50.0,
        air_density_kg_m3: float = 1.225,
        disk_area_m2: float | None = None,
        thrust_range_n: tuple[float, float],
        failsafe: FailsafeConfig | None = None,
    ) -> None:
        self.plan, self.config = plan, config
        c = config
        home = plan.home_enu_m
        landed_z = float(home[2] + landed_height_m)
        ground = np.array([home[0], home[1], landed_z])
        # The top of the climb, the targets in order, then (with return_home) the way back over home.
        cruise = plan.cruise_path_enu_m
        top, points = cruise[0], cruise[1:]
        self._names: list[str | None] = list(plan.names) + ([None] if plan.return_home else [])
        self.targets = tg = _record(TARGET_DTYPE, len(points))
        tg.pos_enu_m, tg.named = points, [name is not None for name in self._names]
        tg.reached_s, tg.miss_m = math.nan, math.inf
        last = cruise[-1]
        land_point = np.array([last[0], last[1], landed_z])
        descent_end = land_point + np.array([0.0, 0.0, c.land_height_m])
        # Planned path pieces (cross-track and planned-so-far): climb, legs, descent.
        ends = np.array([ground, top, *points, land_point])
        self.segments = sg = _record(SEGMENT_DTYPE, len(ends) - 1)
        sg.start_enu_m, sg.end_enu_m = ends[:-1], ends[1:]
        sg.length_m = [distance(*b, a) for a, b in zip(ends[:-1], ends[1:])]
        totals = np.cumsum(sg.length_m)  # sequential: the sums of the pieces so far, m
        sg.offset_m[1:] = totals[:-1]
        self.planned_total_m = float(totals[-1])

        self.record = r = _record(MISSION_DTYPE)
        self._m = m = r[0]  # a view of the one element
        for name in _CONFIG_FIELDS:
            m[name] = getattr(c, name)
        for name in _NOT_YET:
            m[name] = math.nan
        m.fixed_heading = c.heading_deg is not None
        m.yaw_rad = 0.0 if c.heading_deg is None else math.radians(c.heading_deg)
        m.landed_z_m, m.top_enu_m, m.land_point_enu_m, m.descent_end_enu_m = landed_z, top, land_point, descent_end
        m.planned_total_m, m.period_s, m.air_density_kg_m3 = self.planned_total_m, period_s, air_density_kg_m3
        m.disk_area_m2 = 0.0 if disk_area_m2 is None else disk_area_m2
        low, hover = thrust_range_n
        if not 0.0 <= low < hover:
            raise ValueError(f"thrust_range_n: expected 0 <= lowest < hover thrust, got {thrust_range_n}")
        m.land_rot_max_rad_s = math.radians(c.land_rot_max_deg_s)
        m.land_thrust_contact_n = low + GROUND_CONTACT_THRUST_FRACTION * (hover - low)
        m.land_thrust_maybe_n = low + MAYBE_LANDED_THRUST_FRACTION * (hover - low)
        m.phase, m.status, m.k = PREFLIGHT, RUNNING, -1
        m.tilt_cos_min = 1.0
        m.setpoint_shown_enu_m = math.nan
        self.queue = _record(EVENT_DTYPE, EVENT_CAPACITY)
        # The position-loss failsafe: its limits; the estimator's figures trusted until the flight writes them.
        self.failsafe_config = fs = failsafe if failsafe is not None else FailsafeConfig()
        m.fs_eph_limit_m = EPH_INVALIDATION_FACTOR * fs.pos_fs_eph_m if fs.pos_fs_eph_m > 0.0 else math.inf
        m.fs_noaid_timeout_s, m.fs_delay_s, m.fs_hold_s = fs.noaid_timeout_s, fs.delay_s, fs.hold_s
        m.pos_eph_m = m.pos_unaided_s = 0.0
        m.fs_eph_since_s = m.fs_noaid_since_s = m.failsafe_s = m.fs_value = m.fs_limit = m.fs_z_m = math.nan
        m.fs_trigger, m.fs_phase = -1, -1

        # The estimated mission time, s: the alignment and the settling, the legs as planned (each one's speed limit,
        # the acceleration limit), the dwells, the final descent and the land detector's trigger time.
        legs = [(ground, top, m.climb_rate_m_s, 0.0)]
        legs += [(a, b, m.speed_m_s, c.dwell_s if name is not None else 0.0)
                 for a, b, name in zip([top, *points], points, self._names)]
        legs.append((last, descent_end, m.descent_rate_m_s, 0.0))
        leg, t = _record(LEG_DTYPE)[0], align_time_s + c.preflight_settle_s
        for a, b, speed, dwell_s in legs:
            leg_init(leg, a, b, speed, m.accel_m_s2)
            t += float(leg.duration_s)
            t += dwell_s
        self.estimated_duration_s = t + c.land_height_m / c.land_speed_m_s + c.land_trigger_time_s
        if time_limit_s is None:
            time_limit_s = c.time_limit_s if c.time_limit_s is not None else 1.5 * self.estimated_duration_s + 60.0
        self.time_limit_s = m.time_limit_s = float(time_limit_s)
        self.message = ""
        self.events: list[MissionEvent] = []

    # -- what the flight reads -------------------------------------------------------

    @property
    def phase(self) -> Phase:
        return PHASES[self._m.phase]

    @property
    def status(self) -> Status:
        return STATUSES[self._m.status]

    @property
    def finished(self) -> bool:
        return self._m.status != RUNNING

    # The flight asks these at every step it handles: the same functions, run by the
    # interpreter (a compiled call would cost more in its dispatch than their arithmetic).

    @property
    def armed(self) -> bool:
        """Whether the motors run."""
        return bool(_interpreted(is_armed)(self._m))

    @property
    def visits(self) -> list[Visit]:
        """The targets whose dwell is done, in visiting order."""
        return [Visit(name, float(t.reached_s), float(t.miss_m)) for name, t in zip(self._names, self.targets)
                if t.visited]

    @property
    def missed(self) -> list[str]:
        """The targets given up (the estimate never came within the radius), in visiting order."""
        return [name for name, t in zip(self._names, self.targets) if t.missed]

    @property
    def true_misses(self) -> list[tuple[str, float]]:
        """Each target flown to (named, in visiting order) and its TRUE closest approach, m."""
        return [(name, float(t.miss_m)) for name, t in zip(self._names, self.targets)
                if name is not None and math.isfinite(t.miss_m)]

    @property
    def targets_within(self) -> int:
        """Distinct targets whose TRUE closest approach was within the acceptance radius."""
        return len({name for name, miss in self.true_misses if miss <= self.config.acceptance_radius_m})

    @property
    def failsafe(self) -> FailsafeTrip | None:
        """The position-loss failsafe's trip, or None (it did not trip)."""
        m = self._m
        if math.isnan(m.failsafe_s):
            return None
        eph = m.fs_trigger == FS_EPH
        return FailsafeTrip("eph" if eph else "no_aiding", float(m.failsafe_s), float(m.fs_value), float(m.fs_limit),
                            "m" if eph else "s", "COM_POS_FS_EPH" if eph else "EKF2_NOAID_TOUT", PHASES[m.fs_phase])

    @property
    def max_tilt_deg(self) -> float:
        """The largest true tilt while armed, at the navigator's ticks, deg."""
        return math.degrees(math.acos(min(1.0, max(-1.0, float(self._m.tilt_cos_min)))))

    @property
    def max_altitude_deficit_m(self) -> float:
        """The most the true height fell below the setpoint's in the cruise (legs and
        dwells), at the navigator's ticks, m (0: never below)."""
        return float(self._m.alt_deficit_max_m)

    @property
    def max_altitude_deficit_est_m(self) -> float:
        """The same below the setpoint by the ESTIMATE: the control's part of it (the rest is
        the estimate's vertical error), m."""
        return float(self._m.alt_deficit_est_max_m)

    @property
    def touchdown_speed_m_s(self) -> float | None:
        """Sink rate at the first touchdown, m/s, or None (no touchdown)."""
        speed = float(self._m.touchdown_speed_m_s)
        return None if math.isnan(speed) else speed

    @property
    def mission_time_s(self) -> float:
        """From arming (take-off) to the end (landing confirmed or failure) or now, s; 0 before arming."""
        armed, end = float(self._m.armed_s), float(self._m.end_time_s)
        return 0.0 if math.isnan(armed) else (armed if math.isnan(end) else end) - armed

    @property
    def climb_m(self) -> float:
        """Planned climb of the body origin, landed height to cruise altitude, m."""
        return float(self.segments[0].length_m)

    @property
    def descent_m(self) -> float:
        """Planned descent of the body origin, cruise altitude to landed height, m."""
        return float(self.segments[-1].length_m)

    def planned_so_far_m(self) -> float:
        """Length of the planned path behind the setpoint, m (climb, cruise, descent)."""
        return float(planned_so_far_m(self.record, self.segments))

    # -- the events ------------------------------------------------------------------

    def interrupt(self, time_s: float, reason: str) -> None:
        """End the mission now because the run was stopped."""
        self._end_outside(time_s, INTERRUPTED, reason)

    def diverge(self, time_s: float, reason: str) -> None:
        """End the mission as diverged (the caller found the state unusable)."""
        self._end_outside(time_s, DIVERGED, reason)

    def note(self, time_s: float, kind: EventKind, message: str, level: str = "info") -> None:
        """Add an event from outside the mission (a sensor's, for instance)."""
        self.drain()
        self.events.append(MissionEvent(time_s, kind, message, level))

    def drain(self) -> None:
        """Turn the queued events into :attr:`events`, with their messages."""
        m = self._m
        for e in self.queue[:m.n_events]:
            self.events.append(self._describe(e))
        m.n_events = 0

    def _end_outside(self, time_s: float, status: int, reason: str) -> None:
        if self.finished:
            return
        self.drain()
        m = self._m
        m.status, m.end_time_s, m.has_guidance = status, time_s, False
        self.events.append(self._ended(time_s, STATUSES[status], reason))

    def _ended(self, time_s: float, status: Status, message: str) -> MissionEvent:
        self.message = message
        level = "info" if status.succeeded else ("warn" if status in (Status.INCOMPLETE, Status.FAILSAFE_LANDED)
                                                 else "error")
        return MissionEvent(time_s, EventKind.END, f"{status}: {message}", level)

    def _describe(self, e) -> MissionEvent:
        """The :class:`MissionEvent` of a queued event (an :data:`EVENT_DTYPE` record)."""
        kind, t, value = KINDS[e.kind], float(e.time_s), float(e.value)
        name = self._names[e.target] if e.target >= 0 else None
        if kind is EventKind.END:
            return self._ended(t, STATUSES[e.status], self._end_message(e))
        text = {
            EventKind.ARMED: "armed: take-off",
            EventKind.LIFTOFF: "lift-off",
            EventKind.CRUISE_ALTITUDE: f"cruise altitude {self.plan.cruise_altitude_m:g} m",
            EventKind.HOME: "over home",
            EventKind.REACHED: f"reached {name} ({e.count}/{len(self.plan.names)}), {value:.2f} m by the estimate",
            EventKind.DWELL_DONE: f"{name}: dwell done, true closest approach {value:.2f} m",
            EventKind.MISSED: (f"missed {name or 'home'}: the estimate {value:.2f} m away after "
                               f"{self.config.reach_timeout_s:g} s"),
            EventKind.LANDING: "landing",
            EventKind.TOUCHDOWN: f"touchdown at {value:.2f} m/s (true contact)",
            EventKind.GROUND_CONTACT: f"land detector: ground contact (estimated sink rate {value:.2f} m/s)",
            EventKind.LANDED: "land detector: landed, motors off",
        }[kind] if kind is not EventKind.FAILSAFE else self._failsafe_message()
        return MissionEvent(t, kind, text, "warn" if kind in (EventKind.MISSED, EventKind.FAILSAFE) else "info", name)

    def _failsafe_message(self) -> str:
        """The FAILSAFE event's message: what tripped, its value against the limit, what follows."""
        trip, fs, c = self.failsafe, self.failsafe_config, self.config
        if trip.trigger == "eph":
            why = (f"estimated horizontal position error (eph) {trip.value:.2f} m above {trip.limit:.2f} m "
                   f"(2.5 x COM_POS_FS_EPH {fs.pos_fs_eph_m:g} m)")
        else:
            why = (f"no horizontal aiding (GPS position or velocity fused) for {trip.value:.2f} s, limit "
                   f"{trip.limit:g} s (EKF2_NOAID_TOUT)")
        return (f"position-loss failsafe: {why}, held {fs.delay_s:g} s (COM_POS_FS_DELAY); mission abandoned in "
                f"phase {trip.phase}: holding {float(self._m.fs_z_m):.1f} m for {fs.hold_s:g} s, then landing in "
                f"place at {c.land_speed_m_s:g} m/s (PX4 Descend)")

    def _end_message(self, e) -> str:
        """The message of an END event (why the mission ended: ``e.reason``, END_*)."""
        value, phase = float(e.value), PHASES[e.phase]
        short = (f" (shorter than the estimated mission time of {self.estimated_duration_s:.1f} s)"
                 if self.time_limit_s < self.estimated_duration_s else "")
        landed = (f"landed; missed {', '.join(self.missed)}" if STATUSES[e.status] is Status.INCOMPLETE
                  else f"all {len({v.name for v in self.visits})} targets reached by the estimate, landed")
        if int(e.reason) == END_FAILSAFE_LANDED:
            trip = self.failsafe
            done = len({v.name for v in self.visits if v.name is not None})
            return (f"landed in place by the position-loss failsafe: {trip.trigger.replace('_', ' ')} "
                    f"{trip.value:.2f} {trip.unit} > {trip.limit:g} {trip.unit} ({trip.px4}) at {trip.time_s:.1f} s "
                    f"in phase {trip.phase}; mission abandoned after {done} of {len(self.plan.names)} targets")
        return {
            END_NOT_FINITE: "the simulated state is not finite",
            END_TIME_LIMIT: f"time limit of {self.time_limit_s:.1f} s reached in phase {phase}{short}",
            END_TILT: f"attitude lost: tilt above {MAX_TILT_DEG:g} deg",
            END_DEVIATION: f"{value:.1f} m from the setpoint (limit {self.config.max_deviation_m:g} m)",
            END_GROUND_CONTACT: f"ground contact in phase {phase}",
            END_HARD_TOUCHDOWN: f"hard touchdown at {value:.2f} m/s (limit {MAX_TOUCHDOWN_SPEED_M_S:g} m/s)",
            END_LANDED: landed,
            END_DISARMED_IN_AIR: f"disarmed in the air, {value:.2f} m above the ground (the land detector fooled)",
        }[int(e.reason)]


def refusal(mission: Mission) -> str | None:
    """Why ``mission`` cannot be flown (one line), or None: an estimated mission time over
    :data:`MAX_MISSION_TIME_S` (targets far apart). A time limit shorter than the estimate
    is flown: the flight ends as TIMEOUT at the limit (with the estimate in the message)."""
    est = mission.estimated_duration_s
    if not math.isfinite(est) or est > MAX_MISSION_TIME_S:
        longest = float(mission.segments.length_m.max(initial=0.0))
        return (f"mission cannot be flown: estimated mission time {est:.0f} s exceeds the "
                f"{MAX_MISSION_TIME_S:.0f} s limit (planned {mission.planned_total_m / 1000:.1f} km, "
                f"longest leg {longest / 1000:.1f} km at {mission.config.speed_m_s:g} m/s)")
    return None
