"""Process faults on the real stack: `quadsitl --restart` brings back a SIGKILLed sim or fcu.

- The sim killed mid-hover: the fcu (alive) reports "Sim link lost", the launcher starts a new
  sim on the same port, the fcu reports "Sim link restored", sees sim time go back and reboots its
  core. Documented outcome: a new sim is a new world, the vehicle stands at home, disarmed.
- The fcu killed mid-flight: the launcher starts it again with the same arguments; it reloads its
  parameter file (a PARAM_SET made before the kill reads back after), rejoins the sim (telemetry
  with advancing sim time on the same TCP port) and the launcher said what happened. A second kill
  past `--max-restarts 1` makes the launcher give up, non-zero.

Waits that span a dead process are on the wall clock (no telemetry, so no sim time to wait on),
as hang guards only; everything else waits in sim time from the vehicle's own telemetry.
A GCS that vanishes and comes back is covered by engineer E's data-safety e2e (brief item 4).
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from gcs.launcher import RestartBudget, _free_restart_record, _restart_record
from sim.geo import CMAC_HOME
from tests.e2e.stack import MODES, Stack, StackError, Vehicle

_M = mavutil.mavlink
ACCEPTED = _M.MAV_RESULT_ACCEPTED
GUARD_S = 60.0  # wall-clock hang guard while a process is away


# -- the pure parts of the supervisor ---------------------------------------------------------
def test_restart_budget_refuses_the_restart_past_max_within_the_window():
    budget = RestartBudget(max_restarts=2, window_s=10.0)
    assert budget.allow(0.0) and budget.allow(5.0)
    assert not budget.allow(9.9)  # a third within 10 s: a crash loop
    assert budget.allow(10.5)  # the first one has left the window
    assert budget.total == 3


def test_restart_budget_of_zero_never_restarts_and_bad_budgets_are_refused():
    assert not RestartBudget(0, 1.0).allow(0.0)
    for bad in ((-1, 1.0), (1, 0.0), (1, float("nan"))):
        with pytest.raises(ValueError, match="bad restart budget"):
            RestartBudget(*bad)


def test_a_restarted_fcu_records_beside_the_killed_recording_not_over_it():
    assert _restart_record("flights/run-v1.mcap", 0) == "flights/run-v1.mcap"
    assert _restart_record("flights/run-v1.mcap", 2) == str(Path("flights/run-v1-r2.mcap"))
    assert _restart_record(None, 3) is None


def test_a_restart_record_name_skips_files_left_by_an_earlier_run(tmp_path):
    first = tmp_path / "run.mcap"
    assert _free_restart_record(str(first), 0) == str(first)  # the first start: the user's name
    (tmp_path / "run-r1.mcap").write_bytes(b"an earlier crash")
    assert _free_restart_record(str(first), 1) == str(tmp_path / "run-r2.mcap")


# -- the real stack ---------------------------------------------------------------------------
def _child_pid(stack: Stack, module: str) -> int:
    """The pid of the launcher's child running `python -m <module>` (from /proc)."""
    assert stack.proc is not None
    task_dir = Path(f"/proc/{stack.proc.pid}/task")
    for task in task_dir.iterdir():
        for pid in (task / "children").read_text().split():
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            if b"-m" in argv and argv[argv.index(b"-m") + 1] == module.encode():
                return int(pid)
    raise StackError(f"no {module} child of the launcher")


def _wait(v: Vehicle, predicate, what: str, wall_s: float = GUARD_S):
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        msg = v.recv(0.5)
        if msg is not None and predicate(msg):
            return msg
    raise StackError(f"no {what} within {wall_s} s of wall time")


def _wait_output(stack: Stack, text: str, wall_s: float = GUARD_S) -> str:
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        hits = [line for line in list(stack.output) if text in line]
        if hits:
            return hits[0]
        time.sleep(0.1)
    raise StackError(f"launcher never printed {text!r}:\n" + "\n".join(stack.output))


def _hover(v: Vehicle, alt_m: float = 3.0) -> None:
    v.wait_armable()
    assert v.set_mode("GUIDED") == ACCEPTED
    assert v.arm() == ACCEPTED
    assert v.takeoff(alt_m) == ACCEPTED
    v.wait_rel_alt_m(alt_m - 0.4, alt_m + 0.4, minimum_duration_s=1.0, timeout_sim_s=20.0)


def _is_text(prefix: str):
    return lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith(prefix)


def _from_autopilot(kind: str):
    return lambda m: m.get_type() == kind and m.get_srcComponent() == 1


