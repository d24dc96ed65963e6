"""HEARTBEAT both ways, STATUSTEXT out, and the boot banner — ArduCopter 4.5's identity.

Out: one HEARTBEAT per second of sim time on every link (and per second of wall time while the
sim is away, with system_status CRITICAL), filled as ArduCopter fills it: type QUADROTOR,
autopilot ARDUPILOTMEGA, custom_mode = the ArduCopter mode number, base_mode =
CUSTOM_MODE_ENABLED | STABILIZE_ENABLED | MANUAL_INPUT_ENABLED, plus GUIDED_ENABLED in the modes
that run the horizontal position controller and SAFETY_ARMED when armed.
A mode or arming change is visible in the very next heartbeat: an extra HEARTBEAT goes out on
the first cycle after the change, as ArduCopter sends one from its mode-change and arming paths.
In: heartbeats from ground stations are reported to the core (GCS failsafe counts only
SYSID_MYGCS, which the core decides).

Status texts, as ArduCopter sends them: the banner (firmware version, frame) at boot and again
when a GCS asks for AUTOPILOT_VERSION, or first heartbeats or requests streams (the "GCS
connected" banner; once per GCS for those, which MAVProxy repeats every few seconds, and at most
once per `BANNER_MIN_PERIOD_US` of sim time), and the pre-arm failure reasons ("PreArm: ...",
severity CRITICAL) every `PREARM_DISPLAY_PERIOD_US` (30 s, ArduPilot's PREARM_DISPLAY_PERIOD)
while disarmed and failing, checked once a second of sim time from
`Autopilot.prearm_failures()` (first shown 30 s after boot, at once after a disarm).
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
PREARM_CHECK_PERIOD_US = 1_000_000
PREARM_DISPLAY_PERIOD_US = 30_000_000
BANNER_MIN_PERIOD_US = 2_000_000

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
        self._banner_time_us: int | None = None
        self._greeted: set[tuple[int, tuple[str, int], int]] = set()
        self._sim_connected = False
        self._last_state: tuple[int, bool] | None = None
        self._seen_mode: object = None  # the mode object and armed flag of the previous cycle
        self._seen_armed: object = None
        self._next_prearm_check_us = 0
        self._last_prearm_display_us: int | None = None
        self.extra_heartbeats = 0
        gcs.on("HEARTBEAT", self._on_heartbeat)
        # runs when a heartbeat or pre-arm check is due and on the cycle the core changed (mode,
        # arming, a queued status text): not on the other cycles
        gcs.on_change(self._on_cycle, autopilot)
        gcs.on_idle(self._on_idle)
        gcs.on_sim_link(self._on_sim_link)

    @property
    def last_time_us(self) -> int:
        """The sim time (µs) of the last control cycle."""
        return self.gcs.time_us

    def banner(self) -> list[tuple[int, str]]:
        return [
            (_F.MAV_SEVERITY_INFO, FIRMWARE_BANNER),
            (_F.MAV_SEVERITY_INFO, f"Frame: {self.frame_name}"),
        ]

    def send_banner(self) -> None:
        """The boot banner to every link."""
        self._banner_sent = True
        self._banner_time_us = self.last_time_us
        for severity, text in self.banner():
            self.send_text(severity, text)

    def greet(self, req: Request) -> None:
        """Banner for a GCS's first stream request (MAVProxy repeats them every few seconds)."""
        key = (id(req.link), req.peer, req.src_system)
        if key in self._greeted:
            return
        self._greeted.add(key)
        self.send_banner()  # once per GCS: not subject to the rate limit

    def resend_banner(self, _req: Request | None = None) -> None:
        """Banner again for a GCS that just connected (rate-limited in sim time)."""
        t = self._banner_time_us
        if t is not None and self.last_time_us - t < BANNER_MIN_PERIOD_US:
            return
        self.send_banner()

    def send_text(self, severity: int, text: str) -> None:
        for msg in statustext_messages(severity, text):
            self.gcs.broadcast(msg)
        if self.on_text is not None:
            self.on_text(int(severity), text)

    def _on_heartbeat(self, req: Request) -> None:
        msg = req.msg
        if msg.type == _F.MAV_TYPE_GCS:
            self.autopilot.note_gcs_heartbeat(req.src_system, self.last_time_us)
            if self._banner_sent:
                self.greet(req)  # a new GCS on a link: it gets the banner (MAVProxy never asks)

    def _send_heartbeat(self, critical: bool = False) -> None:
        ap = self.autopilot
        mode, armed = int(ap.mode.number), bool(ap.armed)
        system_status = _F.MAV_STATE_CRITICAL if critical else ap.status.system_status
        self._last_state = (mode, armed)
        self.gcs.broadcast(heartbeat_message(mode, armed, system_status))

    def _report_prearm(self, t: int) -> None:
        if t < self._next_prearm_check_us:
            return
        self._next_prearm_check_us = t + PREARM_CHECK_PERIOD_US
        if self.autopilot.armed:
            self._last_prearm_display_us = None  # next disarmed failure is shown at once
            return
        last = self._last_prearm_display_us
        if last is not None and t - last < PREARM_DISPLAY_PERIOD_US:
            return
        failures = self.autopilot.prearm_failures()
        if not failures:
            return
        self._last_prearm_display_us = t
        for text in failures:
            self.send_text(_F.MAV_SEVERITY_CRITICAL, text)

    def _on_cycle(self, frame: SensorFrame) -> int:
        """Banner, queued texts, the extra heartbeat after a mode or arming change, the 1 Hz
        heartbeat and pre-arm check; the next sim time (µs) one of the last two is due."""
        t = frame.time_us
        ap = self.autopilot
        if not self._banner_sent:
            self.send_banner()
            # ArduPilot shows the first pre-arm reasons one display period after boot.
            self._last_prearm_display_us = t
        if ap.statustext_pending:
            for severity, text in ap.drain_statustext():
                self.send_text(severity, text)
        # Mode and armed state: compared with the last heartbeat's only when either object
        # changed since the previous look (a cheap identity test).
        mode, armed = ap.mode, ap.armed
        changed = False
        if mode is not self._seen_mode or armed is not self._seen_armed:
            self._seen_mode, self._seen_armed = mode, armed
            changed = self._last_state is not None and self._last_state != (
                int(mode.number),
                bool(armed),
            )
        if changed or t >= self._next_us:
            if changed:
                self.extra_heartbeats += 1
            self._next_us = t + HEARTBEAT_PERIOD_US
            self._send_heartbeat()
        if t >= self._next_prearm_check_us:
            self._report_prearm(t)
        nxt = self._next_us
        return nxt if nxt < self._next_prearm_check_us else self._next_prearm_check_us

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
