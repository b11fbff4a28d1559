"""The navigator's quiet ticks and the recorder's samples, in compiled code.

At the navigator's rate (50 Hz by default) the flight runs :meth:`sim.mission.Mission.update`,
the metrics of ``sim.flight._Metrics`` and the setpoint (``sim.flight._Flight._nav_tick``);
at the recorder's rate it buffers one sample row (:meth:`sim.recorder.FlightRecorder.sample_arrays`).
Nearly every tick is *quiet*: the mission stays in its phase, and only the setpoint, the
closest approach to the target and the metrics move on. :func:`nav_and_record` takes
those ticks in the compiled loop, and hands every other one to the Python side, which
stays the only judge of the mission: a tick goes to Python when anything could happen in
it (an event, a phase change, a failure, a note, a progress report).

It is handed over, conservatively, when any of these holds:

* the phase is not TAKEOFF, LEG, DWELL, DESCENT or FINAL, or the time has come for a
  note or a progress report (``NV_PY_FROM``), or the time limit has passed;
* the true state or the estimate is not finite, the tilt is beyond ``MAX_TILT_DEG``,
  or the true position is too far from the setpoint;
* the body origin is low enough for a geom to touch the ground (``NV_CLEAR_Z``: the
  model's ground plane plus the vehicle's bounding radius plus a margin), instead of
  asking MuJoCo for the contacts;
* TAKEOFF: not yet lifted off, or the leg done and the top within the acceptance radius;
  LEG: the target reached now, or the leg done; DWELL: the dwell done; DESCENT: the leg
  done; FINAL: a ground contact being timed.

A quiet tick computes what Python computes, with the same operations in the same order
(``tests/test_compiled_flight.py`` flies both engines and compares their events, visits,
lengths and recordings). The state lives in three arrays that :class:`NavigatorKernel`
fills from the Python objects after each step the Python side handled, and writes back
before the Python side reads them: it mirrors the private attributes of
:class:`sim.mission.Mission` and ``sim.flight._Metrics``.
"""

from __future__ import annotations

import math

import numpy as np

import controllers.cascade as controller_cascade
import core.pymath as pymath
import sim.compiled.estimator as compiled_estimator
import sim.mission as mission_module
from controllers.cascade import SP_ACC_FF, SP_POS, SP_VEL_FF, SP_YAW
from core.pymath import hypot2
from core.pymath import py_max as _py_max
from core.pymath import py_min as _py_min
from sim.compiled.estimator import EST_POS, EST_QUAT
from core.jit import njit_cached
from sim.mission import _COS_MAX_TILT, Guidance, Phase
from sim.trajectory import Reference

# Every kernel here compiles in what it imports: core.pymath's helpers, the setpoint's
# slots (controllers.cascade), the estimate's slots, the mission's tilt limit. numba's
# disk cache would key a kernel on this file alone and keep it stale after a change there.
_kernel = njit_cached(controller_cascade, pymath, compiled_estimator, mission_module)

# Phases (Mission.phase) as codes.
PHASES = (Phase.PREFLIGHT, Phase.TAKEOFF, Phase.LEG, Phase.DWELL, Phase.DESCENT, Phase.FINAL, Phase.LANDED)
PREFLIGHT, TAKEOFF, LEG, DWELL, DESCENT, FINAL, LANDED = range(7)

