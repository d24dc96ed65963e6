"""MAVLink parameter client: download the whole list, read one, set one — on pymavlink.

Download: PARAM_REQUEST_LIST, collect PARAM_VALUE by index until `param_count` are in; when the
stream goes quiet with gaps, re-request the missing indices with PARAM_REQUEST_READ (a lossy UDP
link loses some), as MAVProxy and QGroundControl do.

Set: PARAM_SET, then the PARAM_VALUE echo decides: the echoed value equal to the request (in
the wire's float32, or as an integer for integer types) = accepted; anything else = refused. An
ArduPilot-style vehicle answers a refused set with the *unchanged* PARAM_VALUE and a STATUSTEXT
saying why; quadsitl's fcu adds PARAM_ERROR. The reason is taken from either.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.connection import GcsError, VehicleLink

_M = mavlink2
REAL32 = _M.MAV_PARAM_TYPE_REAL32
QUIET_S = 1.0  # a download stream silent this long (wall) has finished or lost values
RETRY_S = 1.0
ATTEMPTS = 3
REASON_WAIT_S = 0.5  # after a refused echo, how long to listen for the STATUSTEXT reason


class UnknownParameter(GcsError):
    """The vehicle has no parameter of that name (bad input: exit code 2)."""

    exit_code = 2


@dataclass(frozen=True, slots=True)
class ParamValue:
    """One parameter as the vehicle reported it."""

    name: str
    value: float
    param_type: int  # MAV_PARAM_TYPE
    index: int

    @property
    def is_integer(self) -> bool:
        return self.param_type != REAL32 and self.param_type != _M.MAV_PARAM_TYPE_REAL64


@dataclass(frozen=True, slots=True)
class SetResult:
    """The outcome of one PARAM_SET."""

    name: str
    requested: float
    value: float  # what the vehicle holds afterwards
    accepted: bool
    reason: str = ""


def param_name(raw: object) -> str:
    """A PARAM_* `param_id` as text (pymavlink gives str or bytes, maybe NUL-padded)."""
    if isinstance(raw, bytes | bytearray):
        raw = bytes(raw).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0].strip()


def same_value(a: float, b: float, param_type: int) -> bool:
    """Equal as the wire carries them: float32 for REAL32, integer otherwise."""
    if not (math.isfinite(a) and math.isfinite(b)):
        return False
    if param_type in (REAL32, _M.MAV_PARAM_TYPE_REAL64):
        return bool(np.float32(a) == np.float32(b))
    return int(round(a)) == int(round(b))


def _encode_id(name: str) -> bytes:
    return name.encode("ascii", errors="replace")[:16]


class ParamClient:
    """Parameter operations on a `VehicleLink`."""

    def __init__(self, link: VehicleLink) -> None:
        self.link = link

    def _value_from(self, msg: object) -> ParamValue:
        return ParamValue(
            param_name(msg.param_id),  # type: ignore[attr-defined]
            float(msg.param_value),  # type: ignore[attr-defined]
            int(msg.param_type),  # type: ignore[attr-defined]
            int(msg.param_index),  # type: ignore[attr-defined]
        )

    # -- download --------------------------------------------------------------------------------
    def fetch_all(
        self, progress: Callable[[int, int], None] | None = None
    ) -> dict[str, ParamValue]:
        """Every parameter, by name. `progress(received, count)` after each new value."""
        link = self.link
        mav = link.conn.mav
        by_index: dict[int, ParamValue] = {}
        count: int | None = None
        deadline = time.monotonic() + link.timeout_s
        mav.param_request_list_send(link.target_system, link.target_component)
        last_new = time.monotonic()
        rounds = 0
        while count is None or len(by_index) < count:
            now = time.monotonic()
            if now > deadline:
                got = len(by_index)
                raise GcsError(
                    f"parameter download incomplete after {link.timeout_s:g} s: "
                    f"{got} of {count if count is not None else '?'} received"
                )
            if now - last_new > QUIET_S:
                rounds += 1
                if count is None:
                    if rounds > ATTEMPTS:
                        raise GcsError("the vehicle does not answer PARAM_REQUEST_LIST")
                    mav.param_request_list_send(link.target_system, link.target_component)
                else:
                    for index in range(count):
                        if index not in by_index:
                            mav.param_request_read_send(
                                link.target_system, link.target_component, b"", index
                            )
                last_new = now
            msg = link.recv(0.2)
            if msg is None or msg.get_type() != "PARAM_VALUE":
                continue
            pv = self._value_from(msg)
            if count is None or msg.param_count != count:
                count = int(msg.param_count)  # the list may grow (e.g. SIM_* arriving)
            if 0 <= pv.index < count and pv.index not in by_index:
                by_index[pv.index] = pv
                last_new = time.monotonic()
                if progress is not None:
                    progress(len(by_index), count)
            elif 0 <= pv.index < count:
                by_index[pv.index] = pv  # a newer value for one we had
        return {pv.name: pv for pv in by_index.values()}

    # -- read ------------------------------------------------------------------------------------
    def get(self, name: str) -> ParamValue:
        """One parameter by name; UnknownParameter if the vehicle says it has none."""
        link = self.link
        key = name.upper()
        for _ in range(ATTEMPTS):
            link.conn.mav.param_request_read_send(
                link.target_system, link.target_component, _encode_id(key), -1
            )
            end = time.monotonic() + RETRY_S
            while time.monotonic() < end:
                msg = link.recv(0.2)
                if msg is None:
                    continue
                kind = msg.get_type()
                if kind == "PARAM_VALUE" and param_name(msg.param_id) == key:
                    return self._value_from(msg)
                if kind == "PARAM_ERROR" and param_name(msg.param_id) == key:
                    if msg.error == _M.MAV_PARAM_ERROR_DOES_NOT_EXIST:
                        raise UnknownParameter(f"unknown parameter {key}")
                    raise GcsError(f"reading {key} failed: {_param_error_name(msg.error)}")
        raise GcsError(f"no answer for parameter {key} (unknown to the vehicle, or no link)")

    # -- write -----------------------------------------------------------------------------------
    def set(self, name: str, value: float, param_type: int | None = None) -> SetResult:
        """PARAM_SET and judge the echo. `param_type` defaults to what a read reports."""
        link = self.link
        key = name.upper()
        if not math.isfinite(value):
            raise GcsError(f"{key}: value must be finite, got {value}")
        if param_type is None:
            param_type = self.get(key).param_type
        texts_before = len(link.state.texts)
        for _ in range(ATTEMPTS):
            link.conn.mav.param_set_send(
                link.target_system, link.target_component, _encode_id(key), float(value), param_type
            )
            end = time.monotonic() + RETRY_S
            while time.monotonic() < end:
                msg = link.recv(0.2)
                if msg is None:
                    continue
                kind = msg.get_type()
                if kind == "PARAM_ERROR" and param_name(msg.param_id) == key:
                    if msg.error == _M.MAV_PARAM_ERROR_DOES_NOT_EXIST:
                        raise UnknownParameter(f"unknown parameter {key}")
                    reason = self._reason(key, texts_before) or _param_error_name(msg.error)
                    current = self._current_after_refusal(key)
                    return SetResult(key, value, current, False, reason)
                if kind == "PARAM_VALUE" and param_name(msg.param_id) == key:
                    got = float(msg.param_value)
                    if same_value(got, value, int(msg.param_type)):
                        return SetResult(key, value, got, True)
                    reason = self._wait_reason(key, texts_before)
                    return SetResult(key, value, got, False, reason or "value not taken")
        raise GcsError(f"no answer to setting {key} (vehicle not answering)")

    def _reason(self, key: str, texts_before: int) -> str:
        for _sev, text in self.link.state.texts[texts_before:]:
            if key in text or "param" in text.lower():
                return text
        return ""

    def _wait_reason(self, key: str, texts_before: int) -> str:
        end = time.monotonic() + REASON_WAIT_S
        while time.monotonic() < end:
            reason = self._reason(key, texts_before)
            if reason and self.link.state.text_complete:
                return reason
            self.link.recv(0.1)
        return self._reason(key, texts_before)

    def _current_after_refusal(self, key: str) -> float:
        try:
            return self.get(key).value
        except GcsError:
            return math.nan


def _param_error_name(error: int) -> str:
    entry = _M.enums["MAV_PARAM_ERROR"].get(int(error))
    return entry.name.removeprefix("MAV_PARAM_ERROR_") if entry is not None else str(error)
