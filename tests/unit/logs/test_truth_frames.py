"""`TruthFromFrames.feed_values` (the worker's path: frames checked and unpacked once by
`FrameJson`) gives exactly what `feed` gives from the raw frames."""

from __future__ import annotations

import math

import orjson
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from fcu.link.hil import TRUTH_GROUPS
from logs.mavlink_json import FrameJson
from logs.truth_frames import TRUTH_MSG_IDS, TruthFromFrames

N_TRUTH = sum(n for _name, n in TRUTH_GROUPS)


def _step(sim: mavlink.MAVLink, i: int) -> list[bytes]:
    """Step `i` of the sim's HIL stream: every 3rd step a HIL_STATE_QUATERNION (every 6th with
    a NaN attitude, which the fcu rejects) and a TRUTH array (every 5th step another array
    name), then HIL_SENSOR; every 7th step also an ESC telemetry frame."""
    t_us = i * 2500
    out = []
    if i % 3 == 0:
        q = [math.nan if i % 6 == 0 else 0.9998, 0.01, -0.02, 0.001 * i]
        out.append(mavlink.MAVLink_hil_state_quaternion_message(
            t_us, q, 0.1, -0.2, 0.003 * i, 473977418 + i, 85455938 - i, 500_000 + 10 * i,
            1, -2, 3, 0, 0, 4, -5, -1000))  # fmt: skip
        name = b"OTHER" if i % 5 == 0 else b"TRUTH"
        data = [0.5 * i + 0.001 * k for k in range(N_TRUTH)] + [0.0] * (58 - N_TRUTH)
        out.append(mavlink.MAVLink_debug_float_array_message(t_us, name, 1, data))
    if i % 7 == 0:
        out.append(mavlink.MAVLink_esc_telemetry_1_to_4_message(
            [25] * 4, [1200] * 4, [300] * 4, [500] * 4, [7500] * 4, [10] * 4))  # fmt: skip
    out.append(mavlink.MAVLink_hil_sensor_message(
        t_us, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 1013.0, 0.0, 12.0, 25.0,
        0x1FFF, 0))  # fmt: skip
    return [bytes(m.pack(sim)) for m in out]


def test_feed_values_gives_the_records_feed_gives_frame_by_frame():
    sim = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    by_raw = TruthFromFrames(TRUTH_GROUPS, "TRUTH")
    by_values = TruthFromFrames(TRUTH_GROUPS, "TRUTH")
    kinds = {}
    records = []
    for i in range(60):
        for raw in _step(sim, i):
            msg_id = raw[7] | raw[8] << 8 | raw[9] << 16
            want = by_raw.feed(raw)
            if msg_id in TRUTH_MSG_IDS:
                kind = kinds.setdefault(msg_id, FrameJson.build(msg_id))
                got = by_values.feed_values(msg_id, kind.values(raw))
            else:
                got = None  # the worker feeds only the truth ids
            assert got == want
            if want is not None:
                assert orjson.dumps(got[1]) == orjson.dumps(want[1])
                records.append((want[0], "lat_deg" in want[1]))
    # a record per step with a TRUTH array; lat/lon only when the attitude was finite
    assert records == [(i * 2500, i % 6 != 0) for i in range(60) if i % 3 == 0 and i % 5]
    assert {
        mavlink.MAVLINK_MSG_ID_HIL_SENSOR,
        mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
        mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY,
    } == TRUTH_MSG_IDS
