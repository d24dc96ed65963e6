"""MAVLink sender: policy setpoints and actions -> an ArduCopter-style vehicle, via pymavlink.

- `guided()` switches to GUIDED (custom mode 4) with MAV_CMD_DO_SET_MODE;
- attitude mode streams SET_ATTITUDE_TARGET: quaternion from (roll, pitch, yaw setpoint), body
  yaw rate, roll/pitch rates ignored; thrust uses ArduCopter's climb-rate semantics (GUIDED,
  GUID_OPTIONS bit 3 clear): 0.5 = hold altitude, 1 = climb at `max_climb_m_s`, 0 = descend;
  the yaw setpoint integrates the commanded yaw rate from the vehicle's last reported yaw;
- velocity mode streams SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_BODY_OFFSET_NED with only
  vx, vy, vz and yaw rate used (type_mask 0x5C7);
- actions: ARM (MAV_CMD_COMPONENT_ARM_DISARM), TAKEOFF (MAV_CMD_NAV_TAKEOFF, altitude in
  metres), LAND (mode LAND, custom mode 9);
- a GCS HEARTBEAT once per second (`tick`).

Callers stream at the camera rate (>= 10 Hz at 30 fps); `tick(now)` re-sends the last setpoint
whenever `min_rate_hz` would otherwise be missed. Time is injected (`now_s`).
"""

from __future__ import annotations

import math
import secrets
from dataclasses import dataclass

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.connection import open_mavlink2
from gcs.gesture.policy import Action, ControlMode, Setpoint

COPTER_MODE_GUIDED = 4
COPTER_MODE_LAND = 9
ATTITUDE_TYPE_MASK = (
    mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
)
VELOCITY_TYPE_MASK = 0x5C7  # ignore x,y,z, accelerations and yaw; use vx,vy,vz and yaw rate


class SenderError(RuntimeError):
    """The MAVLink connection could not be opened or the vehicle did not answer."""


