"""MAVLink mission protocol client (mission, fence and rally plans), on pymavlink.

Upload: MISSION_COUNT -> the vehicle requests each item (MISSION_REQUEST_INT, or the legacy
MISSION_REQUEST) -> MISSION_ITEM_INT -> MISSION_ACK. If the vehicle goes quiet the COUNT (before
the first request) or the last item is sent again, so an upload survives a lossy link.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT per seq (re-requested when
unanswered) -> MISSION_ACK. Clear: MISSION_CLEAR_ALL -> MISSION_ACK.

ArduPilot's mission plan has home at seq 0: `upload_plan` sends `PlanSet.home_item()` there
and `download_plan` returns seq 0 as the home, seq 1..N as the mission.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.connection import GcsError, VehicleLink
from gcs.mission_plan import (
    FENCE,
    MISSION,
    RALLY,
    TYPE_NAMES,
    PlanItem,
    PlanSet,
    item_from_wire,
    wire_xy,
)

_M = mavlink2
RESEND_S = 1.0
ATTEMPTS = 5
Progress = Callable[[int, int], None]


def mission_result_name(result: int) -> str:
    entry = _M.enums["MAV_MISSION_RESULT"].get(int(result))
    return entry.name.removeprefix("MAV_MISSION_") if entry is not None else str(result)


class MissionClient:
    """Plan transfers on a `VehicleLink`."""

    def __init__(self, link: VehicleLink) -> None:
        self.link = link

    def _mine(self, msg: object, mission_type: int) -> bool:
        return int(getattr(msg, "mission_type", 0)) == mission_type

    def _send_item(self, seq: int, item: PlanItem, mission_type: int) -> None:
        x, y = wire_xy(item)
        self.link.conn.mav.mission_item_int_send(
            self.link.target_system, self.link.target_component, seq, item.frame, item.command,
            0, int(item.autocontinue), item.param1, item.param2, item.param3, item.param4,
            x, y, item.z, mission_type,
        )  # fmt: skip

    # -- upload ----------------------------------------------------------------------------------
    def upload(
        self, items: list[PlanItem], mission_type: int, progress: Progress | None = None
    ) -> None:
        """Send `items` as seq 0..N-1 of `mission_type`; GcsError unless the vehicle ACCEPTs."""
        link = self.link
        name = TYPE_NAMES[mission_type]
        count = len(items)
        mav = link.conn.mav
        mav.mission_count_send(link.target_system, link.target_component, count, mission_type)
        deadline = time.monotonic() + link.timeout_s
        last_activity = time.monotonic()
        last_sent: int | None = None
        resends = 0
        sent: set[int] = set()
        while True:
            if time.monotonic() > deadline:
                raise GcsError(
                    f"{name} upload timed out after {link.timeout_s:g} s ({len(sent)} of {count})"
                )
            msg = link.recv(0.2)
            if msg is None:
                if time.monotonic() - last_activity > RESEND_S:
                    resends += 1
                    if resends > ATTEMPTS:
                        raise GcsError(f"{name} upload: the vehicle stopped answering")
                    if last_sent is None:
                        mav.mission_count_send(
                            link.target_system, link.target_component, count, mission_type
                        )
                    else:
                        self._send_item(last_sent, items[last_sent], mission_type)
                    last_activity = time.monotonic()
                continue
            kind = msg.get_type()
            if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and self._mine(msg, mission_type):
                seq = int(msg.seq)
                if not 0 <= seq < count:
                    raise GcsError(f"{name} upload: the vehicle asked for item {seq} of {count}")
                self._send_item(seq, items[seq], mission_type)
                last_sent, last_activity, resends = seq, time.monotonic(), 0
                if seq not in sent:
                    sent.add(seq)
                    if progress is not None:
                        progress(len(sent), count)
            elif kind == "MISSION_ACK" and self._mine(msg, mission_type):
                if msg.type != _M.MAV_MISSION_ACCEPTED:
                    where = f" at item {last_sent}" if last_sent is not None else ""
                    raise GcsError(
                        f"{name} upload refused{where}: {mission_result_name(msg.type)}"
                        + (f" ({link.recent_text()})" if link.recent_text() else "")
                    )
                if count and len(sent) < count:
                    raise GcsError(f"{name} upload: ACK after only {len(sent)} of {count} items")
                return

    # -- download --------------------------------------------------------------------------------
    def download(self, mission_type: int, progress: Progress | None = None) -> list[PlanItem]:
        """Every item of `mission_type`, seq 0..N-1."""
        link = self.link
        mav = link.conn.mav
        name = TYPE_NAMES[mission_type]
        count = None
        for _ in range(ATTEMPTS):
            mav.mission_request_list_send(link.target_system, link.target_component, mission_type)
            try:
                msg = link.wait_for(
                    "MISSION_COUNT",
                    lambda m: self._mine(m, mission_type),
                    timeout_s=RESEND_S,
                    what=f"{name} MISSION_COUNT",
                )
            except GcsError:
                continue
            count = int(msg.count)
            break
        if count is None:
            raise GcsError(f"{name} download: no MISSION_COUNT from the vehicle")
        items: list[PlanItem] = []
        for seq in range(count):
            items.append(self._request(seq, mission_type))
            if progress is not None:
                progress(seq + 1, count)
        mav.mission_ack_send(
            link.target_system, link.target_component, _M.MAV_MISSION_ACCEPTED, mission_type
        )
        return items

    def _request(self, seq: int, mission_type: int) -> PlanItem:
        link = self.link
        for _ in range(ATTEMPTS):
            link.conn.mav.mission_request_int_send(
                link.target_system, link.target_component, seq, mission_type
            )
            end = time.monotonic() + RESEND_S
            while time.monotonic() < end:
                msg = link.recv(0.2)
                if msg is None:
                    continue
                kind = msg.get_type()
                if (
                    kind in ("MISSION_ITEM_INT", "MISSION_ITEM")
                    and self._mine(msg, mission_type)
                    and int(msg.seq) == seq
                ):
                    return item_from_wire(msg)
                if kind == "MISSION_ACK" and self._mine(msg, mission_type):
                    raise GcsError(
                        f"{TYPE_NAMES[mission_type]} download aborted by the vehicle at item "
                        f"{seq}: {mission_result_name(msg.type)}"
                    )
        raise GcsError(f"{TYPE_NAMES[mission_type]} download: item {seq} never arrived")

    # -- clear -----------------------------------------------------------------------------------
    def clear(self, mission_type: int) -> None:
        """MISSION_CLEAR_ALL for one plan type; GcsError unless ACCEPTED."""
        link = self.link
        name = TYPE_NAMES[mission_type]
        for _ in range(ATTEMPTS):
            link.conn.mav.mission_clear_all_send(
                link.target_system, link.target_component, mission_type
            )
            try:
                ack = link.wait_for(
                    "MISSION_ACK",
                    lambda m: self._mine(m, mission_type),
                    timeout_s=RESEND_S,
                    what=f"{name} clear ACK",
                )
            except GcsError:
                continue
            if ack.type != _M.MAV_MISSION_ACCEPTED:
                raise GcsError(f"{name} clear refused: {mission_result_name(ack.type)}")
            return
        raise GcsError(f"{name} clear: no MISSION_ACK from the vehicle")

    # -- whole plans -----------------------------------------------------------------------------
    def upload_plan(
        self, plan: PlanSet, progress: Callable[[str, int, int], None] | None = None
    ) -> None:
        """Mission (home at seq 0), then fence and rally if the plan has them."""

        def cb(kind: str) -> Progress | None:
            return None if progress is None else (lambda got, n: progress(kind, got, n))

        self.upload([plan.home_item(), *plan.mission], MISSION, cb("mission"))
        if plan.fence:
            self.upload(plan.fence, FENCE, cb("fence"))
        if plan.rally:
            self.upload(plan.rally, RALLY, cb("rally"))

    def download_plan(self, progress: Callable[[str, int, int], None] | None = None) -> PlanSet:
        """Mission, fence and rally from the vehicle as one PlanSet."""

        def cb(kind: str) -> Progress | None:
            return None if progress is None else (lambda got, n: progress(kind, got, n))

        mission = self.download(MISSION, cb("mission"))
        plan = PlanSet()
        if mission:
            home = mission[0]
            plan.home = (home.x, home.y, home.z)
            plan.mission = mission[1:]
        plan.fence = self.download(FENCE, cb("fence"))
        plan.rally = self.download(RALLY, cb("rally"))
        return plan
