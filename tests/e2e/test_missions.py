"""Missions, fence, offboard and attitude targets against the real `sim` + `fcu` processes.

The sim runs at --speed max; every wait is in sim time (time_boot_ms of the fcu's telemetry).
Clients: pymavlink and MAVSDK-Python (mission_raw, offboard). Truth comes from SIM_STATE,
the sim's ground truth the fcu relays (as ArduPilot SITL does).
"""

from __future__ import annotations

import asyncio
import math
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.estimator.geodesy import lla_to_ne_m, ne_m_to_lla
from fcu.core.geometry import quat_from_euler

from .conftest import start_sim

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
HOME = (-35.363261, 149.165230, 584.0)
# MAVLink 2 whatever the session imported first (MAVLINK20 only counts before mavutil's import):
# MISSION_ITEM_INT needs its mission_type extension for fence and rally plans.
_M = mavlink2
WALL_LIMIT_S = 240.0


def mavlink2_connection(address: str, sysid: int = 255, compid: int = 190):
    """A pymavlink connection that speaks MAVLink 2 even if mavutil was loaded for MAVLink 1."""
    conn = mavutil.mavlink_connection(address, source_system=sysid, source_component=compid)
    if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        conn.mav = mavlink2.MAVLink(conn, srcSystem=sysid, srcComponent=compid)
        conn.mav.robust_parsing = conn.robust_parsing
        conn.WIRE_PROTOCOL_VERSION = "2.0"  # no auto-switch that reloads mavutil's module
    return conn


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Stack:
    sim: object
    fcu: subprocess.Popen
    gcs_port: int
    mavsdk_port: int
    record: Path
    fcu_stderr: Path

    def stop(self) -> str:
        if self.fcu.poll() is None:
            self.fcu.send_signal(signal.SIGTERM)
            try:
                self.fcu.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.fcu.kill()
                self.fcu.wait()
        self.sim.stop()
        return self.fcu_stderr.read_text()


def start_stack(tmp: Path, params: dict[str, float] | None = None) -> Stack:
    sim = start_sim()
    gcs_port = free_port()
    mavsdk_port = free_port()
    param_file = tmp / "fcu.parm"
    lines = [f"{k} {v}" for k, v in (params or {}).items()]
    param_file.write_text("\n".join(lines) + "\n")
    record = tmp / "flight.mcap"
    stderr_path = tmp / "fcu.stderr"
    fcu = subprocess.Popen(
        [sys.executable, "-m", "fcu", "--sim", f"tcp:{sim.host}:{sim.port}",
         "--out", f"127.0.0.1:{gcs_port}", "--out", f"127.0.0.1:{mavsdk_port}", "--tcp", "-1",
         "--params", str(param_file), "--no-record"],
        stdout=subprocess.PIPE, stderr=open(stderr_path, "w"), stdin=subprocess.DEVNULL,  # noqa: SIM115
        text=True, cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )  # fmt: skip
    assert fcu.stdout is not None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = fcu.stdout.readline()
        if not line:
            break
        if line.startswith("fcu: ready"):
            return Stack(sim, fcu, gcs_port, mavsdk_port, record, stderr_path)
    fcu.kill()
    sim.stop()
    raise RuntimeError(f"fcu did not start: {stderr_path.read_text()}")


@pytest.fixture
def stack_factory() -> Iterator:
    started: list[Stack] = []
    tmp = Path(tempfile.mkdtemp(prefix="missions-e2e-"))

    def factory(params: dict[str, float] | None = None) -> Stack:
        sub = tmp / f"s{len(started)}"
        sub.mkdir()
        s = start_stack(sub, params)
        started.append(s)
        return s

    yield factory
    for s in started:
        s.stop()


