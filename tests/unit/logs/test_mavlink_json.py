"""The recorder's lean MAVLink 2 decode gives exactly what pymavlink's decode gives."""

from __future__ import annotations

import math

import numpy as np
import orjson
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from logs.mavlink_json import FrameDecodeError, FrameDecoder, FrameJson, has_message_id
from tests.fuzz.mutators import FrameMutator, flip_bits

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _same(a, b) -> bool:
    """Equal, with NaN equal to NaN (neither path lets one through; this guards the test)."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    return type(a) is type(b) and a == b


def test_every_message_type_with_edge_values_decodes_the_same_on_both_paths():
    rng = np.random.default_rng(20261214)
    mutator = FrameMutator(rng)  # every message type of the dialect, NaN/inf/limits as edges
    decoder = FrameDecoder()
    signer = mavlink2.MAVLink(None, srcSystem=42, srcComponent=7)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    seen: set[str] = set()
    for i in range(6000):
        msg, _ = mutator.message(edge_prob=0.3)
        raw = bytes(msg.pack(signer)) if i % 5 == 0 else mutator.pack(msg)
        lean = decoder._decode_lean(raw)
        assert lean is not None, msg.get_type()  # every MAVLink 2 frame takes the lean path
        reference = decoder.decode_pymavlink(raw)
        assert _same(lean, reference), (msg.get_type(), lean, reference)
        seen.add(lean[0])
    assert len(seen) > 200  # the dialect's types, not a few


def test_damaged_frames_get_the_same_verdict_as_pymavlink():
    rng = np.random.default_rng(7)
    mutator = FrameMutator(rng)
    decoder = FrameDecoder()
    outcomes = {"same": 0, "error": 0}
    for _ in range(3000):
        msg, _ = mutator.message()
        raw = flip_bits(mutator.pack(msg), rng, n=int(rng.integers(1, 3)))
        try:
            reference = decoder.decode_pymavlink(raw)
        except FrameDecodeError:
            reference = None
        try:
            got = decoder.decode(raw)
        except FrameDecodeError:
            got = None
        assert (got is None) == (reference is None), raw.hex()
        if got is None:
            outcomes["error"] += 1
        else:
            assert _same(got, reference), raw.hex()
            outcomes["same"] += 1
    assert outcomes["error"] > 2000  # a flipped bit almost always breaks the CRC


def test_mavlink1_frames_and_secrets_still_decode_through_pymavlink_rules():
    from pymavlink.dialects.v10 import ardupilotmega as mavlink1

    decoder = FrameDecoder()
    v1 = mavlink1.MAVLink(None, srcSystem=3, srcComponent=4)
    raw = bytes(mavlink1.MAVLink_heartbeat_message(2, 3, 4, 5, 6, 3).pack(v1))
    assert decoder._decode_lean(raw) is None
    name, fields = decoder.decode(raw)
    assert name == "HEARTBEAT" and fields["header"]["sysid"] == 3
    v2 = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    secret = mavlink2.MAVLink_setup_signing_message(1, 1, bytes(range(1, 33)), 1234).pack(v2)
    name, fields = decoder.decode(bytes(secret))
    assert name == "SETUP_SIGNING" and fields["secret_key"] is None
    assert fields["initial_timestamp"] == 1234


def _reference_json(decoder: FrameDecoder, raw: bytes, link: str, direction: str) -> bytes | None:
    """What the recorder wrote before `FrameJson`: the decoded dict, link and direction added
    to its header, through orjson with the sink's options (None: a decode error)."""
    try:
        _name, fields = decoder.decode(raw)
    except FrameDecodeError:
        return None
    fields["header"]["link"] = link
    fields["header"]["direction"] = direction
    return orjson.dumps(fields, option=orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS)


def test_frame_json_writes_the_bytes_of_the_decoded_dict_for_every_message_type():
    """`FrameJson` (one unpack and one generated dict display per type) gives the bytes the
    decoder's dict gives, over every message type with NaN/inf/limit edges, signed frames,
    trimmed payloads and link names that need escaping; `encode` is `json(values(...))`."""
    rng = np.random.default_rng(20261215)
    mutator = FrameMutator(rng)
    decoder = FrameDecoder()
    signer = mavlink2.MAVLink(None, srcSystem=42, srcComponent=7)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    links = [("hil", "rx"), ('gcs "0" %s', "tx"), ("ünï", "rx")]
    lean: dict[int, FrameJson | None] = {}
    seen: set[str] = set()
    for i in range(6000):
        msg, _ = mutator.message(edge_prob=0.3)
        raw = bytes(msg.pack(signer)) if i % 5 == 0 else mutator.pack(msg)
        msgid = msg.get_msgId()
        kind = lean[msgid] if msgid in lean else lean.setdefault(msgid, FrameJson.build(msgid))
        assert kind is not None and kind.name == msg.get_type()
        link, direction = links[i % len(links)]
        values = kind.values(raw)
        assert values is not None, msg.get_type()  # every MAVLink 2 frame takes the lean path
        got = kind.json(values, link, direction)
        assert got == _reference_json(decoder, raw, link, direction), msg.get_type()
        assert kind.encode(raw, link, direction) == got
        seen.add(kind.name)
    assert len(seen) > 200
    assert FrameJson.build(436) is None and not has_message_id(436)  # not in the dialect
    assert has_message_id(b"\x00\x00\x00") and has_message_id(0)


def test_frame_json_refuses_exactly_the_frames_the_lean_decode_leaves_to_pymavlink():
    """Damaged frames (bit flips, bad CRC, truncated, oversized) and MAVLink 1: `values` and
    `encode` give None exactly where `_decode_lean` does, and the same bytes elsewhere."""
    rng = np.random.default_rng(8)
    mutator = FrameMutator(rng)
    decoder = FrameDecoder()
    verdicts = {"lean": 0, "refused": 0}
    for i in range(3000):
        msg, _ = mutator.message()
        raw = mutator.pack(msg)
        raw = (flip_bits(raw, rng, n=1), mutator.truncated(raw), mutator.oversized(raw),
               mutator.mavlink1(msg), raw)[i % 5]  # fmt: skip
        if len(raw) < 10:
            continue
        kind = FrameJson.build(raw[7] | raw[8] << 8 | raw[9] << 16)
        if kind is None:
            continue
        values = kind.values(raw)
        assert (values is None) == (decoder._decode_lean(raw) is None), raw.hex()
        assert (kind.encode(raw, "l", "rx") is None) == (values is None)
        if values is None:
            verdicts["refused"] += 1
        else:
            assert kind.json(values, "l", "rx") == _reference_json(decoder, raw, "l", "rx")
            verdicts["lean"] += 1
    assert verdicts["lean"] > 500 and verdicts["refused"] > 1000
