"""100-item mission upload and download over a clean loopback link to the real fcu process.

Target (issue 5): <= 1 s each. Prints wall-clock times of three runs; pymavlink as the GCS,
answering each request as soon as it arrives (what QGC/MAVProxy do).
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import pytest

from fcu.core.estimator.geodesy import ne_m_to_lla
from tests.e2e.test_missions import HOME, Gcs, start_stack, wp

pytestmark = pytest.mark.bench
N_ITEMS = 100


def _items():
    items = [wp(0, 16)]
    for i in range(1, N_ITEMS):
        lat, lon = ne_m_to_lla(4.0 * i, 1.5 * i, HOME[0], HOME[1])
        items.append(wp(i, 16, lat, lon, 10.0 + 0.1 * i))
    return items


def _upload(g: Gcs, items) -> float:
    c = g.conn
    t0 = time.perf_counter()
    c.mav.mission_count_send(1, 1, len(items), 0)
    while True:
        m = c.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=5)
        assert m is not None, "upload stalled"
        if m.get_type() == "MISSION_ACK":
            assert m.type == 0, m
            return time.perf_counter() - t0
        c.mav.send(items[m.seq])


def _download(g: Gcs) -> float:
    c = g.conn
    t0 = time.perf_counter()
    c.mav.mission_request_list_send(1, 1, 0)
    m = c.recv_match(type="MISSION_COUNT", blocking=True, timeout=5)
    assert m is not None and m.count == N_ITEMS
    for seq in range(m.count):
        c.mav.mission_request_int_send(1, 1, seq, 0)
        it = c.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=5)
        assert it is not None and it.seq == seq
    c.mav.mission_ack_send(1, 1, 0, 0)
    return time.perf_counter() - t0


def test_bench_100_item_mission_upload_and_download_clean_link():
    stack = start_stack(Path(tempfile.mkdtemp(prefix="bench-missions-")))
    try:
        g = Gcs(stack.gcs_port)
        items = _items()
        ups, downs = [], []
        for _ in range(3):
            ups.append(_upload(g, items))
            downs.append(_download(g))
        print(f"\n100-item mission upload:   {[f'{t:.3f}' for t in ups]} s "
              f"(median {statistics.median(ups):.3f} s, target <= 1 s)")  # fmt: skip
        print(f"100-item mission download: {[f'{t:.3f}' for t in downs]} s "
              f"(median {statistics.median(downs):.3f} s, target <= 1 s)")  # fmt: skip
        g.close()
    finally:
        stack.stop()
