"""The launcher pins each lockstep sim/fcu pair to one CPU and keeps the recorder off it."""

import os
import socket
import time

import pytest

from tests.bench.bench_stack import _descendants, _stack_processes
from tests.e2e.stack import Stack, free_port

pytestmark = [pytest.mark.e2e, pytest.mark.filterwarnings("ignore:airframe")]


def _affinity(pid: int) -> set[int]:
    return set(os.sched_getaffinity(pid))


def _recorder_worker(pids: list[int]) -> int:
    for pid in pids:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            if b"logs.recorder_worker" in f.read():
                return pid
    raise AssertionError("no recorder worker among the stack's processes")


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="Linux CPU affinity API")
def test_pair_shares_one_cpu_and_the_recorder_runs_on_the_others(tmp_path):
    allowed = _affinity(0)
    stack = Stack(tmp_path, record=True, gcs_udp_port=free_port(socket.SOCK_DGRAM)).start()
    try:
        procs = _stack_processes(stack.proc.pid)
        sim, fcu = _affinity(procs["sim"]), _affinity(procs["fcu"])
        worker_pid = _recorder_worker(_descendants(procs["fcu"]))
        want = allowed - sim if len(allowed) >= 2 else allowed
        deadline = time.monotonic() + 30.0  # it moves itself once its imports are done
        while _affinity(worker_pid) != want and time.monotonic() < deadline:
            time.sleep(0.1)
        worker = _affinity(worker_pid)
    finally:
        assert stack.stop() == 0
    if len(allowed) >= 2:
        assert sim == fcu and len(sim) == 1 and sim <= allowed
        assert worker == allowed - sim
    else:  # one CPU: nothing to choose, nothing pinned
        assert sim == fcu == worker == allowed


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="Linux CPU affinity API")
def test_cpu_pin_off_leaves_placement_to_the_scheduler(tmp_path):
    allowed = _affinity(0)
    stack = Stack(tmp_path, record=False, extra_args=["--cpu-pin", "off"]).start()
    try:
        procs = _stack_processes(stack.proc.pid)
        assert _affinity(procs["sim"]) == _affinity(procs["fcu"]) == allowed
    finally:
        assert stack.stop() == 0
