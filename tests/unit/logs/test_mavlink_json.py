"""The recorder's lean MAVLink 2 decode gives exactly what pymavlink's decode gives."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from logs.mavlink_json import FrameDecodeError, FrameDecoder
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
