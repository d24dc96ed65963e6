"""The TCP GCS server never cuts a frame and keeps a slow client's frames in order."""

import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.link import transports
from fcu.link.transports import TcpServerLink


def _connected_pair(link: TcpServerLink) -> socket.socket:
    client = socket.create_connection(link.local_address)
    client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # a slow, small client
    deadline = time.monotonic() + 5.0
    while not link._clients and time.monotonic() < deadline:
        link.poll()
    assert link._clients
    for sock in link._clients.values():  # small kernel buffers: the backlog is what holds it
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
    return client


def _read_all(client: socket.socket, link: TcpServerLink, quiet_s: float = 0.3) -> bytes:
    client.setblocking(False)
    data = bytearray()
    last = time.monotonic()
    while time.monotonic() - last < quiet_s:
        link.poll()  # lets the server flush its backlog
        try:
            chunk = client.recv(1 << 16)
        except BlockingIOError:
            time.sleep(0.001)
            continue
        if chunk:
            data += chunk
            last = time.monotonic()
    return bytes(data)


def test_a_client_that_stops_reading_gets_every_frame_whole_and_in_order_later():
    link = TcpServerLink("tcp", ("127.0.0.1", 0), 1, 1)
    client = _connected_pair(link)
    try:
        n = 5_000  # ~200 kB of ATTITUDE: far beyond the socket buffers, within the backlog
        for i in range(n):
            link.send(mavlink2.MAVLink_attitude_message(i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
        link.send(mavlink2.MAVLink_command_ack_message(176, 0))
        assert link._backlog  # the socket did not take it all: the rest waited
        data = _read_all(client, link)
        parser = mavlink2.MAVLink(None)
        msgs = parser.parse_buffer(data) or []
        assert parser.total_receive_errors == 0  # no cut frame anywhere
        times = [m.time_boot_ms for m in msgs if m.get_type() == "ATTITUDE"]
        assert times == list(range(n))
        assert msgs[-1].get_type() == "COMMAND_ACK"
        assert link.counters.tx_errors == 0
    finally:
        client.close()
        link.close()


def test_beyond_the_backlog_limit_frames_are_lost_whole_and_counted(monkeypatch):
    monkeypatch.setattr(transports, "TCP_BACKLOG_BYTES", 64 * 1024)
    link = TcpServerLink("tcp", ("127.0.0.1", 0), 1, 1)
    client = _connected_pair(link)
    try:
        n = 5_000
        for i in range(n):
            link.send(mavlink2.MAVLink_attitude_message(i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
        assert link.counters.tx_errors > 0
        data = _read_all(client, link)
        parser = mavlink2.MAVLink(None)
        msgs = parser.parse_buffer(data) or []
        assert parser.total_receive_errors == 0
        times = [m.time_boot_ms for m in msgs]
        assert times == sorted(times) and len(times) + link.counters.tx_errors == n
    finally:
        client.close()
        link.close()
