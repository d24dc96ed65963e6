"""Telemetry streams: which message goes out how often, per link, on sim time.

Two ways to set a rate, as on ArduCopter: REQUEST_DATA_STREAM (the stream groups MAVProxy and
QGroundControl use with ArduPilot; `STREAM_GROUPS` lists what each group holds, as
GCS_MAVLink_Copter does) and per message with MAV_CMD_SET_MESSAGE_INTERVAL (what MAVSDK uses;
handled in `commands`, which calls `set_interval`). Rates are per link, like ArduPilot's
channels: MAVSDK asking for 50 Hz attitude on 14540 does not flood QGC on 14550.
The messages themselves are built in `telemetry`.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.sensors import SensorFrame
from fcu.link.gcs import GcsEndpoint, Request
from fcu.link.transports import Link

_D = mavlink2
# ArduCopter 4.5 stream groups (GCS_MAVLink_Copter.cpp), limited to what this fcu produces.
STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    _D.MAV_DATA_STREAM_RAW_SENSORS: ("RAW_IMU", "SCALED_IMU", "SCALED_PRESSURE"),
    _D.MAV_DATA_STREAM_EXTENDED_STATUS: (
        "SYS_STATUS",
        "POWER_STATUS",
        "MEMINFO",
        "MISSION_CURRENT",
        "GPS_RAW_INT",
        "NAV_CONTROLLER_OUTPUT",
        "FENCE_STATUS",
        "POSITION_TARGET_GLOBAL_INT",
        "EXTENDED_SYS_STATE",
        "CURRENT_MODE",
    ),
    _D.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    _D.MAV_DATA_STREAM_RC_CHANNELS: ("SERVO_OUTPUT_RAW", "RC_CHANNELS"),
    _D.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE", "PID_TUNING"),
    _D.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    _D.MAV_DATA_STREAM_EXTRA3: (
        "SYSTEM_TIME",
        "BATTERY_STATUS",
        "EKF_STATUS_REPORT",
        "VIBRATION",
        "ESC_TELEMETRY_1_TO_4",
        "WIND",
        "HOME_POSITION",
    ),
}

#: Rates (Hz) every link starts with, so a client that asks for nothing still sees the vehicle.
DEFAULT_GROUP_RATES_HZ: dict[int, float] = {
    _D.MAV_DATA_STREAM_RAW_SENSORS: 2.0,
    _D.MAV_DATA_STREAM_EXTENDED_STATUS: 2.0,
    _D.MAV_DATA_STREAM_POSITION: 4.0,
    _D.MAV_DATA_STREAM_RC_CHANNELS: 2.0,
    _D.MAV_DATA_STREAM_EXTRA1: 10.0,
    _D.MAV_DATA_STREAM_EXTRA2: 4.0,
    _D.MAV_DATA_STREAM_EXTRA3: 1.0,
}

MAX_RATE_HZ = 400.0  # one per control cycle at most
#: A builder returns one message, several (PID_TUNING: one per axis) or None (nothing to send).
Builder = Callable[[], "mavlink2.MAVLink_message | list[mavlink2.MAVLink_message] | None"]
FALLBACK_INTERVAL_US = 1_000_000  # "default rate" of a message that is in no group


_NONE_DUE: list[str] = []  # shared empty answer of `LinkStreams.due` (never mutated)


def default_interval_us(name: str) -> int:
    """The interval a message gets by default (its group's rate), for SET_MESSAGE_INTERVAL 0."""
    for group, names in STREAM_GROUPS.items():
        if name in names:
            return int(round(1e6 / DEFAULT_GROUP_RATES_HZ[group]))
    return FALLBACK_INTERVAL_US


def as_messages(built) -> list[mavlink2.MAVLink_message]:
    """A builder's result as a list (None -> empty)."""
    if built is None:
        return []
    if isinstance(built, list | tuple):
        return list(built)
    return [built]


class LinkStreams:
    """Interval and next-due time per message for one link (sim-time microseconds).

    `on_change` (if given) is called whenever a rate changes, so a scheduler that skips cycles
    until `next_due_us` looks again.
    """

    def __init__(self, on_change: Callable[[], None] | None = None) -> None:
        self.interval_us: dict[str, int] = {}
        self._due_us: dict[str, int] = {}
        self._next_due_us = 0  # the earliest of `_due_us`: `due()` is free until then
        self._on_change = on_change
        for group, rate in DEFAULT_GROUP_RATES_HZ.items():
            self.set_group(group, rate)

    def set_group(self, group: int, rate_hz: float) -> None:
        names = (
            [n for g in STREAM_GROUPS.values() for n in g]
            if group == _D.MAV_DATA_STREAM_ALL
            else STREAM_GROUPS.get(group, ())
        )
        for name in names:
            self.set_rate(name, rate_hz)

    @property
    def next_due_us(self) -> int:
        """Sim time (µs) before which `due()` returns nothing (0: look on the next cycle)."""
        return self._next_due_us

    def set_rate(self, name: str, rate_hz: float) -> None:
        self._next_due_us = 0  # recomputed on the next `due()`
        if self._on_change is not None:
            self._on_change()
        if rate_hz <= 0:
            self.interval_us.pop(name, None)
            self._due_us.pop(name, None)
            return
        rate_hz = min(rate_hz, MAX_RATE_HZ)
        interval = int(round(1e6 / rate_hz))
        if self.interval_us.get(name) != interval:
            self._due_us[name] = 0  # a new rate starts now, not at the old rate's next slot
        self.interval_us[name] = interval

    def set_interval_us(self, name: str, interval_us: int) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 off, 0 default (here: leave), >0 period."""
        if interval_us < 0:
            self.set_rate(name, 0.0)
        elif interval_us > 0:
            self.set_rate(name, 1e6 / interval_us)

    def due(self, time_us: int) -> list[str]:
        """The messages due at `time_us` (their next due times move on); usually none."""
        if time_us < self._next_due_us:
            return _NONE_DUE
        out = []
        due_us = self._due_us
        for name, due in due_us.items():
            if time_us >= due:
                interval = self.interval_us[name]
                # Keep the phase but never fall behind by more than one period.
                nxt = due + interval
                due_us[name] = nxt if nxt > time_us else time_us + interval
                out.append(name)
        self._next_due_us = min(due_us.values(), default=time_us + FALLBACK_INTERVAL_US)
        return out


class StreamsProtocol:
    """REQUEST_DATA_STREAM handling and the per-cycle sending of due messages on each link."""

    def __init__(self, gcs: GcsEndpoint, builders: dict[str, Builder]) -> None:
        self.gcs = gcs
        self.builders = builders
        self._wake: Callable[[int], None] | None = None
        self.per_link: dict[int, LinkStreams] = {
            id(link): LinkStreams(self._rates_changed) for link in gcs.links
        }
        self._links = [(link, self.per_link[id(link)]) for link in gcs.links]
        #: Called with the Request after every REQUEST_DATA_STREAM (the banner is re-sent then).
        self.on_stream_request: list[Callable[[Request], None]] = []
        gcs.on("REQUEST_DATA_STREAM", self._on_request_data_stream)
        self._wake = gcs.on_due(self._on_cycle)

    def _rates_changed(self) -> None:
        if self._wake is not None:
            self._wake(0)

    def streams_of(self, link: Link) -> LinkStreams:
        return self.per_link[id(link)]

    def _on_request_data_stream(self, req: Request) -> None:
        m = req.msg
        rate = float(m.req_message_rate) if m.start_stop else 0.0
        self.streams_of(req.link).set_group(int(m.req_stream_id), rate)
        for hook in self.on_stream_request:
            hook(req)

    def _on_cycle(self, frame: SensorFrame) -> int:
        """Send what is due on each link; the next sim time (µs) anything is due."""
        t = frame.time_us
        cache: dict[str, list[mavlink2.MAVLink_message]] | None = None
        for link, streams in self._links:
            names = streams.due(t)
            if not names:
                continue
            if cache is None:
                cache = {}
            for name in names:
                if name not in cache:
                    builder = self.builders.get(name)
                    cache[name] = as_messages(builder() if builder is not None else None)
                for msg in cache[name]:
                    link.send(msg)
        return min(streams.next_due_us for _, streams in self._links) if self._links else None
