"""sim.physics: the pure physics core (paper model: rigid body, DC motors, rotor aero, wind).

Public API: `load_airframe`, `list_airframes`, `AirframeError`, `Airframe`,
`EnvironmentConfig`, `WindConfig`, `Gust`, `VehicleModel`, `VehicleState`, `VehicleView`
(the lockstep fast path's live read-out), and the numba
kernel `step(x, u, dt_s, p, noise) -> x_new` with `build_params`; `linearize_hover`,
`impulse_response_comparison` and `render_impulse_comparison` (the paper's sec. 1 check).
"""

from sim.physics.kernel_cache import drop_stale_kernel_caches

drop_stale_kernel_caches()  # before any kernel module loads its numba cache

from sim.physics.airframe import (  # noqa: E402
    Airframe,
    AirframeError,
    BatteryParams,
    MotorParams,
    RotorParams,
    list_airframes,
    load_airframe,
)
from sim.physics.dynamics import advance_n, outputs, step  # noqa: E402
from sim.physics.environment import EnvironmentConfig, Gust, WindConfig, isa_density_kg_m3  # noqa: E402
from sim.physics.linearize import (  # noqa: E402
    ImpulseComparison,
    impulse_response_comparison,
    linearize_hover,
    render_impulse_comparison,
)
from sim.physics.params import build_params  # noqa: E402
from sim.physics.state import VehicleState  # noqa: E402
from sim.physics.vehicle import VehicleModel  # noqa: E402
from sim.physics.view import VehicleView  # noqa: E402

__all__ = [
    "Airframe",
    "AirframeError",
    "BatteryParams",
    "EnvironmentConfig",
    "Gust",
    "ImpulseComparison",
    "MotorParams",
    "RotorParams",
    "VehicleModel",
    "VehicleState",
    "VehicleView",
    "WindConfig",
    "advance_n",
    "build_params",
    "impulse_response_comparison",
    "isa_density_kg_m3",
    "linearize_hover",
    "list_airframes",
    "load_airframe",
    "outputs",
    "render_impulse_comparison",
    "step",
]
