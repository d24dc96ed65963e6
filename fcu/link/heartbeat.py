"""HEARTBEAT both ways, STATUSTEXT out, and the boot banner — ArduCopter 4.5's identity.

Out: one HEARTBEAT per second of sim time on every link (and per second of wall time while the
sim is away, with system_status CRITICAL), filled as ArduCopter fills it: type QUADROTOR,
autopilot ARDUPILOTMEGA, custom_mode = the ArduCopter mode number, base_mode =
CUSTOM_MODE_ENABLED | STABILIZE_ENABLED | MANUAL_INPUT_ENABLED, plus GUIDED_ENABLED in the modes
that run the horizontal position controller and SAFETY_ARMED when armed.
In: heartbeats from ground stations are reported to the core (GCS failsafe counts only
SYSID_MYGCS, which the core decides).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.sensors import SensorFrame
from fcu.link.gcs import GcsEndpoint, Request

FIRMWARE_VERSION = (4, 5, 7)
FIRMWARE_BANNER = "ArduCopter V{}.{}.{} (quadsitl)".format(*FIRMWARE_VERSION)
HEARTBEAT_PERIOD_US = 1_000_000

# ArduCopter modes whose base_mode carries GUIDED_ENABLED (GCS_MAVLINK_Copter::base_mode)
# AUTO, GUIDED, LOITER, RTL, POSHOLD, BRAKE, SMART_RTL
_GUIDED_FLAG_MODES = frozenset({3, 4, 5, 6, 16, 17, 21})

_F = mavlink2
BASE_FLAGS = (
    _F.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    | _F.MAV_MODE_FLAG_STABILIZE_ENABLED
    | _F.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
)


def base_mode(mode: int, armed: bool) -> int:
    flags = BASE_FLAGS
    if mode in _GUIDED_FLAG_MODES:
        flags |= _F.MAV_MODE_FLAG_GUIDED_ENABLED
    if armed:
        flags |= _F.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def heartbeat_message(mode: int, armed: bool, system_status: int) -> mavlink2.MAVLink_message:
    return mavlink2.MAVLink_heartbeat_message(
        _F.MAV_TYPE_QUADROTOR,
        _F.MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode(mode, armed),
        mode,
        system_status,
        3,
    )


def statustext_messages(severity: int, text: str) -> list[mavlink2.MAVLink_message]:
    """STATUSTEXT, split into 50-byte chunks with an id as MAVLink 2 allows for long texts."""
    data = text.encode("utf-8", errors="replace")
    if len(data) <= 50:
        return [mavlink2.MAVLink_statustext_message(severity, data, 0, 0)]
    chunks = [data[i : i + 50] for i in range(0, len(data), 50)]
    msg_id = (zlib.crc32(data) & 0x7FFF) or 1  # stable across runs (determinism)
    return [
        mavlink2.MAVLink_statustext_message(severity, chunk, msg_id, seq)
        for seq, chunk in enumerate(chunks)
    ]


class HeartbeatProtocol:
    """Sends heartbeats and status texts; notes GCS heartbeats for the failsafe."""

    def __init__(
        self,
        gcs: GcsEndpoint,
        autopilot,
        frame_name: str = "QUAD/X",
        on_text: Callable[[int, str], None] | None = None,
    ) -> None:
        self.gcs = gcs
        self.on_text = on_text
        self.autopilot = autopilot
        self.frame_name = frame_name
        self._next_us = 0
        self._next_wall_s = 0.0
        self._banner_sent = False
        self._sim_connected = False
        self.last_time_us = 0
        gcs.on("HEARTBEAT", self._on_heartbeat)
        gcs.on_each_cycle(self._on_cycle)
        gcs.on_idle(self._on_idle)
        gcs.on_sim_link(self._on_sim_link)

    def banner(self) -> list[tuple[int, str]]:
        return [
            (_F.MAV_SEVERITY_INFO, FIRMWARE_BANNER),
            (_F.MAV_SEVERITY_INFO, f"Frame: {self.frame_name}"),
        ]

    def send_text(self, severity: int, text: str) -> None:
        for msg in statustext_messages(severity, text):
            self.gcs.broadcast(msg)
        if self.on_text is not None:
            self.on_text(int(severity), text)

    def _on_heartbeat(self, req: Request) -> None:
        msg = req.msg
        if msg.type == _F.MAV_TYPE_GCS:
            self.autopilot.note_gcs_heartbeat(req.src_system, self.last_time_us)

    def _send_heartbeat(self, critical: bool = False) -> None:
        st = self.autopilot.status
        system_status = _F.MAV_STATE_CRITICAL if critical else st.system_status
        self.gcs.broadcast(heartbeat_message(int(st.mode), bool(st.armed), system_status))

    def _on_cycle(self, frame: SensorFrame) -> None:
        self.last_time_us = frame.time_us
        if not self._banner_sent:
            self._banner_sent = True
            for severity, text in self.banner():
                self.send_text(severity, text)
        for severity, text in self.autopilot.drain_statustext():
            self.send_text(severity, text)
        if frame.time_us >= self._next_us:
            self._next_us = frame.time_us + HEARTBEAT_PERIOD_US
            self._send_heartbeat()

    def _on_idle(self, wall_s: float) -> None:
        if wall_s >= self._next_wall_s:
            self._next_wall_s = wall_s + 1.0
            self._send_heartbeat(critical=True)

    def _on_sim_link(self, connected: bool) -> None:
        if connected and not self._sim_connected:
            if self._banner_sent:
                self.send_text(_F.MAV_SEVERITY_INFO, "Sim link restored")
        elif not connected and self._sim_connected:
            self.send_text(_F.MAV_SEVERITY_CRITICAL, "Sim link lost: no sensor data")
        self._sim_connected = connected
