"""FlightRecorder writes every frame byte for byte, plus decoded and Foxglove channels."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest

from logs import foxglove_schemas
from logs.reader import open_recording
from logs.recorder import FlightRecorder, RecorderError

from .conftest import START_EPOCH_US, truth_sample


@pytest.mark.parametrize("backend", ["thread", "process"])
def test_every_frame_is_recorded_byte_for_byte_with_link_direction_and_peer(
    tmp_path, frames, backend
):
    path = tmp_path / "run.mcap"
    with FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend=backend) as rec:
        for t_us, link, direction, raw in frames:
            rec.mavlink(t_us, link, direction, "127.0.0.1:14550", raw)
    assert rec.stats["decode_errors"] == 0
    r = open_recording(path)
    assert r.complete and r.indexed
    got = [
        (t, ch.metadata["link"], ch.metadata["direction"], data)
        for ch, t, data in r.messages()
        if ch.message_encoding == "mavlink"
    ]
    want = sorted(((START_EPOCH_US + t) * 1000, lk, d, raw) for t, lk, d, raw in frames)
    assert sorted(got) == want
    peers = {ch.metadata["peer"] for ch in r.channels.values() if ch.message_encoding == "mavlink"}
    assert peers == {"127.0.0.1:14550"}
    assert {ch.topic for ch in r.channels.values() if ch.message_encoding == "mavlink"} == {
        "/mavlink/hil/rx",
        "/mavlink/gcs/tx",
        "/mavlink/gcs/rx",
    }


def test_decoded_messages_match_pymavlink_and_their_schema(tmp_path, frames):
    path = tmp_path / "run.mcap"
    with FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend="thread") as rec:
        for t_us, link, direction, raw in frames:
            rec.mavlink(t_us, link, direction, "peer", raw)
    r = open_recording(path)
    counts = r.message_counts()
    assert counts["/mavlink/decoded/HIL_SENSOR"] == 150
    assert counts["/mavlink/decoded/HEARTBEAT"] == 6
    assert counts["/mavlink/decoded/COMMAND_LONG"] == 1
    schemas = {
        ch.topic: json.loads(ch.schema_data)
        for ch in r.channels.values()
        if ch.topic.startswith("/mavlink/decoded/")
    }
    seen = 0
    for ch, _t, msg in r.json_messages(
        topics=["/mavlink/decoded/HIL_SENSOR", "/mavlink/decoded/HEARTBEAT"]
    ):
        jsonschema.validate(msg, schemas[ch.topic])
        seen += 1
    assert seen == 156
    hs = [m for _c, _t, m in r.json_messages(topics=["/mavlink/decoded/HIL_SENSOR"])]
    assert hs[10]["zgyro"] == 0.0 and hs[10]["xgyro"] == pytest.approx(0.1)
    assert hs[10]["header"] == {
        "sysid": 1,
        "compid": 1,
        "seq": hs[10]["header"]["seq"],
        "msgid": 107,
        "link": "hil",
        "direction": "rx",
    }


def test_log_time_is_start_epoch_plus_sim_time(tmp_path):
    path = tmp_path / "t.mcap"
    with FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend="thread") as rec:
        rec.event(2_500_000, "mode", {"mode": "GUIDED"})
    ((_ch, t, data),) = list(open_recording(path).messages())
    assert t == START_EPOCH_US * 1000 + 2_500_000 * 1000
    assert json.loads(data) == {"kind": "mode", "mode": "GUIDED"}


def test_foxglove_channels_validate_and_are_converted_to_enu_flu(tmp_path):
    path = tmp_path / "fox.mcap"
    with FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend="thread") as rec:
        rec.set_home(47.397742, 8.545594, 488.0)
        for i in range(100):
            truth = truth_sample(i * 10_000)
            truth["pos_ned_m"] = np.array(truth["pos_ned_m"])  # numpy accepted, copied
            rec.truth(i * 10_000, truth)
        rec.statustext(1_000_000, 4, "Battery low")
        rec.image(1_000_000, b"\xff\xd8jpegdata\xff\xd9", "camera")
    r = open_recording(path)
    counts = r.message_counts()
    for topic in ("/sim/truth", "/tf", "/sim/pose", "/sim/fix"):
        assert counts[topic] == 100
    by_topic: dict[str, list] = {}
    for ch, _t, msg in r.json_messages():
        if ch.schema_name.startswith("foxglove."):
            assert json.loads(ch.schema_data) == foxglove_schemas.SCHEMAS[ch.schema_name]
            jsonschema.validate(msg, foxglove_schemas.SCHEMAS[ch.schema_name])
        by_topic.setdefault(ch.topic, []).append(msg)
    last = by_topic["/sim/pose"][-1]["pose"]
    t = 0.99
    # NED (2t, t, -1.5t) -> ENU (t, 2t, 1.5t)
    assert last["position"] == pytest.approx({"x": t, "y": 2 * t, "z": 1.5 * t})
    fix = by_topic["/sim/fix"][-1]
    assert fix["latitude"] > 47.397742 and fix["longitude"] > 8.545594
    assert fix["altitude"] == pytest.approx(488.0 + 1.5 * t)
    log = by_topic["/log"][0]
    assert log["level"] == 3 and log["message"] == "Battery low"
    assert by_topic["/camera/camera"][0]["format"] == "jpeg"


def test_controller_and_gesture_internals_have_their_own_topics(tmp_path):
    path = tmp_path / "c.mcap"
    with FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend="thread") as rec:
        for i in range(10):
            rec.controller(
                i * 2500,
                "rate",
                {"rate_sp_frd_rad_s": [0.1 * i, 0, 0], "p": [1.0, 2.0, 3.0], "saturated": False},
            )
        rec.gesture(0, {"gesture": "open_palm", "confidence": 0.9})
    r = open_recording(path)
    assert r.message_counts() == {"/fcu/rate": 10, "/gcs/gesture": 1}
    msgs = [m for _c, _t, m in r.json_messages(topics=["/fcu/rate"])]
    assert msgs[3]["rate_sp_frd_rad_s"] == pytest.approx([0.3, 0, 0])


def test_bad_input_raises_clear_errors_and_closed_recorder_refuses(tmp_path):
    rec = FlightRecorder(tmp_path / "bad.mcap", start_epoch_us=START_EPOCH_US, backend="thread")
    with pytest.raises(ValueError, match="direction"):
        rec.mavlink(0, "gcs", "up", "p", b"\xfd\x00")
    with pytest.raises(ValueError, match="link"):
        rec.mavlink(0, "a/b", "tx", "p", b"\xfd\x00")
    with pytest.raises(TypeError, match="raw must be bytes"):
        rec.mavlink(0, "gcs", "tx", "p", "text")
    with pytest.raises(ValueError, match="non-negative"):
        rec.mavlink(-5, "gcs", "tx", "p", b"\xfd")
    with pytest.raises(ValueError, match="severity"):
        rec.statustext(0, 9, "x")
    with pytest.raises(TypeError, match="mapping"):
        rec.truth(0, [1, 2, 3])
    with pytest.raises(ValueError, match="flush_interval_s"):
        FlightRecorder(tmp_path / "x.mcap", start_epoch_us=0, flush_interval_s=5)
    rec.mavlink(0, "gcs", "tx", "p", b"\x01\x02garbage")  # not MAVLink: raw kept, not decoded
    rec.close()
    assert rec.stats["decode_errors"] == 1
    assert rec.stats["messages"] == {"/mavlink/gcs/tx": 1}
    with pytest.raises(RecorderError, match="closed"):
        rec.mavlink(0, "gcs", "tx", "p", b"\xfd")


def test_in_folder_names_file_by_start_time_and_never_overwrites(tmp_path):
    a = FlightRecorder.in_folder(
        tmp_path / "flights", start_epoch_us=START_EPOCH_US, backend="thread"
    )
    b = FlightRecorder.in_folder(
        tmp_path / "flights", start_epoch_us=START_EPOCH_US, backend="thread"
    )
    a.close()
    b.close()
    assert a.path.name == "2023-11-14T22-13-20Z.mcap"
    assert b.path.name == "2023-11-14T22-13-20Z-1.mcap"
    assert open_recording(a.path).metadata["quadsitl"]["start_epoch_us"] == str(START_EPOCH_US)


def test_a_frame_of_an_unknown_message_id_is_kept_raw_and_never_stops_the_recording(tmp_path):
    """A MAVLink 2 frame whose id this dialect lacks (e.g. a newer CURRENT_MODE) is recorded raw;
    the decoded channel skips it and everything after it is still written."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from logs.reader import open_recording
    from logs.recorder import FlightRecorder

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    good = mavlink2.MAVLink_heartbeat_message(2, 3, 81, 0, 3, 3).pack(mav)
    # id 60000 is defined nowhere: patch a heartbeat's header so only the id differs
    unknown = bytearray(good)
    unknown[7:10] = (60000).to_bytes(3, "little")
    path = tmp_path / "unknown.mcap"
    with FlightRecorder(path, start_epoch_us=1_000_000) as rec:
        rec.mavlink(1000, "udp0", "tx", "127.0.0.1:1", bytes(unknown))
        rec.mavlink(2000, "udp0", "tx", "127.0.0.1:1", good)
    r = open_recording(path)
    raw = [d for _c, _t, d in r.messages(topics=["/mavlink/udp0/tx"])]
    assert raw == [bytes(unknown), good]
    assert r.message_counts().get("/mavlink/decoded/HEARTBEAT") == 1
