"""Sim ground truth rebuilt from the HIL link's raw frames, in the recorder's worker.

The sim sends its full ground truth each truth period as DEBUG_FLOAT_ARRAY "TRUTH" (a float
array laid out by named groups), next to HIL_STATE_QUATERNION (whose lat/lon/alt the fcu adds),
before the HIL_SENSOR that ends the step. Every one of those frames is recorded raw anyway, so
the worker can build the /sim/truth record from them instead of the flight process (where it
cost ~8 µs per sample: unpacking, a dict, JSON). `TruthFromFrames` does exactly what the fcu's
`RecordingTap` did per control cycle: at each HIL_SENSOR, the TRUTH array received since the
previous one (if any) becomes one record, time = the array's `time_usec`, values = its groups
(vectors as lists, scalars as floats, ``on_ground`` as bool) plus ``lat_deg``, ``lon_deg``,
``alt_amsl_m`` from the HIL_STATE_QUATERNION of the same step (the fcu's `HilDecoder`
conversions: 1e-7 deg, 1e-3 m; left out when it had a non-finite attitude or rate, which the
fcu rejects). Frames with a bad CRC are ignored, as the fcu ignores them.

The layout comes from the fcu (`FlightRecorder.truth_from_link`): logs imports neither the sim
nor the fcu. Pure: no I/O, no clock.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import Any

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from logs.mavlink_json import VALUES_HEAD

_MAGIC_V2 = 0xFD
_HEADER_V2 = 10
_SENSOR = mavlink.MAVLink_hil_sensor_message
_STATE = mavlink.MAVLink_hil_state_quaternion_message
_ARRAY = mavlink.MAVLink_debug_float_array_message
_STATE_LAYOUT = struct.Struct(_STATE.unpacker.format)
_ARRAY_LAYOUT = struct.Struct(_ARRAY.unpacker.format)
# wire order (as unpacked): time_usec, q[4], p, q, r, lat, lon, alt, ...
assert _STATE.unpacker.format.startswith("<Q4ffffiii")
# wire order: time_usec, array_id, name[10], data[58]
assert _ARRAY.unpacker.format == "<QH10s58f"
_ARRAY_DATA_LEN = 58
_CRC_EXTRA = {m.id: bytes((m.crc_extra,)) for m in (_SENSOR, _STATE, _ARRAY)}  # mcrf4xx data
#: Message ids `TruthFromFrames` reads: HIL_SENSOR, HIL_STATE_QUATERNION, DEBUG_FLOAT_ARRAY.
TRUTH_MSG_IDS = frozenset(_CRC_EXTRA)


def _payload(raw: bytes, size: int) -> bytes:
    """The frame's payload at its full size (MAVLink 2 trims trailing zero bytes)."""
    n = raw[1]
    payload = raw[_HEADER_V2 : _HEADER_V2 + n]
    if n < size:
        return payload + bytes(size - n)
    return payload[:size]


