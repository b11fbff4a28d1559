"""The mission state machine: take off, fly the legs, dwell over each target, land.

Phases, in order::

    PREFLIGHT  motors off until the estimator has aligned (on the ground, still)
    TAKEOFF    vertical trapezoidal leg from the ground to the cruise altitude over home
    LEG        trapezoidal leg to the next waypoint (speed and acceleration limited)
    DWELL      hold over the target for ``dwell_s`` (the reconnaissance)
    ... LEG / DWELL for each target; with return_home a last LEG back over home ...
    DESCENT    vertical trapezoidal leg down to ``land_height_m`` above the ground
    FINAL      constant descent at ``land_speed_m_s`` until touchdown is confirmed
    LANDED     motors off (disarmed): the mission is over

"Reached" is judged on the TRUE position: a target is reached the first time the vehicle
comes within ``acceptance_radius_m`` of its waypoint; the dwell begins once the leg's
setpoint has also arrived there, and the next leg after the dwell. A target not reached
``reach_timeout_s`` after the setpoint arrived is given up (missed).

Touchdown: ground contact in FINAL. It is confirmed (and the motors stopped) after
``LAND_CONFIRM_S`` of continuous contact, PX4's land detector in spirit (it asks for
low thrust and no vertical motion for a moment); the contact itself comes from the
physics.

Failures end the mission with a :class:`Status` and a message: ground contact while
airborne outside the landing (crashed), a touchdown faster than
``MAX_TOUCHDOWN_SPEED_M_S`` (crashed), a true position more than ``max_deviation_m``
from the setpoint, a non-finite state or a tilt beyond ``MAX_TILT_DEG`` (diverged), the
time limit (timeout). No MuJoCo here: the caller passes the true values in.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from sim.plan import FlightPlan
from sim.scenario import MissionConfig
from sim.trajectory import Reference, TrapezoidalLeg

# Continuous ground contact in the final descent that confirms a landing, s.
LAND_CONFIRM_S = 0.5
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


class Status(enum.StrEnum):
    """How the mission ended (``RUNNING`` while it has not).

    COMPLETED: every target reached, landed. INCOMPLETE: landed, but a target was missed.
    CRASHED, DIVERGED, TIMEOUT: failures (see the module docstring). INTERRUPTED: the
    run was stopped (Ctrl-C, SIGTERM).
    """

    RUNNING = "running"
    COMPLETED = "completed"
    INCOMPLETE = "incomplete"
    CRASHED = "crashed"
    DIVERGED = "diverged"
    TIMEOUT = "timeout"
    INTERRUPTED = "interrupted"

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
    LANDED = "landed"
    SENSOR = "sensor"
    FAULT = "fault"
    END = "end"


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
        t_s: when it was first within the acceptance radius (true position), s.
        miss_m: the closest the true position came to its waypoint, from reaching it to
            the end of the dwell, m.
    """

    name: str
    t_s: float
    miss_m: float


@dataclass(frozen=True)
class Guidance:
    """What the mission asks of the controller: a reference and a heading.

    Attributes:
        reference: position, velocity and acceleration feed-forward, ENU.
        yaw_rad: heading, rad, counter-clockwise from east.
    """

    reference: Reference
    yaw_rad: float


@dataclass(frozen=True)
class _Segment:
    """A straight piece of the planned path: start, end, and the length before it."""

    start_enu_m: NDArray
    end_enu_m: NDArray
    offset_m: float

    @cached_property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.end_enu_m - self.start_enu_m))


def distance_to_segment(p: NDArray, a: NDArray, b: NDArray) -> float:
    """Distance from a point to the segment ``[a, b]``, m (all ``(3,)`` in m)."""
    # On Python floats: the navigator calls this 50 times a second, where numpy's calls
    # on 3-vectors cost several times the arithmetic.
    px, py, pz = p.tolist()
    ax, ay, az = a.tolist()
    bx, by, bz = b.tolist()
    abx, aby, abz = bx - ax, by - ay, bz - az
    denom = abx * abx + aby * aby + abz * abz
    u = 0.0
    if denom != 0.0:
        u = min(max(((px - ax) * abx + (py - ay) * aby + (pz - az) * abz) / denom, 0.0), 1.0)
    dx, dy, dz = px - (ax + u * abx), py - (ay + u * aby), pz - (az + u * abz)
    return math.sqrt(dx * dx + dy * dy + dz * dz)


