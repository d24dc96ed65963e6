"""MAVLink 2 signing of the fcu's GCS links: key file, SETUP_SIGNING, the gate, redaction.

The assembled fcu (build_fcu) on a real loopback UDP link, driven by a pymavlink ground station
that signs with pymavlink's own `MAVLink.signing`, so both sides of the wire format are checked
against the reference implementation. No sim process, no wall-clock assertions.
"""

from __future__ import annotations

import json
import os
import stat
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.app import FcuConfig, build_fcu
from fcu.link.signing import (
    BOOT_ADVANCE,
    NEW_STREAM_WINDOW,
    SigningKey,
    SigningKeyFile,
    SigningState,
    Verdict,
    key_file_for,
    redact_setup_signing,
    signing_time_now,
)
from logs.mavlink_json import FrameDecoder, message_schema
from tests.unit.fcu.test_link_gcs import Fcu

_M = mavlink2
KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
T0 = signing_time_now(1.9e9)  # a timestamp well ahead of the host clock (2030)


def signer(key: bytes | None, *, sysid: int = 255, link_id: int = 0, timestamp: int = T0):
    """A pymavlink codec that signs what it packs with `key` (None: unsigned)."""
    mav = _M.MAVLink(None, srcSystem=sysid, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.timestamp = timestamp
        mav.signing.sign_outgoing = True
    return mav


def pack(msg, mav) -> bytes:
    raw = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return raw


def setup_signing(key: bytes, timestamp: int, target=(1, 1)) -> _M.MAVLink_setup_signing_message:
    return _M.MAVLink_setup_signing_message(target[0], target[1], list(key), timestamp)


def set_mode(mode: int) -> _M.MAVLink_command_long_message:
    return _M.MAVLink_command_long_message(1, 1, _M.MAV_CMD_DO_SET_MODE, 0, 1, mode, 0, 0, 0, 0, 0)


@pytest.fixture
def fcu(tmp_path):
    f = Fcu(tmp_path)
    f.run_s(1.0)
    yield f
    f.close()


def enable(fcu: Fcu, key: bytes = KEY, timestamp: int = T0):
    gcs = signer(None)
    fcu.send_raw(pack(setup_signing(key, timestamp), gcs))
    assert fcu.runtime.protocols["signing"].enabled
    return signer(key, timestamp=timestamp + 1)


def verified(key: bytes) -> _M.MAVLink:
    """A pymavlink parser that checks signatures with `key` and refuses unsigned frames."""
    mav = _M.MAVLink(None)
    mav.signing.secret_key = key
    mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: False
    mav.robust_parsing = True
    return mav


# -- key file ----------------------------------------------------------------------------------
def test_key_file_round_trips_key_and_timestamp_with_owner_only_mode(tmp_path):
    path = key_file_for(tmp_path / "params.parm")
    assert path == tmp_path / "params.parm.signing"
    store = SigningKeyFile(path)
    assert store.load() is None and store.load_error == ""
    store.save(SigningKey(KEY, 123_456))
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert store.load() == SigningKey(KEY, 123_456)
    assert [p.name for p in tmp_path.iterdir()] == ["params.parm.signing"]  # no tmp left
    store.remove()
    assert not path.exists() and store.load() is None


@pytest.mark.parametrize(
    "text", ["not json", '{"secret_key": "abcd", "timestamp": 5}', '{"timestamp": 5}', "[]"]
)
def test_corrupt_key_file_leaves_signing_off_with_the_reason(tmp_path, text):
    path = tmp_path / "p.parm.signing"
    path.write_text(text)
    store = SigningKeyFile(path)
    assert store.load() is None
    assert str(path) in store.load_error


def test_bad_keys_are_refused_with_a_clear_error():
    with pytest.raises(ValueError, match="32 bytes"):
        SigningKey(b"short", 1)
    with pytest.raises(ValueError, match="48-bit"):
        SigningKey(KEY, 1 << 48)
    with pytest.raises(ValueError, match="all-zero"):
        SigningState(SigningKey(bytes(32), 0))


# -- the gate, pure ------------------------------------------------------------------------------
def test_gate_accepts_pymavlink_signatures_and_refuses_replays_and_stale_new_streams():
    state = SigningState(SigningKey(KEY, T0))
    mav = signer(KEY, timestamp=T0 + 10)
    raw = pack(set_mode(2), mav)
    assert state.check(raw, 76, 255, 190) is Verdict.ACCEPTED
    assert state.check(raw, 76, 255, 190) is Verdict.REPLAY  # byte-identical replay
    assert state.timestamp == T0 + 10  # raised to the newest accepted
    fresh = pack(set_mode(2), mav)
    assert state.check(fresh, 76, 255, 190) is Verdict.ACCEPTED
    # A new stream (another link id) more than one minute behind us: refused as a replay...
    old = signer(KEY, link_id=7, timestamp=T0 - NEW_STREAM_WINDOW - 100)
    assert state.check(pack(set_mode(2), old), 76, 255, 190) is Verdict.REPLAY
    # ...one that is less than a minute behind is a new stream and accepted.
    recent = signer(KEY, link_id=8, timestamp=T0 - NEW_STREAM_WINDOW + 100)
    assert state.check(pack(set_mode(2), recent), 76, 255, 190) is Verdict.ACCEPTED
    assert state.check(pack(set_mode(2), signer(None)), 76, 255, 190) is Verdict.UNSIGNED
    assert state.check(pack(set_mode(2), signer(OTHER_KEY)), 76, 255, 190) is Verdict.BAD_SIGNATURE


def test_forged_future_timestamp_does_not_lock_out_the_real_stream():
    """pymavlink's own check records the timestamp before the signature; this gate does not."""
    state = SigningState(SigningKey(KEY, T0))
    forged = signer(OTHER_KEY, timestamp=T0 + 10**9)  # same stream key, wrong key
    assert state.check(pack(set_mode(2), forged), 76, 255, 190) is Verdict.BAD_SIGNATURE
    real = signer(KEY, timestamp=T0 + 5)
    assert state.check(pack(set_mode(2), real), 76, 255, 190) is Verdict.ACCEPTED
    # pymavlink's parser, fed the same two frames, refuses the real one afterwards:
    ref = verified(KEY)
    ref.parse_buffer(pack(set_mode(2), signer(OTHER_KEY, timestamp=T0 + 10**9)))
    msgs = ref.parse_buffer(pack(set_mode(2), signer(KEY, timestamp=T0 + 6))) or []
    assert [m.get_type() for m in msgs] == ["BAD_DATA"]


def test_radio_status_and_radio_pass_unsigned_and_everything_else_does_not():
    state = SigningState(SigningKey(KEY, T0))
    plain = signer(None)
    radio_status = _M.MAVLink_radio_status_message(200, 190, 50, 20, 10, 0, 0)
    assert state.check(pack(radio_status, plain), 109, 51, 68) is Verdict.ALLOWED_UNSIGNED
    radio = _M.MAVLink_radio_message(200, 190, 50, 20, 10, 0, 0)
    assert state.check(pack(radio, plain), 166, 51, 68) is Verdict.ALLOWED_UNSIGNED
    hb = _M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    assert state.check(pack(hb, plain), 0, 255, 190) is Verdict.UNSIGNED


# -- redaction -----------------------------------------------------------------------------------
def test_setup_signing_frames_lose_their_key_in_logs_and_decoded_json():
    raw = pack(setup_signing(KEY, T0), signer(KEY))
    redacted = redact_setup_signing(raw)
    assert len(redacted) == len(raw) and KEY not in redacted and KEY in raw
    msg = _M.MAVLink(None).decode(bytearray(redacted))  # CRC valid again
    assert list(msg.secret_key) == [0] * 32 and msg.initial_timestamp == T0
    kind, fields = FrameDecoder().decode(raw)  # even the real frame decodes without its key
    assert kind == "SETUP_SIGNING" and fields["secret_key"] is None
    assert fields["initial_timestamp"] == T0 and fields["target_system"] == 1
    assert message_schema("SETUP_SIGNING")["properties"]["secret_key"]["type"] == "null"
    hb = pack(_M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), signer(None))
    assert redact_setup_signing(hb) == hb


