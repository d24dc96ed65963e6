"""Fixed cases the fuzzers found, each replayed deterministically (one per fix)."""

from __future__ import annotations

import json

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core import Autopilot, CommandResult, ParameterStore
from fcu.link.hil import HilDecoder
from fcu.link.transports import Link, Received
from gcs.mission_plan import PlanError
from gcs.plan_file import parse_plan, render_plan
from logs.reader import open_recording
from logs.recorder import FlightRecorder
from tests.unit.fcu.conftest import LAT0, LON0, standing_frame
from tests.unit.gcs.test_plan_files import QGC_PLAN
from tests.unit.logs.conftest import START_EPOCH_US, vehicle_frames


def test_fcu_link_frames_carry_a_running_sequence_number():
    link = Link("gcs", 1, 1)
    msg = mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3)
    seqs = [link._pack(msg)[4] for _ in range(300)]
    assert seqs[:3] == [0, 1, 2] and seqs[256] == 0 and len(set(seqs)) == 256


def test_hil_truth_with_a_nan_body_rate_is_rejected():
    q = mavlink2.MAVLink_hil_state_quaternion_message(
        1000, [1, 0, 0, 0], float("nan"), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    raw = bytes(q.pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)))
    dec = HilDecoder()
    dec.feed(Received(mavlink2.MAVLink(None).parse_buffer(raw)[0], raw, ("127.0.0.1", 1)))
    assert dec.counters.rejected == 1 and dec.counters.truth == 0


@pytest.mark.parametrize(
    ("path", "value"),
    [
        (("mission", "items", 0, "params", 4), float("inf")),
        (("mission", "items", 0, "params", 6), 10**400),
        (("geoFence", "polygons"), float("inf")),
        (("geoFence", "circles"), "x"),
    ],
)
def test_plan_with_non_finite_numbers_or_wrong_shapes_is_a_plan_error(path, value):
    doc = json.loads(json.dumps(QGC_PLAN))
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    with pytest.raises(PlanError):
        parse_plan(json.dumps(doc))


def test_plan_with_null_home_and_rally_altitudes_renders_and_reads_back():
    doc = json.loads(json.dumps(QGC_PLAN))
    doc["mission"]["plannedHomePosition"][2] = None
    doc["rallyPoints"]["points"][0][2] = None
    plan = parse_plan(json.dumps(doc))
    again = parse_plan(render_plan(plan))
    assert len(again.rally) == 2 and again.home is not None


def test_do_set_home_far_from_the_ekf_origin_is_denied():
    ap = Autopilot(ParameterStore(), frame="X")
    for i in range(4000):  # 10 s standing: the estimator sets its origin
        ap.step(standing_frame(i))
    assert ap.estimator.origin is not None
    assert ap.set_home(-81.39, 33.12, 0.0) is CommandResult.DENIED  # 5000 km away
    assert ap.set_home(LAT0 + 0.1, LON0, 600.0) is CommandResult.ACCEPTED  # 11 km away


def test_corrupt_chunk_behind_an_intact_index_is_salvaged_and_listed_as_damage_at_open(tmp_path):
    path = tmp_path / "r.mcap"
    with FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend="thread") as rec:
        for t_us, link, direction, raw in vehicle_frames(n_s=1.0):
            rec.mavlink(t_us, link, direction, "p", raw)
    data = bytearray(path.read_bytes())
    data[len(data) // 4] ^= 0xFF  # inside the first chunk's compressed records
    path.write_bytes(bytes(data))
    rec = open_recording(path)
    assert not rec.indexed  # the chunk check refused the index: read linearly instead
    (lost,) = [d for d in rec.damage if "chunk" in d.reason]
    assert lost.lost_bytes > 1000, rec.summary_lines()  # the whole zstd chunk, not one byte
    assert sum(1 for _ in rec.messages()) == sum(rec.message_counts().values())
