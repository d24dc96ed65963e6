"""Flight modes, one file each (ArduCopter mode_*.cpp), wire numbers in `CopterMode`."""

from fcu.core.modes.althold import AltHoldMode
from fcu.core.modes.auto import AutoMode
from fcu.core.modes.base import CopterMode, FlightMode, ModeContext, Setpoints
from fcu.core.modes.brake import BrakeMode
from fcu.core.modes.guided import GuidedMode
from fcu.core.modes.land import LandMode
from fcu.core.modes.loiter import LoiterMode
from fcu.core.modes.rtl import RtlMode
from fcu.core.modes.stabilize import StabilizeMode

MODE_CLASSES: dict[CopterMode, type[FlightMode]] = {
    CopterMode.STABILIZE: StabilizeMode,
    CopterMode.ALT_HOLD: AltHoldMode,
    CopterMode.GUIDED: GuidedMode,
    CopterMode.LOITER: LoiterMode,
    CopterMode.RTL: RtlMode,
    CopterMode.LAND: LandMode,
    CopterMode.BRAKE: BrakeMode,
    CopterMode.AUTO: AutoMode,
}

__all__ = [
    "MODE_CLASSES",
    "AltHoldMode",
    "AutoMode",
    "BrakeMode",
    "CopterMode",
    "FlightMode",
    "GuidedMode",
    "LandMode",
    "LoiterMode",
    "ModeContext",
    "RtlMode",
    "Setpoints",
    "StabilizeMode",
]
