"""Parameter protocol and MAVLink-FTP on the GCS links: pymavlink-built packets in, frames out."""

from __future__ import annotations

import math
import socket
import struct
import threading
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.mavftp import MAVFTP, FtpError, MAVFTPSettings

from fcu.core.param_defs import PARAM_DEFS, ParamType
from fcu.core.params import ParameterStore
from fcu.link.ftp import FtpPacket, FtpServer, answer
from fcu.link.gcs import GcsEndpoint
from fcu.link.params import (
    PARAMS_PER_CYCLE,
    ParamProtocol,
    decode_param_id,
    encode_param_id,
    wire_value,
)
from fcu.link.transports import Link, UdpOutLink, new_codec
from sim.hil_server import HilSession
from sim.sim_params import SIM_PARAM_SPECS, SimParams

_M = mavlink2
SYSID = 1
N_OWN = len(PARAM_DEFS)
N_SIM = len(SIM_PARAM_SPECS)
GCS_PEER = ("127.0.0.1", 14550)
OTHER_PEER = ("127.0.0.1", 14551)


class RecordingLink(Link):
    """A Link whose wire is a list: frames go in through `inject`, sent frames are decoded back."""

    def __init__(self, name: str) -> None:
        super().__init__(name, SYSID, 1)
        self._inbox: list[tuple[tuple[str, int], bytes]] = []
        self.sent: list[tuple[tuple[str, int] | None, mavlink2.MAVLink_message]] = []
        self._decoder = new_codec(255, 190)

    def inject(self, msg: mavlink2.MAVLink_message, peer=GCS_PEER, sysid=255, compid=190) -> None:
        self._inbox.append((peer, msg.pack(new_codec(sysid, compid))))

    def poll(self):
        out = []
        for peer, data in self._inbox:
            self._parse(peer, data, out)
        self._inbox.clear()
        return out

    def send(self, msg, peer=None) -> None:
        raw = self._pack(msg)
        decoded = self._decoder.parse_buffer(raw)
        assert decoded and len(decoded) == 1, "every sent frame must decode back"
        self.sent.append((peer, decoded[0]))
        self._sent(peer or GCS_PEER, raw)

    def of_type(self, kind: str, peer=...) -> list:
        return [m for p, m in self.sent if m.get_type() == kind and (peer is ... or p == peer)]

    def fileno_list(self):
        return []

    def close(self) -> None:
        pass


class _SimWorldParams:
    """The two things HilSession's parameter handling needs from the world."""

    def __init__(self) -> None:
        self.params = SimParams()

    def set_param(self, name: str, value: float) -> float:
        return self.params.set(name, value)


class SimEnd:
    """The real sim-side parameter server (HilSession) behind a `sim_forward` callable."""

    def __init__(self) -> None:
        self.session = HilSession(_SimWorldParams(), warn=None)
        self._codec = new_codec(SYSID, 1)
        self._parser = new_codec(0, 0)
        self.answers: list[mavlink2.MAVLink_message] = []
        self.forwarded: list[str] = []

    def forward(self, msg: mavlink2.MAVLink_message) -> None:
        self.forwarded.append(msg.get_type())
        reply = self.session.receive(msg.pack(self._codec))
        self.answers.extend(self._parser.parse_buffer(reply) or [])

    def deliver(self, gcs: GcsEndpoint) -> None:
        answers, self.answers = self.answers, []
        for m in answers:
            gcs.on_sim_param(m)


def _frame(i: int):
    from tests.unit.fcu.conftest import standing_frame

    return standing_frame(i)


def _cycles(gcs: GcsEndpoint, n: int) -> None:
    for i in range(n):
        gcs.on_cycle(_frame(i))


@pytest.fixture
def setup():
    a, b = RecordingLink("udp"), RecordingLink("tcp")
    gcs = GcsEndpoint([a, b], SYSID)
    store = ParameterStore()
    proto = ParamProtocol(gcs, store)
    return gcs, a, b, store, proto


def _request_list(link: RecordingLink, gcs: GcsEndpoint, peer=GCS_PEER) -> None:
    link.inject(_M.MAVLink_param_request_list_message(SYSID, 1), peer=peer)
    gcs.poll()


def _read(link, gcs, name: str = "", index: int = -1, peer=GCS_PEER) -> None:
    link.inject(_M.MAVLink_param_request_read_message(SYSID, 1, name.encode(), index), peer=peer)
    gcs.poll()


