"""Transport framing: what a datagram or a stream may carry across its boundaries."""

from __future__ import annotations

import socket

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.link.transports import UdpOutLink


def _heartbeat(seq: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.seq = seq
    return mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav)


def _poll_until(link: UdpOutLink, n_bytes: int) -> list:
    got = []
    for _ in range(1000):  # a hang guard: loopback delivers at once
        got += link.poll()
        if link.counters.rx_bytes >= n_bytes:
            return got
    return got


def test_a_frame_cut_short_in_one_datagram_does_not_swallow_the_next_datagrams_frame():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", 0))
        link = UdpOutLink("udp", gcs.getsockname(), 1, 1)
        try:
            whole = _heartbeat(7)
            cut = _heartbeat(6)[:12]  # header and half the payload: the rest never comes
            gcs.sendto(cut, link.local_address)
            gcs.sendto(whole, link.local_address)
            got = _poll_until(link, len(cut) + len(whole))
            assert [(r.msg.get_type(), r.raw) for r in got] == [("HEARTBEAT", whole)]
            assert link.counters.rx_bad == 1  # the cut frame, counted once
        finally:
            link.close()
