"""`quadsitl -n N`: a fleet on PX4's multi-vehicle ports, seen and flown from one GCS UDP port.

The planning tests (no processes) pin the port/sysid/home convention; the e2e test starts three
vehicles at --speed max, listens on the shared GCS port like QGroundControl, and flies each by
sysid to its own altitude while a disarmed one stays on the ground.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from gcs.launcher import build_parser, grid_homes, main, plan_fleet, read_spawn_file
from sim.geo import CMAC_HOME, GeoPoint, geodetic_to_ned
from tests.e2e.stack import MODES, WALL_GUARD_S, Stack, StackError, free_port

BASE = GeoPoint(*CMAC_HOME)


def _plans(*argv: str):
    return plan_fleet(build_parser().parse_args(list(argv)))


# -- planning (pure) --------------------------------------------------------------------------
def test_one_vehicle_is_passed_through_unchanged() -> None:
    (plan,) = _plans("--sim-port", "0", "--tcp", "6000", "--out", "127.0.0.1:9", "--sysid", "7")
    assert (plan.sim_name, plan.fcu_name) == ("sim", "fcu")
    assert (plan.sysid, plan.sim_port, plan.tcp_port, plan.seed) == (7, 0, 6000, 0)
    assert plan.outs == ("127.0.0.1:9",)
    assert plan.home is None and plan.params is None and plan.record is None


def test_fleet_follows_px4_ports_and_sysids() -> None:
    plans = _plans("-n", "3", "--seed", "4")
    assert [p.sysid for p in plans] == [1, 2, 3]
    assert [p.seed for p in plans] == [4, 5, 6]
    assert [p.sim_port for p in plans] == [4560, 4561, 4562]
    assert [p.tcp_port for p in plans] == [5760, 5770, 5780]
    assert [p.outs for p in plans] == [
        ("127.0.0.1:14550", f"127.0.0.1:{14540 + i}") for i in range(3)
    ]
    assert [p.params for p in plans] == [f"params-v{i}.parm" for i in range(3)]
    assert [p.fcu_name for p in plans] == ["fcu0", "fcu1", "fcu2"]


def test_fleet_records_one_mcap_per_vehicle(tmp_path: Path) -> None:
    plans = _plans("-n", "2", "--flights-dir", str(tmp_path))
    stems = [Path(p.record).name for p in plans]
    assert stems[0].endswith("-v0.mcap") and stems[1].endswith("-v1.mcap")
    assert stems[0][: -len("-v0.mcap")] == stems[1][: -len("-v1.mcap")]
    named = _plans("-n", "2", "--record", str(tmp_path / "run.mcap"), "--tcp", "-1")
    assert [Path(p.record).name for p in named] == ["run-v0.mcap", "run-v1.mcap"]
    assert [p.tcp_port for p in named] == [-1, -1]
    assert [p.record for p in _plans("-n", "2", "--no-record")] == [None, None]


def test_free_sim_ports_stay_free_in_a_fleet() -> None:
    assert [p.sim_port for p in _plans("-n", "3", "--sim-port", "0")] == [0, 0, 0]


def test_grid_homes_are_spacing_apart_on_a_square_grid() -> None:
    homes = grid_homes(BASE, 5, 4.0)  # 3 columns: (0,0) (0,4) (0,8) / (4,0) (4,4)
    ned = np.array([geodetic_to_ned(h, BASE) for h in homes])
    expected = [(0, 0), (0, 4), (0, 8), (4, 0), (4, 4)]
    np.testing.assert_allclose(ned[:, :2], expected, atol=1e-6)
    assert all(h.alt_amsl_m == BASE.alt_amsl_m for h in homes)


def test_spawn_file_takes_offsets_and_absolute_positions(tmp_path: Path) -> None:
    text = "# fleet\n10,-2\n\n-35.36,149.16,600  # absolute\n"
    homes = read_spawn_file(text, BASE)
    np.testing.assert_allclose(geodetic_to_ned(homes[0], BASE)[:2], [10.0, -2.0], atol=1e-6)
    assert homes[1] == GeoPoint(-35.36, 149.16, 600.0)
    f = tmp_path / "spawn.csv"
    f.write_text(text)
    plans = _plans("-n", "2", "--spawn-file", str(f))
    assert plans[1].home == "-35.360000000,149.160000000,600.000"


@pytest.mark.parametrize(
    ("text", "needle"),
    [("1,2,3,4\n", "line 1"), ("ok\n", "not numbers"), ("1,nan\n", "not finite"),
     ("0,0\n95,0,0\n", "line 2: latitude")],
)  # fmt: skip
def test_bad_spawn_file_line_is_named(text: str, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        read_spawn_file(text, BASE)


def test_fleet_that_does_not_fit_is_refused(tmp_path: Path, capsys) -> None:
    f = tmp_path / "spawn.csv"
    f.write_text("0,0\n")
    for argv in (["-n", "3", "--spawn-file", str(f)], ["-n", "3", "--sysid", "254"], ["-n", "0"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "1 positions for 3 vehicles" in err and "do not fit in 1..255" in err
    assert "-n must be a vehicle count" in err


# -- the real fleet ---------------------------------------------------------------------------
def _free_base(kind: int, stride: int, count: int) -> int:
    """A port P with P, P+stride, ... free on loopback (checked by binding them all)."""
    for _ in range(200):
        base = free_port(kind)
        socks = []
        try:
            for i in range(count):
                s = socket.socket(socket.AF_INET, kind)
                socks.append(s)
                s.bind(("127.0.0.1", base + stride * i))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port range")


class FleetLink:
    """One pymavlink UDP server on the shared GCS port; state and sim time kept per sysid.

    Three vehicles at --speed max stream far faster than real time into this one socket, so a
    datagram (an ACK) can be lost to a full receive buffer, exactly as on a busy radio: the buffer
    is enlarged and commands are retransmitted with `confirmation` counting up, as a GCS does.
    """

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.last: dict[int, dict[str, object]] = {}
        self.sim_time_s: dict[int, float] = {}

    def recv(self, timeout_s: float = 2.0):
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if msg is None or msg.get_srcComponent() != 1:
            return msg
        sysid = msg.get_srcSystem()
        self.last.setdefault(sysid, {})[msg.get_type()] = msg
        t_ms = getattr(msg, "time_boot_ms", None)
        if t_ms is not None:
            self.sim_time_s[sysid] = max(self.sim_time_s.get(sysid, 0.0), t_ms / 1000.0)
        return msg

    def wait(self, sysid: int, kind: str, condition=None, timeout_sim_s: float = 30.0):
        start = self.sim_time_s.get(sysid, 0.0)
        wall_deadline = time.monotonic() + WALL_GUARD_S
        while time.monotonic() < wall_deadline:
            msg = self.recv()
            if msg is None or msg.get_srcSystem() != sysid:
                continue
            if msg.get_type() == kind and (condition is None or condition(msg)):
                return msg
            if self.sim_time_s.get(sysid, 0.0) - start > timeout_sim_s:
                break
        raise StackError(f"sysid {sysid}: no {kind} within {timeout_sim_s} s of sim time")

    def command(self, sysid: int, command: int, *params: float) -> int:
        p = [*params, *([0.0] * (7 - len(params)))]
        for confirmation in range(4):
            self.conn.mav.command_long_send(sysid, 1, command, confirmation, *p)
            try:
                ack = self.wait(sysid, "COMMAND_ACK", lambda m: m.command == command, 3.0)
            except StackError:
                continue
            return int(ack.result)
        raise StackError(f"sysid {sysid}: command {command} never acknowledged (4 attempts)")

    def armed(self, sysid: int) -> bool:
        hb = self.last[sysid]["HEARTBEAT"]
        return bool(hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def rel_alt_m(self, sysid: int) -> float:
        return self.last[sysid]["GLOBAL_POSITION_INT"].relative_alt / 1000.0

    def take_off(self, sysid: int, alt_m: float) -> None:
        mav = mavutil.mavlink
        bit = mav.MAV_SYS_STATUS_PREARM_CHECK
        self.wait(sysid, "SYS_STATUS", lambda m: m.onboard_control_sensors_health & bit, 60.0)
        accepted = mav.MAV_RESULT_ACCEPTED
        mode = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert self.command(sysid, mav.MAV_CMD_DO_SET_MODE, mode, MODES["GUIDED"]) == accepted
        assert self.command(sysid, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == accepted
        assert self.command(sysid, mav.MAV_CMD_NAV_TAKEOFF, *[0] * 6, alt_m) == accepted


@pytest.mark.e2e
def test_three_vehicles_fly_independently_by_sysid(tmp_path: Path) -> None:
    gcs_port = free_port(socket.SOCK_DGRAM)
    link = FleetLink(gcs_port)
    # Paced at 2x real time, not --speed max: three vehicles at full speed stream ~20k
    # messages/s into this one pymavlink client, which falls behind by more than its sim-time
    # windows on 2 busy cores (the test is about independence, not throughput: bench_fleet).
    stack = Stack(
        tmp_path,
        speed="2",
        tcp_port=_free_base(socket.SOCK_STREAM, 10, 3),
        gcs_udp_port=gcs_port,
        api_udp_port=_free_base(socket.SOCK_DGRAM, 1, 3),
        extra_args=["-n", "3", "--spacing", "5"],
    )
    stack.start()
    try:
        assert any("a fleet of 3 vehicles" in line for line in stack.output)
        seen: set[int] = set()
        deadline = time.monotonic() + 60.0
        while seen != {1, 2, 3} and time.monotonic() < deadline:
            msg = link.recv()
            if msg is not None and msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                seen.add(msg.get_srcSystem())
        assert seen == {1, 2, 3}

        # On the ground, pre-arm checks passed: the homes are a 2x2 grid 5 m apart (vehicle 2
        # east of 1, vehicle 3 north of 1). Seen through each EKF's GPS-noisy estimate (~0.5 m
        # each), so 1.5 m: a shared home would be 5 m off, a transposed grid 7 m.
        bit = mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK
        ground = {}
        for sysid in (1, 2, 3):
            link.wait(sysid, "SYS_STATUS", lambda m: m.onboard_control_sensors_health & bit, 60.0)
            msg = link.wait(sysid, "GLOBAL_POSITION_INT")
            ground[sysid] = GeoPoint(msg.lat / 1e7, msg.lon / 1e7, 0.0)
        for sysid, (north, east) in {2: (0.0, 5.0), 3: (5.0, 0.0)}.items():
            ned = geodetic_to_ned(ground[sysid], ground[1])
            assert math.hypot(ned[0] - north, ned[1] - east) < 1.5, (sysid, ned)

        targets = {1: 3.0, 2: 5.0, 3: 7.0}
        link.take_off(1, targets[1])
        _hold(link, 1, 2.7, 3.3)
        # Vehicle 1 flew; 2 and 3 were never armed and are still on their own ground.
        for other in (2, 3):
            link.wait(other, "GLOBAL_POSITION_INT")
            assert not link.armed(other)
            assert abs(link.rel_alt_m(other)) < 0.2
        for sysid in (2, 3):
            link.take_off(sysid, targets[sysid])
        for sysid in (2, 3):
            _hold(link, sysid, targets[sysid] - 0.3, targets[sysid] + 0.3)
        for sysid, alt_m in targets.items():  # all three at once, each at its own altitude
            link.wait(sysid, "GLOBAL_POSITION_INT")
            assert link.armed(sysid)
            assert abs(link.rel_alt_m(sysid) - alt_m) < 0.4, (sysid, link.rel_alt_m(sysid))
    finally:
        rc = stack.stop()
        link.conn.close()
    assert rc == 0, "\n".join(stack.output)


def _hold(link: FleetLink, sysid: int, lo: float, hi: float, duration_s: float = 2.0) -> None:
    """Until sysid's relative altitude has stayed in [lo, hi] for `duration_s` of sim time."""
    since: list[float | None] = [None]

    def inside(msg) -> bool:
        t = link.sim_time_s[sysid]
        if lo <= msg.relative_alt / 1000.0 <= hi:
            since[0] = t if since[0] is None else since[0]
            return t - since[0] >= duration_s
        since[0] = None
        return False

    link.wait(sysid, "GLOBAL_POSITION_INT", inside, 60.0)


@pytest.mark.e2e
def test_one_dying_vehicle_stops_the_whole_fleet_and_is_named(tmp_path: Path) -> None:
    stack = Stack(
        tmp_path,
        speed="1",
        tcp_port=-1,
        api_udp_port=_free_base(socket.SOCK_DGRAM, 1, 2),
        extra_args=["-n", "2"],
    )
    stack.start()
    try:
        assert any("a fleet of 2 vehicles" in line for line in stack.output)
        children = {}
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
                argv = (entry / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if ppid == stack.proc.pid:
                children[int(entry.name)] = [a.decode() for a in argv]
        assert len(children) == 4, children
        (fcu1,) = [
            p for p, a in children.items() if "fcu" in a and a[a.index("--sysid") + 1] == "2"
        ]
        os.kill(fcu1, signal.SIGKILL)
        rc = stack.proc.wait(timeout=60)
    finally:
        stack.stop()
    assert rc != 0
    assert any(
        "fcu1 exited with code -9; stopped sim0, sim1, fcu0" in line for line in stack.output
    )
    for pid in children:  # every other child was stopped and reaped by the launcher
        assert not Path(f"/proc/{pid}").exists(), children[pid]
