"""Re-entering a mode: every ACCEPTED DO_SET_MODE really switches, however the GCS sends it.

The GCS CLI starts a new process (new socket, MAVLink sequence restarting at 0) for every
command, so `gcs mode GUIDED` twice sends byte-identical frames: the second is a new command,
not a duplicated packet, and must act.
"""

from __future__ import annotations

import socket

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.modes.base import CopterMode
from tests.unit.fcu.test_link_gcs import Fcu

_M = mavlink2


def _fresh_process_set_mode(fcu: Fcu, mode: int) -> int:
    """DO_SET_MODE as a one-shot CLI process sends it: new socket, new encoder (seq 0)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    try:
        tx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        msg = _M.MAVLink_command_long_message(
            1, 1, _M.MAV_CMD_DO_SET_MODE, 0, _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode,
            0, 0, 0, 0, 0,
        )  # fmt: skip
        got: list = []
        fcu.send_raw(msg.pack(tx), sock)
        fcu.drain(sock, into=got)
        acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
        assert acks, "no COMMAND_ACK"
        return int(acks[-1].result)
    finally:
        sock.close()


def test_guided_reentered_after_land_from_one_shot_cli_commands(tmp_path):
    fcu = Fcu(tmp_path)
    try:
        fcu.run_s(3.0)
        for mode in (CopterMode.ALT_HOLD, CopterMode.GUIDED, CopterMode.LAND, CopterMode.GUIDED,
                     CopterMode.STABILIZE, CopterMode.GUIDED):  # fmt: skip
            assert _fresh_process_set_mode(fcu, int(mode)) == _M.MAV_RESULT_ACCEPTED
            fcu.cycles(2)
            assert fcu.ap.mode.number is mode
            hbs = fcu.of_type("HEARTBEAT")
            assert hbs and hbs[-1].custom_mode == int(mode)
    finally:
        fcu.close()


def test_a_duplicated_packet_is_still_answered_without_acting_again(tmp_path):
    fcu = Fcu(tmp_path)
    try:
        fcu.run_s(3.0)
        raw = _M.MAVLink_command_long_message(
            1, 1, _M.MAV_CMD_DO_SET_MODE, 0, _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 0, 0, 0, 0, 0
        ).pack(fcu.tx)
        calls: list[int] = []
        set_mode = fcu.ap.set_mode
        fcu.ap.set_mode = lambda m: (calls.append(m), set_mode(m))[1]  # count what reaches the core
        fcu.send_raw(raw)
        fcu.send_raw(raw)  # the network duplicated it: same peer, same bytes, same sequence
        acks = [m for m in fcu.received if m.get_type() == "COMMAND_ACK"]
        assert [a.result for a in acks] == [_M.MAV_RESULT_ACCEPTED] * 2
        assert calls == [4]
        assert fcu.ap.mode.number is CopterMode.GUIDED
    finally:
        fcu.close()
