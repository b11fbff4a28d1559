"""The result of a flight: a typed summary, its JSON form and its table."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from sim.navigation.mission import FailsafeTrip, MissionEvent, Status, Visit

if TYPE_CHECKING:
    from sim.plant.camera import PhotoFigure

# Fields that depend on the machine, not on the flight: left out when two runs are
# compared for determinism.
WALL_CLOCK_FIELDS = ("wall_time_s", "real_time_factor")
# The summary's keys that issue 5 asks for (after "status", before "visits"), in its order.
_ISSUE_KEYS = ("targets_total", "targets_reached", "planned_length_m", "flown_length_m", "mission_time_s",
               "sim_time_s", "wall_time_s", "real_time_factor", "max_cross_track_m")


@dataclass(frozen=True)
class FlightSummary:
    """What a flight achieved.

    Attributes:
        scenario: the scenario's name.
        status: how the mission ended; ``message`` says why.
        seed: the seed of the sensors' noise and the turbulence.
        truth: whether the controller flew on the ground truth instead of the estimate.
        algorithm, endpoints: how the route was planned; ``order`` the target names in
            visiting order.
        targets_total: number of distinct targets.
        targets_reached: distinct targets whose TRUE closest approach was within the
            acceptance radius (the mission sequences on the estimate, which the vehicle
            knows; this counts what it truly did).
        planned_length_m: length of the planned cruise path at cruise altitude (top of
            climb, waypoints, back over home if asked), m; ``route_length_m`` the
            planner's own figure for its route.
        climb_m, descent_m: planned heights of the take-off and the landing (of the
            body origin, from and to its landed height), m.
        flown_length_m: 3-D length of the true path from arming to landing, sampled at
            the navigator's rate (50 Hz by default), m.
        mission_time_s: arming to landing (or to the failure), s;
            ``estimated_mission_time_s`` the plan's estimate (alignment included).
        sim_time_s: simulated time of the run, from power-on, s.
        wall_time_s: wall-clock time of the flight loop, s; ``real_time_factor`` =
            sim_time_s / wall_time_s.
        max_cross_track_m, rms_cross_track_m: distance of the true position from the
            planned segment being flown, while armed, m.
        energy_j: integral of the rotors' ideal induced power (see :mod:`sim.plant.energy`),
            J; ``mean_power_w`` = energy_j / mission_time_s.
        nav_error_max_h_m, nav_error_rms_h_m: horizontal error of the estimate the
            controller flew on, while armed, m (0 on truth).
        touchdown_speed_m_s: true sink rate at the first true ground contact while
            landing, m/s (None: no touchdown).
        max_tilt_deg: the largest true tilt while armed, at the navigator's rate, deg.
        max_altitude_deficit_m: the most the true height fell below the setpoint's in the
            cruise (legs and dwells), at the navigator's rate, m;
            ``max_altitude_deficit_est_m`` the same by the estimate (the control's part).
        true_miss_m: each target flown to, in visiting order, and its true closest
            approach (leg and dwell), m.
        rejected_gps_pos_h, rejected_gps_pos_v, rejected_gps_vel, rejected_baro: GPS
            fixes whose horizontal position, vertical position, velocity the position
            filter's innovation gates rejected, and barometer samples rejected (PX4
            ``EKF2_GPS_P_GATE``, ``EKF2_GPS_V_GATE``, ``EKF2_BARO_GATE``); 0 on truth.
        gps_resets: resets of the position and velocity to GPS after sustained rejection.
        failsafe: the position-loss failsafe's trip (what tripped, its value against the
            limit, when, the phase abandoned), or None; the mission then ends
            ``failsafe_landed`` if the vehicle landed in place.
        visits: targets reached by the estimate and dwelt over, in order, with the time
            and the true closest approach.
        missed: targets given up.
        events: the mission's events.
        recording: the ``.rrd`` path, or None.
        pose_samples: number of samples recorded.
        physics_rate_hz, imu_rate_hz, navigator_rate_hz: the rates flown.
        photos: with a camera flown (``FlightOptions.photos`` and ``camera.enabled``), each
            visit's photo figure (``sim.plant.camera.PhotoFigure``: the target's true position
            projected from the true camera pose at its dwell start), in the order of
            ``visits``, None for a visit without a photo; None without a camera.
        targets_photographed: distinct targets in frame in their photo; None without a
            camera or where no photo could be rendered (``camera_warning`` says why).
    """

    scenario: str
    status: Status
    message: str
    seed: int
    truth: bool
    algorithm: str
    endpoints: str
    order: tuple[str, ...]
    targets_total: int
    targets_reached: int
    planned_length_m: float
    route_length_m: float
    climb_m: float
    descent_m: float
    flown_length_m: float
    mission_time_s: float
    estimated_mission_time_s: float
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float
    max_cross_track_m: float
    rms_cross_track_m: float
    energy_j: float
    mean_power_w: float
    nav_error_max_h_m: float
    nav_error_rms_h_m: float
    touchdown_speed_m_s: float | None
    max_tilt_deg: float
    max_altitude_deficit_m: float
    max_altitude_deficit_est_m: float
    true_miss_m: tuple[tuple[str, float], ...]
    visits: tuple[Visit, ...]
    missed: tuple[str, ...]
    events: tuple[MissionEvent, ...]
    recording: str | None
    pose_samples: int
    physics_rate_hz: float
    imu_rate_hz: float
    navigator_rate_hz: float
    rejected_gps_pos_h: int = 0
    rejected_gps_pos_v: int = 0
    rejected_gps_vel: int = 0
    rejected_baro: int = 0
    gps_resets: int = 0
    failsafe: FailsafeTrip | None = None
    # The camera (issue 14).
    photos: tuple[PhotoFigure | None, ...] | None = None
    targets_photographed: int | None = None
    camera_warning: str | None = None

    def to_json(self) -> dict:
        """The ``--summary`` JSON object: the keys of issue 5 first, then the extras."""
        def fields(*names: str) -> dict:
            return {k: getattr(self, k) for k in names}

        return {
            "status": str(self.status),
            **fields(*_ISSUE_KEYS),
            "visits": [{"name": v.name, "t_s": v.t_s, "miss_m": v.miss_m, **self._photo_json(i)}
                       for i, v in enumerate(self.visits)],
            # Extras.
            **fields("message", "scenario", "seed", "truth"),
            "planner": {"algorithm": self.algorithm, "endpoints": self.endpoints, "order": list(self.order),
                        "route_length_m": self.route_length_m},
            **fields("climb_m", "descent_m", "estimated_mission_time_s", "rms_cross_track_m", "energy_j"),
            "energy_definition": "integral of sum(T_i^1.5) / sqrt(2 rho A): ideal induced power, arming to landing",
            **fields("mean_power_w", "nav_error_max_h_m", "nav_error_rms_h_m", "touchdown_speed_m_s", "max_tilt_deg",
                     "max_altitude_deficit_m", "max_altitude_deficit_est_m"),
            "gate_rejections": {"gps_pos_h": self.rejected_gps_pos_h, "gps_pos_v": self.rejected_gps_pos_v,
                                "gps_vel": self.rejected_gps_vel, "baro": self.rejected_baro},
            "gps_resets": self.gps_resets,
            "failsafe": None if self.failsafe is None else self.failsafe.to_json(),
            "true_miss_m": [{"name": name, "miss_m": miss} for name, miss in self.true_miss_m],
            "missed": list(self.missed),
            "events": [{"t_s": e.time_s, "kind": str(e.kind), "level": e.level, "message": e.message}
                       for e in self.events],
            **fields("recording", "pose_samples"),
            "rates_hz": {"physics": self.physics_rate_hz, "imu": self.imu_rate_hz,
                         "navigator": self.navigator_rate_hz},
            "targets_photographed": self.targets_photographed,
        }

    def _failsafe_line(self) -> str:
        """The table's failsafe row: not tripped, or what tripped, against what, when."""
        f = self.failsafe
        if f is None:
            return "not tripped"
        return (f"position lost at {f.time_s:.1f} s in phase {f.phase}: {f.trigger.replace('_', ' ')} "
                f"{f.value:.2f} {f.unit} > {f.limit:g} {f.unit} ({f.px4})")

    def _photo_json(self, i: int) -> dict:
        """A visit's ``photo`` key, with a camera flown: its figure, or None (no photo)."""
        if self.photos is None:
            return {}
        figure = self.photos[i] if i < len(self.photos) else None
        return {"photo": None if figure is None else figure.to_json()}

    def _photo_row(self) -> tuple[str, str] | None:
        """The table's line about the photos, with a camera flown."""
        if self.photos is None:
            return None
        if self.targets_photographed is None:
            return "photos", f"none: {self.camera_warning}"
        gsd = [f.ground_sample_distance_m for f in self.photos if f is not None and f.in_frame]
        scale = f", {min(gsd):.3f}-{max(gsd):.3f} m per pixel" if gsd else ""
        return "photos", (f"{self.targets_photographed} of {self.targets_total} targets in frame at their dwell "
                          f"start{scale}")

    def table(self) -> str:
        """The end-of-run table, one quantity per line."""
        rows = [
            ("status", f"{self.status}: {self.message}"),
            ("targets reached", f"{self.targets_reached} / {self.targets_total}"),
            ("route", f"{self.algorithm} ({self.endpoints}): {'-'.join(self.order)}"),
            ("planned length", f"{self.planned_length_m:.1f} m (+ {self.climb_m:.1f} m climb, "
                               f"{self.descent_m:.1f} m descent)"),
            ("flown length", f"{self.flown_length_m:.1f} m"),
            ("mission time", f"{self.mission_time_s:.1f} s (estimated {self.estimated_mission_time_s:.1f} s)"),
            ("cross-track error", f"max {self.max_cross_track_m:.2f} m, RMS {self.rms_cross_track_m:.2f} m"),
            ("true miss", ", ".join(f"{name} {miss:.1f}" for name, miss in self.true_miss_m) + " m"
             if self.true_miss_m else "none flown to"),
            ("tilt, altitude", f"max tilt {self.max_tilt_deg:.1f} deg, max {self.max_altitude_deficit_m:.2f} m "
                               f"below the setpoint in the cruise ({self.max_altitude_deficit_est_m:.2f} m by "
                               f"the estimate)"),
            ("navigation error", f"horizontal max {self.nav_error_max_h_m:.2f} m, RMS {self.nav_error_rms_h_m:.2f} m"
                                 + (" (flown on truth)" if self.truth else "")),
            ("gate rejections", f"GPS position {self.rejected_gps_pos_h} horizontal, {self.rejected_gps_pos_v} "
                                f"vertical; GPS velocity {self.rejected_gps_vel}; barometer {self.rejected_baro}; "
                                f"resets to GPS {self.gps_resets}"),
            ("failsafe", self._failsafe_line()),
            ("energy (induced)", f"{self.energy_j / 1e3:.1f} kJ, mean {self.mean_power_w:.0f} W"),
            ("simulated / wall", f"{self.sim_time_s:.1f} s / {self.wall_time_s:.2f} s, "
                                 f"real-time factor {self.real_time_factor:.1f}"),
        ]
        if (photo_row := self._photo_row()) is not None:
            rows.append(photo_row)
        if self.recording:
            rows.append(("recording", f"{self.recording} ({self.pose_samples} samples)"))
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
