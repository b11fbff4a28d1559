"""The mission an autopilot flies, as the exported files carry it.

A take-off to the cruise altitude over home, one NAV_WAYPOINT per target in the
flight's order (:mod:`planner.flight_order`), then RTL with ``mission.return_home``,
else LAND at the last target. Each waypoint: hold = ``mission.dwell_s``, acceptance
radius = ``mission.acceptance_radius_m``, altitude = ``mission.cruise_altitude_m`` relative
to home (MAV_FRAME_GLOBAL_RELATIVE_ALT, 3), yaw NaN (the autopilot's own choice) or the
fixed ``mission.heading_deg`` converted to MAVLink's convention.

Angles: the scenario's ``heading_deg`` is ENU yaw, degrees counter-clockwise from east;
MAVLink's yaw is degrees clockwise from north: yaw = (90 - heading) mod 360.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink

from planner.flight_order import flight_order
from planner.scenario import Scenario, ScenarioError

# QGroundControl's firmwareType (MAV_AUTOPILOT): 12 PX4, 3 ArduPilot; vehicleType
# (MAV_TYPE): 2 quadrotor. The items are MAVLink common commands that both stacks fly; a
# .plan names the firmware so that QGroundControl loads it for that autopilot.
# ArduCopter reads only NAV_WAYPOINT's hold, lat, lon and alt (ArduCopter's
# command_description.txt): its acceptance radius is its own WPNAV_RADIUS and the yaw
# follows WP_YAW_BEHAVIOR.
FIRMWARE_TYPES = {"px4": mavlink.MAV_AUTOPILOT_PX4, "ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA}
FIRMWARE_PX4 = FIRMWARE_TYPES["px4"]
VEHICLE_QUADROTOR = mavlink.MAV_TYPE_QUADROTOR


class MissionSettings(Protocol):
    """The keys of the scenario's ``mission`` section that an exported mission carries:
    ``sim.scenario.MissionConfig`` has them (their meanings, units, defaults and checks
    are there; planner does not import sim, so the type is named by its attributes)."""

    cruise_altitude_m: float
    speed_m_s: float
    dwell_s: float
    acceptance_radius_m: float
    return_home: bool
    heading_deg: float | None


@dataclass(frozen=True)
class MissionItem:
    """One MAVLink mission item: command, frame, params [p1, p2, p3, p4, lat, lon, alt]."""

    command: int
    frame: int
    params: tuple[float, float, float, float, float, float, float]
    has_position: bool


@dataclass(frozen=True)
class ExportMission:
    """A mission to write.

    Attributes:
        name: the scenario's name.
        home: ``(3,)`` lon deg, lat deg, h m of the take-off point.
        names: target names in visiting order.
        targets: ``(n, 3)`` lon, lat, h of the targets in visiting order.
        route: ``(k, 3)`` lon, lat, h of the planned path: home, the waypoints at the
            cruise altitude above home (and home again with return_home).
        items: the mission items after home (take-off, waypoints, RTL or LAND).
        speed_m_s: the cruise speed, m/s.
        firmware_type: the autopilot the .plan is for (MAV_AUTOPILOT, FIRMWARE_TYPES).
        vehicle_type: the vehicle (MAV_TYPE).
    """

    name: str
    home: NDArray
    names: tuple[str, ...]
    targets: NDArray
    route: NDArray
    items: tuple[MissionItem, ...]
    speed_m_s: float
    firmware_type: int = FIRMWARE_PX4
    vehicle_type: int = VEHICLE_QUADROTOR

    def first_visits(self) -> list[tuple[int, str, NDArray]]:
        """(visiting index from 1, name, lon/lat/h) of each target once, at its first visit
        (a closed tour visits its start again at the end: the route shows that)."""
        seen: set[str] = set()
        out = []
        for k, (name, point) in enumerate(zip(self.names, self.targets)):
            if name not in seen:
                seen.add(name)
                out.append((k + 1, name, point))
        return out


def mavlink_yaw_deg(heading_deg: float | None) -> float:
    """MAVLink yaw (deg clockwise from north) of an ENU heading (deg counter-clockwise from east); NaN for None."""
    if heading_deg is None:
        return math.nan
    return (90.0 - heading_deg) % 360.0


def build_mission(scenario: Scenario, settings: MissionSettings, endpoints_given: bool,
                  algorithm: str | None = None, seed: int = 0, firmware: str = "px4") -> ExportMission:
    """Plan the flight's order over a geodetic scenario's targets and lay out its mission
    for ``firmware`` (a key of FIRMWARE_TYPES).

    Raises:
        ScenarioError: local targets (no longitude and latitude to write).
        PlannerError: the planner refused.
    """
    t = scenario.targets
    if t.kind != "geodetic" or scenario.frame is None:
        raise ScenarioError(scenario.path, "targets", "local x/y targets have no longitude and latitude: "
                            "a mission file needs geodetic targets (lon, lat)")
    world = t.enu_m - scenario.home_enu_m
    fo = flight_order(world, scenario.planner, endpoints_given, settings.return_home, algorithm, seed)
    frame = scenario.frame
    home = np.array([frame.lon0_deg, frame.lat0_deg, frame.h0_m], dtype=float)
    targets = t.geodetic[fo.order]
    alt = settings.cruise_altitude_m
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    yaw = mavlink_yaw_deg(settings.heading_deg)
    items = [MissionItem(mavlink.MAV_CMD_NAV_TAKEOFF, rel, (0.0, 0.0, 0.0, math.nan, home[1], home[0], alt), True)]
    items += [MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, rel,
                          (settings.dwell_s, settings.acceptance_radius_m, 0.0, yaw, lat, lon, alt), True)
              for lon, lat, _ in targets]
    if settings.return_home:
        items.append(MissionItem(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_FRAME_MISSION, (0.0,) * 7, False))
    else:
        lon, lat = targets[-1, 0], targets[-1, 1]
        items.append(MissionItem(mavlink.MAV_CMD_NAV_LAND, rel, (0.0, 0.0, 0.0, math.nan, lat, lon, 0.0), True))
    cruise_h = home[2] + alt
    route = [home, *([lon, lat, cruise_h] for lon, lat, _ in targets)]
    if settings.return_home:
        route.append(np.array([home[0], home[1], cruise_h]))
    return ExportMission(scenario.name, home, tuple(t.names[i] for i in fo.order), targets, np.array(route, dtype=float),
                         tuple(items), settings.speed_m_s, FIRMWARE_TYPES[firmware])
