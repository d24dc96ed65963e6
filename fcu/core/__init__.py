"""fcu control core: pure estimator, controllers, modes, arming, failsafes, parameters."""

from fcu.core.kernel_cache import drop_stale_kernel_caches

drop_stale_kernel_caches()  # before any kernel module loads its numba cache

from fcu.core.autopilot import Autopilot  # noqa: E402
from fcu.core.commands import CommandResult, PilotInput, Severity  # noqa: E402
from fcu.core.modes.base import CopterMode  # noqa: E402
from fcu.core.params import ParamError, ParameterStore  # noqa: E402
from fcu.core.sensors import (  # noqa: E402
    BaroSample,
    BatterySample,
    GpsSample,
    ImuSample,
    MagSample,
    SensorFrame,
    TruthSample,
)
from fcu.core.status import LandedState, MavState, MotorOutputs, VehicleStatus  # noqa: E402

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