class Gcs:
    """pymavlink ground station on the fcu's UDP out, with a sim-time clock."""

    def __init__(self, port: int, sysid: int = 255) -> None:
        self.conn = mavlink2_connection(f"udpin:127.0.0.1:{port}", sysid)
        self.time_ms = 0
        self.texts: list[str] = []
        self.reached: list[tuple[int, int]] = []  # (seq, time_boot_ms)
        self.truth: list[tuple[float, float, float]] = []  # SIM_STATE lat, lon, alt AMSL
        self.truth_at_reached: dict[int, int] = {}  # seq -> index of the next SIM_STATE
        self.last: dict[str, object] = {}
        self.wait_heartbeat()

    def wait_heartbeat(self) -> None:
        hb = self.conn.wait_heartbeat(timeout=30)
        assert hb is not None, "no heartbeat from the fcu"

    def recv(self, timeout: float = 1.0):
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        if msg is None:
            return None
        kind = msg.get_type()
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None and kind != "MISSION_CURRENT":
            self.time_ms = max(self.time_ms, int(tb))
        if kind == "STATUSTEXT":
            self.texts.append(msg.text)
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.append((msg.seq, self.time_ms))
            self.truth_at_reached[msg.seq] = len(self.truth)
        elif kind == "SIM_STATE":
            self.truth.append((msg.lat_int * 1e-7, msg.lon_int * 1e-7, msg.alt))
        self.last[kind] = msg
        return msg

    def wait(self, pred, sim_s: float, what: str):
        """Receive until `pred(msg)` is true; fail after `sim_s` of sim time."""
        end_ms = self.time_ms + sim_s * 1000
        wall_end = time.monotonic() + WALL_LIMIT_S
        while self.time_ms < end_ms and time.monotonic() < wall_end:
            msg = self.recv()
            if msg is not None and pred(msg):
                return msg
        raise AssertionError(f"timed out waiting for {what}; texts: {self.texts[-8:]}")

    def run_for(self, sim_s: float, each=None) -> None:
        end_ms = self.time_ms + sim_s * 1000
        wall_end = time.monotonic() + WALL_LIMIT_S
        while self.time_ms < end_ms and time.monotonic() < wall_end:
            msg = self.recv()
            if each is not None and msg is not None:
                each(msg)

    def command(self, cmd: int, *params: float, sim_s: float = 5.0) -> int:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, sim_s,
                        f"ack of {cmd}")  # fmt: skip
        return ack.result

    def stream(self, msg_id: int, hz: float) -> None:
        assert self.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz) == 0

    def set_mode(self, number: int) -> None:
        assert self.command(_M.MAV_CMD_DO_SET_MODE, 1, number) == 0
        self.wait(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == number, 5, "mode")

    def wait_ready(self) -> None:
        self.wait(
            lambda m: m.get_type() == "SYS_STATUS"
            and m.onboard_control_sensors_health & _M.MAV_SYS_STATUS_PREARM_CHECK,
            60, "pre-arm checks",
        )  # fmt: skip

    def takeoff(self, alt_m: float) -> None:
        self.set_mode(4)
        assert self.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0, self.texts[-5:]
        assert self.command(_M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m) == 0
        self.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT"
                  and m.relative_alt > (alt_m - 0.3) * 1000, 30, "takeoff")  # fmt: skip

    def upload(self, mission_type: int, items: list) -> int:
        """Plain pymavlink upload (answers every request); returns the final ACK type."""
        c = self.conn
        c.mav.mission_count_send(1, 1, len(items), mission_type)
        kinds = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
        while True:
            m = self.wait(lambda m: m.get_type() in kinds, 20, "mission request")
            if m.get_type() == "MISSION_ACK":
                return m.type
            c.mav.send(items[m.seq])

    def close(self) -> None:
        self.conn.close()


REL_INT = _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def wp(seq: int, cmd: int, lat: float = 0.0, lon: float = 0.0, alt: float = 0.0,
       p1: float = 0.0, mission_type: int = 0, frame: int = REL_INT):  # fmt: skip
    return _M.MAVLink_mission_item_int_message(
        1, 1, seq, frame, cmd, 0, 1, p1, 0, 0, 0, int(round(lat * 1e7)), int(round(lon * 1e7)),
        alt, mission_type,
    )  # fmt: skip


# -------------------------------------------------------------------------------------------------
WAYPOINTS_NE_ALT = [(25.0, 0.0, 10.0), (25.0, 25.0, 14.0), (0.0, 25.0, 10.0), (-15.0, 10.0, 8.0),
                    (0.0, 0.0, 10.0)]  # fmt: skip