def _set(link, gcs, name: str, value: float, ptype=_M.MAV_PARAM_TYPE_REAL32) -> None:
    link.inject(_M.MAVLink_param_set_message(SYSID, 1, name.encode(), value, ptype))
    gcs.poll()


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


# --- names and encoding ---------------------------------------------------------------------
def test_param_id_decoding_strips_nul_padding_from_bytes_and_str():
    assert decode_param_id(b"ATC_RAT_RLL_P\x00\x00\x00") == "ATC_RAT_RLL_P"
    assert decode_param_id("RTL_ALT\x00garbage") == "RTL_ALT"
    assert decode_param_id(b"SIXTEEN_CHARS_AB") == "SIXTEEN_CHARS_AB"
    assert decode_param_id(None) == ""
    assert encode_param_id("RTL_ALT") == b"RTL_ALT" + b"\x00" * 9
    assert len(encode_param_id("X" * 20)) == 16


def test_integer_values_are_c_cast_encoded():
    assert wire_value(3000, _M.MAV_PARAM_TYPE_INT16) == 3000.0
    assert wire_value(-5, _M.MAV_PARAM_TYPE_INT8) == -5.0
    assert wire_value(0.25, _M.MAV_PARAM_TYPE_REAL32) == 0.25


# --- PARAM_REQUEST_LIST ---------------------------------------------------------------------
def test_full_list_is_paced_and_has_every_param_once_with_count_and_index(setup):
    gcs, a, b, store, _ = setup
    _request_list(a, gcs)
    assert a.of_type("PARAM_VALUE") == []  # nothing sent from the handler itself
    _cycles(gcs, 1)
    assert len(a.of_type("PARAM_VALUE")) == PARAMS_PER_CYCLE
    _cycles(gcs, math.ceil(N_OWN / PARAMS_PER_CYCLE) + 3)
    values = a.of_type("PARAM_VALUE")
    assert len(values) == N_OWN
    assert [v.param_index for v in values] == list(range(N_OWN))
    assert {v.param_count for v in values} == {N_OWN}
    assert [v.param_id for v in values] == [d.name for d in PARAM_DEFS]
    for v in values:
        d = store.definition(v.param_id)
        assert v.param_type == int(d.type)
        assert v.param_value == pytest.approx(_f32(store.get(v.param_id)), rel=1e-7)
    assert b.of_type("PARAM_VALUE") == []  # only the asking link
    assert {p for p, _ in a.sent} == {GCS_PEER}  # only the asking peer


def test_two_askers_each_get_the_whole_list(setup):
    gcs, a, _, _, proto = setup
    _request_list(a, gcs, peer=GCS_PEER)
    _request_list(a, gcs, peer=OTHER_PEER)
    _cycles(gcs, 2 * math.ceil(N_OWN / PARAMS_PER_CYCLE) + 2)
    assert proto.pending_list_values() == 0
    for peer in (GCS_PEER, OTHER_PEER):
        got = a.of_type("PARAM_VALUE", peer=peer)
        assert sorted(v.param_index for v in got) == list(range(N_OWN))


def test_list_is_served_from_the_idle_hook_while_the_sim_is_away(setup):
    gcs, a, _, _, _ = setup
    _request_list(a, gcs)
    for k in range(5):
        gcs.idle_tick(float(k))
    assert len(a.of_type("PARAM_VALUE")) == N_OWN


# --- PARAM_REQUEST_READ ---------------------------------------------------------------------
def test_read_by_name_and_by_index_answer_the_asker_only(setup):
    gcs, a, b, store, _ = setup
    _read(a, gcs, name="ANGLE_MAX")
    (v,) = a.of_type("PARAM_VALUE")
    assert (v.param_id, v.param_value, v.param_type) == ("ANGLE_MAX", 3000.0, ParamType.INT16)
    assert v.param_index == store.index_of("ANGLE_MAX") and v.param_count == N_OWN
    _read(a, gcs, index=5)
    v = a.of_type("PARAM_VALUE")[-1]
    assert v.param_id == PARAM_DEFS[5].name and v.param_index == 5
    assert b.of_type("PARAM_VALUE") == []


