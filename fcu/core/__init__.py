"""fcu control core: pure estimator, controllers, modes, arming, failsafes, parameters."""

from fcu.core.autopilot import Autopilot
from fcu.core.commands import CommandResult, PilotInput, Severity
from fcu.core.modes.base import CopterMode
from fcu.core.params import ParamError, ParameterStore
from fcu.core.sensors import (
    BaroSample,
    BatterySample,
    GpsSample,
    ImuSample,
    MagSample,
    SensorFrame,
    TruthSample,
)
from fcu.core.status import LandedState, MavState, MotorOutputs, VehicleStatus

__all__ = [
    "Autopilot",
    "BaroSample",
    "BatterySample",
    "CommandResult",
    "CopterMode",
    "GpsSample",
    "ImuSample",
    "LandedState",
    "MagSample",
    "MavState",
    "MotorOutputs",
    "ParamError",
    "ParameterStore",
    "PilotInput",
    "SensorFrame",
    "Severity",
    "TruthSample",
    "VehicleStatus",
]