# -- the assembled fcu -----------------------------------------------------------------------------
def test_setup_signing_for_another_vehicle_or_broadcast_is_ignored(fcu):
    plain = signer(None)
    for target in ((2, 1), (0, 0), (1, 50)):
        fcu.send_raw(pack(setup_signing(KEY, T0, target), plain))
    assert not fcu.runtime.protocols["signing"].enabled
    assert not key_file_for(fcu.params_path).exists()
    assert fcu.command(_M.MAV_CMD_DO_SET_MODE, 1, 2) == _M.MAV_RESULT_ACCEPTED  # still unsigned


def test_enabled_signing_signs_all_gcs_traffic_stores_the_key_and_never_says_it(fcu):
    taps: list[bytes] = []
    fcu.link.tap = lambda _link, direction, _peer, raw: taps.append(raw)
    fcu.clear()
    enable(fcu)
    fcu.run_s(1.0)
    assert fcu.runtime.hil.signing is None  # the sim link is never signed
    stored = json.loads(key_file_for(fcu.params_path).read_text())
    assert bytes.fromhex(stored["secret_key"]) == KEY and stored["timestamp"] >= T0
    frames = [m.get_msgbuf() for m in fcu.received]
    assert len(frames) > 50 and all(f[2] & 0x01 for f in frames)  # every frame signed
    ref = verified(KEY)
    good = [m for f in frames for m in ref.parse_buffer(bytes(f)) or []]
    assert len(good) == len(frames) and all(m.get_type() != "BAD_DATA" for m in good)
    assert "signing enabled" in [m.text for m in good if m.get_type() == "STATUSTEXT"]
    assert not any(KEY in raw for raw in taps)  # the recorder never sees the key
    assert any(redact_setup_signing(raw) == raw and raw[7] == 0 and raw[8] == 1 for raw in taps)


