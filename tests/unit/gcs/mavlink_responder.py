"""A tiny vehicle on 127.0.0.1 UDP for the gcs client tests: real sockets, pymavlink encoding.

`Responder` binds an ephemeral UDP port, learns the ground station's address from the first
datagram, sends a vehicle HEARTBEAT every 0.2 s and answers COMMAND_LONG/COMMAND_INT and the
mission protocol (upload, download, clear) from a thread. Knobs make it misbehave the ways a
real link does: drop the first ACKs, refuse an upload (NO_SPACE / INVALID at an item), go quiet.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.connection import VehicleLink, open_mavlink2

_M = mavlink2
VEHICLE_SYSID = 7


@dataclass
class Responder:
    """An in-test MAVLink vehicle (sysid 7, component 1) answering from a thread."""

    capacity: int = 100  # items the vehicle stores; a bigger MISSION_COUNT gets NO_SPACE
    invalid_at: int | None = None  # item seq answered with MAV_MISSION_INVALID
    drop_acks: int = 0  # COMMAND_ACKs to swallow before answering
    command_result: int = _M.MAV_RESULT_ACCEPTED
    answer_commands: bool = True
    answer_missions: bool = True
    commands: list[tuple[int, int]] = field(default_factory=list)  # (command, confirmation)
    stored: dict[int, list[Any]] = field(default_factory=dict)  # mission_type -> items
    received: list[str] = field(default_factory=list)  # message types from the GCS, in order

    def __post_init__(self) -> None:
        self.conn = open_mavlink2(  # MAVLink 2, as the fcu speaks
            "udpin:127.0.0.1:0", source_system=VEHICLE_SYSID, source_component=1,
            dialect="ardupilotmega",
        )  # fmt: skip
        self.port = self.conn.port.getsockname()[1]
        self._upload: dict[int, tuple[int, list[Any]]] = {}  # type -> (count, items so far)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._lock = threading.Lock()

    def __enter__(self) -> Responder:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()

    def link(self, timeout_s: float = 3.0) -> VehicleLink:
        """A VehicleLink to this responder that has heard its heartbeat."""
        link = VehicleLink.open(f"udpout:127.0.0.1:{self.port}", timeout_s=timeout_s)
        link.tick()  # the first datagram tells the responder where the GCS is
        link.wait_heartbeat()
        return link

    # -- thread ----------------------------------------------------------------------------------
    def _run(self) -> None:
        last_hb = 0.0
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            now = time.monotonic()
            if self.conn.clients and now - last_hb >= 0.2:
                last_hb = now
                self.conn.mav.heartbeat_send(
                    _M.MAV_TYPE_QUADROTOR, _M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                    _M.MAV_STATE_STANDBY,
                )  # fmt: skip
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            with self._lock:
                self.received.append(msg.get_type())
            self._handle(msg)

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        mav = self.conn.mav
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            confirmation = int(getattr(msg, "confirmation", 0))
            with self._lock:
                self.commands.append((int(msg.command), confirmation))
            if not self.answer_commands:
                return
            if self.drop_acks > 0:
                self.drop_acks -= 1
                return
            mav.command_ack_send(msg.command, self.command_result)
            return
        if not self.answer_missions:
            return
        mtype = int(getattr(msg, "mission_type", 0))
        if kind == "MISSION_COUNT":
            if msg.count > self.capacity:
                mav.mission_ack_send(255, 190, _M.MAV_MISSION_NO_SPACE, mtype)
                return
            self._upload[mtype] = (int(msg.count), [])
            if msg.count == 0:
                self.stored[mtype] = []
                mav.mission_ack_send(255, 190, _M.MAV_MISSION_ACCEPTED, mtype)
            else:
                mav.mission_request_int_send(255, 190, 0, mtype)
        elif kind == "MISSION_ITEM_INT" and mtype in self._upload:
            count, items = self._upload[mtype]
            if msg.seq == self.invalid_at:
                del self._upload[mtype]
                mav.mission_ack_send(255, 190, _M.MAV_MISSION_INVALID, mtype)
                return
            if msg.seq != len(items):
                return  # a resend of an item already stored
            items.append(msg)
            if len(items) < count:
                mav.mission_request_int_send(255, 190, len(items), mtype)
            else:
                self.stored[mtype] = items
                del self._upload[mtype]
                mav.mission_ack_send(255, 190, _M.MAV_MISSION_ACCEPTED, mtype)
        elif kind == "MISSION_REQUEST_LIST":
            mav.mission_count_send(255, 190, len(self.stored.get(mtype, [])), mtype)
        elif kind == "MISSION_REQUEST_INT":
            items = self.stored.get(mtype, [])
            if not 0 <= msg.seq < len(items):
                mav.mission_ack_send(255, 190, _M.MAV_MISSION_INVALID_SEQUENCE, mtype)
                return
            it = items[msg.seq]
            mav.mission_item_int_send(
                255, 190, it.seq, it.frame, it.command, 0, it.autocontinue, it.param1,
                it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype,
            )  # fmt: skip
        elif kind == "MISSION_CLEAR_ALL":
            self.stored[mtype] = []
            mav.mission_ack_send(255, 190, _M.MAV_MISSION_ACCEPTED, mtype)
