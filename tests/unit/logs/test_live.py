"""Live Foxglove view: a real websocket client subscribes and decodes what the fcu would publish."""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import struct

import jsonschema
import pytest
import websockets

from logs import foxglove_schemas as fox
from logs.live import LiveView, LiveViewError, RecorderTee, truth_messages
from tests.unit.logs.conftest import truth_sample

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
START_EPOCH_US = 1_700_000_000_000_000
HOME = (-35.363261, 149.165230, 584.0)


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


async def _session(view: LiveView, topic: str, feed, n_messages: int = 1):
    """Connect, subscribe to `topic`, call feed() until n binary messages arrive; decode them."""
    async with websockets.connect(
        view.url, subprotocols=SUBPROTOCOLS, compression=None, open_timeout=5
    ) as ws:
        channels = {}
        while topic not in channels:
            msg = json.loads(await asyncio.wait_for(ws.recv(), 5))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        channel = channels[topic]
        await ws.send(
            json.dumps(
                {"op": "subscribe", "subscriptions": [{"id": 42, "channelId": channel["id"]}]}
            )
        )
        out = []
        for _ in range(400):  # 4 s at most
            if len(out) >= n_messages:
                break
            feed()
            try:
                frame = await asyncio.wait_for(ws.recv(), 0.01)
            except TimeoutError:
                continue
            if isinstance(frame, bytes) and frame[0] == 0x01:  # MessageData
                sub_id, log_ns = struct.unpack_from("<IQ", frame, 1)
                out.append((sub_id, log_ns, json.loads(frame[13:])))
        return ws.subprotocol, channel, out


def test_client_subscribes_to_pose_and_decodes_it_in_enu():
    clock = FakeClock()
    with LiveView("127.0.0.1", 0, start_epoch_us=START_EPOCH_US, clock=clock) as view:
        assert view.port > 0
        truth = truth_sample(2_000_000)  # pos NED (4, 2, -3), yaw 0.6 rad

        def feed():
            clock.t += 1.0
            view.truth(2_000_000, truth)

        subprotocol, channel, got = asyncio.run(_session(view, "/sim/pose", feed))
        assert subprotocol == "foxglove.sdk.v1"
        assert channel["schemaName"] == "foxglove.PoseInFrame"
        assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
        sub_id, log_ns, msg = got[0]
        assert sub_id == 42
        assert log_ns == START_EPOCH_US * 1000 + 2_000_000 * 1000
        jsonschema.validate(msg, json.loads(channel["schema"]))
        assert msg["frame_id"] == "map"
        p = msg["pose"]["position"]
        assert (p["x"], p["y"], p["z"]) == pytest.approx((2.0, 4.0, 3.0))  # ENU of NED (4, 2, -3)
        o = msg["pose"]["orientation"]
        # NED yaw 0.6 about down == ENU heading pi/2 - 0.6 about up: q = (cos, 0, 0, sin) of half
        half = (math.pi / 2 - 0.6) / 2
        sign = 1.0 if o["w"] >= 0 else -1.0  # q and -q are the same rotation
        assert tuple(sign * o[k] for k in "wxyz") == pytest.approx(
            (math.cos(half), 0.0, 0.0, math.sin(half)), abs=1e-9
        )
        assert view.published["/sim/pose"] >= 1
        assert view.published["/tf"] == 0  # nobody subscribed: not even converted


def test_statustext_reaches_a_log_subscriber():
    with LiveView("127.0.0.1", 0, start_epoch_us=START_EPOCH_US) as view:
        _, _, got = asyncio.run(
            _session(view, "/log", lambda: view.statustext(5_000, 4, "EKF3 IMU0 is using GPS"))
        )
        _, _, msg = got[0]
        assert msg["message"] == "EKF3 IMU0 is using GPS"
        assert msg["level"] == fox.mav_severity_to_log_level(4) == 3  # WARNING -> WARN


def test_without_clients_nothing_is_published():
    with LiveView("127.0.0.1", 0) as view:
        for i in range(100):
            view.truth(i * 10_000, truth_sample(i * 10_000))
            view.statustext(i, 6, "hello")
        assert view.published == {"/tf": 0, "/sim/pose": 0, "/sim/fix": 0, "/log": 0}
        assert not view.has_clients()