def test_five_waypoint_mission_in_auto_reaches_each_within_wpnav_radius(stack_factory):
    stack = stack_factory()
    g = Gcs(stack.gcs_port)
    g.wait_ready()
    g.stream(_M.MAVLINK_MSG_ID_SIM_STATE, 50.0)
    items = [wp(0, _M.MAV_CMD_NAV_WAYPOINT), wp(1, _M.MAV_CMD_NAV_TAKEOFF, alt=10.0)]
    for i, (n, e, a) in enumerate(WAYPOINTS_NE_ALT):
        lat, lon = ne_m_to_lla(n, e, HOME[0], HOME[1])
        items.append(wp(i + 2, _M.MAV_CMD_NAV_WAYPOINT, lat, lon, a))
    items.append(wp(7, _M.MAV_CMD_NAV_LAND))
    assert g.upload(0, items) == _M.MAV_MISSION_ACCEPTED
    g.set_mode(4)
    assert g.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0, g.texts[-5:]
    assert g.command(_M.MAV_CMD_MISSION_START, 1, 0) == _M.MAV_RESULT_DENIED  # partial: no
    assert g.command(_M.MAV_CMD_MISSION_START, 0, 0) == 0
    g.wait(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & 128, 150, "disarm")
    g.run_for(0.5)
    seqs = [s for s, _ in g.reached]
    assert seqs == [1, 2, 3, 4, 5, 6, 7], (seqs, g.texts[-10:])
    radius = 2.0  # WPNAV_RADIUS default 200 cm
    assert len(g.truth) > 1000
    truth_ne = [(*lla_to_ne_m(la, lo, HOME[0], HOME[1]), alt - HOME[2]) for la, lo, alt in g.truth]
    for i, wp_ne_alt in enumerate(WAYPOINTS_NE_ALT):
        seq = i + 2
        closest = min(math.dist(wp_ne_alt, p) for p in truth_ne)
        k = g.truth_at_reached[seq]
        at_reached = math.dist(wp_ne_alt, truth_ne[min(k, len(truth_ne) - 1)])
        print(f"wp {seq}: closest {closest:.2f} m, at MISSION_ITEM_REACHED {at_reached:.2f} m")
        assert closest <= radius
        assert at_reached <= radius
    g.close()


# -------------------------------------------------------------------------------------------------
class Sdk:
    """MAVSDK (native binding, asyncio API) on the fcu's second UDP out, driven from sync code."""

    def __init__(self, port: int) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

        self.loop = asyncio.new_event_loop()
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self.mavsdk = Mavsdk(cfg)
        self.run(self.mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}"))
        self.system = self.run(self.mavsdk.first_autopilot(timeout_s=30.0))
        assert self.system is not None, "MAVSDK found no autopilot"

    def run(self, coro, timeout_s: float = 120.0):
        return self.loop.run_until_complete(asyncio.wait_for(coro, timeout_s))

    def close(self) -> None:
        self.mavsdk.destroy()
        self.loop.close()