# Slots of the float64 state (nav).
NV_NEXT_NAV = 0  # the navigator's next tick, s
NV_NAV_PERIOD = 1  # s
NV_NEXT_REC = 2  # the recorder's next sample, s
NV_REC_PERIOD = 3  # s
NV_DUE_TOL = 4  # the due tolerance, in periods (sim.flight._DUE_TOLERANCE)
NV_PY_FROM = 5  # from this time on, every navigator tick goes to Python (notes, progress), s
NV_TIME_LIMIT = 6  # s
NV_MAX_DEV = 7  # the largest distance from the setpoint, m
NV_RADIUS = 8  # the acceptance radius, m
NV_DWELL = 9  # the dwell, s
NV_CLEAR_Z = 10  # above this height of the body origin no geom can touch the ground, m
NV_T0 = 11  # start of the leg or dwell or final descent, s
NV_YAW = 12  # heading, rad
NV_MISS = 13  # closest approach to the target since it was reached, m
NV_LEG_LEN = 14  # the leg's length, m
NV_LEG_TACC = 15  # its acceleration time, s
NV_LEG_TCRUISE = 16  # its cruise time, s
NV_LEG_VPEAK = 17  # its peak speed, m/s
NV_LEG_ACC = 18  # its acceleration limit, m/s^2
NV_LEG_DURATION = 19  # s
NV_FINAL_Z0 = 20  # height the final descent starts from, m
NV_LAND_SPEED = 21  # m/s
NV_SEG_OFFSET = 22  # planned length before the segment flown, m
NV_SEG_LEN = 23  # its length, m
NV_PLANNED_TOTAL = 24  # m
NV_FLOWN = 25  # metrics: flown length, m
NV_CT = 26  # last cross-track error, m
NV_CT_MAX = 27
NV_CT_SQ = 28  # sum of squares, m^2
NV_NAVH_MAX = 29  # horizontal navigation error, m
NV_NAVH_SQ = 30
NV_ENERGY = 31  # J
NV_POWER_DEN = 32  # sqrt(2 rho A) of the induced power, sqrt(kg/m^3 m^2)
NV_ENERGY_DT = 33  # the energy's integration step (the navigator's period), s
N_NAV = 34

# Slots of the int64 state (navi).
NI_NAV = 0  # the kernel takes quiet navigator ticks
NI_REC = 1  # the kernel writes the recorder's samples
NI_PHASE = 2
NI_AIRBORNE = 3
NI_REACHED = 4  # the target of the leg was reached
NI_CONTACT_TIMED = 5  # FINAL: a ground contact is being timed
NI_HAS_GUIDANCE = 6
NI_GUIDANCE_NEW = 7  # the kernel computed a guidance the Python side has not seen
NI_PREV_SET = 8  # metrics: the flown length has started
NI_METRIC_N = 9  # metrics: armed ticks
NI_REC_N = 10  # rows filled in the recorder's buffer
NI_TICKS = 11  # navigator ticks taken here (a count, for tests and benchmarks)
N_NAVI = 12

# Rows of the vector state (vec, 3 columns).
V_LEG_START, V_LEG_END, V_LEG_DIR, V_TARGET, V_TOP, V_LAND, V_SEG_START, V_SEG_END = range(8)
V_PREV = 8  # metrics: the last armed position
V_GUID_POS, V_GUID_VEL, V_GUID_ACC = 9, 10, 11  # the mission's last guidance
V_SP_REC = 12  # the setpoint the recording shows
V_WIND = 13  # the wind of the last physics step, ENU, m/s
N_VEC = 14

# Slots of the recorder's column starts (cols): FlightRecorder.sample_buffer's layout.
(C_T, C_POS, C_QUAT, C_VEL, C_EST_POS, C_EST_QUAT, C_SP, C_THRUST, C_WIND, C_CT, C_PLANNED,
 C_FLOWN) = range(12)
# Slots of the truth sensors' starts in MjData.sensordata (truth_adr).
T_POS, T_QUAT, T_VEL = 0, 1, 2

_EPS_DONE_S = 1e-9  # Mission's slack on leg and dwell ends, s