class Mission:
    """The mission: call :meth:`update` at the navigator's rate with the true state.

    Args:
        plan: what to fly.
        config: how.
        landed_height_m: height of the body origin above the ground when landed, m.
        time_limit_s: simulated-time limit, s; None for ``config.time_limit_s`` or, if
            that is None too, 1.5 x :attr:`estimated_duration_s` + 60 s.
        align_time_s: expected duration of the preflight alignment, s (for the estimate).
    """

    def __init__(
        self,
        plan: FlightPlan,
        config: MissionConfig,
        landed_height_m: float,
        *,
        time_limit_s: float | None = None,
        align_time_s: float = 1.0,
    ) -> None:
        self.plan = plan
        self.config = config
        c = config
        home = plan.home_enu_m
        self._ground = np.array([home[0], home[1], home[2] + landed_height_m])
        self._landed_z = float(home[2] + landed_height_m)
        # The legs, in order: the climb, one per waypoint, back over home.
        top = plan.top_of_climb_enu_m
        self._takeoff = TrapezoidalLeg(self._ground, top, c.climb_rate_m_s, c.accel_m_s2)
        self._targets: list[tuple[str | None, NDArray]] = [(n, w) for n, w in zip(plan.names, plan.waypoints_enu_m)]
        if plan.return_home:
            self._targets.append((None, top))
        last = self._targets[-1][1] if self._targets else top
        self._land_point = np.array([last[0], last[1], self._landed_z])
        self._descent_end = self._land_point + np.array([0.0, 0.0, c.land_height_m])
        # Planned path pieces (cross-track and planned-so-far): climb, legs, descent.
        pieces = [(self._ground, top)]
        prev = top
        for _, w in self._targets:
            pieces.append((prev, w))
            prev = w
        pieces.append((prev, self._land_point))
        self._segments: list[_Segment] = []
        offset = 0.0
        for a, b in pieces:
            seg = _Segment(np.asarray(a, dtype=float), np.asarray(b, dtype=float), offset)
            self._segments.append(seg)
            offset += seg.length_m
        self.planned_total_m = offset

        self.estimated_duration_s = self._estimate(align_time_s)
        if time_limit_s is None:
            time_limit_s = c.time_limit_s if c.time_limit_s is not None else 1.5 * self.estimated_duration_s + 60.0
        self.time_limit_s = float(time_limit_s)

        self.phase = Phase.PREFLIGHT
        self.status = Status.RUNNING
        self.message = ""
        self.end_time_s: float | None = None
        self.events: list[MissionEvent] = []
        self.visits: list[Visit] = []
        self.missed: list[str] = []
        self.armed_s: float | None = None
        self.touchdown_s: float | None = None
        self.landed_s: float | None = None
        self.touchdown_speed_m_s: float | None = None
        self._airborne = False
        self._k = -1  # index into self._targets of the current leg / dwell
        self._seg = 0  # index into self._segments
        self._leg: TrapezoidalLeg = self._takeoff
        self._t0 = 0.0
        self._reached_s: float | None = None
        self._arrived_s: float | None = None
        self._miss = math.inf
        self._contact_since: float | None = None
        self._yaw = 0.0 if c.heading_deg is None else math.radians(c.heading_deg)
        self._hold: Guidance | None = None
        self._final_z0 = 0.0
        self._guidance: Guidance | None = None

    # -- what the flight reads -------------------------------------------------------

    @property
    def finished(self) -> bool:
        return self.status is not Status.RUNNING

    @property
    def armed(self) -> bool:
        """Whether the motors run."""
        return self.phase not in (Phase.PREFLIGHT, Phase.LANDED) and not self.finished

    @property
    def guidance(self) -> Guidance | None:
        """The latest guidance (None while disarmed)."""
        return self._guidance

    @property
    def mission_time_s(self) -> float:
        """From arming (take-off) to the end: landing confirmed or failure, s."""
        if self.armed_s is None:
            return 0.0
        end = self.landed_s if self.landed_s is not None else self.end_time_s
        return (end if end is not None else self.armed_s) - self.armed_s

    @property
    def climb_m(self) -> float:
        """Planned climb of the body origin, landed height to cruise altitude, m."""
        return self._segments[0].length_m

    @property
    def descent_m(self) -> float:
        """Planned descent of the body origin, cruise altitude to landed height, m."""
        return self._segments[-1].length_m

    def cross_track_m(self, pos_enu_m: NDArray) -> float:
        """Distance of a position from the planned segment now flown, m."""
        s = self._segments[self._seg]
        return distance_to_segment(pos_enu_m, s.start_enu_m, s.end_enu_m)

    def planned_so_far_m(self) -> float:
        """Length of the planned path behind the setpoint, m (climb, cruise, descent)."""
        if self.phase is Phase.LANDED:
            return self.planned_total_m
        if self.phase is Phase.PREFLIGHT or self._guidance is None:
            return 0.0
        s = self._segments[self._seg]
        return s.offset_m + min(_dist(self._guidance.reference.pos_enu_m, s.start_enu_m), s.length_m)

    # -- the machine -----------------------------------------------------------------

    def update(
        self,
        time_s: float,
        pos_enu_m: NDArray,
        vel_up_m_s: float,
        tilt_cos: float,
        in_contact: bool,
        aligned: bool,
    ) -> Guidance | None:
        """Advance the mission.

        Args:
            time_s: simulated time, s.
            pos_enu_m: TRUE position of the body origin, ENU, m, (3,).
            vel_up_m_s: true vertical velocity, m/s.
            tilt_cos: cosine of the true tilt (body z against world up).
            in_contact: whether the vehicle touches the ground.
            aligned: whether the estimator can be flown on.

        Returns:
            The guidance, or None for motors off.
        """
        if self.finished:
            return None
        if not (math.isfinite(sum(pos_enu_m.tolist())) and math.isfinite(vel_up_m_s) and math.isfinite(tilt_cos)):
            return self._end(time_s, Status.DIVERGED, "the simulated state is not finite")
        if time_s > self.time_limit_s:
            short = (f" (shorter than the estimated mission time of {self.estimated_duration_s:.1f} s)"
                     if self.time_limit_s < self.estimated_duration_s else "")
            return self._end(time_s, Status.TIMEOUT,
                             f"time limit of {self.time_limit_s:.1f} s reached in phase {self.phase}{short}")
        if self.armed:
            if tilt_cos < _COS_MAX_TILT:
                return self._end(time_s, Status.DIVERGED, f"attitude lost: tilt above {MAX_TILT_DEG:g} deg")
            if self._guidance is not None:
                dev = _dist(pos_enu_m, self._guidance.reference.pos_enu_m)
                if dev > self.config.max_deviation_m:
                    return self._end(
                        time_s, Status.DIVERGED,
                        f"{dev:.1f} m from the setpoint (limit {self.config.max_deviation_m:g} m)",
                    )
            if in_contact and self._airborne and self.phase not in (Phase.DESCENT, Phase.FINAL):
                return self._end(time_s, Status.CRASHED, f"ground contact in phase {self.phase}")

        phase = self.phase
        if phase is Phase.PREFLIGHT:
            if aligned:
                self.armed_s = time_s
                self._event(time_s, EventKind.ARMED, "armed: take-off")
                self._start_leg(Phase.TAKEOFF, self._takeoff, time_s, segment=0)
        elif phase is Phase.TAKEOFF:
            if not self._airborne and not in_contact and pos_enu_m[2] > self._landed_z + LIFTOFF_HEIGHT_M:
                self._airborne = True
                self._event(time_s, EventKind.LIFTOFF, "lift-off")
            top = self._takeoff.end_enu_m
            if self._leg_done(time_s) and _dist(pos_enu_m, top) <= self.config.acceptance_radius_m:
                self._event(time_s, EventKind.CRUISE_ALTITUDE, f"cruise altitude {self.plan.cruise_altitude_m:g} m")
                self._next_leg(time_s, pos_enu_m)
        elif phase is Phase.LEG:
            self._fly_leg(time_s, pos_enu_m)
        elif phase is Phase.DWELL:
            self._miss = min(self._miss, _dist(pos_enu_m, self._targets[self._k][1]))
            if time_s - self._t0 >= self.config.dwell_s - 1e-9:
                name = self._targets[self._k][0]
                self.visits.append(Visit(name, self._reached_s, self._miss))
                self._event(time_s, EventKind.DWELL_DONE, f"{name}: dwell done, closest {self._miss:.2f} m", target=name)
                self._next_leg(time_s, pos_enu_m)
        elif phase is Phase.DESCENT:
            if in_contact:
                self._touchdown(time_s, vel_up_m_s)
            if self._leg_done(time_s) and self.phase is Phase.DESCENT:
                self.phase = Phase.FINAL
                self._t0 = time_s
                self._final_z0 = float(self._leg.end_enu_m[2])
        if self.phase is Phase.FINAL:
            if in_contact:
                if self.touchdown_s is None:
                    self._touchdown(time_s, vel_up_m_s)
                if self._contact_since is None:
                    self._contact_since = time_s
                if time_s - self._contact_since >= LAND_CONFIRM_S - 1e-9:
                    return self._land(time_s)
            else:
                self._contact_since = None
        if self.finished or not self.armed:
            self._guidance = None
            return None
        self._guidance = self._compute_guidance(time_s)
        return self._guidance

    def interrupt(self, time_s: float, reason: str) -> None:
        """End the mission now because the run was stopped."""
        if not self.finished:
            self._end(time_s, Status.INTERRUPTED, reason)

    def diverge(self, time_s: float, reason: str) -> None:
        """End the mission as diverged (the caller found the state unusable)."""
        if not self.finished:
            self._end(time_s, Status.DIVERGED, reason)

    def note(self, time_s: float, kind: EventKind, message: str, level: str = "info") -> None:
        """Add an event from outside the mission (a sensor's, for instance)."""
        self._event(time_s, kind, message, level)

    # -- internals -------------------------------------------------------------------

    def _estimate(self, align_time_s: float) -> float:
        c = self.config
        t = align_time_s + self._takeoff.duration_s
        prev = self._takeoff.end_enu_m
        for name, w in self._targets:
            t += TrapezoidalLeg(prev, w, c.speed_m_s, c.accel_m_s2).duration_s
            t += c.dwell_s if name is not None else 0.0
            prev = w
        t += TrapezoidalLeg(prev, self._descent_end, c.descent_rate_m_s, c.accel_m_s2).duration_s
        return t + c.land_height_m / c.land_speed_m_s + LAND_CONFIRM_S

    def _event(self, time_s: float, kind: EventKind, message: str, level: str = "info",
               target: str | None = None) -> None:
        self.events.append(MissionEvent(time_s, kind, message, level, target))

    def _end(self, time_s: float, status: Status, message: str) -> None:
        self.status, self.message, self.end_time_s = status, message, time_s
        level = "info" if status.succeeded else ("warn" if status is Status.INCOMPLETE else "error")
        self._event(time_s, EventKind.END, f"{status}: {message}", level)
        self._guidance = None
        return None

    def _leg_done(self, time_s: float) -> bool:
        return time_s - self._t0 >= self._leg.duration_s - 1e-9

    def _start_leg(self, phase: Phase, leg: TrapezoidalLeg, time_s: float, segment: int) -> None:
        self.phase, self._leg, self._t0, self._seg = phase, leg, time_s, segment
        self._hold = None
        d = leg.end_enu_m - leg.start_enu_m
        if self.config.heading_deg is None and math.hypot(d[0], d[1]) > 1e-6:
            self._yaw = math.atan2(d[1], d[0])

    def _next_leg(self, time_s: float, pos_enu_m: NDArray) -> None:
        """Start the leg to the next target, the way home, or the descent."""
        start = self._leg.end_enu_m
        self._k += 1
        self._reached_s, self._arrived_s, self._miss = None, None, math.inf
        if self._k < len(self._targets):
            name, w = self._targets[self._k]
            leg = TrapezoidalLeg(start, w, self.config.speed_m_s, self.config.accel_m_s2)
            self._start_leg(Phase.LEG, leg, time_s, segment=self._k + 1)
            self._fly_leg(time_s, pos_enu_m)  # a zero-length leg may be reached at once
            return
        leg = TrapezoidalLeg(start, self._descent_end, self.config.descent_rate_m_s, self.config.accel_m_s2)
        self._start_leg(Phase.DESCENT, leg, time_s, segment=len(self._segments) - 1)
        self._event(time_s, EventKind.LANDING, "landing")

    def _fly_leg(self, time_s: float, pos_enu_m: NDArray) -> None:
        name, w = self._targets[self._k]
        d = _dist(pos_enu_m, w)
        if self._reached_s is None and d <= self.config.acceptance_radius_m:
            self._reached_s = time_s
            if name is None:
                self._event(time_s, EventKind.HOME, "over home")
            else:
                n_done = len(self.visits) + len(self.missed) + 1
                self._event(time_s, EventKind.REACHED, f"reached {name} ({n_done}/{self.plan.n_visits}), {d:.2f} m",
                            target=name)
        if self._reached_s is not None:
            self._miss = min(self._miss, d)
        if not self._leg_done(time_s):
            return
        if self._arrived_s is None:
            self._arrived_s = time_s
        if self._reached_s is not None:
            if name is None:
                self._next_leg(time_s, pos_enu_m)
            else:
                self.phase, self._t0 = Phase.DWELL, time_s
        elif time_s - self._arrived_s >= self.config.reach_timeout_s:
            label = name if name is not None else "home"
            if name is not None:
                self.missed.append(name)
            self._event(time_s, EventKind.MISSED, f"missed {label}: {d:.2f} m away after {self.config.reach_timeout_s:g} s",
                        "warn", target=name)
            self._next_leg(time_s, pos_enu_m)

    def _touchdown(self, time_s: float, vel_up_m_s: float) -> None:
        self.touchdown_s = time_s
        self.touchdown_speed_m_s = -vel_up_m_s
        self._event(time_s, EventKind.TOUCHDOWN, f"touchdown at {-vel_up_m_s:.2f} m/s")
        if -vel_up_m_s > MAX_TOUCHDOWN_SPEED_M_S:
            self._end(time_s, Status.CRASHED,
                      f"hard touchdown at {-vel_up_m_s:.2f} m/s (limit {MAX_TOUCHDOWN_SPEED_M_S:g} m/s)")
            return
        if self.phase is Phase.DESCENT:
            # Touched down before the final descent began (the estimate's height was
            # high): go straight to the land detection.
            self.phase = Phase.FINAL
            self._t0 = time_s
            self._final_z0 = float(self._guidance.reference.pos_enu_m[2]) if self._guidance else self._landed_z
            self._contact_since = time_s

    def _land(self, time_s: float) -> None:
        self.phase = Phase.LANDED
        self.landed_s = time_s
        self._event(time_s, EventKind.LANDED, "landed: motors off")
        if self.missed:
            return self._end(time_s, Status.INCOMPLETE, f"landed; missed {', '.join(self.missed)}")
        n = len({v.name for v in self.visits})
        return self._end(time_s, Status.COMPLETED, f"all {n} targets reached, landed")

    def _compute_guidance(self, time_s: float) -> Guidance:
        """The setpoint of the current (armed) phase."""
        phase = self.phase
        if phase in (Phase.TAKEOFF, Phase.LEG, Phase.DESCENT):
            if self._leg_done(time_s):
                if self._hold is None:
                    self._hold = Guidance(Reference.hold(self._leg.end_enu_m), self._yaw)
                return self._hold
            return Guidance(self._leg.sample(time_s - self._t0), self._yaw)
        if phase is Phase.DWELL:
            if self._hold is None:
                self._hold = Guidance(Reference.hold(self._leg.end_enu_m), self._yaw)
            return self._hold
        # FINAL: sink at the land speed, with its velocity as feed-forward, through the
        # ground until the contact is confirmed.
        v = self.config.land_speed_m_s
        z = self._final_z0 - v * (time_s - self._t0)
        p = np.array([self._land_point[0], self._land_point[1], z])
        return Guidance(Reference(p, np.array([0.0, 0.0, -v]), np.zeros(3)), self._yaw)