def test_read_of_unknown_name_or_index_sends_no_value_but_param_error(setup):
    gcs, a, _, _, proto = setup
    _read(a, gcs, name="NO_SUCH_PARAM")
    _read(a, gcs, index=N_OWN + 40)
    assert a.of_type("PARAM_VALUE") == []
    errors = a.of_type("PARAM_ERROR")
    assert [(e.param_id, e.param_index) for e in errors] == [
        ("NO_SUCH_PARAM", -1),
        ("", N_OWN + 40),
    ]
    assert {e.error for e in errors} == {_M.MAV_PARAM_ERROR_DOES_NOT_EXIST}
    assert {(e.target_system, e.target_component) for e in errors} == {(255, 190)}
    assert proto.unknown_requests == 2


# --- PARAM_SET ------------------------------------------------------------------------------
def test_set_applies_and_echoes_on_every_link(setup):
    gcs, a, b, store, _ = setup
    _set(a, gcs, "ATC_RAT_RLL_P", 0.135)
    assert store.get("ATC_RAT_RLL_P") == pytest.approx(0.135, rel=1e-6)
    for link in (a, b):
        (v,) = link.of_type("PARAM_VALUE")
        assert v.param_id == "ATC_RAT_RLL_P"
        assert v.param_value == pytest.approx(0.135, rel=1e-6)
        assert v.param_index == store.index_of("ATC_RAT_RLL_P")
        assert v.param_count == N_OWN


def test_set_to_the_current_value_still_echoes_once(setup):
    gcs, a, b, store, _ = setup
    _set(a, gcs, "RTL_ALT", store.get("RTL_ALT"))
    assert len(a.of_type("PARAM_VALUE")) == 1 and len(b.of_type("PARAM_VALUE")) == 1


def test_out_of_range_set_is_refused_with_unchanged_value_and_reason(setup):
    gcs, a, b, store, proto = setup
    before = store.get("ATC_RAT_RLL_P")
    _set(a, gcs, "ATC_RAT_RLL_P", 9.0)  # max 5
    assert store.get("ATC_RAT_RLL_P") == before
    for link in (a, b):
        (v,) = link.of_type("PARAM_VALUE")
        assert v.param_value == pytest.approx(before, rel=1e-7)
        texts = " ".join(t.text for t in link.of_type("STATUSTEXT"))
        assert "ATC_RAT_RLL_P" in texts and "out of range" in texts
    (err,) = a.of_type("PARAM_ERROR")
    assert err.error == _M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
    assert proto.refused_sets == 1


def test_nan_set_is_refused(setup):
    gcs, a, _, store, _ = setup
    before = store.get("LAND_SPEED")
    _set(a, gcs, "LAND_SPEED", float("nan"))
    assert store.get("LAND_SPEED") == before
    (v,) = a.of_type("PARAM_VALUE")
    assert v.param_value == before


def test_integer_params_keep_their_type_and_refuse_fractions(setup):
    gcs, a, _, store, _ = setup
    _set(a, gcs, "ANGLE_MAX", 4500.0, _M.MAV_PARAM_TYPE_INT16)
    assert store.get("ANGLE_MAX") == 4500 and isinstance(store.get("ANGLE_MAX"), int)
    (v,) = a.of_type("PARAM_VALUE")
    assert (v.param_type, v.param_value) == (_M.MAV_PARAM_TYPE_INT16, 4500.0)
    _set(a, gcs, "RTL_LOIT_TIME", 12345.0, _M.MAV_PARAM_TYPE_INT32)
    v = a.of_type("PARAM_VALUE")[-1]
    assert (v.param_type, v.param_value, store.get("RTL_LOIT_TIME")) == (6, 12345.0, 12345)
    _set(a, gcs, "DISARM_DELAY", 2.5, _M.MAV_PARAM_TYPE_INT8)
    assert store.get("DISARM_DELAY") == 10
    assert a.of_type("PARAM_VALUE")[-1].param_value == 10.0


def test_int32_max_written_back_as_its_float32_image_is_accepted(setup):
    gcs, a, _, store, _ = setup
    _set(a, gcs, "ARMING_CHECK", float(2**31), _M.MAV_PARAM_TYPE_INT32)  # float32(2**31 - 1)
    assert store.get("ARMING_CHECK") == 2**31 - 1


def test_unknown_set_names_the_reason_and_sends_no_value(setup):
    gcs, a, _, _, _ = setup
    _set(a, gcs, "BOGUS_PARAM", 1.0)
    assert a.of_type("PARAM_VALUE") == []
    assert "BOGUS_PARAM" in a.of_type("STATUSTEXT")[0].text
    assert a.of_type("PARAM_ERROR")[0].error == _M.MAV_PARAM_ERROR_DOES_NOT_EXIST


