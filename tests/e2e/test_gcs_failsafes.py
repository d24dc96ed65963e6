"""Failsafes through the real stack: GCS heartbeat loss, battery low/critical, sim link loss.

Each is set up through the GCS link only (PARAM_SET), as a user would, and judged on what a
ground station sees: the mode in HEARTBEAT, system_status CRITICAL, the CRITICAL STATUSTEXT.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from tests.e2e.conftest import start_sim
from tests.e2e.stack import MODES, REPO, Stack, StackError, Vehicle, free_port

_M = mavutil.mavlink
ACCEPTED = _M.MAV_RESULT_ACCEPTED
HEARTBEAT_PERIOD_S = 0.5  # of sim time, what the test GCS sends while "alive"
pytestmark = pytest.mark.e2e


class BeatingVehicle(Vehicle):
    """A GCS that sends its own HEARTBEAT every 0.5 s of sim time while `beating`.

    It beats on the newest sim time on the wire (`catch_up()`), not on the last message the
    test looked at, so its beats follow the stack's clock even while the test works through
    queued telemetry. `last_beat_s` is that time at the last beat sent: the fcu heard it at
    this sim time or later.
    """

    def __init__(self, conn, *extra_gcs) -> None:
        super().__init__(conn)
        self.beating = True
        self.last_beat_s = float("nan")
        self.critical: list[str] = []  # CRITICAL-or-worse STATUSTEXTs, in order
        self.extra_gcs = list(extra_gcs)  # other connections that keep beating regardless
        self._next_beat_s = 0.0

    def recv(self, timeout_s: float = 5.0):
        now_s = self.catch_up()
        if now_s >= self._next_beat_s:
            self._next_beat_s = now_s + HEARTBEAT_PERIOD_S
            if self.beating:
                self.conn.mav.heartbeat_send(_M.MAV_TYPE_GCS, _M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self.last_beat_s = now_s
            for other in self.extra_gcs:
                other.mav.heartbeat_send(_M.MAV_TYPE_GCS, _M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        return super().recv(min(timeout_s, 0.5))

    def set_param(self, name: str, value: float) -> float:
        self.conn.mav.param_set_send(1, 1, name.encode(), float(value), 0)
        msg = self.wait_message("PARAM_VALUE", 5.0, condition=lambda m: m.param_id == name)
        assert msg.param_value == pytest.approx(value, rel=1e-6), f"{name} not set"
        return msg.param_value

    def mode(self) -> int:
        return int(self.last["HEARTBEAT"].custom_mode)

    def wait_mode(self, name: str, timeout_sim_s: float) -> object:
        return self.wait_message(
            "HEARTBEAT",
            timeout_sim_s,
            condition=lambda m: m.get_srcComponent() == 1 and m.custom_mode == MODES[name],
        )

    def _note(self, msg) -> None:
        super()._note(msg)
        if msg.get_type() == "STATUSTEXT" and msg.severity <= _M.MAV_SEVERITY_CRITICAL:
            self.critical.append(msg.text)

    def take_off(self, alt_m: float) -> None:
        self.wait_armable()
        assert self.set_mode("GUIDED") == ACCEPTED
        assert self.arm() == ACCEPTED
        assert self.takeoff(alt_m) == ACCEPTED
        self.wait_rel_alt_m(alt_m - 0.4, alt_m + 0.4, timeout_sim_s=20.0)


def connect(stack: Stack, source_system: int) -> BeatingVehicle:
    conn = mavutil.mavlink_connection(
        f"tcp:127.0.0.1:{stack.tcp_port}", source_system=source_system, autoreconnect=False
    )
    v = BeatingVehicle(conn)
    v.wait_heartbeat()
    return v


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    s = Stack(tmp_path_factory.mktemp("failsafes")).start()
    yield s
    s.stop()


def test_gcs_heartbeat_loss_triggers_rtl_only_for_sysid_mygcs(stack):
    other = mavutil.mavlink_connection(
        f"tcp:127.0.0.1:{stack.tcp_port}", source_system=254, autoreconnect=False
    )
    v = connect(stack, 255)  # SYSID_MYGCS default 255
    v.extra_gcs.append(other)  # a second GCS keeps beating: it must not keep the link alive
    try:
        assert v.set_param("FS_GCS_ENABLE", 1) == 1  # RTL
        v.set_param("FS_GCS_TIMEOUT", 2.0)
        v.take_off(3.0)
        v.critical.clear()
        v.beating = False
        t_last_beat = v.last_beat_s  # the fcu heard SYSID_MYGCS last at this sim time or later
        v.wait_mode("RTL", timeout_sim_s=6.0)
        # The RTL heartbeat carries no time: the next ATTITUDE (10 Hz) was built after it.
        after_s = v.wait_message("ATTITUDE", 1.0).time_boot_ms / 1000.0
        quiet_s = after_s - t_last_beat
        assert quiet_s >= 2.0, f"failsafe before FS_GCS_TIMEOUT: {quiet_s:.2f} s after the beat"
        assert "GCS Failsafe" in v.critical
        hb = v.wait_message("HEARTBEAT", 2.0, condition=lambda m: m.get_srcComponent() == 1)
        assert hb.system_status == _M.MAV_STATE_CRITICAL
        v.beating = True
        v.wait_message("STATUSTEXT", 3.0, condition=lambda m: m.text == "GCS Failsafe Cleared")
        assert v.set_param("FS_GCS_ENABLE", 0) == 0
        assert v.set_mode("LAND") == ACCEPTED
        v.wait_disarmed(timeout_sim_s=30.0)
    finally:
        v.close()
        other.close()


def test_battery_low_then_critical_trigger_rtl_then_land(stack):
    v = connect(stack, 255)
    try:
        v.set_param("BATT_LOW_TIMER", 1)
        v.set_param("BATT_FS_LOW_ACT", 2)  # RTL
        v.set_param("BATT_FS_CRT_ACT", 1)  # LAND
        v.take_off(3.0)
        volts = v.wait_message("SYS_STATUS", 2.0).voltage_battery / 1000.0
        assert 5.0 < volts < 60.0
        v.critical.clear()
        v.set_param("BATT_LOW_VOLT", round(volts + 5.0, 1))  # now "below" the low threshold
        v.wait_mode("RTL", timeout_sim_s=4.0)
        assert any(t.startswith("Battery 1 is low") for t in v.critical), v.critical
        v.set_param("BATT_CRT_VOLT", round(volts + 2.0, 1))
        v.wait_mode("LAND", timeout_sim_s=4.0)
        assert any(t.startswith("Battery 1 is critical") for t in v.critical), v.critical
        hb = v.wait_message("HEARTBEAT", 2.0, condition=lambda m: m.get_srcComponent() == 1)
        assert hb.system_status == _M.MAV_STATE_CRITICAL
        v.wait_disarmed(timeout_sim_s=30.0)
        # disarmed and still failing: the pre-arm reason is reported (at once after disarm)
        v.wait_message(
            "STATUSTEXT", 3.0, condition=lambda m: m.text.startswith("PreArm: Battery 1")
        )
        assert v.arm() != ACCEPTED
    finally:
        v.close()


def _start_fcu(sim_port: int, gcs_port: int, params: str) -> subprocess.Popen:
    cmd = [
        sys.executable, "-m", "fcu", "--sim", f"tcp:127.0.0.1:{sim_port}",
        "--out", f"127.0.0.1:{gcs_port}", "--tcp", "-1", "--no-record", "--params", params,
    ]  # fmt: skip
    return subprocess.Popen(
        cmd, cwd=REPO, env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip


def _wait(conn, predicate, wall_s: float, what: str):
    deadline = time.monotonic() + wall_s  # hang guard: the sim is away, no sim time to wait on
    while time.monotonic() < deadline:
        msg = conn.recv_match(blocking=True, timeout=0.5)
        if msg is not None and predicate(msg):
            return msg
    raise StackError(f"no {what}")


def test_sim_link_loss_reported_critical_and_recovered_when_a_sim_returns(tmp_path):
    sim_port = free_port()
    gcs_port = free_port(socket.SOCK_DGRAM)
    sim = start_sim("--port", str(sim_port))
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255)
    fcu = _start_fcu(sim_port, gcs_port, str(tmp_path / "params.parm"))
    sim2 = None
    try:
        hb = _wait(conn, lambda m: m.get_type() == "HEARTBEAT", 60.0, "heartbeat")
        assert hb.system_status in (_M.MAV_STATE_STANDBY, _M.MAV_STATE_BOOT)
        _wait(conn, lambda m: m.get_type() == "ATTITUDE", 10.0, "attitude")
        os.kill(sim.proc.pid, signal.SIGKILL)
        sim.proc.wait()
        lost = _wait(
            conn,
            lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith("Sim link lost"),
            10.0,
            "'Sim link lost' text",
        )
        assert lost.severity == _M.MAV_SEVERITY_CRITICAL
        beats = [
            _wait(conn, lambda m: m.get_type() == "HEARTBEAT", 5.0, "heartbeat while away")
            for _ in range(2)
        ]  # the fcu keeps heartbeating on the wall clock
        assert all(b.system_status == _M.MAV_STATE_CRITICAL for b in beats)
        sim2 = start_sim("--port", str(sim_port))  # a new sim on the same port
        _wait(
            conn,
            lambda m: m.get_type() == "STATUSTEXT" and m.text == "Sim link restored",
            20.0,
            "'Sim link restored' text",
        )
        first = _wait(conn, lambda m: m.get_type() == "ATTITUDE", 10.0, "attitude again")
        later = _wait(
            conn,
            lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms > first.time_boot_ms + 1000,
            20.0,
            "sim time advancing again",
        )
        assert later.time_boot_ms > first.time_boot_ms
        hb = _wait(
            conn,
            lambda m: m.get_type() == "HEARTBEAT" and m.system_status == _M.MAV_STATE_STANDBY,
            20.0,
            "STANDBY heartbeat after recovery",
        )
        assert hb.custom_mode == 0
    finally:
        if fcu.poll() is None:
            fcu.send_signal(signal.SIGTERM)
            try:
                fcu.wait(timeout=10)
            except subprocess.TimeoutExpired:
                fcu.kill()
                fcu.wait()
        conn.close()
        for s in (sim, sim2):
            if s is not None:
                s.stop()
                s.stderr_path.unlink(missing_ok=True)