def _dist(a: NDArray, b: NDArray) -> float:
    """Distance between two points, m (both ``(3,)`` in m)."""
    # On Python floats, as distance_to_segment: a BLAS dot on a 3-vector, called between
    # stretches of the compiled loop, costs microseconds with its code out of the caches.
    ax, ay, az = a.tolist()
    bx, by, bz = b.tolist()
    dx, dy, dz = ax - bx, ay - by, az - bz
    return math.sqrt(dx * dx + dy * dy + dz * dz)


def refusal(mission: Mission) -> str | None:
    """Why ``mission`` cannot be flown (one line), or None: an estimated mission time over
    :data:`MAX_MISSION_TIME_S` (targets far apart). A time limit shorter than the estimate
    is flown: the flight ends as TIMEOUT at the limit (with the estimate in the message)."""
    est = mission.estimated_duration_s
    if not math.isfinite(est) or est > MAX_MISSION_TIME_S:
        longest = max((seg.length_m for seg in mission._segments), default=0.0)
        return (f"mission cannot be flown: estimated mission time {est:.0f} s exceeds the "
                f"{MAX_MISSION_TIME_S:.0f} s limit (planned {mission.planned_total_m / 1000:.1f} km, "
                f"longest leg {longest / 1000:.1f} km at {mission.config.speed_m_s:g} m/s)")
    return None