def test_set_addressed_to_another_system_is_ignored(setup):
    gcs, a, _, store, _ = setup
    a.inject(_M.MAVLink_param_set_message(7, 1, b"RTL_ALT", 3000.0, 9))
    gcs.poll()
    assert store.get("RTL_ALT") == 1500.0 and a.sent == []


def test_change_made_inside_the_fcu_is_broadcast(setup):
    _, a, b, store, _ = setup
    store.set("MOT_THST_HOVER", 0.4)
    for link in (a, b):
        (v,) = link.of_type("PARAM_VALUE")
        assert v.param_id == "MOT_THST_HOVER" and v.param_value == pytest.approx(0.4)


# --- SIM_* merge ----------------------------------------------------------------------------
@pytest.fixture
def with_sim():
    a, b = RecordingLink("udp"), RecordingLink("tcp")
    gcs = GcsEndpoint([a, b], SYSID)
    store = ParameterStore()
    sim = SimEnd()
    proto = ParamProtocol(gcs, store, sim_forward=sim.forward)
    gcs.sim_link_changed(connected=True)
    sim.deliver(gcs)
    return gcs, a, b, sim, proto


def test_sim_params_follow_own_params_in_the_list(with_sim):
    gcs, a, _, sim, proto = with_sim
    assert sim.forwarded == ["PARAM_REQUEST_LIST"]
    assert proto.sim_ready and proto.param_count == N_OWN + N_SIM
    _request_list(a, gcs)
    _cycles(gcs, math.ceil((N_OWN + N_SIM) / PARAMS_PER_CYCLE) + 1)
    values = a.of_type("PARAM_VALUE")
    assert len(values) == N_OWN + N_SIM
    assert [v.param_index for v in values] == list(range(N_OWN + N_SIM))
    assert {v.param_count for v in values} == {N_OWN + N_SIM}
    assert [v.param_id for v in values[N_OWN:]] == [s.name for s in SIM_PARAM_SPECS]
    gps_lag = values[N_OWN + [s.name for s in SIM_PARAM_SPECS].index("SIM_GPS_LAG_MS")]
    assert gps_lag.param_value == 120.0 and gps_lag.param_type == _M.MAV_PARAM_TYPE_REAL32


def test_sim_read_is_answered_from_the_cache(with_sim):
    gcs, a, _, sim, _ = with_sim
    _read(a, gcs, name="SIM_WIND_SPD")
    _read(a, gcs, index=N_OWN + 1)
    first, second = a.of_type("PARAM_VALUE")
    assert (first.param_id, first.param_index) == ("SIM_WIND_SPD", N_OWN)
    assert (second.param_id, second.param_index) == (SIM_PARAM_SPECS[1].name, N_OWN + 1)
    assert sim.forwarded == ["PARAM_REQUEST_LIST"]


def test_sim_set_is_forwarded_and_the_answer_relayed_to_all_links(with_sim):
    gcs, a, b, sim, _ = with_sim
    _set(a, gcs, "SIM_WIND_SPD", 7.5)
    assert sim.forwarded[-1] == "PARAM_SET"
    assert a.of_type("PARAM_VALUE") == []  # the sim has not answered yet
    sim.deliver(gcs)
    assert sim.session.world.params.get("SIM_WIND_SPD") == 7.5
    for link in (a, b):
        (v,) = link.of_type("PARAM_VALUE")
        assert (v.param_id, v.param_value) == ("SIM_WIND_SPD", 7.5)
        assert (v.param_index, v.param_count) == (N_OWN, N_OWN + N_SIM)
    _read(a, gcs, name="SIM_WIND_SPD")
    assert a.of_type("PARAM_VALUE")[-1].param_value == 7.5  # cache updated


def test_sim_clamps_and_refusals_come_back_as_the_value_in_force(with_sim):
    gcs, a, _, sim, _ = with_sim
    _set(a, gcs, "SIM_WIND_SPD", 500.0)  # sim max 50: the sim clamps
    sim.deliver(gcs)
    assert a.of_type("PARAM_VALUE")[-1].param_value == 50.0
    _set(a, gcs, "SIM_WIND_SPD", float("inf"))  # the sim refuses, answers the unchanged value
    sim.deliver(gcs)
    assert a.of_type("PARAM_VALUE")[-1].param_value == 50.0


