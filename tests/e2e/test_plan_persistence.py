"""An uploaded mission and rally plan survive a reboot command and a restart of the whole stack.

ArduPilot keeps its plans in storage; so does the fcu (`<params>.plans` beside the parameter
file). A pymavlink client uploads them with the MISSION_* protocol, then downloads them after
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, and again from a new stack started on the same files.
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.e2e.stack import Stack, Vehicle

pytestmark = pytest.mark.e2e
_M = mavlink2
LAT, LON = -35.363261, 149.165230  # the launcher's default home (CMAC)
REL = _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def _items(mission_type: int) -> list[tuple[int, int, int, float]]:
    """(command, lat e7, lon e7, alt) of each stored item (the mission's home at seq 0 excluded)."""
    if mission_type == _M.MAV_MISSION_TYPE_MISSION:
        north, east = round((LAT + 3e-4) * 1e7), round((LON + 4e-4) * 1e7)
        return [(22, 0, 0, 12.0), (16, north, round(LON * 1e7), 15.5), (16, north, east, 9.25),
                (20, 0, 0, 0.0)]  # fmt: skip
    return [(5100, round((LAT - 2e-4) * 1e7), round((LON + 1e-4) * 1e7), 30.0)]


def _upload(v: Vehicle, mission_type: int) -> None:
    items = _items(mission_type)
    first = 1 if mission_type == _M.MAV_MISSION_TYPE_MISSION else 0  # the mission's seq 0: home
    wire = ([(16, round(LAT * 1e7), round(LON * 1e7), 0.0)] if first else []) + items
    v.conn.mav.mission_count_send(1, 1, len(wire), mission_type)
    while True:
        m = v.wait_message("MISSION_REQUEST_INT", 20.0, lambda m: m.mission_type == mission_type)
        cmd, lat, lon, alt = wire[m.seq]
        v.conn.mav.mission_item_int_send(1, 1, m.seq, REL, cmd, 0, 1, 0, 0, 0, 0, lat, lon, alt,
                                         mission_type)  # fmt: skip
        if m.seq == len(wire) - 1:
            break
    ack = v.wait_message("MISSION_ACK", 20.0, lambda m: m.mission_type == mission_type)
    assert ack.type == _M.MAV_MISSION_ACCEPTED


def _download(v: Vehicle, mission_type: int) -> list[tuple[int, int, int, float]]:
    v.conn.mav.mission_request_list_send(1, 1, mission_type)
    count = v.wait_message("MISSION_COUNT", 20.0, lambda m: m.mission_type == mission_type).count
    first = 1 if mission_type == _M.MAV_MISSION_TYPE_MISSION else 0
    out = []
    for seq in range(first, count):
        v.conn.mav.mission_request_int_send(1, 1, seq, mission_type)
        m = v.wait_message(
            "MISSION_ITEM_INT", 20.0, lambda m, s=seq: m.seq == s and m.mission_type == mission_type
        )
        out.append((m.command, m.x, m.y, m.z))
    v.conn.mav.mission_ack_send(1, 1, _M.MAV_MISSION_ACCEPTED, mission_type)
    return out


def test_uploaded_plans_are_there_after_a_reboot_and_after_a_restart(tmp_path):
    types = (_M.MAV_MISSION_TYPE_MISSION, _M.MAV_MISSION_TYPE_RALLY)
    stack = Stack(tmp_path).start()
    try:
        v = stack.connect()
        v.wait_armable()
        for t in types:
            _upload(v, t)
        assert (tmp_path / "params.parm.plans").exists()
        assert v.command(_M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == _M.MAV_RESULT_ACCEPTED
        v.wait_message("STATUSTEXT", 10.0, lambda m: m.text.startswith("ArduCopter V4.5"))
        for t in types:
            assert _download(v, t) == _items(t), f"mission type {t} lost over the reboot"
        v.close()
    finally:
        assert stack.stop() == 0
    stack = Stack(tmp_path).start()  # the same parameter file, so the same plans file
    try:
        v = stack.connect()
        for t in types:
            assert _download(v, t) == _items(t), f"mission type {t} lost over a restart"
        v.close()
    finally:
        stack.stop()
