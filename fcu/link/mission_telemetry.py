"""Telemetry of the missions issue: MISSION_CURRENT, FENCE_STATUS, POSITION_TARGET_*, SYS_STATUS.

A `TelemetrySource` subclass: the base builders stay as they are; this adds the builders the
EXTENDED_STATUS stream group already names (MISSION_CURRENT, FENCE_STATUS,
POSITION_TARGET_GLOBAL_INT) plus POSITION_TARGET_LOCAL_NED, and sets SYS_STATUS's GEOFENCE bit
(present when a fence type is configured, enabled with FENCE_ENABLE, healthy while not
breached), as ArduPilot does. The position target is the GUIDED target or the AUTO leg's
destination (the message is not sent in other modes, like ArduCopter).
SIM_STATE carries the simulator's ground truth (from HIL_STATE_QUATERNION), as ArduPilot SITL
offers it, so a GCS or a test can compare the estimate with reality; it is in no stream group,
ask for it with MAV_CMD_SET_MESSAGE_INTERVAL.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.estimator.geodesy import ne_m_to_lla
from fcu.core.geometry import quat_to_euler
from fcu.link.telemetry import S_FENCE, TelemetrySource

_M = mavlink2
U16_MAX = 65535
IGNORE_POS = 1 | 2 | 4
IGNORE_VEL = 8 | 16 | 32
IGNORE_ACC = 64 | 128 | 256
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048


def _f(v: float | None) -> float:
    return 0.0 if v is None else float(v)


def mission_current_message(autopilot) -> mavlink2.MAVLink_message:
    """MISSION_CURRENT: seq of the active command, total items without home (UINT16_MAX when
    there is no mission), MISSION_STATE, and 1 in AUTO / 2 suspended."""
    seq, count, state, in_auto = autopilot.mission_progress
    total = count - 1 if count > 1 else U16_MAX
    return _M.MAVLink_mission_current_message(
        max(0, min(U16_MAX, seq)), total, int(state), 1 if in_auto else 2
    )


class MissionTelemetrySource(TelemetrySource):
    """TelemetrySource plus mission, fence, position-target and sim-truth messages."""

    def sim_state(self):
        t = self.truth
        if t is None:
            return None
        w, x, y, z = t.q_wxyz
        r, p, yaw = quat_to_euler(t.q_wxyz)
        ax, ay, az = t.accel_frd_m_s2
        gx, gy, gz = t.omega_frd_rad_s
        vn, ve, vd = t.vel_ned_m_s
        return _M.MAVLink_sim_state_message(
            w, x, y, z, r, p, yaw, ax, ay, az, gx, gy, gz, t.lat_deg, t.lon_deg, t.alt_amsl_m,
            0.0, 0.0, vn, ve, vd, int(round(t.lat_deg * 1e7)), int(round(t.lon_deg * 1e7)),
        )  # fmt: skip

    def sys_status(self):
        msg = super().sys_status()
        ap = self.autopilot
        if ap.fence_present:
            msg.onboard_control_sensors_present |= S_FENCE
            if ap.fence_enabled:
                msg.onboard_control_sensors_enabled |= S_FENCE
            if not ap.fence.breaches:
                msg.onboard_control_sensors_health |= S_FENCE
        return msg

    def mission_current(self):
        return mission_current_message(self.autopilot)

    def fence_status(self):
        ap = self.autopilot
        if not ap.fence_enabled:
            return None  # ArduPilot sends FENCE_STATUS only with the fence enabled
        f = ap.fence
        return _M.MAVLink_fence_status_message(
            1 if f.breaches else 0, min(U16_MAX, f.breach_count), int(f.last_breach_type),
            (f.breach_time_us // 1000) & 0xFFFFFFFF, _M.FENCE_MITIGATE_NONE,
        )  # fmt: skip

    def _target(self):
        kind, pos, vel, yaw = self.autopilot.target_report()
        if kind == "none":
            return None
        mask = IGNORE_ACC | IGNORE_YAW_RATE
        if pos is None:
            mask |= IGNORE_POS
        if vel is None:
            mask |= IGNORE_VEL
        if yaw is None:
            mask |= IGNORE_YAW
        return mask, pos, vel, yaw

    def position_target_local_ned(self):
        t = self._target()
        if t is None:
            return None
        mask, pos, vel, yaw = t
        p = pos or (0.0, 0.0, 0.0)
        v = vel or (0.0, 0.0, 0.0)
        return _M.MAVLink_position_target_local_ned_message(
            self.time_boot_ms, _M.MAV_FRAME_LOCAL_NED, mask, p[0], p[1], p[2], v[0], v[1], v[2],
            0.0, 0.0, 0.0, _f(yaw), 0.0,
        )  # fmt: skip

    def position_target_global_int(self):
        t = self._target()
        origin = self.autopilot.estimator.origin
        if t is None or origin is None:
            return None
        mask, pos, vel, yaw = t
        lat = lon = 0
        alt = 0.0
        if pos is not None:
            la, lo = ne_m_to_lla(pos[0], pos[1], origin[0], origin[1])
            lat, lon = int(round(la * 1e7)), int(round(lo * 1e7))
            home = self.status.home
            home_alt = home.alt_amsl_m if home is not None else origin[2]
            alt = origin[2] - pos[2] - home_alt  # relative to home
        v = vel or (0.0, 0.0, 0.0)
        return _M.MAVLink_position_target_global_int_message(
            self.time_boot_ms, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask, lat, lon, alt,
            v[0], v[1], v[2], 0.0, 0.0, 0.0, _f(yaw), 0.0,
        )  # fmt: skip

    def builders(self) -> dict[str, Callable[[], mavlink2.MAVLink_message | None]]:
        out = super().builders()
        out.update(
            {
                "SYS_STATUS": self.sys_status,
                "MISSION_CURRENT": self.mission_current,
                "FENCE_STATUS": self.fence_status,
                "POSITION_TARGET_LOCAL_NED": self.position_target_local_ned,
                "POSITION_TARGET_GLOBAL_INT": self.position_target_global_int,
                "SIM_STATE": self.sim_state,
            }
        )
        return out
