"""Typed gains of the cascade and their loading from YAML.

The defaults for ``models/quad.xml`` are in ``controllers/gains.yaml`` (the rationale of
each number is commented there). A gains file given by the user, then a mapping (a
scenario's ``controller:`` section), are merged over the defaults key by key, so either
may set a single gain::

    gains = load_gains()                                   # the defaults
    gains = load_gains("my_gains.yaml")                    # a file over the defaults
    gains = load_gains(overrides={"position": {"xy": {"kp": 1.0}}}, overrides_source="scenario.yaml")

Every problem raises :class:`GainsError`, whose message is one line naming the source and
the dotted key: ``my_gains.yaml: velocity.xy.kpp: unknown key (expected one of ...)``.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from controllers.errors import ParameterError
from controllers.pid import PIDGains
from core.yamlfile import YamlFileError, read_yaml

DEFAULT_GAINS_PATH = Path(__file__).resolve().with_name("gains.yaml")

# Rates the issue requires of the loops (issue 4): rate loop at the IMU rate, >= 250 Hz;
# attitude >= 100 Hz; position and velocity >= 25 Hz.
MIN_RATE_HZ = {"rate_hz": 250.0, "attitude_hz": 100.0, "position_hz": 25.0}


class GainsError(ValueError):
    """Gains that cannot be used. ``str(err)`` is one line: ``source: key: problem``."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source, self.key, self.problem = str(source), key, problem
        where = f"{self.source}: {key}" if key else self.source
        super().__init__(f"{where}: {problem}")


@dataclass(frozen=True)
class LoopRates:
    """Update rates of the loops, Hz; the controller runs each loop when it is due.

    Attributes:
        rate_hz: body-rate loop and mixer (the IMU rate).
        attitude_hz: attitude loop.
        position_hz: position and velocity loops.
    """

    rate_hz: float = 500.0
    attitude_hz: float = 250.0
    position_hz: float = 50.0

    def __post_init__(self) -> None:
        for name, minimum in MIN_RATE_HZ.items():
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= minimum):
                raise ParameterError("LoopRates", name, f"must be >= {minimum:g} Hz, got {value}")
        if not self.attitude_hz <= self.rate_hz:
            raise ParameterError("LoopRates", "attitude_hz", "must not exceed rate_hz")
        if not self.position_hz <= self.attitude_hz:
            raise ParameterError("LoopRates", "position_hz", "must not exceed attitude_hz")


@dataclass(frozen=True)
class TranslationGains:
    """A translational loop: one PID for each horizontal axis (east, north), one vertical."""

    xy: PIDGains
    z: PIDGains


@dataclass(frozen=True)
class RotationGains:
    """A rotational loop: one PID for roll and pitch (symmetric airframe), one for yaw."""

    roll_pitch: PIDGains
    yaw: PIDGains


@dataclass(frozen=True)
class Limits:
    """Limits and priorities of the setpoint generation (PX4's names beside ours).

    Attributes:
        max_tilt_deg: largest angle between body z and world up, deg, in (0, 80]
            (``MPC_TILTMAX_AIR``).
        yaw_rate_auto_max_deg_s: fastest rate at which the heading setpoint follows the
            mission's, deg/s, > 0; ``.inf`` follows it at once (``MPC_YAWRAUTO_MAX``, PX4's
            default 45 deg/s).
        yaw_weight: share of a yaw error the attitude loop turns together with the tilt, in
            (0, 1]; 1 is the full attitude error (``MC_YAW_WEIGHT``, PX4's default 0.4;
            see :mod:`controllers.attitude`).
    """

    max_tilt_deg: float = 35.0
    yaw_rate_auto_max_deg_s: float = 45.0
    yaw_weight: float = 0.4

    def __post_init__(self) -> None:
        if not 0.0 < self.max_tilt_deg <= 80.0:
            raise ParameterError("Limits", "max_tilt_deg", f"must be in (0, 80], got {self.max_tilt_deg}")
        if not self.yaw_rate_auto_max_deg_s > 0.0:
            raise ParameterError("Limits", "yaw_rate_auto_max_deg_s",
                                 f"must be > 0 (.inf: no limit), got {self.yaw_rate_auto_max_deg_s}")
        if not 0.0 < self.yaw_weight <= 1.0:
            raise ParameterError("Limits", "yaw_weight", f"must be in (0, 1], got {self.yaw_weight}")

    @property
    def max_tilt_rad(self) -> float:
        """The tilt limit, rad."""
        return math.radians(self.max_tilt_deg)