def test_unsigned_wrong_key_and_replayed_commands_never_act_and_are_counted(fcu):
    gcs = enable(fcu)
    handled = fcu.runtime.protocols["commands"].handled
    fcu.send_raw(pack(set_mode(2), signer(None)))  # unsigned
    fcu.send_raw(pack(set_mode(2), signer(OTHER_KEY, timestamp=T0 + 50)))  # wrong key
    assert int(fcu.ap.mode.number) == 0
    assert fcu.runtime.protocols["commands"].handled == handled
    c = fcu.link.counters
    assert (c.rx_unsigned, c.rx_bad_signature, c.rx_replay) == (1, 1, 0)
    signed = pack(set_mode(2), gcs)
    fcu.clear()
    fcu.send_raw(signed)
    assert int(fcu.ap.mode.number) == 2
    acks = fcu.of_type("COMMAND_ACK")
    assert [a.result for a in acks] == [_M.MAV_RESULT_ACCEPTED] and acks[0].get_msgbuf()[2] & 1
    fcu.send_raw(pack(set_mode(0), gcs))  # back to STABILIZE, signed
    assert int(fcu.ap.mode.number) == 0
    handled = fcu.runtime.protocols["commands"].handled
    fcu.clear()
    fcu.send_raw(signed)  # the captured ALT_HOLD frame again, byte for byte
    assert int(fcu.ap.mode.number) == 0 and fcu.of_type("COMMAND_ACK") == []
    assert fcu.runtime.protocols["commands"].handled == handled
    assert (c.rx_unsigned, c.rx_bad_signature, c.rx_replay) == (1, 1, 1)
    fcu.clear()
    fcu.run_s(1.2)  # the health report names the three counters, signed
    report = {m.name: m.value for m in fcu.of_type("NAMED_VALUE_INT")}
    assert report == {"sig_unsign": 1, "sig_badsig": 1, "sig_replay": 1}


def test_unsigned_setup_signing_cannot_change_or_remove_a_key(fcu):
    enable(fcu)
    plain = signer(None)
    fcu.send_raw(pack(setup_signing(OTHER_KEY, T0 + 5), plain))
    fcu.send_raw(pack(setup_signing(bytes(32), 0), plain))
    state = fcu.runtime.protocols["signing"].state
    assert state is not None and state.secret_key == KEY
    assert fcu.link.counters.rx_unsigned == 2


def test_signed_zero_key_disables_signing_and_removes_the_key_file(fcu):
    gcs = enable(fcu)
    fcu.clear()
    fcu.send_raw(pack(setup_signing(bytes(32), 0), gcs))
    assert not fcu.runtime.protocols["signing"].enabled
    assert not key_file_for(fcu.params_path).exists()
    texts = [m for m in fcu.of_type("STATUSTEXT") if m.text == "signing disabled"]
    assert texts and not texts[0].get_msgbuf()[2] & 1  # said unsigned: signing is off
    assert fcu.command(_M.MAV_CMD_DO_SET_MODE, 1, 2) == _M.MAV_RESULT_ACCEPTED  # unsigned again


def test_signed_setup_signing_changes_the_key(fcu):
    gcs = enable(fcu)
    fcu.send_raw(pack(setup_signing(OTHER_KEY, T0 + 1000), gcs))
    assert fcu.runtime.protocols["signing"].state.secret_key == OTHER_KEY
    fcu.send_raw(pack(set_mode(2), signer(KEY, timestamp=T0 + 2000)))  # old key: refused
    assert int(fcu.ap.mode.number) == 0 and fcu.link.counters.rx_bad_signature == 1
    fcu.send_raw(pack(set_mode(2), signer(OTHER_KEY, timestamp=T0 + 2000)))
    assert int(fcu.ap.mode.number) == 2


