"""Summary of a recording: duration, channels, mode and arming timeline, altitude, distance."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

from logs.reader import Recording

#: ArduCopter custom_mode numbers (HEARTBEAT.custom_mode) -> name.
COPTER_MODES: dict[int, str] = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    11: "DRIFT",
    13: "SPORT",
    14: "FLIP",
    15: "AUTOTUNE",
    16: "POSHOLD",
    17: "BRAKE",
    18: "THROW",
    19: "AVOID_ADSB",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
    22: "FLOWHOLD",
    23: "FOLLOW",
    24: "ZIGZAG",
    25: "SYSTEMID",
    26: "AUTOROTATE",
    27: "AUTO_RTL",
}
_MAV_TYPE_GCS = 6
_MAV_AUTOPILOT_INVALID = 8
_ARMED_FLAG = 128


def mode_name(custom_mode: int) -> str:
    return COPTER_MODES.get(int(custom_mode), f"MODE_{int(custom_mode)}")


@dataclass
class FlightInfo:
    """What `summarize` found. Times are seconds of sim time since the first message."""

    path: str
    complete: bool
    damage: list[str]
    start_epoch_us: int | None
    duration_s: float
    channels: dict[str, int]
    modes: list[tuple[float, str]] = field(default_factory=list)
    arming: list[tuple[float, bool]] = field(default_factory=list)
    max_altitude_m: float | None = None
    altitude_source: str = ""
    distance_m: float | None = None
    max_range_m: float | None = None


def _vehicle_heartbeat(msg: dict) -> bool:
    head = msg.get("header", {})
    return (
        head.get("direction") == "tx"
        and msg.get("type") != _MAV_TYPE_GCS
        and msg.get("autopilot") != _MAV_AUTOPILOT_INVALID
    )


def summarize(rec: Recording) -> FlightInfo:
    """Compute the flight summary from truth (preferred) or decoded telemetry."""
    t0 = rec.start_ns
    info = FlightInfo(
        path=str(rec.path),
        complete=rec.complete and not rec.damage,
        damage=rec.summary_lines(),
        start_epoch_us=rec.start_epoch_us,
        duration_s=rec.duration_s,
        channels=rec.message_counts(),
    )
    mode, armed = None, None
    for _ch, t, msg in rec.json_messages(topics=["/mavlink/decoded/HEARTBEAT"]):
        if not _vehicle_heartbeat(msg):
            continue
        ts = (t - t0) / 1e9
        m = msg.get("custom_mode")
        if m is not None and m != mode:
            mode = m
            info.modes.append((ts, mode_name(m)))
        a = bool(int(msg.get("base_mode", 0)) & _ARMED_FLAG)
        if a != armed:
            armed = a
            info.arming.append((ts, a))
    track = [
        tuple(m["pos_ned_m"][:3])
        for _c, _t, m in rec.json_messages(topics=["/sim/truth"])
        if isinstance(m.get("pos_ned_m"), list) and len(m["pos_ned_m"]) >= 3
    ]
    source = "sim truth"
    if not track:
        track = [
            (m.get("x", 0.0), m.get("y", 0.0), m.get("z", 0.0))
            for _c, _t, m in rec.json_messages(topics=["/mavlink/decoded/LOCAL_POSITION_NED"])
            if m.get("header", {}).get("direction") == "tx"
        ]
        source = "LOCAL_POSITION_NED"
    track = [p for p in track if all(v is not None and math.isfinite(v) for v in p)]
    if track:
        info.max_altitude_m = max(-p[2] for p in track)
        info.altitude_source = source
        dist = 0.0
        for a, b in itertools.pairwise(track):
            dist += math.hypot(b[0] - a[0], b[1] - a[1])
        info.distance_m = dist
        info.max_range_m = max(math.hypot(p[0] - track[0][0], p[1] - track[0][1]) for p in track)
    else:
        alts = [
            m["relative_alt"] / 1000.0
            for _c, _t, m in rec.json_messages(topics=["/mavlink/decoded/GLOBAL_POSITION_INT"])
            if m.get("relative_alt") is not None
        ]
        if alts:
            info.max_altitude_m = max(alts)
            info.altitude_source = "GLOBAL_POSITION_INT"
    return info


def format_info(info: FlightInfo) -> str:
    """Plain-text report for `gcs log info`."""
    lines = [f"file:       {info.path}"]
    lines += [f"state:      {s}" for s in info.damage]
    lines.append(f"duration:   {info.duration_s:.3f} s (sim time)")
    if info.max_altitude_m is not None:
        lines.append(f"max alt:    {info.max_altitude_m:.2f} m ({info.altitude_source})")
    if info.distance_m is not None:
        lines.append(
            f"distance:   {info.distance_m:.2f} m horizontal path, "
            f"max {info.max_range_m:.2f} m from start"
        )
    if info.modes:
        lines.append("modes:")
        lines += [f"  {t:9.3f} s  {name}" for t, name in info.modes]
    else:
        lines.append("modes:      (no vehicle HEARTBEAT recorded)")
    if info.arming:
        lines.append("arming:")
        lines += [f"  {t:9.3f} s  {'ARMED' if a else 'disarmed'}" for t, a in info.arming]
    lines.append(f"channels:   {len(info.channels)}")
    width = max((len(k) for k in info.channels), default=0)
    lines += [f"  {topic:<{width}}  {n:>9}" for topic, n in info.channels.items()]
    return "\n".join(lines)
