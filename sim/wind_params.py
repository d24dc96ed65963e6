"""SIM_WIND_* parameters -> the physics' `WindConfig`, applied at run time.

ArduPilot semantics: SIM_WIND_SPD (m/s) and SIM_WIND_DIR (deg, where the wind comes *from*,
0 = north) give the steady wind; SIM_WIND_DIR_Z (deg) tilts it (+ = air moving up);
SIM_WIND_TURB (m/s) is the turbulence standard deviation, passed to the Dryden model as a fixed
sigma on all three axes (the length scales keep the MIL-F-8785C altitude formulas). `--gust
SPEED,DURATION,START` adds 1-cosine gusts along the current wind direction.
"""

from __future__ import annotations

import math

import numpy as np

from sim.sim_params import SimParams


def wind_vector_ned_m_s(speed_m_s: float, from_dir_deg: float, elevation_deg: float) -> np.ndarray:
    """Air velocity (NED, m/s) for a wind of `speed_m_s` coming from `from_dir_deg`.

    `from_dir_deg` = 0 means from the north (air moves south); `elevation_deg` > 0 tilts the air
    velocity upward (an updraft: NED down component < 0).
    """
    d = math.radians(from_dir_deg)
    z = math.radians(elevation_deg)
    horizontal = speed_m_s * math.cos(z)
    return np.array(
        [-horizontal * math.cos(d), -horizontal * math.sin(d), -speed_m_s * math.sin(z)]
    )


class WindBinding:
    """Builds `WindConfig`s from SIM_WIND_* values and pushes them into a model.

    `gusts`: (speed m/s, duration s, start s of sim time) tuples along the wind direction.
    `model` is bound after construction (the model needs the first config to be built).
    """

    def __init__(self, gusts: tuple[tuple[float, float, float], ...] = ()) -> None:
        self.gusts = tuple(gusts)
        self.model = None  # sim.physics.VehicleModel once bound

    def config(self, params: SimParams):
        """The WindConfig the parameters describe."""
        from sim.physics import WindConfig
        from sim.physics.environment import Gust

        direction = params.get("SIM_WIND_DIR")
        elevation = params.get("SIM_WIND_DIR_Z")
        steady = wind_vector_ned_m_s(params.get("SIM_WIND_SPD"), direction, elevation)
        gusts = tuple(
            Gust(
                start_s=start,
                duration_s=duration,
                peak_ned_m_s=tuple(float(v) for v in wind_vector_ned_m_s(speed, direction, 0.0)),
            )
            for speed, duration, start in self.gusts
        )
        sigma = params.get("SIM_WIND_TURB")
        return WindConfig(
            steady_ned_m_s=(float(steady[0]), float(steady[1]), float(steady[2])),
            gusts=gusts,
            turbulence_sigma_m_s=sigma if sigma > 0.0 else None,
            turbulence_sigma_w_m_s=sigma if sigma > 0.0 else None,
        )

    def apply(self, params: SimParams) -> None:
        """Push the current parameters into the bound model (no-op before binding)."""
        if self.model is not None:
            self.model.set_wind(self.config(params))
