"""CommandProtocol: one ACK per command, duplicates answered without acting twice, NaN refused."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.link.commands import ACCEPTED, DENIED, DUPLICATE_WINDOW_S, CommandProtocol, finite
from fcu.link.gcs import GcsEndpoint, Request
from tests.unit.fcu.memory_link import MemoryLink


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _setup():
    link = MemoryLink()
    gcs = GcsEndpoint([link], sysid=1)
    clock = FakeClock()
    proto = CommandProtocol(gcs, clock=clock)
    calls: list[float] = []

    def handler(cmd, req):
        if not finite(cmd.p1):
            return DENIED
        calls.append(cmd.p1)
        return ACCEPTED

    proto.register(mavlink2.MAV_CMD_DO_SET_MODE, handler)
    return link, gcs, clock, proto, calls


def _request(link, *, p1: float = 1.0, seq: int = 0, confirmation: int = 0) -> Request:
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.seq = seq
    msg = mavlink2.MAVLink_command_long_message(
        1, 1, mavlink2.MAV_CMD_DO_SET_MODE, confirmation, p1, 4, 0, 0, 0, 0, 0
    )
    raw = msg.pack(mav)
    parsed = mavlink2.MAVLink(None).parse_buffer(raw)[0]
    return Request(parsed, link, ("127.0.0.1", 9999), raw)


def test_a_duplicated_packet_is_acked_again_without_acting_twice():
    link, _gcs, clock, proto, calls = _setup()
    req = _request(link)
    proto._on_command_long(req)
    clock.t += 0.05
    proto._on_command_long(req)  # the same bytes again: a link duplicated it
    assert calls == [1.0]
    acks = [m for m in link.sent if m.get_type() == "COMMAND_ACK"]
    assert [a.result for a in acks] == [ACCEPTED, ACCEPTED]
    assert proto.duplicates == 1


def test_the_same_bytes_from_a_new_client_later_are_a_new_command():
    """A fresh pymavlink process restarts its sequence at 0 and may send identical bytes."""
    link, _gcs, clock, proto, calls = _setup()
    proto._on_command_long(_request(link))
    clock.t += DUPLICATE_WINDOW_S + 0.5
    proto._on_command_long(_request(link))
    assert calls == [1.0, 1.0]


def test_a_retransmission_with_confirmation_counting_up_is_not_acted_on_twice():
    link, _gcs, clock, proto, calls = _setup()
    proto._on_command_long(_request(link, seq=3))
    clock.t += 0.5
    proto._on_command_long(_request(link, seq=4, confirmation=1))
    assert calls == [1.0]


def test_nan_parameter_is_denied_and_never_reaches_the_handler():
    link, _gcs, _clock, proto, calls = _setup()
    proto._on_command_long(_request(link, p1=float("nan")))
    assert calls == []
    assert link.sent[-1].result == DENIED
