"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT and SET_ATTITUDE_TARGET.

Decoded the way ArduCopter's GCS_MAVLINK_Copter decodes them, then handed to the core's GUIDED
target API (acted on in GUIDED only; other modes ignore them, as ArduCopter does):
- type_mask: a group (position, velocity, acceleration) counts as ignored only when all three
  of its bits are set; valid combinations are position, velocity, acceleration,
  position + velocity (+ acceleration), velocity + acceleration, each with yaw or yaw rate.
  FORCE_SET with an acceleration, position + acceleration without velocity, and nothing at all
  are rejected;
- frames LOCAL_NED (from the EKF origin), LOCAL_OFFSET_NED (from the vehicle), BODY_NED and
  BODY_OFFSET_NED (rotated by the heading and from the vehicle; yaw relative in
  BODY_OFFSET_NED); GLOBAL(_INT) altitudes AMSL, GLOBAL_RELATIVE_ALT(_INT) above home;
  terrain frames are not supported;
- SET_ATTITUDE_TARGET: quaternion (unit length within 1e-3) or body rates, thrust 0..1 read as
  a climb-rate demand (0.5 = hold) unless GUID_OPTIONS bit 3 says thrust;
- NaN, infinities and values beyond `LIMITS` reject the whole message.
There is no ACK for these messages; `counters` say what happened to each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.commands import CommandResult
from fcu.link.gcs import GcsEndpoint, Request

_M = mavlink2
POS_IGNORE = 0b0000_0000_0111
VEL_IGNORE = 0b0000_0011_1000
ACC_IGNORE = 0b0001_1100_0000
FORCE_SET = 0b0010_0000_0000
YAW_IGNORE = 0b0100_0000_0000
YAW_RATE_IGNORE = 0b1000_0000_0000

ATT_ROLL_RATE_IGNORE = 1
ATT_PITCH_RATE_IGNORE = 2
ATT_YAW_RATE_IGNORE = 4
ATT_THROTTLE_IGNORE = 64
ATT_ATTITUDE_IGNORE = 128

