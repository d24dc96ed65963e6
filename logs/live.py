"""Live Foxglove view: the recording's Foxglove channels, served over Foxglove's WebSocket protocol.

`LiveView(host, port)` starts a foxglove-sdk WebSocket server (its own SDK `Context`, so nothing
else in the process leaks onto it) and advertises the same channels, schemas and frames as the
MCAP recording: /tf (foxglove.FrameTransform map -> base_link), /sim/pose (foxglove.PoseInFrame),
/sim/fix (foxglove.LocationFix) in ENU/FLU, and /log (foxglove.Log) for STATUSTEXT. Open
Foxglove, "Open connection", `ws://127.0.0.1:8765`.

It is meant to sit on the fcu's hot path, so it is cheap:
- no subscriber on a channel -> nothing is converted or encoded for it (`has_sinks()`);
- truth is rate-limited to `rate_hz` (30) of *wall* time, whatever the sim speed;
- the SDK sends from its own (Rust) threads; `truth()` never blocks on a client.

Timestamps follow the recorder: log time = `start_epoch_us` + sim time, in nanoseconds.
The current foxglove-sdk (0.30) speaks the protocol under the subprotocol name
"foxglove.sdk.v1" (identical to the older "foxglove.websocket.v1"); Foxglove and recent Lichtblick
offer both, very old clients that offer only the old name get HTTP 400.

`RecorderTee(recorder, live)` feeds both from the place the fcu feeds the recorder today: pass it
wherever a `FlightRecorder` goes (`RecordingTap(RecorderTee(recorder, live), ...)`); calls the live
view does not have (mavlink, controller, ...) go to the recorder only, and a failing live view
never disturbs the recording.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import foxglove
from foxglove import Channel, Context, Schema

from logs import foxglove_schemas as fox
from logs import frames

WORLD_FRAME = "map"  # ENU, as in the recording
BODY_FRAME = "base_link"  # FLU
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT_RATE_HZ = 30.0

TOPICS = {
    "/tf": "foxglove.FrameTransform",
    "/sim/pose": "foxglove.PoseInFrame",
    "/sim/fix": "foxglove.LocationFix",
    "/log": "foxglove.Log",
}


class LiveViewError(RuntimeError):
    """The live view could not start (port in use, bad address) or was used after close()."""


def truth_messages(
    log_ns: int, values: Mapping[str, Any], home: tuple[float, float, float] | None
) -> dict[str, dict[str, Any]]:
    """Foxglove messages for one truth sample: {"/tf": ..., "/sim/pose": ..., "/sim/fix": ...}.

    `values` as for `FlightRecorder.truth` (pos_ned_m, q_wxyz body->NED; optional lat_deg,
    lon_deg, alt_amsl_m/alt_m). Missing or invalid pose -> {} (never raises on bad data).
    /sim/fix needs lat/lon in `values` or a home to offset from.
    """
    pos, q = values.get("pos_ned_m"), values.get("q_wxyz")
    if pos is None or q is None:
        return {}
    try:
        pos_enu = frames.ned_to_enu(pos)
        q_enu = frames.quat_ned_frd_to_enu_flu(q)
    except (ValueError, TypeError):
        return {}
    stamp = fox.time_ns_to_stamp(log_ns)
    out = {
        "/tf": fox.frame_transform(stamp, WORLD_FRAME, BODY_FRAME, pos_enu, q_enu),
        "/sim/pose": fox.pose_in_frame(stamp, WORLD_FRAME, pos_enu, q_enu),
    }
    fix = _fix(values, pos, home)
    if fix is not None:
        out["/sim/fix"] = fox.location_fix(stamp, BODY_FRAME, *fix)
    return out


def _fix(
    values: Mapping[str, Any], pos_ned_m: Sequence[float], home: tuple[float, float, float] | None
) -> tuple[float, float, float] | None:
    try:
        if "lat_deg" in values and "lon_deg" in values:
            alt = values.get("alt_amsl_m", values.get("alt_m", math.nan))
            lat, lon, alt = float(values["lat_deg"]), float(values["lon_deg"]), float(alt)
        elif home is not None:
            lat, lon, alt = frames.ned_to_geodetic(pos_ned_m, *home)
        else:
            return None
    except (ValueError, TypeError):
        return None
    if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
        return None
    return lat, lon, alt


class LiveView:
    """Foxglove WebSocket server with the recording's Foxglove channels (truth, log)."""

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        *,
        start_epoch_us: int | None = None,
        rate_hz: float = DEFAULT_RATE_HZ,
        name: str = "quadsitl",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise LiveViewError(f"port must be 0..65535, got {port!r}")
        if not (isinstance(rate_hz, int | float) and rate_hz > 0 and math.isfinite(rate_hz)):
            raise LiveViewError(f"rate_hz must be a positive number, got {rate_hz!r}")
        self._ctx = Context()
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port, context=self._ctx)
        except Exception as exc:  # the SDK raises its own error types for bind failures
            raise LiveViewError(f"cannot serve Foxglove on {host}:{port}: {exc}") from None
        self.host = host
        self.port: int = self._server.port
        self.start_epoch_ns = (
            time.time_ns() if start_epoch_us is None else int(start_epoch_us) * 1000
        )
        self._period_s = 1.0 / float(rate_hz)
        self._clock = clock
        self._next_wall_s = -math.inf
        self._home: tuple[float, float, float] | None = None
        self._closed = False
        self._channels = {
            topic: Channel(
                topic,
                schema=Schema(name=schema, encoding="jsonschema", data=fox.schema_bytes(schema)),
                message_encoding="json",
                context=self._ctx,
            )
            for topic, schema in TOPICS.items()
        }
        self.published: dict[str, int] = dict.fromkeys(TOPICS, 0)
        self.skipped_rate = 0  # truth samples dropped by the wall-clock rate limit

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def has_clients(self) -> bool:
        """True when some client subscribed to at least one channel."""
        return any(ch.has_sinks() for ch in self._channels.values())

    def _log_ns(self, time_us: int) -> int:
        return self.start_epoch_ns + int(time_us) * 1000

    def _publish(self, topic: str, log_ns: int, msg: dict[str, Any]) -> None:
        self._channels[topic].log(msg, log_time=log_ns)
        self.published[topic] += 1

    # -- the recorder subset ---------------------------------------------------------------
    def set_home(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """Home (WGS-84 deg, m AMSL) that NED positions are offset from for /sim/fix."""
        lat, lon, alt = float(lat_deg), float(lon_deg), float(alt_m)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
            raise ValueError(f"invalid home lat/lon/alt: {lat_deg!r}, {lon_deg!r}, {alt_m!r}")
        self._home = (lat, lon, alt)

    def truth(self, time_us: int, truth: Mapping[str, Any]) -> None:
        """Sim ground truth -> /tf, /sim/pose, /sim/fix (at most `rate_hz` per wall second)."""
        if self._closed:
            return
        wanted = [t for t in ("/tf", "/sim/pose", "/sim/fix") if self._channels[t].has_sinks()]
        if not wanted:
            return  # nobody watching: no work at all
        now = self._clock()
        if now < self._next_wall_s:
            self.skipped_rate += 1
            return
        self._next_wall_s = now + self._period_s
        if not isinstance(truth, Mapping):
            return
        log_ns = self._log_ns(time_us)
        for topic, msg in truth_messages(log_ns, truth, self._home).items():
            if topic in wanted:
                self._publish(topic, log_ns, msg)

    def statustext(self, time_us: int, severity: int, text: str) -> None:
        """A STATUSTEXT (MAV_SEVERITY 0..7) -> /log (never rate-limited)."""
        if self._closed or not self._channels["/log"].has_sinks():
            return
        if isinstance(text, bytes | bytearray):
            text = bytes(text).decode("utf-8", "replace")
        log_ns = self._log_ns(time_us)
        level = fox.mav_severity_to_log_level(int(severity))
        self._publish(
            "/log", log_ns, fox.log(fox.time_ns_to_stamp(log_ns), level, str(text), "fcu")
        )

    def close(self) -> None:
        """Stop the server (clients are disconnected). Idempotent."""
        if self._closed:
            return
        self._closed = True
        for ch in self._channels.values():
            ch.close()
        self._server.stop()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RecorderTee:
    """Forwards recorder calls to a recorder (may be None) and to a live view.

    Methods the live view lacks go to the recorder only. Recorder errors propagate as before;
    live-view errors are counted in `live_errors` and never reach the caller.
    """

    _METHODS = (
        "mavlink",
        "set_home",
        "truth",
        "controller",
        "event",
        "statustext",
        "gesture",
        "image",
        "flush",
    )

    def __init__(self, recorder: Any | None, live: LiveView | None) -> None:
        self.recorder = recorder
        self.live = live
        self.live_errors = 0
        self.last_live_error = ""

    def __getattr__(self, name: str) -> Callable[..., None]:
        if name not in self._METHODS:
            raise AttributeError(name)
        rec_fn = getattr(self.recorder, name, None) if self.recorder is not None else None
        live_fn = getattr(self.live, name, None) if self.live is not None else None

        def call(*args: Any, **kwargs: Any) -> None:
            if live_fn is not None:
                try:
                    live_fn(*args, **kwargs)
                except Exception as exc:  # the live view must never break recording or flight
                    self.live_errors += 1
                    self.last_live_error = f"{name}: {type(exc).__name__}: {exc}"
            if rec_fn is not None:
                rec_fn(*args, **kwargs)

        return call

    @property
    def path(self) -> Any:
        """The recording's path (None without a recorder), as `FlightRecorder.path`."""
        return getattr(self.recorder, "path", None)

    def close(self) -> None:
        """Close both; the recorder last (its close flushes the file)."""
        try:
            if self.live is not None:
                self.live.close()
        finally:
            if self.recorder is not None:
                self.recorder.close()