@dataclass(frozen=True)
class CascadeGains:
    """All gains of the cascade.

    Attributes:
        rates: loop rates.
        position: position loop, error m, output velocity setpoint m/s.
        velocity: velocity loop, error m/s, output acceleration m/s^2 (vertical: about
            hover).
        attitude: attitude loop, error rad (body rotation vector), output body-rate
            setpoint rad/s.
        rate: body-rate loop, error rad/s, output angular acceleration rad/s^2 (times
            the inertia gives the torque).
        limits: tilt limit.
    """

    rates: LoopRates
    position: TranslationGains
    velocity: TranslationGains
    attitude: RotationGains
    rate: RotationGains
    limits: Limits

    def without_integral_separation(self) -> CascadeGains:
        """The same gains with every loop integrating always (``epsilon=None``)."""
        return replace(
            self,
            position=TranslationGains(self.position.xy.without_separation(), self.position.z.without_separation()),
            velocity=TranslationGains(self.velocity.xy.without_separation(), self.velocity.z.without_separation()),
            attitude=RotationGains(
                self.attitude.roll_pitch.without_separation(), self.attitude.yaw.without_separation()
            ),
            rate=RotationGains(self.rate.roll_pitch.without_separation(), self.rate.yaw.without_separation()),
        )


def read_gains_file(path: str | Path) -> dict[str, Any]:
    """Read a gains YAML file (safe loader, no duplicate keys) as a mapping.

    Raises:
        GainsError: missing or unreadable file, malformed YAML, not a mapping.
    """
    try:
        doc = read_yaml(path)
    except YamlFileError as err:
        raise GainsError(path, "", err.problem) from None
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise GainsError(path, "", f"expected a mapping of gains, got {type(doc).__name__}")
    return doc


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


_OPTIONAL_NUMBER_FIELDS = ("epsilon", "d_cutoff_hz")


def _check_layer(cls: type, doc: Any, prefix: str, source: str, origin: dict[str, str]) -> None:
    """Check one layer (partial allowed) against the schema of ``cls``; record leaf origins."""
    if not isinstance(doc, Mapping):
        raise GainsError(source, prefix, f"expected a mapping, got {type(doc).__name__}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in fields(cls)]
    for key, value in doc.items():
        dotted = f"{prefix}.{key}" if prefix else str(key)
        if key not in names:
            raise GainsError(source, dotted, f"unknown key (expected one of: {', '.join(names)})")
        kind = hints[key]
        if is_dataclass(kind):
            _check_layer(kind, value, dotted, source, origin)
            continue
        if kind is str:
            if not isinstance(value, str):
                raise GainsError(source, dotted, f"expected a string, got {value!r}")
        elif value is None and key in _OPTIONAL_NUMBER_FIELDS:
            pass
        elif not _is_number(value):
            allowed = "a number or null" if key in _OPTIONAL_NUMBER_FIELDS else "a number"
            raise GainsError(source, dotted, f"expected {allowed}, got {value!r}")
        elif math.isnan(value):
            raise GainsError(source, dotted, "expected a number, got NaN")
        origin[dotted] = source


def _merge(base: Mapping, over: Mapping) -> dict:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _build(cls: type, doc: Mapping, prefix: str, origin: dict[str, str], default_source: str):
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in fields(cls):
        dotted = f"{prefix}.{f.name}" if prefix else f.name
        if is_dataclass(hints[f.name]):
            if f.name not in doc:
                raise GainsError(default_source, dotted, "missing")
            kwargs[f.name] = _build(hints[f.name], doc[f.name], dotted, origin, default_source)
        elif f.name in doc:
            value = doc[f.name]
            kwargs[f.name] = value if hints[f.name] is str or value is None else float(value)
    try:
        return cls(**kwargs)
    except ParameterError as err:
        key = f"{prefix}.{err.field}" if prefix else err.field
        raise GainsError(origin.get(key, default_source), key, err.problem) from None


def gains_from_layers(layers: list[tuple[str, Mapping]]) -> CascadeGains:
    """Merge mappings in order (later wins, key by key) and build the typed gains.

    Args:
        layers: ``(source name, mapping)`` pairs; the source names appear in errors.

    Raises:
        GainsError: an unknown key, a non-number, a missing section or an invalid value,
            naming the source and the dotted key.
    """
    origin: dict[str, str] = {}
    merged: dict = {}
    for source, doc in layers:
        _check_layer(CascadeGains, doc, "", source, origin)
        merged = _merge(merged, doc)
    return _build(CascadeGains, merged, "", origin, layers[0][0] if layers else "gains")


def load_gains(
    path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    *,
    overrides_source: str = "overrides",
) -> CascadeGains:
    """Load the default gains, a gains file merged over them, then an override mapping.

    Args:
        path: a gains YAML file (any subset of the keys of ``controllers/gains.yaml``);
            None for the defaults alone.
        overrides: a mapping of the same shape (for example a scenario's ``controller:``
            section), merged last.
        overrides_source: the name given to ``overrides`` in error messages (the
            scenario's file name).

    Returns:
        The typed, validated gains.

    Raises:
        GainsError: see :func:`gains_from_layers`; also a missing or malformed file.
    """
    layers: list[tuple[str, Mapping]] = [(str(DEFAULT_GAINS_PATH), read_gains_file(DEFAULT_GAINS_PATH))]
    if path is not None:
        layers.append((str(path), read_gains_file(path)))
    if overrides is not None:
        layers.append((overrides_source, overrides))
    return gains_from_layers(layers)