def test_sim_link_loss_drops_sim_params_from_the_list(with_sim):
    gcs, a, _, _, proto = with_sim
    gcs.sim_link_changed(connected=False)
    assert proto.param_count == N_OWN and not proto.sim_ready
    _request_list(a, gcs)
    _cycles(gcs, math.ceil(N_OWN / PARAMS_PER_CYCLE) + 5)
    assert len(a.of_type("PARAM_VALUE")) == N_OWN
    _set(a, gcs, "SIM_WIND_SPD", 3.0)
    assert a.of_type("STATUSTEXT")[-1].text == "Param set refused: SIM_WIND_SPD: no sim"
    assert a.of_type("PARAM_ERROR")[-1].error == _M.MAV_PARAM_ERROR_COMPONENT_NOT_FOUND


def test_unknown_sim_name_is_refused_once_the_sim_list_is_complete(with_sim):
    gcs, a, _, sim, _ = with_sim
    _set(a, gcs, "SIM_NOT_THERE", 1.0)
    assert sim.forwarded == ["PARAM_REQUEST_LIST"]
    assert a.of_type("PARAM_ERROR")[-1].error == _M.MAV_PARAM_ERROR_DOES_NOT_EXIST


def test_sim_cannot_shadow_an_fcu_parameter(with_sim):
    gcs, _, _, _, proto = with_sim
    gcs.on_sim_param(_M.MAVLink_param_value_message(b"RTL_ALT", 1.0, 9, N_SIM, 0))
    assert "RTL_ALT" not in proto.names()[N_OWN:]
    assert proto.store.get("RTL_ALT") == 1500.0


def test_no_sim_forward_means_only_own_params(setup):
    gcs, _, _, _, proto = setup
    gcs.sim_link_changed(connected=True)
    assert proto.param_count == N_OWN


# --- MAVLink-FTP ----------------------------------------------------------------------------
def _ftp_request(opcode: int, seq: int, session: int = 0, data: bytes = b"", offset: int = 0):
    head = struct.pack("<HBBBBBBI", seq, session, opcode, len(data), 0, 0, 0, offset)
    payload = list((head + data).ljust(251, b"\x00"))
    return _M.MAVLink_file_transfer_protocol_message(0, SYSID, 1, payload)


@pytest.fixture
def ftp():
    link = RecordingLink("udp")
    gcs = GcsEndpoint([link], SYSID)
    server = FtpServer(gcs)
    return gcs, link, server


@pytest.mark.parametrize(
    ("opcode", "error"),
    [
        (_M.MAV_FTP_OPCODE_OPENFILERO, _M.MAV_FTP_ERR_FILENOTFOUND),
        (_M.MAV_FTP_OPCODE_LISTDIRECTORY, _M.MAV_FTP_ERR_FILENOTFOUND),
        (_M.MAV_FTP_OPCODE_CALCFILECRC, _M.MAV_FTP_ERR_FILENOTFOUND),
        (_M.MAV_FTP_OPCODE_READFILE, _M.MAV_FTP_ERR_INVALIDSESSION),
        (_M.MAV_FTP_OPCODE_BURSTREADFILE, _M.MAV_FTP_ERR_INVALIDSESSION),
        (_M.MAV_FTP_OPCODE_CREATEFILE, _M.MAV_FTP_ERR_FILEPROTECTED),
        (77, _M.MAV_FTP_ERR_UNKNOWNCOMMAND),
    ],
)
def test_ftp_requests_get_a_nak_with_seq_plus_one_session_and_req_opcode(ftp, opcode, error):
    gcs, link, _ = ftp
    link.inject(_ftp_request(opcode, seq=41, session=3, data=b"@PARAM/param.pck", offset=512))
    gcs.poll()
    (msg,) = link.of_type("FILE_TRANSFER_PROTOCOL")
    assert (msg.target_network, msg.target_system, msg.target_component) == (0, 255, 190)
    assert len(msg.payload) == 251
    reply = FtpPacket.decode(msg.payload)
    assert reply.opcode == _M.MAV_FTP_OPCODE_NAK
    assert (reply.seq, reply.session, reply.req_opcode, reply.offset) == (42, 3, opcode, 512)
    assert (reply.size, reply.data) == (1, bytes((error,)))