@pytest.mark.e2e
def test_sim_killed_mid_hover_is_restarted_and_the_fcu_restarts_cleanly_on_the_ground(tmp_path):
    stack = Stack(tmp_path, extra_args=["--restart"]).start()
    v = stack.connect()
    try:
        _hover(v)
        before = v.wait_message("ATTITUDE", 2.0).time_boot_ms
        sim_pid = _child_pid(stack, "sim")
        os.kill(sim_pid, signal.SIGKILL)
        t_kill = time.monotonic()
        lost = _wait(v, _is_text("Sim link lost"), "'Sim link lost'")
        assert lost.severity == _M.MAV_SEVERITY_CRITICAL
        _wait(v, _is_text("Sim link restored"), "'Sim link restored'")
        wall_restored_s = time.monotonic() - t_kill
        line = _wait_output(stack, "quadsitl: sim exited with code -9 at ")
        assert line.rstrip().endswith(f"restarting (1), pid {_child_pid(stack, 'sim')}"), line
        assert _child_pid(stack, "sim") != sim_pid
        _wait_output(stack, "fcu: sim time went back (sim restarted): rebooting the core")
        # a new world: its clock started again, and it advances
        first = _wait(v, _from_autopilot("ATTITUDE"), "attitude after restore")
        assert first.time_boot_ms < before
        later = _wait(
            v,
            lambda m: _from_autopilot("ATTITUDE")(m) and m.time_boot_ms > first.time_boot_ms + 2000,
            "sim time advancing in the new world",
        )
        hb = _wait(v, _from_autopilot("HEARTBEAT"), "heartbeat after restore")
        pos = _wait(v, _from_autopilot("GLOBAL_POSITION_INT"), "position after restore")
        print(
            f"\nsim SIGKILL at {before / 1000:.2f} s sim -> restored after {wall_restored_s:.2f} s "
            f"wall; new world at {first.time_boot_ms / 1000:.2f} s, "
            f"{later.time_boot_ms / 1000:.2f} s later; rel alt {pos.relative_alt / 1000:.2f} m, "
            f"armed {bool(hb.base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED)}, mode {hb.custom_mode}"
        )
        assert not hb.base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == _M.MAV_STATE_STANDBY
        assert abs(pos.relative_alt / 1000.0) < 0.3  # on the ground at home
        assert stack.proc is not None and stack.proc.poll() is None  # the stack lives on
    finally:
        v.close()
        assert stack.stop() == 0


@pytest.mark.e2e
def test_fcu_killed_mid_flight_is_restarted_reloads_params_rejoins_and_crash_loop_gives_up(
    tmp_path,
):
    stack = Stack(tmp_path, record=True, extra_args=["--restart", "--max-restarts", "1"]).start()
    v = stack.connect()
    try:
        v.conn.mav.param_set_send(1, 1, b"WPNAV_SPEED", 730.0, _M.MAV_PARAM_TYPE_REAL32)
        v.wait_message("PARAM_VALUE", 5.0, condition=lambda m: m.param_id == "WPNAV_SPEED")
        _hover(v)
        t_sim_kill = v.sim_time_s
        fcu_pid = _child_pid(stack, "fcu")
        os.kill(fcu_pid, signal.SIGKILL)
        t_kill = time.monotonic()
        v.close()
        line = _wait_output(stack, "quadsitl: fcu exited with code -9 at ")
        assert "restarting (1), pid" in line, line
        v = _reconnect(stack)
        wall_rejoined_s = time.monotonic() - t_kill
        v.conn.mav.param_request_read_send(1, 1, b"WPNAV_SPEED", -1)
        value = v.wait_message("PARAM_VALUE", 10.0, condition=lambda m: m.param_id == "WPNAV_SPEED")
        assert value.param_value == pytest.approx(730.0)
        # rejoined the sim: telemetry with sim time advancing (the sim's world kept its clock)
        first = v.wait_message("ATTITUDE", 10.0)
        later = v.wait_message(
            "ATTITUDE", 10.0, condition=lambda m: m.time_boot_ms > first.time_boot_ms + 2000
        )
        hb = v.wait_message("HEARTBEAT", 5.0, condition=lambda m: m.get_srcComponent() == 1)
        v.run_for(3.0)  # what became of the vehicle that was hovering when its autopilot died
        pos = v.wait_message("GLOBAL_POSITION_INT", 2.0)
        climb = v.wait_message("VFR_HUD", 2.0).climb
        print(
            f"\nafter the fcu restart: alt {pos.alt / 1000:.2f} m AMSL, "
            f"rel {pos.relative_alt / 1000:.2f} m, climb {climb:.2f} m/s"
        )
        print(
            f"\nfcu SIGKILL at {t_sim_kill:.2f} s sim -> rejoined (TCP heartbeat) after "
            f"{wall_rejoined_s:.2f} s wall; sim time {first.time_boot_ms / 1000:.2f} -> "
            f"{later.time_boot_ms / 1000:.2f} s; armed "
            f"{bool(hb.base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED)} mode {hb.custom_mode}"
        )
        assert first.time_boot_ms / 1000.0 >= t_sim_kill - 0.5  # the same world, not a new one
        # like an autopilot rebooting in flight: the hovering vehicle (10 m up) fell to the ground.
        # The restarted EKF's AMSL altitude comes from GPS, whose vertical drift is 0.7 m (1 sigma,
        # sim.sensors GpsConfig): 3 sigma still tells the ground from the hover height.
        assert abs(pos.alt / 1000.0 - CMAC_HOME[2]) < 2.1 and abs(climb) < 0.2
        assert not hb.base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED  # a rebooted fcu starts disarmed
        assert hb.custom_mode == MODES["STABILIZE"]
        # the killed run's recording is kept; the restarted fcu records beside it
        assert stack.record_path.stat().st_size > 0
        assert (tmp_path / "flight-r1.mcap").exists()
        # a second death within the window is past --max-restarts 1: stop all, exit non-zero
        os.kill(_child_pid(stack, "fcu"), signal.SIGKILL)
        assert stack.proc is not None
        rc = stack.proc.wait(timeout=GUARD_S)
        assert rc != 0
        _wait_output(stack, "restart limit reached (1 in 60 s), giving up; stopped sim")
    finally:
        v.close()
        stack.stop()


def _reconnect(stack: Stack) -> Vehicle:
    """A TCP client again, once the restarted fcu listens (connection refused until then)."""
    deadline = time.monotonic() + GUARD_S
    while time.monotonic() < deadline:
        try:
            return stack.connect()
        except (OSError, StackError):
            time.sleep(0.5)
    raise StackError("the restarted fcu never accepted a TCP client")