def test_truth_is_rate_limited_by_wall_time():
    clock = FakeClock()
    with LiveView("127.0.0.1", 0, rate_hz=30.0, clock=clock) as view:
        view.set_home(*HOME)
        sent_at: list[float] = []

        def feed():  # 1 ms of wall time per call, truth every call (1000 Hz offered)
            clock.t += 0.001
            before = view.published["/sim/fix"]
            view.truth(int(clock.t * 1e6), truth_sample(int(clock.t * 1e6)))
            if view.published["/sim/fix"] > before:
                sent_at.append(clock.t)

        _, _, got = asyncio.run(_session(view, "/sim/fix", feed, n_messages=3))
        gaps = [b - a for a, b in itertools.pairwise(sent_at)]
        assert gaps and min(gaps) >= 1 / 30 - 1e-9
        assert view.skipped_rate > 0
        _, _, fix = got[0]
        assert -35.4 < fix["latitude"] < -35.3 and 149.1 < fix["longitude"] < 149.2


def test_truth_messages_match_the_recording_frames():
    msgs = truth_messages(7_000, {"pos_ned_m": [1.0, 2.0, -3.0], "q_wxyz": [1, 0, 0, 0]}, HOME)
    assert set(msgs) == {"/tf", "/sim/pose", "/sim/fix"}
    assert msgs["/tf"]["parent_frame_id"] == "map" and msgs["/tf"]["child_frame_id"] == "base_link"
    t = msgs["/tf"]["translation"]
    assert (t["x"], t["y"], t["z"]) == (2.0, 1.0, 3.0)
    assert msgs["/sim/fix"]["altitude"] == pytest.approx(587.0)
    for topic, schema in (("/tf", "foxglove.FrameTransform"), ("/sim/fix", "foxglove.LocationFix")):
        jsonschema.validate(msgs[topic], fox.SCHEMAS[schema])


def test_truth_messages_tolerate_bad_input():
    assert truth_messages(0, {}, None) == {}
    assert truth_messages(0, {"pos_ned_m": [1, 2], "q_wxyz": [1, 0, 0, 0]}, None) == {}
    assert truth_messages(0, {"pos_ned_m": [0, 0, 0], "q_wxyz": [0, 0, 0, 0]}, None) == {}
    no_fix = truth_messages(0, {"pos_ned_m": [0, 0, 0], "q_wxyz": [1, 0, 0, 0]}, None)
    assert set(no_fix) == {"/tf", "/sim/pose"}
    with_lla = truth_messages(
        0,
        {"pos_ned_m": [0, 0, 0], "q_wxyz": [1, 0, 0, 0], "lat_deg": 1.0, "lon_deg": 2.0,
         "alt_amsl_m": 30.0},
        None,
    )  # fmt: skip
    assert with_lla["/sim/fix"]["altitude"] == 30.0


def test_bad_arguments_get_clear_errors():
    with pytest.raises(LiveViewError, match="port"):
        LiveView("127.0.0.1", 70000)
    with pytest.raises(LiveViewError, match="rate_hz"):
        LiveView("127.0.0.1", 0, rate_hz=0)
    with LiveView("127.0.0.1", 0) as view:
        with pytest.raises(LiveViewError, match="cannot serve"):
            LiveView("127.0.0.1", view.port)
        with pytest.raises(ValueError, match="home"):
            view.set_home(123.0, 0.0, 0.0)


class _Recorder:
    """Records calls like FlightRecorder's public methods would receive them."""

    path = "flight.mcap"

    def __init__(self) -> None:
        self.calls: list[tuple] = []
        self.closed = False

    def mavlink(self, *args) -> None:
        self.calls.append(("mavlink", *args))

    def truth(self, *args) -> None:
        self.calls.append(("truth", *args))

    def set_home(self, *args) -> None:
        self.calls.append(("set_home", *args))

    def close(self) -> None:
        self.closed = True


def test_tee_feeds_both_and_survives_a_broken_live_view():
    rec = _Recorder()
    view = LiveView("127.0.0.1", 0)
    tee = RecorderTee(rec, view)
    tee.mavlink(1, "udp", "tx", "127.0.0.1:14550", b"\xfd")  # live view has no mavlink()
    tee.set_home(*HOME)
    tee.truth(10, truth_sample(10))
    tee.set_home(999.0, 0.0, 0.0)  # the live view refuses it, the recorder still gets it
    assert [c[0] for c in rec.calls] == ["mavlink", "set_home", "truth", "set_home"]
    assert tee.live_errors == 1 and "set_home" in tee.last_live_error
    assert tee.path == "flight.mcap"
    with pytest.raises(AttributeError):
        tee.not_a_recorder_method  # noqa: B018
    tee.close()
    assert rec.closed
    tee.truth(20, truth_sample(20))  # after close: the live view ignores, no error
    assert tee.live_errors == 1
