"""Flight control: from an estimated state and a setpoint to four rotor thrusts.

Imports neither MuJoCo nor rerun (nor ``sim/``): the same code runs in the simulator and on
a real vehicle's logged data.

* :mod:`controllers.pid`: the integral-separation PID element.
* :mod:`controllers.mixer`: control allocation from the airframe's geometry.
* :mod:`controllers.attitude`: thrust vector and yaw to attitude, attitude error.
* :mod:`controllers.gains`: typed gains, loaded from ``controllers/gains.yaml``.
* :mod:`controllers.cascade`: the position/velocity/attitude/rate cascade.
"""

from controllers.cascade import CascadeController, ControlCommand, Setpoint, VehicleStateLike
from controllers.errors import ParameterError
from controllers.gains import CascadeGains, GainsError, LoopRates, load_gains
from controllers.mixer import Airframe, Mixer, MixerResult
from controllers.pid import PID, PIDAxes, PIDGains, PIDState

__all__ = [
    "PID",
    "Airframe",
    "CascadeController",
    "CascadeGains",
    "ControlCommand",
    "GainsError",
    "LoopRates",
    "Mixer",
    "MixerResult",
    "PIDAxes",
    "PIDGains",
    "PIDState",
    "ParameterError",
    "Setpoint",
    "VehicleStateLike",
    "load_gains",
]