def test_key_survives_reboot_and_restart_with_the_timestamp_moved_on(fcu, tmp_path):
    gcs = enable(fcu)
    fcu.send(_M.MAVLink_command_long_message(1, 1, 246, 0, 1, 0, 0, 0, 0, 0, 0), sock=None)
    # ^ unsigned: refused, no reboot
    assert fcu.runtime.reboots == 0
    fcu.send_raw(pack(_M.MAVLink_command_long_message(1, 1, 246, 0, 1, 0, 0, 0, 0, 0, 0), gcs))
    assert fcu.runtime.reboots == 1
    state = fcu.runtime.protocols["signing"].state
    assert state is not None and state.secret_key == KEY
    stored = json.loads(key_file_for(fcu.params_path).read_text())["timestamp"]
    assert state.timestamp >= stored + BOOT_ADVANCE
    fcu.send_raw(pack(set_mode(2), signer(None)))  # still refused after the reboot
    assert int(fcu.ap.mode.number) == 0
    # A new process on the same parameter file comes up signing with the same key.
    cfg = FcuConfig(sim=("127.0.0.1", 9), outs=[("127.0.0.1", 9)], tcp_port=None,
                    params_path=fcu.params_path)  # fmt: skip
    runtime, _ = build_fcu(cfg)
    try:
        again = runtime.protocols["signing"].state
        assert again is not None and again.secret_key == KEY
        assert again.timestamp >= stored + BOOT_ADVANCE
        assert runtime.gcs.links[0].signing is again and runtime.hil.signing is None
    finally:
        for link in runtime.gcs.links:
            link.close()


def test_a_new_udp_peer_without_the_key_is_not_streamed_to(fcu):
    import socket

    enable(fcu)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    stranger.setblocking(False)
    try:
        fcu.send_raw(pack(_M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), signer(None)), stranger)
        fcu.run_s(1.0)
        got: list = []
        fcu.drain(sock=stranger, into=got)
        assert got == [] and fcu.link.counters.rx_unsigned == 1
        friend = signer(KEY, sysid=254, timestamp=T0 + 10)
        fcu.send_raw(pack(_M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), friend), stranger)
        fcu.run_s(1.0)
        fcu.drain(sock=stranger, into=got)
        assert any(m.get_type() == "HEARTBEAT" for m in got)  # a key holder is a peer at once
    finally:
        stranger.close()


def test_timestamp_follows_accepted_frames_and_is_saved_every_30_s_of_sim_time(fcu):
    gcs = enable(fcu)
    ahead = T0 + 10**8  # 1000 s ahead of the vehicle
    gcs.signing.timestamp = ahead
    fcu.send_raw(pack(_M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), gcs))
    state = fcu.runtime.protocols["signing"].state
    assert state.timestamp > ahead  # raised to the newest accepted, then +1 per frame sent
    path = key_file_for(fcu.params_path)
    assert json.loads(path.read_text())["timestamp"] < ahead  # saved at setup, not yet since
    fcu.cycles(1, frame_us=31_000_000)  # one frame 31 s of sim time later
    assert json.loads(path.read_text())["timestamp"] > ahead


def test_the_flight_recording_never_holds_the_key(tmp_path):
    import socket

    from logs.reader import open_recording

    gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs_sock.bind(("127.0.0.1", 0))
    record = tmp_path / "flight.mcap"
    cfg = FcuConfig(sim=("127.0.0.1", 9), outs=[gcs_sock.getsockname()], tcp_port=None,
                    params_path=tmp_path / "params.parm", record_path=record)  # fmt: skip
    runtime, recorder = build_fcu(cfg)
    link = runtime.gcs.links[0]
    try:
        gcs_sock.sendto(pack(setup_signing(KEY, T0), signer(None)), link.local_address)
        for _ in range(200):  # a hang guard: until the frame is in
            runtime.service_links()
            if runtime.protocols["signing"].enabled:
                break
            time.sleep(0.01)
        assert runtime.protocols["signing"].enabled
    finally:
        recorder.close()
        for ln in runtime.gcs.links:
            ln.close()
        gcs_sock.close()
    rec = open_recording(record)
    datas = [(ch.topic, data) for ch, _t, data in rec.messages()]
    assert any(topic.endswith("/rx") for topic, _ in datas)  # the frame was recorded...
    assert not any(KEY in data or KEY.hex().encode() in data for _, data in datas)  # ...keyless
    decoded = [msg for ch, _t, msg in rec.json_messages() if ch.topic.endswith("SETUP_SIGNING")]
    assert decoded and decoded[0]["secret_key"] is None
    assert decoded[0]["initial_timestamp"] == T0