@_kernel
def _dist(px, py, pz, b):
    """``sim.mission._dist(p, b)``, m."""
    dx, dy, dz = px - b[0], py - b[1], pz - b[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@_kernel
def _distance_to_segment(px, py, pz, a, b):
    """``sim.mission.distance_to_segment(p, a, b)``, m."""
    ax, ay, az = a[0], a[1], a[2]
    abx, aby, abz = b[0] - ax, b[1] - ay, b[2] - az
    denom = abx * abx + aby * aby + abz * abz
    u = 0.0
    if denom != 0.0:
        u = _py_min(_py_max(((px - ax) * abx + (py - ay) * aby + (pz - az) * abz) / denom, 0.0), 1.0)
    dx, dy, dz = px - (ax + u * abx), py - (ay + u * aby), pz - (az + u * abz)
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@_kernel
def _hold(vec, pos):
    """A hover at ``pos``: the guidance of ``Reference.hold``."""
    for i in range(3):
        vec[V_GUID_POS, i] = pos[i]
        vec[V_GUID_VEL, i] = 0.0
        vec[V_GUID_ACC, i] = 0.0


@_kernel
def _leg_sample(nav, vec, t_s):
    """``TrapezoidalLeg.sample(t_s)`` of the current leg into the guidance rows."""
    length = nav[NV_LEG_LEN]
    if length == 0.0:
        _hold(vec, vec[V_LEG_END])
        return
    t_acc, t_cruise, v_peak = nav[NV_LEG_TACC], nav[NV_LEG_TCRUISE], nav[NV_LEG_VPEAK]
    a = nav[NV_LEG_ACC]
    t = _py_min(_py_max(t_s, 0.0), 2.0 * t_acc + t_cruise)
    if t < t_acc:
        s, ds, dds = 0.5 * a * t * t, a * t, a
    elif t < t_acc + t_cruise:
        s, ds, dds = 0.5 * a * (t_acc * t_acc) + v_peak * (t - t_acc), v_peak, 0.0
    else:
        r = 2.0 * t_acc + t_cruise - t  # time left
        s, ds, dds = length - 0.5 * a * r * r, a * r, -a
        if r == 0.0:
            dds = 0.0
    u = vec[V_LEG_DIR]
    for i in range(3):
        vec[V_GUID_POS, i] = vec[V_LEG_START, i] + s * u[i]
        vec[V_GUID_VEL, i] = ds * u[i]
        vec[V_GUID_ACC, i] = dds * u[i]


@_kernel
def _guidance(nav, navi, vec, time_s):
    """``Mission._compute_guidance(time_s)`` (armed phases) into the guidance rows."""
    phase = navi[NI_PHASE]
    if phase == TAKEOFF or phase == LEG or phase == DESCENT:
        if time_s - nav[NV_T0] >= nav[NV_LEG_DURATION] - _EPS_DONE_S:
            _hold(vec, vec[V_LEG_END])
        else:
            _leg_sample(nav, vec, time_s - nav[NV_T0])
    elif phase == DWELL:
        _hold(vec, vec[V_LEG_END])
    else:  # FINAL: sink at the land speed over the land point
        v = nav[NV_LAND_SPEED]
        vec[V_GUID_POS, 0] = vec[V_LAND, 0]
        vec[V_GUID_POS, 1] = vec[V_LAND, 1]
        vec[V_GUID_POS, 2] = nav[NV_FINAL_Z0] - v * (time_s - nav[NV_T0])
        for i in range(3):
            vec[V_GUID_VEL, i] = 0.0
            vec[V_GUID_ACC, i] = 0.0
        vec[V_GUID_VEL, 2] = -v
    navi[NI_HAS_GUIDANCE] = 1
    navi[NI_GUIDANCE_NEW] = 1


@_kernel
def nav_tick(time_s, nav, navi, vec, qpos, qvel, est, sp, act, act_adr):
    """``_Flight._nav_tick(time_s)`` if it is quiet (see the module docstring): the grid,
    the metrics, the mission's closest approach and guidance, the setpoint ``sp``.

    Returns:
        False, having changed nothing, if the tick is the Python side's.
    """
    px, py, pz = qpos[0], qpos[1], qpos[2]
    vel_up = qvel[2]
    qx, qy = qpos[4], qpos[5]
    tilt_cos = 1.0 - 2.0 * (qx * qx + qy * qy)
    phase = navi[NI_PHASE]
    if phase < TAKEOFF or phase > FINAL or time_s >= nav[NV_PY_FROM] or time_s > nav[NV_TIME_LIMIT]:
        return False
    if not (math.isfinite(px + py + pz) and math.isfinite(vel_up) and math.isfinite(tilt_cos)
            and math.isfinite(est[EST_POS])):
        return False
    if tilt_cos < _COS_MAX_TILT or pz <= nav[NV_CLEAR_Z]:
        return False
    if navi[NI_HAS_GUIDANCE] != 0 and _dist(px, py, pz, vec[V_GUID_POS]) > nav[NV_MAX_DEV]:
        return False
    leg_done = time_s - nav[NV_T0] >= nav[NV_LEG_DURATION] - _EPS_DONE_S
    d = 0.0
    if phase == TAKEOFF:
        if navi[NI_AIRBORNE] == 0 or (leg_done and _dist(px, py, pz, vec[V_TOP]) <= nav[NV_RADIUS]):
            return False
    elif phase == LEG:
        d = _dist(px, py, pz, vec[V_TARGET])
        if (navi[NI_REACHED] == 0 and d <= nav[NV_RADIUS]) or leg_done:
            return False
    elif phase == DWELL:
        d = _dist(px, py, pz, vec[V_TARGET])
        if time_s - nav[NV_T0] >= nav[NV_DWELL] - _EPS_DONE_S:
            return False
    elif phase == DESCENT:
        if leg_done:
            return False
    elif navi[NI_CONTACT_TIMED] != 0:  # FINAL
        return False

    # The tick is quiet: what _nav_tick does, in its order.
    period = nav[NV_NAV_PERIOD]
    nxt = nav[NV_NEXT_NAV] + period
    nav[NV_NEXT_NAV] = nxt if nxt > time_s else time_s + period
    prev = vec[V_PREV]
    if navi[NI_PREV_SET] != 0:  # _Metrics.move_to
        dx, dy, dz = px - prev[0], py - prev[1], pz - prev[2]
        nav[NV_FLOWN] += math.sqrt(dx * dx + dy * dy + dz * dz)
        prev[0], prev[1], prev[2] = px, py, pz
    if (phase == LEG and navi[NI_REACHED] != 0) or phase == DWELL:  # Mission.update
        nav[NV_MISS] = _py_min(nav[NV_MISS], d)
    _guidance(nav, navi, vec, time_s)
    if navi[NI_PREV_SET] == 0:  # _Metrics.armed_tick
        prev[0], prev[1], prev[2] = px, py, pz
        navi[NI_PREV_SET] = 1
    ct = _distance_to_segment(px, py, pz, vec[V_SEG_START], vec[V_SEG_END])
    nav[NV_CT] = ct
    nav[NV_CT_MAX] = _py_max(nav[NV_CT_MAX], ct)
    nav[NV_CT_SQ] += ct * ct
    nav_h = hypot2(est[EST_POS] - px, est[EST_POS + 1] - py)
    nav[NV_NAVH_MAX] = _py_max(nav[NV_NAVH_MAX], nav_h)
    nav[NV_NAVH_SQ] += nav_h * nav_h
    total = 0.0  # sim.energy.induced_power_w
    for i in range(act_adr.shape[0]):
        thrust = act[act_adr[i]]
        thrust = thrust if thrust > 0.0 else 0.0
        total += thrust * math.sqrt(thrust)
    nav[NV_ENERGY] += total / nav[NV_POWER_DEN] * nav[NV_ENERGY_DT]
    navi[NI_METRIC_N] += 1
    for i in range(3):  # the compiled engine's steer
        sp[SP_POS + i] = vec[V_GUID_POS, i]
        sp[SP_VEL_FF + i] = vec[V_GUID_VEL, i]
        sp[SP_ACC_FF + i] = vec[V_GUID_ACC, i]
        vec[V_SP_REC, i] = vec[V_GUID_POS, i]
    sp[SP_YAW] = nav[NV_YAW]
    navi[NI_TICKS] += 1
    return True


@_kernel
def _planned_so_far(nav, navi, vec):
    """``Mission.planned_so_far_m()``, m."""
    phase = navi[NI_PHASE]
    if phase == LANDED:
        return nav[NV_PLANNED_TOTAL]
    if phase == PREFLIGHT or navi[NI_HAS_GUIDANCE] == 0:
        return 0.0
    g = vec[V_GUID_POS]
    return nav[NV_SEG_OFFSET] + _py_min(_dist(g[0], g[1], g[2], vec[V_SEG_START]), nav[NV_SEG_LEN])


@_kernel
def record(time_s, nav, navi, vec, sensordata, truth_adr, est, act, act_adr, buf, cols):
    """``_Flight._record_due(time_s)`` into the recorder's buffer ``buf``.

    Returns:
        False, having changed nothing, if a sample is due and the buffer is full (the
        Python side records it, flushing the buffer first).
    """
    period = nav[NV_REC_PERIOD]
    if time_s < nav[NV_NEXT_REC] - nav[NV_DUE_TOL] * period:
        return True
    n = navi[NI_REC_N]
    if n >= buf.shape[0]:
        return False
    nxt = nav[NV_NEXT_REC] + period
    nav[NV_NEXT_REC] = nxt if nxt > time_s else time_s + period
    row = buf[n]
    row[cols[C_T]] = time_s
    p, q, v = truth_adr[T_POS], truth_adr[T_QUAT], truth_adr[T_VEL]
    for i in range(3):
        row[cols[C_POS] + i] = sensordata[p + i]
        row[cols[C_VEL] + i] = sensordata[v + i]
        row[cols[C_EST_POS] + i] = est[EST_POS + i]
        row[cols[C_SP] + i] = vec[V_SP_REC, i]
        row[cols[C_WIND] + i] = vec[V_WIND, i]
    for i in range(4):
        row[cols[C_QUAT] + i] = sensordata[q + i]
        row[cols[C_EST_QUAT] + i] = est[EST_QUAT + i]
    for i in range(act_adr.shape[0]):
        row[cols[C_THRUST] + i] = act[act_adr[i]]
    row[cols[C_CT]] = nav[NV_CT]
    row[cols[C_PLANNED]] = _planned_so_far(nav, navi, vec)
    row[cols[C_FLOWN]] = nav[NV_FLOWN]
    navi[NI_REC_N] = n + 1
    return True


@_kernel
def nav_and_record(time_s, have_imu, nk, sensordata, est, sp):
    """The navigator's tick (at an IMU sample, when due) and the recorder's sample (when
    due) of one step, after its sensing.

    Args:
        nk: :attr:`NavigatorKernel.kernel`.

    Returns:
        False if the Python side must handle the step (what this did of it is not redone).
    """
    nav, navi, vec, qpos, qvel, act, act_adr, truth_adr, buf, cols = nk
    if (have_imu and navi[NI_NAV] != 0
            and time_s >= nav[NV_NEXT_NAV] - nav[NV_DUE_TOL] * nav[NV_NAV_PERIOD]
            and not nav_tick(time_s, nav, navi, vec, qpos, qvel, est, sp, act, act_adr)):
        return False
    if navi[NI_REC] != 0:
        return record(time_s, nav, navi, vec, sensordata, truth_adr, est, act, act_adr, buf, cols)
    return True


# -- Python side ---------------------------------------------------------------------------


class NavigatorKernel:
    """The state :func:`nav_and_record` works on, filled from and written back to the
    Python side's objects (a ``sim.flight._Flight``: its mission, metrics and recorder).

    Args:
        flight: the flight (read for its vehicle, mission, metrics, periods, log).
        record: whether the kernel writes the recorder's samples (the log has
            ``sample_buffer``).
        clear_z_m: height of the body origin above which no geom can touch the ground, m.
        due_tolerance: the flight's due tolerance, in periods.
    """

    def __init__(self, flight, *, record: bool, clear_z_m: float, due_tolerance: float) -> None:
        vehicle, mission, metrics = flight.vehicle, flight.mission, flight.metrics
        d = vehicle.data
        self.flight = flight
        self.nav = np.zeros(N_NAV)
        self.navi = np.zeros(N_NAVI, dtype=np.int64)
        self.vec = np.zeros((N_VEC, 3))
        nav, navi = self.nav, self.navi
        c = mission.config
        nav[NV_NAV_PERIOD], nav[NV_REC_PERIOD], nav[NV_DUE_TOL] = flight.nav_period, flight.rec_period, due_tolerance
        nav[NV_TIME_LIMIT], nav[NV_MAX_DEV], nav[NV_RADIUS] = mission.time_limit_s, c.max_deviation_m, \
            c.acceptance_radius_m
        nav[NV_DWELL], nav[NV_LAND_SPEED], nav[NV_PLANNED_TOTAL] = c.dwell_s, c.land_speed_m_s, mission.planned_total_m
        nav[NV_CLEAR_Z] = clear_z_m
        nav[NV_POWER_DEN] = math.sqrt(2.0 * metrics._rho * metrics._area)
        nav[NV_ENERGY_DT] = metrics._dt
        navi[NI_NAV] = 1
        if record:
            self.buffer, cols = flight.log.sample_buffer()
            self.cols = np.asarray(cols, dtype=np.int64)
            navi[NI_REC] = 1
        else:  # placeholders of the same types (the kernel never writes them)
            self.buffer, self.cols = np.zeros((1, 1)), np.zeros(12, dtype=np.int64)
        s = vehicle._s
        truth_adr = np.array([s["truth_pos"].start, s["truth_quat"].start, s["truth_linvel"].start], dtype=np.int64)
        self.kernel = (nav, navi, self.vec, d.qpos, d.qvel, d.act, vehicle._act_adr.astype(np.int64), truth_adr,
                       self.buffer, self.cols)
        self._leg = None
        self._loaded = False  # the arrays hold state the Python side has not read back

    @property
    def ticks(self) -> int:
        """Navigator ticks taken in compiled code."""
        return int(self.navi[NI_TICKS])

    def load(self, py_from_s: float) -> None:
        """Fill the state from the Python side's objects (after a step it handled).

        Args:
            py_from_s: from this time on, navigator ticks go to the Python side, s.
        """
        f = self.flight
        m, metrics, nav, navi, vec = f.mission, f.metrics, self.nav, self.navi, self.vec
        self._loaded = True
        nav[NV_NEXT_NAV], nav[NV_NEXT_REC], nav[NV_PY_FROM] = f.next_nav, f.next_rec, py_from_s
        navi[NI_PHASE] = PHASES.index(m.phase)
        navi[NI_AIRBORNE] = m._airborne
        navi[NI_REACHED] = m._reached_s is not None
        navi[NI_CONTACT_TIMED] = m._contact_since is not None
        g = m._guidance
        navi[NI_HAS_GUIDANCE] = g is not None
        navi[NI_GUIDANCE_NEW] = 0
        if g is not None:
            ref = g.reference
            vec[V_GUID_POS], vec[V_GUID_VEL], vec[V_GUID_ACC] = ref.pos_enu_m, ref.vel_enu_m_s, ref.acc_enu_m_s2
        leg = m._leg
        if leg is not self._leg:  # a leg is immutable: loaded once
            self._leg = leg
            vec[V_LEG_START], vec[V_LEG_END] = leg.start_enu_m, leg.end_enu_m
            nav[NV_LEG_LEN], nav[NV_LEG_ACC], nav[NV_LEG_DURATION] = leg.length_m, leg.accel_max_m_s2, leg.duration_s
            if leg.length_m != 0.0:
                nav[NV_LEG_TACC], nav[NV_LEG_TCRUISE], nav[NV_LEG_VPEAK] = leg._profile
                vec[V_LEG_DIR] = leg._direction
        nav[NV_T0], nav[NV_YAW], nav[NV_MISS], nav[NV_FINAL_Z0] = m._t0, m._yaw, m._miss, m._final_z0
        if 0 <= m._k < len(m._targets):
            vec[V_TARGET] = m._targets[m._k][1]
        vec[V_TOP], vec[V_LAND] = m._takeoff.end_enu_m, m._land_point
        seg = m._segments[m._seg]
        vec[V_SEG_START], vec[V_SEG_END] = seg.start_enu_m, seg.end_enu_m
        nav[NV_SEG_OFFSET], nav[NV_SEG_LEN] = seg.offset_m, seg.length_m
        nav[NV_FLOWN], nav[NV_CT], nav[NV_CT_MAX], nav[NV_CT_SQ] = (metrics.flown_m, metrics.cross_track_m,
                                                                    metrics.cross_track_max_m, metrics.cross_track_sq)
        nav[NV_NAVH_MAX], nav[NV_NAVH_SQ], nav[NV_ENERGY] = (metrics.nav_error_max_h_m, metrics.nav_error_sq,
                                                             metrics.energy_j)
        navi[NI_METRIC_N] = metrics.n
        navi[NI_PREV_SET] = metrics._prev is not None
        if metrics._prev is not None:
            vec[V_PREV] = metrics._prev
        vec[V_SP_REC] = f.setpoint_pos
        vec[V_WIND] = f.wind_now
        if navi[NI_REC] != 0:
            navi[NI_REC_N] = f.log.buffered_samples

    def store(self) -> None:
        """Write what the kernel changed back into the Python side's objects (after a
        :meth:`load` and the compiled loop's run; again, it does nothing)."""
        if not self._loaded:
            return
        self._loaded = False
        f = self.flight
        m, metrics, nav, navi, vec = f.mission, f.metrics, self.nav, self.navi, self.vec
        f.next_nav, f.next_rec = float(nav[NV_NEXT_NAV]), float(nav[NV_NEXT_REC])
        m._miss = float(nav[NV_MISS])
        if navi[NI_GUIDANCE_NEW] != 0:
            navi[NI_GUIDANCE_NEW] = 0
            m._guidance = Guidance(Reference(vec[V_GUID_POS].copy(), vec[V_GUID_VEL].copy(), vec[V_GUID_ACC].copy()),
                                   float(nav[NV_YAW]))
            f.last_guidance = m._guidance
            f.setpoint_pos = m._guidance.reference.pos_enu_m
        metrics.flown_m, metrics.cross_track_m = float(nav[NV_FLOWN]), float(nav[NV_CT])
        metrics.cross_track_max_m, metrics.cross_track_sq = float(nav[NV_CT_MAX]), float(nav[NV_CT_SQ])
        metrics.nav_error_max_h_m, metrics.nav_error_sq = float(nav[NV_NAVH_MAX]), float(nav[NV_NAVH_SQ])
        metrics.energy_j, metrics.n = float(nav[NV_ENERGY]), int(navi[NI_METRIC_N])
        if navi[NI_PREV_SET] != 0:
            metrics._prev = vec[V_PREV].copy()
        f.wind_now = vec[V_WIND].copy()
        if navi[NI_REC] != 0:
            added = int(navi[NI_REC_N]) - f.log.buffered_samples
            if added:
                f.n_samples += added
                f.log.samples_written(added)
            navi[NI_REC_N] = f.log.buffered_samples