def test_ftp_session_resets_are_acked_and_seq_wraps(ftp):
    gcs, link, _ = ftp
    link.inject(_ftp_request(_M.MAV_FTP_OPCODE_RESETSESSION, seq=65535))
    gcs.poll()
    reply = FtpPacket.decode(link.of_type("FILE_TRANSFER_PROTOCOL")[0].payload)
    assert (reply.opcode, reply.seq, reply.size) == (_M.MAV_FTP_OPCODE_ACK, 0, 0)


def test_ftp_replies_sent_to_us_are_not_answered(ftp):
    gcs, link, server = ftp
    link.inject(_ftp_request(_M.MAV_FTP_OPCODE_NAK, seq=5))
    gcs.poll()
    assert link.sent == [] and server.requests == 1


def test_ftp_retransmission_gets_the_identical_answer():
    req = FtpPacket(9, 0, _M.MAV_FTP_OPCODE_OPENFILERO, 4, 0, 0, 0, b"@SYS")
    assert answer(req) == answer(req) and answer(req).encode() == answer(req).encode()


# --- real UDP: pymavlink's own clients ------------------------------------------------------
class _FcuThread:
    """GcsEndpoint on a real UDP link, polled and cycled at 400 Hz wall (--speed 1) in a thread."""

    def __init__(self, target) -> None:
        self.link = UdpOutLink("udp", target, SYSID, 1)
        self.gcs = GcsEndpoint([self.link], SYSID)
        self.proto = ParamProtocol(self.gcs, ParameterStore())
        self.ftp = FtpServer(self.gcs)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        i = 0
        next_t = time.monotonic()
        while not self._stop.is_set():
            if i % 400 == 0:
                self.link.send(_M.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3))
            self.gcs.poll()
            self.gcs.on_cycle(_frame(i))
            i += 1
            next_t = max(next_t + 0.0025, time.monotonic())  # never catch up in bursts
            time.sleep(max(0.0, next_t - time.monotonic()))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.link.close()


def _ftp_settings() -> MAVFTPSettings:
    return MAVFTPSettings(
        [
            ("debug", int, 0),
            ("pkt_loss_tx", int, 0),
            ("pkt_loss_rx", int, 0),
            ("max_backlog", int, 5),
            ("burst_read_size", int, 80),
            ("write_size", int, 80),
            ("write_qsize", int, 5),
            ("idle_detection_time", float, 0.6),
            ("read_retry_time", float, 0.5),
            ("retry_time", float, 0.4),
        ]
    )


def _client():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=255, source_component=190, dialect="ardupilotmega"
    )
    return conn, ("127.0.0.1", port)


def test_real_udp_param_download_and_ftp_nak_with_pymavlink_clients():
    conn, addr = _client()
    try:
        with _FcuThread(addr):
            assert conn.wait_heartbeat(timeout=5) is not None
            # FTP first, as MAVProxy does: the NAK must come back at once, not after a timeout
            # (MAVProxy's param module falls back when its callback gets None; pymavlink's
            # blocking wrapper then idles out its own quiet period, shortened here)
            ftp = MAVFTP(conn, SYSID, 1, settings=_ftp_settings())
            failed_at: list[tuple[object, float]] = []
            t0 = time.monotonic()
            ftp.cmd_get(
                ["@PARAM/param.pck"], callback=lambda fh: failed_at.append((fh, time.monotonic()))
            )
            ret = ftp.process_ftp_reply("OpenFileRO", timeout=5)
            assert ret.error_code == FtpError.FileNotFound
            assert [fh for fh, _ in failed_at] == [None]
            ftp_s = failed_at[0][1] - t0
            # then the classic list
            t0 = time.monotonic()
            conn.mav.param_request_list_send(SYSID, 1)
            seen: dict[int, str] = {}
            count = None
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and (count is None or len(seen) < count):
                m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
                if m is not None:
                    seen[m.param_index] = m.param_id
                    count = m.param_count
            list_s = time.monotonic() - t0
        assert count == N_OWN
        assert seen == {i: d.name for i, d in enumerate(PARAM_DEFS)}
        print(f"\nFTP NAK round trip {ftp_s * 1e3:.1f} ms; {N_OWN} params over UDP in "
              f"{list_s * 1e3:.1f} ms at 400 cycles/s, {PARAMS_PER_CYCLE}/cycle")  # fmt: skip
    finally:
        conn.close()