def euler_to_quaternion_wxyz(roll_rad: float, pitch_rad: float, yaw_rad: float) -> list[float]:
    """ZYX Euler angles -> unit quaternion (w, x, y, z), body FRD -> world NED."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def thrust_from_climb(climb_m_s: float, max_climb_m_s: float) -> float:
    """ArduCopter GUIDED thrust-as-climb-rate: 0.5 hold, 0..1 = full descent..full climb."""
    if max_climb_m_s <= 0:
        raise ValueError("max_climb_m_s must be positive")
    return min(1.0, max(0.0, 0.5 + 0.5 * climb_m_s / max_climb_m_s))


@dataclass
class SenderStats:
    """Counts of what went out, for the status line and tests."""

    setpoints: int = 0
    heartbeats: int = 0
    commands: int = 0


class MavlinkSender:
    """Streams gesture setpoints over one pymavlink connection (any pymavlink URL)."""

    def __init__(
        self,
        connection: mavutil.mavfile,
        *,
        target_system: int = 1,
        target_component: int = 1,
        max_climb_m_s: float = 1.0,
        min_rate_hz: float = 10.0,
        takeoff_alt_m: float = 2.5,
    ) -> None:
        self.conn = connection
        self.target_system = target_system
        self.target_component = target_component
        self.max_climb_m_s = max_climb_m_s
        self.min_period_s = 1.0 / min_rate_hz
        self.takeoff_alt_m = takeoff_alt_m
        self.stats = SenderStats()
        self.vehicle_yaw_rad = 0.0
        self._yaw_sp_rad: float | None = None
        self._last: Setpoint | None = None
        self._last_send_s: float | None = None
        self._last_heartbeat_s: float | None = None
        self._boot_s: float | None = None

    @classmethod
    def connect(cls, url: str, *, source_system: int = 255, **kw: float) -> MavlinkSender:
        """Open a pymavlink URL (tcp:HOST:PORT, udpout:HOST:PORT, udpin:..., serial)."""
        try:
            conn = open_mavlink2(
                url, source_system=source_system, source_component=190, autoreconnect=True
            )
        except Exception as exc:  # pymavlink raises bare OSError/ValueError/socket errors
            raise SenderError(f"cannot open MAVLink connection {url!r}: {exc}") from exc
        conn.mav.seq = secrets.randbelow(256)  # see gcs.connection: no byte-identical reruns
        return cls(conn, **kw)  # type: ignore[arg-type]

    def wait_vehicle(self, timeout_s: float = 10.0) -> None:
        """Block until a vehicle HEARTBEAT arrives; learn its system id."""
        self.heartbeat_now()
        msg = self.conn.wait_heartbeat(timeout=timeout_s)
        if msg is None:
            raise SenderError(f"no HEARTBEAT from a vehicle within {timeout_s:.0f} s")
        self.target_system = msg.get_srcSystem()
        self.target_component = msg.get_srcComponent()

    def poll(self) -> None:
        """Read pending messages without blocking; keep the vehicle's yaw (ATTITUDE)."""
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            if msg.get_type() == "ATTITUDE":
                self.vehicle_yaw_rad = float(msg.yaw)

    def heartbeat_now(self) -> None:
        """Send a GCS heartbeat."""
        self.conn.mav.heartbeat_send(
            mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE
        )
        self.stats.heartbeats += 1

    def _command(self, command: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.conn.mav.command_long_send(self.target_system, self.target_component, command, 0, *p)
        self.stats.commands += 1

    def set_mode(self, custom_mode: int) -> None:
        """MAV_CMD_DO_SET_MODE with an ArduCopter custom mode number."""
        self._command(
            mavlink2.MAV_CMD_DO_SET_MODE,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            float(custom_mode),
        )

    def guided(self) -> None:
        """Switch the vehicle to GUIDED (where it accepts setpoint streams)."""
        self.set_mode(COPTER_MODE_GUIDED)

    def act(self, action: Action) -> None:
        """Send the MAVLink command(s) for one policy action."""
        if action is Action.ARM:
            self.guided()
            self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        elif action is Action.TAKEOFF:
            self.guided()
            self._command(mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, self.takeoff_alt_m)
        elif action is Action.LAND:
            self.set_mode(COPTER_MODE_LAND)
        else:  # pragma: no cover - Action is closed
            raise ValueError(f"unknown action {action!r}")

    def send(self, setpoint: Setpoint, now_s: float) -> None:
        """Stream one setpoint now (time_boot_ms from the injected clock)."""
        if self._boot_s is None:
            self._boot_s = now_s
        dt_s = 0.0 if self._last_send_s is None else max(0.0, now_s - self._last_send_s)
        boot_ms = int((now_s - self._boot_s) * 1000) & 0xFFFFFFFF
        if setpoint.mode is ControlMode.ATTITUDE:
            if self._yaw_sp_rad is None or self._last is None or self._last.mode != setpoint.mode:
                self._yaw_sp_rad = self.vehicle_yaw_rad
            self._yaw_sp_rad = _wrap_pi(self._yaw_sp_rad + setpoint.yaw_rate_rad_s * dt_s)
            q = euler_to_quaternion_wxyz(setpoint.roll_rad, setpoint.pitch_rad, self._yaw_sp_rad)
            self.conn.mav.set_attitude_target_send(
                boot_ms,
                self.target_system,
                self.target_component,
                ATTITUDE_TYPE_MASK,
                q,
                0.0,
                0.0,
                setpoint.yaw_rate_rad_s,
                thrust_from_climb(setpoint.climb_m_s, self.max_climb_m_s),
            )
        else:
            self.conn.mav.set_position_target_local_ned_send(
                boot_ms,
                self.target_system,
                self.target_component,
                mavlink2.MAV_FRAME_BODY_OFFSET_NED,
                VELOCITY_TYPE_MASK,
                0.0,
                0.0,
                0.0,
                setpoint.vel_fwd_m_s,
                setpoint.vel_right_m_s,
                -setpoint.climb_m_s,  # NED: down is +
                0.0,
                0.0,
                0.0,
                0.0,
                setpoint.yaw_rate_rad_s,
            )
        self._last = setpoint
        self._last_send_s = now_s
        self.stats.setpoints += 1

    def stop_stream(self) -> None:
        """Stop re-sending the last setpoint (after TAKEOFF/LAND: let the vehicle's mode act)."""
        self._last = None

    def tick(self, now_s: float) -> None:
        """Heartbeat at 1 Hz; re-send the last setpoint if the stream would drop below rate."""
        if self._last_heartbeat_s is None or now_s - self._last_heartbeat_s >= 1.0:
            self.heartbeat_now()
            self._last_heartbeat_s = now_s
        if (
            self._last is not None
            and self._last_send_s is not None
            and now_s - self._last_send_s >= self.min_period_s
        ):
            self.send(self._last, now_s)

    def close(self) -> None:
        """Close the connection."""
        self.conn.close()


def _wrap_pi(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