LOCAL_FRAMES = (
    _M.MAV_FRAME_LOCAL_NED,
    _M.MAV_FRAME_LOCAL_OFFSET_NED,
    _M.MAV_FRAME_BODY_NED,
    _M.MAV_FRAME_BODY_OFFSET_NED,
)
GLOBAL_AMSL_FRAMES = (_M.MAV_FRAME_GLOBAL, _M.MAV_FRAME_GLOBAL_INT)
GLOBAL_REL_FRAMES = (_M.MAV_FRAME_GLOBAL_RELATIVE_ALT, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


@dataclass(frozen=True)
class Limits:
    """Largest magnitudes accepted per component (beyond: the message is rejected)."""

    pos_m: float = 100_000.0
    vel_m_s: float = 50.0
    accel_m_s2: float = 20.0
    yaw_rate_rad_s: float = 2.0 * math.pi
    body_rate_rad_s: float = 4.0 * math.pi


LIMITS = Limits()


@dataclass
class OffboardCounters:
    accepted: int = 0
    rejected: int = 0  # invalid message (mask, frame, NaN, out of range)
    ignored: int = 0  # valid, but not in GUIDED (or the core refused it)


def _ok(values, limit: float) -> bool:
    return all(math.isfinite(v) and abs(v) <= limit for v in values)


class OffboardProtocol:
    """Turns setpoint messages into GUIDED targets."""

    def __init__(self, gcs: GcsEndpoint, autopilot) -> None:
        self.gcs = gcs
        self.ap = autopilot
        self.counters = OffboardCounters()
        gcs.on("SET_POSITION_TARGET_LOCAL_NED", self._on_local)
        gcs.on("SET_POSITION_TARGET_GLOBAL_INT", self._on_global)
        gcs.on("SET_ATTITUDE_TARGET", self._on_attitude)

    def _result(self, result: CommandResult | None) -> None:
        if result is None:
            self.counters.rejected += 1
        elif result is CommandResult.ACCEPTED:
            self.counters.accepted += 1
        else:
            self.counters.ignored += 1

    # -- shared decoding --------------------------------------------------------------------------
    def _groups(self, m):
        mask = int(m.type_mask)
        pos_i = mask & POS_IGNORE == POS_IGNORE
        vel_i = mask & VEL_IGNORE == VEL_IGNORE
        acc_i = mask & ACC_IGNORE == ACC_IGNORE
        if mask & FORCE_SET and not acc_i:
            return None  # force setpoints are not supported (ArduCopter)
        if pos_i and vel_i and acc_i:
            return None
        if not pos_i and vel_i and not acc_i:
            return None  # position + acceleration without velocity
        vel = None if vel_i else (float(m.vx), float(m.vy), float(m.vz))
        acc = None if acc_i else (float(m.afx), float(m.afy), float(m.afz))
        if vel is not None and not _ok(vel, LIMITS.vel_m_s):
            return None
        if acc is not None and not _ok(acc, LIMITS.accel_m_s2):
            return None
        yaw = None if mask & YAW_IGNORE else float(m.yaw)
        yaw_rate = None if mask & YAW_RATE_IGNORE else float(m.yaw_rate)
        if yaw is not None and not _ok((yaw,), 4.0 * math.pi):
            return None
        if yaw_rate is not None and not _ok((yaw_rate,), LIMITS.yaw_rate_rad_s):
            return None
        return pos_i, vel, acc, yaw, yaw_rate

    def _send(self, pos, vel, acc, yaw, yaw_rate) -> CommandResult:
        return self.ap.set_guided_target(
            pos_ned_m=pos, vel_ned_m_s=vel, accel_ned_m_s2=acc, yaw_rad=yaw,
            yaw_rate_rad_s=yaw_rate,
        )  # fmt: skip

    # -- SET_POSITION_TARGET_LOCAL_NED -------------------------------------------------------------
    def _on_local(self, req: Request) -> None:
        m = req.msg
        frame = int(m.coordinate_frame)
        groups = self._groups(m)
        if frame not in LOCAL_FRAMES or groups is None:
            self._result(None)
            return
        pos_i, vel, acc, yaw, yaw_rate = groups
        nav = self.ap.status.nav
        heading = nav.euler_rad[2]
        body = frame in (_M.MAV_FRAME_BODY_NED, _M.MAV_FRAME_BODY_OFFSET_NED)
        c, s = math.cos(heading), math.sin(heading)

        def rot(v):
            return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]) if body else v

        pos = None
        if not pos_i:
            p = (float(m.x), float(m.y), float(m.z))
            if not _ok(p, LIMITS.pos_m):
                self._result(None)
                return
            pos = rot(p)
            if frame != _M.MAV_FRAME_LOCAL_NED:
                cur = nav.pos_ned_m
                pos = (pos[0] + cur[0], pos[1] + cur[1], pos[2] + cur[2])
        if vel is not None:
            vel = rot(vel)
        if acc is not None:
            acc = rot(acc)
        if yaw is not None and frame == _M.MAV_FRAME_BODY_OFFSET_NED:
            yaw += heading
        self._result(self._send(pos, vel, acc, yaw, yaw_rate))

    # -- SET_POSITION_TARGET_GLOBAL_INT ------------------------------------------------------------
    def _on_global(self, req: Request) -> None:
        m = req.msg
        frame = int(m.coordinate_frame)
        groups = self._groups(m)
        if frame not in GLOBAL_AMSL_FRAMES + GLOBAL_REL_FRAMES or groups is None:
            self._result(None)
            return
        pos_i, vel, acc, yaw, yaw_rate = groups
        pos = None
        if not pos_i:
            lat, lon, alt = m.lat_int * 1e-7, m.lon_int * 1e-7, float(m.alt)
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or not _ok(
                (alt,), LIMITS.pos_m
            ):
                self._result(None)
                return
            pos = self.ap.ctx.location_to_ned(lat, lon, alt, frame in GLOBAL_REL_FRAMES)
            if pos is None:
                self.counters.ignored += 1  # no EKF origin yet
                return
        self._result(self._send(pos, vel, acc, yaw, yaw_rate))

    # -- SET_ATTITUDE_TARGET -----------------------------------------------------------------------
    def _on_attitude(self, req: Request) -> None:
        m = req.msg
        mask = int(m.type_mask)
        thrust = float(m.thrust)
        if mask & ATT_THROTTLE_IGNORE or not math.isfinite(thrust) or not 0.0 <= thrust <= 1.0:
            self._result(None)
            return
        q = None
        if not mask & ATT_ATTITUDE_IGNORE:
            q = tuple(float(c) for c in m.q)
            if not _ok(q, 1.5) or abs(math.sqrt(sum(c * c for c in q)) - 1.0) > 1e-3:
                self._result(None)
                return
        rates = (float(m.body_roll_rate), float(m.body_pitch_rate), float(m.body_yaw_rate))
        rp_given = not mask & (ATT_ROLL_RATE_IGNORE | ATT_PITCH_RATE_IGNORE)
        yaw_given = not mask & ATT_YAW_RATE_IGNORE
        if (rp_given or yaw_given) and not _ok(rates, LIMITS.body_rate_rad_s):
            self._result(None)
            return
        body_rates = None
        yaw_rate = rates[2] if yaw_given else 0.0
        if q is None:
            if rp_given and yaw_given:
                body_rates = rates
            elif yaw_given:
                body_rates = (0.0, 0.0, rates[2])
            else:
                self._result(None)
                return
        result = self.ap.set_guided_attitude_target(
            q, thrust, body_rates_frd_rad_s=body_rates, yaw_rate_rad_s=yaw_rate if q else 0.0
        )
        self._result(result)
