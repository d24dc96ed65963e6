"""Sensor frames of a vehicle standing still at a fixed place, for core tests without physics."""

import pytest

from fcu.core.sensors import (
    BaroSample,
    BatterySample,
    GpsSample,
    ImuSample,
    MagSample,
    SensorFrame,
)

G = 9.80665
LAT0, LON0, ALT0 = -35.363261, 149.165230, 584.0


def standing_frame(
    i: int,
    *,
    voltage_v: float = 16.0,
    gps: bool = True,
    baro: bool = True,
    mag: bool = True,
    fix_type: int = 3,
    alt_m: float = ALT0,
) -> SensorFrame:
    """Frame i at 400 Hz: IMU every frame, baro 50 Hz, mag 100 Hz, GPS and battery 10 Hz."""
    t = 1_000 + i * 2_500
    pressure = 101_325.0 * (1.0 - alt_m / 44_330.77) ** (1.0 / 0.190263)
    return SensorFrame(
        t,
        ImuSample(t, (0.0, 0.0, -G), (0.0, 0.0, 0.0)),
        BaroSample(t, pressure, 15.0) if baro and i % 8 == 0 else None,
        MagSample(t, (0.25, 0.0, 0.4)) if mag and i % 4 == 0 else None,
        GpsSample(t, fix_type, LAT0, LON0, alt_m, (0.0, 0.0, 0.0), 0.8, 1.2, 14)
        if gps and i % 40 == 0
        else None,
        BatterySample(t, voltage_v, 1.0, 90.0) if i % 40 == 0 else None,
    )


@pytest.fixture
def frames():
    return standing_frame