def test_mavsdk_mission_raw_upload_then_download_gives_the_same_items(stack_factory):
    from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    stack = stack_factory()
    sdk = Sdk(stack.mavsdk_port)
    raw = MissionRawAsync(sdk.system)

    def item(seq, frame, cmd, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0):
        return RawItem(seq, frame, cmd, 1 if seq == 0 else 0, 1, p1, p2, p3, p4, x, y, z, 0)

    items = [item(0, 0, _M.MAV_CMD_NAV_WAYPOINT, x=int(HOME[0] * 1e7), y=int(HOME[1] * 1e7),
                  z=HOME[2])]  # fmt: skip
    items.append(item(1, 3, _M.MAV_CMD_NAV_TAKEOFF, z=12.5))
    for i in range(2, 12):
        lat, lon = ne_m_to_lla(10.0 * i, -3.0 * i, HOME[0], HOME[1])
        items.append(item(i, 3, _M.MAV_CMD_NAV_WAYPOINT, p1=float(i % 3),
                          x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=5.0 + i))  # fmt: skip
    items.append(item(12, 2, _M.MAV_CMD_DO_CHANGE_SPEED, 1, 4.5, -1))
    items.append(item(13, 2, _M.MAV_CMD_DO_JUMP, 2, 1))
    items.append(item(14, 3, _M.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    try:
        sdk.run(raw.upload_mission(items))
        back = sdk.run(raw.download_mission())
        fence = sdk.run(raw.download_geofence())
        rally = sdk.run(raw.download_rallypoints())
    finally:
        sdk.close()

    def key(it):
        return (it.seq, it.frame, it.command, it.param1, it.param2, it.param3, it.param4, it.x,
                it.y, it.z, it.mission_type, it.autocontinue)  # fmt: skip

    assert len(back) == len(items) == 15
    # seq 0 is home on ArduPilot: the vehicle answers with its own home, not the uploaded one
    assert [key(b) for b in back[1:]] == [key(i) for i in items[1:]]
    assert back[0].command == _M.MAV_CMD_NAV_WAYPOINT
    assert fence == [] and rally == []


class LossyRelay:
    """UDP relay between the fcu's out port and a GCS that drops `loss` of packets each way."""

    def __init__(self, fcu_side_port: int, loss: float, seed: int = 5) -> None:
        self.rng = random.Random(seed)
        self.loss = loss
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # fcu talks to this
        self.a.bind(("127.0.0.1", fcu_side_port))
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the GCS talks to this
        self.b.bind(("127.0.0.1", 0))
        self.gcs_port = free_port()
        self.fcu_addr = None
        self.dropped = 0
        self.passed = 0
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        import select

        while not self._stop:
            r, _, _ = select.select([self.a, self.b], [], [], 0.1)
            for s in r:
                data, addr = s.recvfrom(65536)
                if s is self.a:
                    self.fcu_addr = addr
                    dest, out = ("127.0.0.1", self.gcs_port), self.b
                else:
                    if self.fcu_addr is None:
                        continue
                    dest, out = self.fcu_addr, self.a
                if self.rng.random() < self.loss:
                    self.dropped += 1
                    continue
                self.passed += 1
                out.sendto(data, dest)

    def close(self) -> None:
        self._stop = True
        self.thread.join(timeout=2)
        self.a.close()
        self.b.close()


def test_100_item_mission_uploads_complete_over_a_link_dropping_30_percent(stack_factory):
    stack = stack_factory()
    # the relay takes the fcu's out port; the GCS listens behind it
    relay_port = stack.gcs_port
    g0 = Gcs(relay_port)  # first make sure the fcu is up, then hand the port to the relay
    g0.close()
    relay = LossyRelay(relay_port, 0.30)
    try:
        conn = mavlink2_connection(f"udpin:127.0.0.1:{relay.gcs_port}")
        items = [wp(0, _M.MAV_CMD_NAV_WAYPOINT)]
        for i in range(1, 100):
            lat, lon = ne_m_to_lla(5.0 * i, 2.0 * i, HOME[0], HOME[1])
            items.append(wp(i, _M.MAV_CMD_NAV_WAYPOINT, lat, lon, 10.0 + i * 0.1))
        # A GCS that re-sends MISSION_COUNT until the vehicle starts requesting, answers what
        # the vehicle asks for, and re-sends the last item when the final ACK does not come (as
        # MAVProxy and QGC do); the vehicle's re-requests make up for every other loss.
        deadline = time.monotonic() + 90
        result = None
        requested = False
        next_count = 0.0
        last_item_sent_at = None
        while time.monotonic() < deadline and result is None:
            now = time.monotonic()
            if not requested and now >= next_count:
                conn.mav.mission_count_send(1, 1, len(items), 0)
                next_count = now + 1.0
            if last_item_sent_at is not None and now - last_item_sent_at > 1.0:
                conn.mav.send(items[-1])
                last_item_sent_at = now
            m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True,
                                timeout=0.2)  # fmt: skip
            if m is None:
                continue
            if m.get_type() == "MISSION_ACK":
                if m.mission_type == 0:
                    result = m.type
                continue
            requested = True
            conn.mav.send(items[m.seq])
            if m.seq == len(items) - 1:
                last_item_sent_at = time.monotonic()
        assert result == _M.MAV_MISSION_ACCEPTED, result
        assert relay.dropped > 30
        # read it back over a clean connection
        relay.close()
        relay = None
        g = Gcs(relay_port)
        g.conn.mav.mission_request_list_send(1, 1, 0)
        count = g.wait(lambda m: m.get_type() == "MISSION_COUNT", 10, "count").count
        assert count == 100
        for seq in (1, 50, 99):
            g.conn.mav.mission_request_int_send(1, 1, seq, 0)
            m = g.wait(lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s, 10,
                       f"item {seq}")  # fmt: skip
            assert (m.x, m.y, m.z) == (items[seq].x, items[seq].y, pytest.approx(items[seq].z))
        g.close()
    finally:
        if relay is not None:
            relay.close()


# -------------------------------------------------------------------------------------------------
def test_altitude_fence_breach_switches_to_rtl_with_statustext_and_fence_status(stack_factory):
    stack = stack_factory({"FENCE_ENABLE": 1, "FENCE_TYPE": 1, "FENCE_ALT_MAX": 15})
    g = Gcs(stack.gcs_port)
    g.wait_ready()
    g.takeoff(10.0)
    st = g.wait(lambda m: m.get_type() == "SYS_STATUS", 5, "sys status")
    fence_bit = _M.MAV_SYS_STATUS_GEOFENCE
    assert st.onboard_control_sensors_present & fence_bit
    assert st.onboard_control_sensors_enabled & fence_bit
    assert st.onboard_control_sensors_health & fence_bit
    # climb 10 m more (LOCAL_OFFSET_NED: relative to the vehicle): through the 15 m fence
    mask = 0b0000_1101_1111_1000  # position only, yaw and yaw rate ignored
    g.conn.mav.set_position_target_local_ned_send(0, 1, 1, _M.MAV_FRAME_LOCAL_OFFSET_NED, mask,
                                                  0, 0, -10, 0, 0, 0, 0, 0, 0, 0, 0)  # fmt: skip
    peak = [0.0]  # the highest relative altitude seen from here on (m)

    def seen(m, kind: str, test=lambda m: True) -> bool:
        if m.get_type() == "GLOBAL_POSITION_INT":
            peak[0] = max(peak[0], m.relative_alt / 1000.0)
        return m.get_type() == kind and test(m)

    g.wait(lambda m: seen(m, "HEARTBEAT", lambda m: m.custom_mode == 6), 20, "RTL after breach")
    assert any("Fence breached" in t for t in g.texts), g.texts
    fs = g.wait(lambda m: seen(m, "FENCE_STATUS"), 5, "fence status")
    assert fs.breach_count == 1 and fs.breach_type == _M.FENCE_BREACH_MAXALT
    g.run_for(2.0, each=lambda m: seen(m, ""))  # the climb's end: RTL stops it above the fence
    assert 15.0 < peak[0] < 18.0, peak[0]
    # RTL brings it back below the fence and home
    g.wait(lambda m: m.get_type() == "FENCE_STATUS" and m.breach_status == 0, 30, "breach over")
    g.close()


def test_set_attitude_target_tilts_to_the_commanded_roll_then_stream_loss_holds(stack_factory):
    stack = stack_factory()
    g = Gcs(stack.gcs_port)
    g.wait_ready()
    g.takeoff(10.0)
    g.run_for(2.0)
    yaw = g.last["ATTITUDE"].yaw
    roll_cmd = math.radians(10.0)
    q = list(quat_from_euler(roll_cmd, 0.0, yaw))
    rolls, alts = [], []
    start_ms = g.time_ms
    next_send = 0
    while g.time_ms < start_ms + 4000:
        if g.time_ms >= next_send:
            g.conn.mav.set_attitude_target_send(0, 1, 1, 0b0000_0111, q, 0, 0, 0, 0.5)
            next_send = g.time_ms + 50
        m = g.recv(0.5)
        if m is not None and m.get_type() == "ATTITUDE" and g.time_ms > start_ms + 2500:
            rolls.append(m.roll)
        if m is not None and m.get_type() == "GLOBAL_POSITION_INT":
            alts.append(m.relative_alt / 1000.0)
    roll_mean = math.degrees(sum(rolls) / len(rolls))
    print(
        f"roll: commanded 10.0 deg, held {roll_mean:.2f} deg; alt {min(alts):.2f}..{max(alts):.2f}"
    )
    assert abs(roll_mean - 10.0) < 1.5
    assert max(alts) - min(alts) < 2.0  # thrust 0.5 = hold altitude (climb-rate reading)
    # the stream stops: after GUID_TIMEOUT (3 s) the vehicle brakes and holds position
    g.run_for(3.0 + 5.0)
    p0 = g.last["LOCAL_POSITION_NED"]
    g.run_for(3.0)
    p1 = g.last["LOCAL_POSITION_NED"]
    att = g.last["ATTITUDE"]
    drift = math.hypot(p1.x - p0.x, p1.y - p0.y)
    print(f"after stream loss: drift {drift:.2f} m over 3 s, roll {math.degrees(att.roll):.2f} deg")
    assert drift < 1.0
    assert abs(math.degrees(att.roll)) < 3.0
    assert math.hypot(p1.vx, p1.vy) < 0.5
    g.close()


def test_velocity_stream_loss_brakes_and_holds_position(stack_factory):
    stack = stack_factory()
    g = Gcs(stack.gcs_port)
    g.wait_ready()
    g.takeoff(10.0)
    mask = 0b0000_1101_1100_0111  # velocity only, yaw and yaw rate ignored
    start_ms = g.time_ms
    next_send = 0
    while g.time_ms < start_ms + 4000:
        if g.time_ms >= next_send:
            g.conn.mav.set_position_target_local_ned_send(
                0, 1, 1, _M.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, 4.0, 0, 0, 0, 0, 0, 0, 0
            )
            next_send = g.time_ms + 100
        g.recv(0.5)
    v = g.last["LOCAL_POSITION_NED"]
    assert v.vx > 3.0, v  # it flew the velocity
    g.run_for(3.0 + 4.0)  # timeout, then braking at WPNAV_ACCEL
    p0 = g.last["LOCAL_POSITION_NED"]
    g.run_for(4.0)
    p1 = g.last["LOCAL_POSITION_NED"]
    drift = math.hypot(p1.x - p0.x, p1.y - p0.y)
    print(f"velocity stream loss: drift {drift:.2f} m over 4 s after braking")
    assert drift < 1.0 and math.hypot(p1.vx, p1.vy) < 0.3
    g.close()


def test_mavsdk_offboard_flies_a_square_with_position_then_velocity_setpoints(stack_factory):
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw, VelocityNedYaw

    stack = stack_factory()
    g = Gcs(stack.gcs_port)
    g.wait_ready()
    g.takeoff(10.0)
    sdk = Sdk(stack.mavsdk_port)
    off = OffboardAsync(sdk.system)
    here = g.last["LOCAL_POSITION_NED"]
    down = here.z
    try:
        sdk.run(off.set_position_ned(PositionNedYaw(here.x, here.y, down, 0.0)))
        sdk.run(off.start())
        errors = []
        for n, e in ((15.0, 0.0), (15.0, 15.0), (0.0, 15.0), (0.0, 0.0)):
            sdk.run(off.set_position_ned(PositionNedYaw(n, e, down, 0.0)))
            m = g.wait(lambda m, n=n, e=e: m.get_type() == "LOCAL_POSITION_NED"
                       and math.hypot(m.x - n, m.y - e) < 0.5 and math.hypot(m.vx, m.vy) < 0.5,
                       30, f"corner {n},{e}")  # fmt: skip
            errors.append(math.hypot(m.x - n, m.y - e))
        print(f"offboard position square: corners reached, errors {[round(x, 2) for x in errors]}")
        start = g.last["LOCAL_POSITION_NED"]
        legs = ((3.0, 0.0), (0.0, 3.0), (-3.0, 0.0), (0.0, -3.0))
        for vn, ve in legs:
            sdk.run(off.set_velocity_ned(VelocityNedYaw(vn, ve, 0.0, 0.0)))
            g.run_for(4.0)
        sdk.run(off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)))
        g.run_for(3.0)
        end = g.last["LOCAL_POSITION_NED"]
        closure = math.hypot(end.x - start.x, end.y - start.y)
        print(f"offboard velocity square: closure error {closure:.2f} m")
        assert closure < 3.0
        assert abs(end.z - down) < 1.0
    finally:
        sdk.close()
    g.close()
