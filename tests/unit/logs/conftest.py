"""Shared fixtures for the logs tests: real MAVLink frames from pymavlink's encoder."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

START_EPOCH_US = 1_700_000_000_000_000


def vehicle_frames(n_s: float = 3.0, rate_hz: int = 50) -> list[tuple[int, str, str, bytes]]:
    """(time_us, link, direction, raw) for a small flight: HEARTBEATs (mode changes), ATTITUDE,
    HIL_SENSOR on the sim link and a COMMAND_LONG from the GCS."""
    veh = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    out = []
    steps = int(n_s * rate_hz)
    for i in range(steps):
        t_us = i * 1_000_000 // rate_hz
        out.append(
            (
                t_us,
                "hil",
                "rx",
                bytes(
                    mavlink.MAVLink_hil_sensor_message(
                        t_us,
                        0.0,
                        0.0,
                        -9.81,
                        0.01 * i,
                        0.0,
                        0.0,
                        0.2,
                        0.0,
                        0.4,
                        1013.25,
                        0.0,
                        float(i),
                        25.0,
                        0x1FFF,
                        0,
                    ).pack(veh)
                ),
            )
        )
        out.append(
            (
                t_us + 10,
                "gcs",
                "tx",
                bytes(
                    mavlink.MAVLink_attitude_message(
                        t_us // 1000, 0.1 * math.sin(i / 10), 0.05, 1.0, 0.0, 0.0, 0.0
                    ).pack(veh)
                ),
            )
        )
        if i % rate_hz == 0:
            mode = (0, 4, 9)[(i // rate_hz) % 3]
            out.append(
                (
                    t_us + 20,
                    "gcs",
                    "tx",
                    bytes(
                        mavlink.MAVLink_heartbeat_message(
                            mavlink.MAV_TYPE_QUADROTOR,
                            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (128 if mode else 0),
                            mode,
                            mavlink.MAV_STATE_ACTIVE,
                            3,
                        ).pack(veh)
                    ),
                )
            )
            out.append(
                (
                    t_us + 30,
                    "gcs",
                    "rx",
                    bytes(
                        mavlink.MAVLink_heartbeat_message(
                            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
                        ).pack(gcs)
                    ),
                )
            )
    out.append(
        (
            steps * 20_000,
            "gcs",
            "rx",
            bytes(
                mavlink.MAVLink_command_long_message(
                    1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
                ).pack(gcs)
            ),
        )
    )
    return out


@pytest.fixture
def frames() -> list[tuple[int, str, str, bytes]]:
    return vehicle_frames()


def truth_sample(t_us: int) -> dict:
    """A plausible truth mapping: climbing, yawing vehicle."""
    t = t_us / 1e6
    yaw = 0.3 * t
    return {
        "pos_ned_m": [2.0 * t, 1.0 * t, -1.5 * t],
        "vel_ned_m_s": [2.0, 1.0, -1.5],
        "q_wxyz": [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)],
        "omega_frd_rad_s": [0.01, -0.02, 0.3],
        "motor_omega_rad_s": [800.0, 810.0, 805.0, 795.0],
        "rotor_thrust_n": [4.0, 4.1, 4.05, 3.95],
        "force_frd_n": [0.0, 0.0, -16.1],
        "moment_frd_nm": [0.001, -0.002, 0.01],
    }
