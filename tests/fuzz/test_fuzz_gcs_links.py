"""Fuzz the fcu's GCS link in process: the real fcu on real physics, mutated frames over UDP.

Invariants: no exception escapes a handler (`handler_errors == 0` on every GcsEndpoint the run
had, reboots included), refused input is counted (parser rejects, foreign targets, refused
commands) and reported to the GCS (NAMED_VALUE_INT rx_bad/cmd_bad), no parameter changes to a
non-finite value, and afterwards the vehicle still arms, takes off to 2 m and lands.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.fuzz.mutators import FrameMutator, scaled
from tests.fuzz.vehicle import FlyingFcu, takeoff_and_land

pytestmark = pytest.mark.filterwarnings("ignore:airframe")

FRAMES = 6000  # x QUADSITL_FUZZ_SCALE
PER_CYCLE = 4  # fuzz datagrams per 2.5 ms control cycle


def _settle(v: FlyingFcu) -> None:
    """Whatever the fuzz made the vehicle do: bring it down and disarmed, in STABILIZE."""
    M = mavlink2
    if v.ap.armed:
        v.command(M.MAV_CMD_DO_SET_MODE, 1, 9)  # LAND
        for _ in range(120):
            if not v.ap.armed:
                break
            v.run_s(0.25, parse=False)
        if v.ap.armed:
            v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)  # forced
    v.run_s(3.0, parse=False)
    # a fuzzed DO_SET_HOME may legitimately have moved home (within 50 km, any altitude):
    # put it back where the vehicle stands, as a pilot would before the next flight
    assert v.command(M.MAV_CMD_DO_SET_HOME, 1) == M.MAV_RESULT_ACCEPTED


def test_mutated_frames_never_escape_a_handler_and_the_vehicle_still_flies(tmp_path):
    v = FlyingFcu(tmp_path, seed=3)
    try:
        v.run_s(4.0, parse=False)
        params_before = dict(v.ap.params.items())
        gcs = v.runtime.gcs
        types = sorted(gcs._handlers)  # every registered protocol's message types
        commands = [*sorted(v.runtime.protocols["commands"].handlers), 0, 1, 65535]
        rng = np.random.default_rng(20261214)
        served = FrameMutator(rng, types=types, commands=commands, param_names=list(params_before))
        anything = FrameMutator(rng, param_names=list(params_before))
        endpoints = {id(gcs): gcs}
        kinds: Counter[str] = Counter()
        n = scaled(FRAMES)
        for i in range(n):
            m = (served if rng.random() < 0.85 else anything).mutant()
            kinds[m.kind] += 1
            v.send_raw(m.data)
            if i % PER_CYCLE == 0:
                v.loop.step()
                v.drain(parse=False)
            endpoints.setdefault(id(v.runtime.gcs), v.runtime.gcs)
        errors = {k: e.handler_errors for k, e in endpoints.items()}
        last = [e.last_handler_error for e in endpoints.values() if e.handler_errors]
        signed = v.runtime.protocols["signing"].enabled  # a fuzzed SETUP_SIGNING may set a key
        print(f"\nGCS fuzz: {n} datagrams {dict(kinds)}; reboots {v.runtime.reboots}; "
              f"signing {'enabled by a fuzzed SETUP_SIGNING' if signed else 'off'}")  # fmt: skip
        print(f"rx_bad {v.link.counters.rx_bad} rx_frames {v.link.counters.rx_frames} "
              f"foreign {sum(e.ignored_foreign for e in endpoints.values())}")  # fmt: skip
        assert sum(errors.values()) == 0, last
        assert v.link.counters.rx_bad > n // 10
        assert sum(e.ignored_foreign for e in endpoints.values()) > 0
        assert v.runtime.protocols["commands"].refused > 0 or v.runtime.reboots > 0
        for name, value in v.ap.params.items():
            assert math.isfinite(value), f"{name} became {value}"
        _settle(v)
        v.received.clear()
        v.run_s(1.5)
        health = {m.name: m.value for m in v.received if m.get_type() == "NAMED_VALUE_INT"}
        assert health.get("rx_bad", 0) > 0, "refused-input counters are reported to the GCS"
        top_m, land_s = takeoff_and_land(v, 2.0)
        print(f"after fuzz: took off to {top_m:.2f} m, landed and disarmed in {land_s:.2f} s")
        assert 1.8 < top_m < 2.5
        assert not v.ap.armed and v.alt_m < 0.2
        assert sum(e.handler_errors for e in endpoints.values()) == 0
    finally:
        v.close()