class TruthFromFrames:
    """HIL frames received by the fcu (exact bytes, in order) -> /sim/truth records.

    `groups`: the TRUTH array layout, ``((name, size), ...)`` in array order (size 1 = a
    scalar; a group named ``on_ground`` is recorded as bool). `array_name`: the
    DEBUG_FLOAT_ARRAY name the sim sends it under.
    """

    def __init__(self, groups: Sequence[tuple[str, int]], array_name: str = "TRUTH") -> None:
        layout, at = [], 0
        for item in groups:
            if not (isinstance(item, list | tuple) and len(item) == 2):
                raise ValueError(f"truth groups must be (name, size) pairs, got {item!r}")
            name, size = item
            if not isinstance(name, str) or not name or type(size) is not int or size < 1:
                raise ValueError(f"bad truth group {item!r}: want (non-empty name, size >= 1)")
            layout.append((name, at, at + size if size > 1 else None))
            at += size
        if not layout or at > _ARRAY_DATA_LEN:
            raise ValueError(f"truth groups must fill 1..{_ARRAY_DATA_LEN} floats, got {at}")
        name_bytes = array_name.encode("ascii") if isinstance(array_name, str) else b""
        if not 0 < len(name_bytes) <= 10:
            raise ValueError(f"array_name must be 1..10 ASCII characters, got {array_name!r}")
        self._layout = tuple(layout)
        self._name = name_bytes
        self._has_on_ground = any(name == "on_ground" for name, _a, _b in layout)
        self._array: tuple[int, tuple[float, ...]] | None = None  # (time_us, data)
        self._lla: tuple[float, float, float] | None = None

    def feed(self, raw: bytes) -> tuple[int, dict[str, Any]] | None:
        """Take one received frame; at a HIL_SENSOR that ends a step with a TRUTH array,
        return its record ``(time_us, values)``, else None. Other messages are ignored."""
        if len(raw) < _HEADER_V2 + 2 or raw[0] != _MAGIC_V2:
            return None
        msg_id = raw[7] | raw[8] << 8 | raw[9] << 16
        extra = _CRC_EXTRA.get(msg_id)
        if extra is None or (msg_id == _SENSOR.id and self._array is None):
            if extra is not None:
                self._lla = None  # a step without a TRUTH array: nothing to record
            return None
        end = _HEADER_V2 + raw[1]
        if len(raw) < end + 2 or mcrf4xx(extra, mcrf4xx(raw[1:end])) != (
            raw[end] | raw[end + 1] << 8
        ):
            return None
        if msg_id == _SENSOR.id:
            return self._step_end()
        if msg_id == _ARRAY.id:
            v = _ARRAY_LAYOUT.unpack(_payload(raw, _ARRAY_LAYOUT.size))
            if v[2].split(b"\x00", 1)[0] == self._name:
                self._array = (v[0], v[3:])
            return None
        v = _STATE_LAYOUT.unpack(_payload(raw, _STATE_LAYOUT.size))
        isfinite = math.isfinite
        if all(isfinite(x) for x in v[1:8]):  # the fcu drops a non-finite attitude or rate
            self._lla = (v[8] * 1e-7, v[9] * 1e-7, v[10] * 1e-3)
        return None

    def feed_values(self, msg_id: int, values: tuple) -> tuple[int, dict[str, Any]] | None:
        """`feed` for a frame already checked and unpacked by `logs.mavlink_json.FrameJson`
        (``values``: its `FrameJson.values` tuple, `VALUES_HEAD` header items then the fields
        in wire order), so the recorder's worker checks and unpacks each HIL frame once for its
        decoded JSON and its truth. Same result as `feed` of that frame."""
        if msg_id == _SENSOR.id:
            if self._array is None:
                self._lla = None  # a step without a TRUTH array: nothing to record
                return None
            return self._step_end()
        h = VALUES_HEAD
        if msg_id == _ARRAY.id:  # time_usec, array_id, name, data[58]
            if values[h + 2].split(b"\x00", 1)[0] == self._name:
                self._array = (values[h], values[h + 3 :])
        elif msg_id == _STATE.id:  # time_usec, q[4], p, q, r, lat, lon, alt, ...
            isfinite = math.isfinite
            if all(isfinite(x) for x in values[h + 1 : h + 8]):
                self._lla = (values[h + 8] * 1e-7, values[h + 9] * 1e-7, values[h + 10] * 1e-3)
        return None

    def _step_end(self) -> tuple[int, dict[str, Any]] | None:
        array, lla = self._array, self._lla
        self._array = self._lla = None
        if array is None:
            return None
        time_us, data = array
        values: dict[str, Any] = {
            name: data[a] if b is None else list(data[a:b]) for name, a, b in self._layout
        }
        if self._has_on_ground:
            values["on_ground"] = bool(values["on_ground"])
        if lla is not None:
            values["lat_deg"], values["lon_deg"], values["alt_amsl_m"] = lla
        return time_us, values
