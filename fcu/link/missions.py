"""MISSION_* protocol for all three plan types (mission, fence, rally), as ArduPilot speaks it.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT per item -> MISSION_ITEM_INT -> MISSION_ACK.
A request unanswered for 5 measured round trips (at least 0.2 s, at most `RETRY_S` = 1 s) is
sent again, so lossy links complete by re-requests without stalling a second per loss; after
`TIMEOUT_S` without an item the upload is abandoned with MISSION_ACK OPERATION_CANCELLED. A
second uploader of the same type is refused (DENIED) while one is in progress; the same sender
may restart with a new MISSION_COUNT. Count 0 clears the plan; a count above the plan's
capacity is answered NO_SPACE. An item ahead of the requested one is answered
INVALID_SEQUENCE; a retransmitted earlier item is ignored, and the final item sent again after
the ACK (the GCS missed it) gets the ACK again. The whole plan is validated by the core before
it replaces the stored one (a rejected upload leaves the old plan).
Download: MISSION_REQUEST_LIST -> MISSION_COUNT, then MISSION_REQUEST_INT / MISSION_REQUEST per
item answered with MISSION_ITEM_INT / MISSION_ITEM. The mission's seq 0 is home (ArduPilot).
Legacy MISSION_ITEM / MISSION_REQUEST (float lat/lon) are accepted both ways.
Also: MISSION_CLEAR_ALL, MISSION_SET_CURRENT, MISSION_CURRENT on change (the stream scheduler
sends it at the EXTENDED_STATUS rate as well) and MISSION_ITEM_REACHED.

Timeouts run on the wall clock (injectable for tests): they pace a conversation with a ground
station that lives in real time, whatever speed the sim runs at.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.mission import (
    CAPACITY,
    GLOBAL_FRAMES,
    MissionItem,
    MissionResult,
    MissionType,
    check_item,
)
from fcu.core.sensors import SensorFrame
from fcu.link.gcs import GcsEndpoint, Request
from fcu.link.mission_telemetry import mission_current_message
from fcu.link.plan_storage import PlanStorage

_M = mavlink2
RETRY_S = 1.0  # longest wait before asking again
MIN_RETRY_S = 0.2
RETRY_RTT_FACTOR = 5.0  # ask again after 5 round trips (fast links recover fast)
TIMEOUT_S = 8.0  # ArduPilot MissionItemProtocol upload_timeout_ms
LAST_ACK_MEMORY_S = 10.0
U16_MAX = 65535
TERRAIN_INT_FRAMES = (_M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,)


def _is_global(frame: int) -> bool:
    return frame in GLOBAL_FRAMES or frame in (
        _M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        _M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    )


def item_from_int(m) -> MissionItem:
    """MISSION_ITEM_INT -> MissionItem (degE7 -> degrees for global frames; others as-is)."""
    frame = int(m.frame)
    if _is_global(frame):
        x, y = m.x * 1e-7, m.y * 1e-7
    else:
        x, y = float(m.x), float(m.y)
    return MissionItem(
        int(m.command), frame, float(m.param1), float(m.param2), float(m.param3),
        float(m.param4), x, y, float(m.z), bool(m.autocontinue),
    )  # fmt: skip


def item_from_float(m) -> MissionItem:
    """Legacy MISSION_ITEM -> MissionItem (lat/lon already in degrees)."""
    return MissionItem(
        int(m.command), int(m.frame), float(m.param1), float(m.param2), float(m.param3),
        float(m.param4), float(m.x), float(m.y), float(m.z), bool(m.autocontinue),
    )  # fmt: skip


def _i32(value: float) -> int:
    if not math.isfinite(value):
        return 0
    return max(-(2**31), min(2**31 - 1, int(round(value))))


def item_int_message(item: MissionItem, seq: int, mission_type: int, target: tuple[int, int],
                     current: bool = False) -> mavlink2.MAVLink_message:  # fmt: skip
    if _is_global(item.frame):
        x, y = _i32(item.x * 1e7), _i32(item.y * 1e7)
    else:
        x, y = _i32(item.x), _i32(item.y)
    return _M.MAVLink_mission_item_int_message(
        target[0], target[1], seq, item.frame, item.command, int(current), int(item.autocontinue),
        item.p1, item.p2, item.p3, item.p4, x, y, item.z, mission_type,
    )  # fmt: skip


def item_float_message(item: MissionItem, seq: int, mission_type: int, target: tuple[int, int],
                       current: bool = False) -> mavlink2.MAVLink_message:  # fmt: skip
    return _M.MAVLink_mission_item_message(
        target[0], target[1], seq, item.frame, item.command, int(current), int(item.autocontinue),
        item.p1, item.p2, item.p3, item.p4, item.x, item.y, item.z, mission_type,
    )  # fmt: skip


@dataclass
class Upload:
    """One upload in progress: who sends, what has arrived, when we last heard/asked."""

    mission_type: MissionType
    req: Request  # the MISSION_COUNT (link, peer, sender ids)
    count: int
    items: list[MissionItem] = field(default_factory=list)
    next_seq: int = 0
    last_rx_s: float = 0.0
    last_request_s: float = 0.0
    legacy: bool = False
    requests_sent: int = 0
    rtt_s: float = RETRY_S / RETRY_RTT_FACTOR  # smoothed request -> item time

    @property
    def retry_s(self) -> float:
        return max(MIN_RETRY_S, min(RETRY_S, RETRY_RTT_FACTOR * self.rtt_s))

    @property
    def sender(self) -> tuple[int, int]:
        return (self.req.src_system, self.req.src_component)


@dataclass
class MissionCounters:
    """What the protocol did (tests, logs)."""

    uploads_ok: int = 0
    uploads_failed: int = 0
    uploads_cancelled: int = 0
    re_requests: int = 0
    items_sent: int = 0
    refused_uploaders: int = 0


class MissionProtocol:
    """Serves MISSION_* for the three plan types against the core's plan store."""

    def __init__(self, gcs: GcsEndpoint, autopilot, *,
                 clock: Callable[[], float] = time.monotonic,
                 storage: PlanStorage | None = None,
                 send_text: Callable[[int, str], None] | None = None) -> None:  # fmt: skip
        self.gcs = gcs
        self.ap = autopilot
        self.clock = clock
        self.storage = storage  # where accepted plans are kept across reboots (None: nowhere)
        self._send_text = send_text
        self.save_errors = 0
        self.last_save_error = ""
        self.uploads: dict[MissionType, Upload] = {}
        self.counters = MissionCounters()
        self._last_done: dict[tuple, tuple[float, int]] = {}  # (type, sender) -> (when, count)
        self._last_current: tuple | None = None
        for name, handler in (
            ("MISSION_COUNT", self._on_count),
            ("MISSION_ITEM_INT", self._on_item_int),
            ("MISSION_ITEM", self._on_item_float),
            ("MISSION_REQUEST_LIST", self._on_request_list),
            ("MISSION_REQUEST_INT", self._on_request_int),
            ("MISSION_REQUEST", self._on_request_float),
            ("MISSION_ACK", self._on_ack),
            ("MISSION_CLEAR_ALL", self._on_clear_all),
            ("MISSION_SET_CURRENT", self._on_set_current),
        ):
            gcs.on(name, handler)
        # runs on the cycle the core changed (reached item, progress, mode) and, while an
        # upload is open, every cycle (its re-requests and timeouts)
        self._wake = gcs.on_change(self._on_cycle, autopilot)
        gcs.on_idle(lambda _wall: self.tick())

    # -- helpers ---------------------------------------------------------------------------------
    @staticmethod
    def _type_of(msg) -> MissionType | None:
        try:
            return MissionType(int(getattr(msg, "mission_type", 0)))
        except ValueError:
            return None

    def _ack(self, req: Request, mission_type: int, result: int) -> None:
        self.gcs.reply(
            req,
            _M.MAVLink_mission_ack_message(
                req.src_system, req.src_component, int(result), int(mission_type)
            ),
        )

    def _send_request(self, up: Upload) -> None:
        req = up.req
        cls = _M.MAVLink_mission_request_message if up.legacy else (
            _M.MAVLink_mission_request_int_message)  # fmt: skip
        self.gcs.reply(req, cls(req.src_system, req.src_component, up.next_seq,
                                int(up.mission_type)))  # fmt: skip
        up.last_request_s = self.clock()
        up.requests_sent += 1

    def _replace(self, mt: MissionType, items) -> int:
        """Hand a whole plan to the core; once accepted, keep every plan in storage.

        A failed save (full disk, read-only folder) does not undo the upload: the plan flies,
        it only will not survive a reboot, and the GCS is told so in a STATUSTEXT warning.
        """
        result = self.ap.replace_plan(mt, items)
        if result == MissionResult.ACCEPTED and self.storage is not None:
            try:
                self.storage.save(self.ap.plan)
            except OSError as exc:
                self.save_errors += 1
                self.last_save_error = f"plans not saved to {self.storage.path}: {exc}"
                if self._send_text is not None:
                    self._send_text(_M.MAV_SEVERITY_WARNING, "Plans not saved: storage failed")
        return result

    # -- upload ----------------------------------------------------------------------------------
    def _on_count(self, req: Request) -> None:
        m = req.msg
        mt = self._type_of(m)
        if mt is None:
            self._ack(req, m.mission_type, MissionResult.UNSUPPORTED)
            return
        current = self.uploads.get(mt)
        sender = (req.src_system, req.src_component)
        if current is not None and current.sender != sender:
            self.counters.refused_uploaders += 1
            self._ack(req, mt, MissionResult.DENIED)
            return
        count = int(m.count)
        stored = count - 1 if mt is MissionType.MISSION and count > 0 else count
        if stored > CAPACITY[mt]:
            self.uploads.pop(mt, None)
            self._ack(req, mt, MissionResult.NO_SPACE)
            return
        now = self.clock()
        if count == 0:
            self.uploads.pop(mt, None)
            result = self._replace(mt, ())
            self._finish(req, mt, result, 0)
            return
        up = Upload(mt, req, count, last_rx_s=now)
        self.uploads[mt] = up
        self._wake(0)  # tick from the next cycle on
        self._send_request(up)

    def _on_item_int(self, req: Request) -> None:
        self._on_item(req, item_from_int, legacy=False)

    def _on_item_float(self, req: Request) -> None:
        self._on_item(req, item_from_float, legacy=True)

    def _on_item(self, req: Request, convert, *, legacy: bool) -> None:
        m = req.msg
        mt = self._type_of(m)
        if mt is None:
            return
        sender = (req.src_system, req.src_component)
        up = self.uploads.get(mt)
        seq = int(m.seq)
        if up is None:
            done = self._last_done.get((mt, sender))
            recent = done is not None and self.clock() - done[0] < LAST_ACK_MEMORY_S
            if recent and seq == done[1] - 1:
                self._ack(req, mt, MissionResult.ACCEPTED)  # our ACK was lost: say it again
            else:
                self._ack(req, mt, MissionResult.ERROR)
            return
        if up.sender != sender:
            self._ack(req, mt, MissionResult.DENIED)
            return
        if seq < up.next_seq:
            return  # a retransmission of an item we already have
        if seq > up.next_seq:
            self._ack(req, mt, MissionResult.INVALID_SEQUENCE)
            return
        try:
            item = convert(m)
        except (TypeError, ValueError, OverflowError):
            self._fail(req, up, MissionResult.ERROR)
            return
        if not (mt is MissionType.MISSION and seq == 0):
            result = check_item(mt, item)
            if result is not MissionResult.ACCEPTED:
                self._fail(req, up, result)
                return
            up.items.append(item)
        up.legacy = legacy
        up.next_seq += 1
        now = self.clock()
        if up.requests_sent == 1:  # answered on the first ask: a clean round trip
            up.rtt_s += 0.2 * (max(0.0, now - up.last_request_s) - up.rtt_s)
        up.requests_sent = 0
        up.last_rx_s = now
        if up.next_seq >= up.count:
            del self.uploads[mt]
            result = self._replace(mt, up.items)
            self._finish(req, mt, result, up.count)
            return
        self._send_request(up)

    def _fail(self, req: Request, up: Upload, result: int) -> None:
        self.uploads.pop(up.mission_type, None)
        self.counters.uploads_failed += 1
        self._ack(req, up.mission_type, result)

    def _finish(self, req: Request, mt: MissionType, result: int, count: int) -> None:
        if result == MissionResult.ACCEPTED:
            self.counters.uploads_ok += 1
            self._last_done[(mt, (req.src_system, req.src_component))] = (self.clock(), count)
        else:
            self.counters.uploads_failed += 1
        self._ack(req, mt, result)

    def tick(self) -> None:
        """Re-request lost items; abandon stalled uploads (wall-clock driven)."""
        now = self.clock()
        for mt, up in list(self.uploads.items()):
            if now - up.last_rx_s > TIMEOUT_S:
                del self.uploads[mt]
                self.counters.uploads_cancelled += 1
                self._ack(up.req, mt, MissionResult.OPERATION_CANCELLED)
            elif now - up.last_request_s >= up.retry_s:
                self.counters.re_requests += 1
                self._send_request(up)

    # -- download --------------------------------------------------------------------------------
    def _home_item(self) -> MissionItem:
        home = self.ap.status.home
        if home is None:
            return MissionItem(_M.MAV_CMD_NAV_WAYPOINT, _M.MAV_FRAME_GLOBAL)
        return MissionItem(
            _M.MAV_CMD_NAV_WAYPOINT, _M.MAV_FRAME_GLOBAL, x=home.lat_deg, y=home.lon_deg,
            z=home.alt_amsl_m,
        )  # fmt: skip

    def _wire_items(self, mt: MissionType) -> tuple[MissionItem, ...]:
        items = self.ap.plan(mt).items
        if mt is MissionType.MISSION:
            return (self._home_item(), *items)
        return items

    def _on_request_list(self, req: Request) -> None:
        mt = self._type_of(req.msg)
        if mt is None:
            self._ack(req, req.msg.mission_type, MissionResult.UNSUPPORTED)
            return
        count = self.ap.plan(mt).wire_count
        self.gcs.reply(
            req, _M.MAVLink_mission_count_message(req.src_system, req.src_component, count, mt)
        )

    def _on_request_int(self, req: Request) -> None:
        self._send_item(req, item_int_message)

    def _on_request_float(self, req: Request) -> None:
        self._send_item(req, item_float_message)

    def _send_item(self, req: Request, build) -> None:
        m = req.msg
        mt = self._type_of(m)
        if mt is None:
            self._ack(req, m.mission_type, MissionResult.UNSUPPORTED)
            return
        items = self._wire_items(mt)
        seq = int(m.seq)
        if not 0 <= seq < len(items):
            self._ack(req, mt, MissionResult.INVALID_SEQUENCE)
            return
        current = mt is MissionType.MISSION and seq == self.ap.mission_progress[0]
        target = (req.src_system, req.src_component)
        self.gcs.reply(req, build(items[seq], seq, int(mt), target, current))
        self.counters.items_sent += 1

    def _on_ack(self, req: Request) -> None:
        """The GCS's ACK closes a download; nothing to keep."""

    # -- other -----------------------------------------------------------------------------------
    def _on_clear_all(self, req: Request) -> None:
        mt = self._type_of(req.msg)
        if mt is None:
            self._ack(req, req.msg.mission_type, MissionResult.UNSUPPORTED)
            return
        up = self.uploads.get(mt)
        if up is not None and up.sender != (req.src_system, req.src_component):
            self._ack(req, mt, MissionResult.DENIED)
            return
        self.uploads.pop(mt, None)
        self._ack(req, mt, self._replace(mt, ()))

    def _on_set_current(self, req: Request) -> None:
        seq = int(req.msg.seq)
        self.ap.set_mission_current(seq)
        self.gcs.reply(req, self.mission_current_message())

    def mission_current_message(self) -> mavlink2.MAVLink_message:
        return mission_current_message(self.ap)

    def _on_cycle(self, frame: SensorFrame) -> int | None:
        """Reached items and progress to every link, the open uploads' tick; due again on the
        next cycle while an upload is open (else only when the core changes)."""
        for seq in self.ap.drain_mission_reached():
            self.gcs.broadcast(_M.MAVLink_mission_item_reached_message(seq))
        progress = self.ap.mission_progress
        if progress != self._last_current:
            if self._last_current is not None:
                self.gcs.broadcast(self.mission_current_message())
            self._last_current = progress
        if self.uploads:
            self.tick()
            if self.uploads:
                return frame.time_us + 1
        return None
