"""The `gcs` CLI against the real stack, as subprocesses: state checked on the vehicle's own
telemetry (a separate UDP listener) and in the files written."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from tests.e2e.stack import REPO, Stack, free_port

pytestmark = pytest.mark.e2e
CLI_TIMEOUT_S = 240


def gcs(stack: Stack | None, *args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    """Run `python -m gcs ARGS --connect <stack TCP>`; returns the finished process."""
    cmd = [sys.executable, "-m", "gcs", *args]
    if stack is not None:
        cmd += ["--connect", f"tcp:127.0.0.1:{stack.tcp_port}", "--timeout", str(timeout_s)]
    return subprocess.run(
        cmd, cwd=REPO, capture_output=True, text=True, timeout=CLI_TIMEOUT_S, check=False
    )


class Telemetry:
    """Listens on the stack's GCS UDP port; `fresh(kind)` = the next message after now."""

    def __init__(self, stack: Stack) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{stack.gcs_udp_port}")

    def fresh(self, kind: str, timeout_s: float = 20.0):
        while self.conn.recv_match(blocking=False) is not None:
            pass  # drop what queued up while the CLI ran
        msg = self.conn.recv_match(type=kind, blocking=True, timeout=timeout_s)
        assert msg is not None, f"no {kind} from the vehicle"
        return msg

    def armed(self) -> bool:
        """The armed bit of the next HEARTBEAT sent after now."""
        hb = self.fresh("HEARTBEAT")
        return bool(hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def close(self) -> None:
        self.conn.close()


def one_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line, got: {text!r}"
    assert "Traceback" not in text
    return lines[0]


def test_watch_params_missions_and_paper_demo_on_one_stack(tmp_path):
    stack = Stack(tmp_path, record=True).start()
    tele = Telemetry(stack)
    try:
        # -- watch --once: one snapshot of the live vehicle
        r = gcs(stack, "watch", "--once")
        assert r.returncode == 0, r.stderr
        assert "disarmed" in r.stdout and "3D" in r.stdout and "attitude" in r.stdout

        # -- bad input: unknown mode -> exit 2 listing the valid names, one line
        r = gcs(stack, "mode", "WARP")
        assert r.returncode == 2
        assert "GUIDED" in one_line(r.stderr) and "LOITER" in r.stderr

        # -- params: get / refused set / set / save / load / diff
        r = gcs(stack, "params", "get", "RTL_ALT")
        assert r.returncode == 0 and r.stdout.split() == ["RTL_ALT", "1500"], r.stdout + r.stderr
        r = gcs(stack, "params", "set", "RTL_ALT", "-5")
        assert r.returncode == 1 and "out of range" in one_line(r.stderr)
        r = gcs(stack, "params", "set", "RTL_ALT", "2000")
        assert r.returncode == 0 and "1500 -> 2000" in r.stdout
        r = gcs(stack, "params", "get", "NO_SUCH_PARAM")
        assert r.returncode == 2 and "unknown parameter" in one_line(r.stderr)
        saved = tmp_path / "saved.parm"
        r = gcs(stack, "params", "save", str(saved))
        assert r.returncode == 0, r.stderr
        lines = saved.read_text().splitlines()
        assert "RTL_ALT,2000" in lines and any(ln.startswith("SIM_DIST_FX,") for ln in lines)
        assert len(lines) > 100
        r = gcs(stack, "params", "save", str(saved))
        assert r.returncode == 1 and "--force" in one_line(r.stderr)
        to_load = tmp_path / "load.parm"
        to_load.write_text("# test\nRTL_ALT 2500\nWPNAV_SPEED,-100\nNOT_A_PARAM,1\n")
        r = gcs(stack, "params", "load", str(to_load))
        assert r.returncode == 1
        assert "refused: WPNAV_SPEED" in r.stderr and "unknown: NOT_A_PARAM" in r.stderr
        assert "1 set, 0 unchanged, 1 refused, 1 unknown" in r.stdout
        r = gcs(stack, "params", "diff", str(saved))
        assert r.returncode == 0
        assert "RTL_ALT" in r.stdout and "saved.parm: 2000  vehicle: 2500" in r.stdout
        r = gcs(None, "params", "load", str(tmp_path / "missing.parm"))
        assert r.returncode == 1 and "no such file" in one_line(r.stderr)

        # -- missions: .plan with fence and rally up, down again, as .waypoints, clear
        pos = tele.fresh("GLOBAL_POSITION_INT")
        lat, lon = pos.lat * 1e-7, pos.lon * 1e-7
        d = 1e-4
        plan = {
            "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {
                "version": 2, "firmwareType": 3, "vehicleType": 2, "cruiseSpeed": 15,
                "hoverSpeed": 5, "globalPlanAltitudeMode": 1,
                "plannedHomePosition": [lat, lon, pos.alt / 1000.0],
                "items": [
                    {"type": "SimpleItem", "command": 22, "frame": 3, "autoContinue": True,
                     "doJumpId": 1, "params": [0, 0, 0, None, lat, lon, 8]},
                    {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True,
                     "doJumpId": 2, "params": [0, 0, 0, None, lat + d, lon, 8]},
                    {"type": "SimpleItem", "command": 20, "frame": 2, "autoContinue": True,
                     "doJumpId": 3, "params": [0, 0, 0, 0, 0, 0, 0]},
                ],
            },
            "geoFence": {"version": 2, "circles": [
                {"circle": {"center": [lat, lon], "radius": 150}, "inclusion": True,
                 "version": 1}], "polygons": [
                {"inclusion": False, "version": 1, "polygon": [
                    [lat + 5 * d, lon + 5 * d], [lat + 5 * d, lon + 6 * d],
                    [lat + 6 * d, lon + 6 * d]]}]},
            "rallyPoints": {"version": 2, "points": [[lat - d, lon - d, 15.0]]},
        }  # fmt: skip
        up = tmp_path / "up.plan"
        up.write_text(json.dumps(plan))
        r = gcs(stack, "mission", "upload", str(up))
        assert r.returncode == 0, r.stderr
        assert "3 mission items, 4 fence items, 1 rally points" in r.stdout
        down = tmp_path / "down.plan"
        r = gcs(stack, "mission", "download", str(down))
        assert r.returncode == 0, r.stderr
        got = json.loads(down.read_text())
        items = got["mission"]["items"]
        assert [i["command"] for i in items] == [22, 16, 20]
        assert items[1]["params"][4] == pytest.approx(lat + d, abs=2e-7)
        assert got["geoFence"]["circles"][0]["circle"]["radius"] == 150
        assert got["geoFence"]["circles"][0]["inclusion"] is True
        assert len(got["geoFence"]["polygons"][0]["polygon"]) == 3
        assert got["geoFence"]["polygons"][0]["inclusion"] is False
        assert got["rallyPoints"]["points"][0][2] == pytest.approx(15.0)
        wpl = tmp_path / "down.waypoints"
        r = gcs(stack, "mission", "download", str(wpl))
        assert r.returncode == 0, r.stderr
        rows = wpl.read_text().splitlines()
        assert rows[0] == "QGC WPL 110" and len(rows) == 5  # header, home, 3 items
        assert [row.split("\t")[3] for row in rows[2:]] == ["22", "16", "20"]
        r = gcs(stack, "mission", "download", str(wpl))
        assert r.returncode == 1 and "--force" in one_line(r.stderr)
        bad = tmp_path / "bad.plan"
        bad.write_text('{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem"}]}}')
        r = gcs(stack, "mission", "upload", str(bad))
        assert r.returncode == 1 and "missing 'command'" in one_line(r.stderr)
        r = gcs(stack, "mission", "clear", "--type", "fence")
        assert r.returncode == 0
        r = gcs(stack, "mission", "download", str(tmp_path / "after.plan"))
        assert r.returncode == 0 and "3 mission items, 0 fence items, 1 rally" in r.stdout

        # -- the paper's demonstration, short, then its figures from the stack's recording
        out = tmp_path / "paper"
        r = gcs(
            stack, "demo", "paper", "--alt", "5", "--hold", "2", "--settle", "2",
            "--tilt-time", "1", "--dist-time", "1.5", "--record", str(stack.record_path),
            "--out", str(out), timeout_s=120,
        )  # fmt: skip
        assert r.returncode == 0, r.stdout + r.stderr
        for phase in ("climb:", "hold:", "yaw:", "pitch:", "roll:", "disturbance:", "land:"):
            assert phase in r.stdout
        assert not tele.armed()
        pngs = sorted(p.name for p in out.glob("*.png"))
        assert len(pngs) >= 5, r.stdout
        assert all((out / p).stat().st_size > 5000 for p in pngs)
    finally:
        tele.close()
        stack.stop()


def test_fly_commands_and_mission_fly_on_one_stack(tmp_path):
    stack = Stack(tmp_path).start()
    tele = Telemetry(stack)
    try:
        r = gcs(stack, "takeoff", "3")  # disarmed: refused with the reason
        assert r.returncode == 1 and "DENIED" in one_line(r.stderr)
        r = gcs(stack, "takeoff", "6", "--arm", "--wait", timeout_s=90)
        assert r.returncode == 0, r.stderr
        pos = tele.fresh("GLOBAL_POSITION_INT")
        assert pos.relative_alt / 1000.0 == pytest.approx(6.0, abs=0.6)
        assert tele.armed()
        lat, lon = pos.lat * 1e-7 + 1e-4, pos.lon * 1e-7  # ~11 m north
        r = gcs(stack, "goto", f"{lat:.7f}", f"{lon:.7f}", "6", "--wait", timeout_s=90)
        assert r.returncode == 0, r.stderr
        pos = tele.fresh("GLOBAL_POSITION_INT")
        north_m = (pos.lat * 1e-7 - lat) * 111_320.0
        assert abs(north_m) < 1.5
        r = gcs(stack, "yaw", "200", "--wait", timeout_s=60)
        assert r.returncode == 0, r.stderr
        yaw_deg = math.degrees(tele.fresh("ATTITUDE").yaw) % 360.0
        assert abs(yaw_deg - 200.0) < 5.0
        r = gcs(stack, "goto", "95", "0", "5")
        assert r.returncode == 2 and "latitude" in one_line(r.stderr)

        # mission fly while airborne: AUTO from the current position, waypoint, then RTL
        home_lat, home_lon = lat - 1e-4, lon
        wpl = tmp_path / "fly.waypoints"
        wpl.write_text(
            "QGC WPL 110\n"
            f"0\t1\t0\t16\t0\t0\t0\t0\t{home_lat:.8f}\t{home_lon:.8f}\t0\t1\n"
            f"1\t0\t3\t16\t0\t0\t0\t0\t{home_lat + 5e-5:.8f}\t{home_lon + 1e-4:.8f}\t6\t1\n"
            "2\t0\t2\t20\t0\t0\t0\t0\t0\t0\t0\t1\n"
        )
        r = gcs(stack, "mission", "fly", "--upload", str(wpl), timeout_s=120)
        assert r.returncode == 0, r.stdout + r.stderr
        assert "reached item 1/2" in r.stdout and "mission complete" in r.stdout
        assert "landed and disarmed" in r.stdout, r.stdout
        assert not tele.armed()
        local = tele.fresh("LOCAL_POSITION_NED")
        assert math.hypot(local.x, local.y) < 2.0, "RTL landed away from home"
    finally:
        tele.close()
        stack.stop()


def test_no_vehicle_is_a_one_line_failure():
    port = free_port()
    start = time.monotonic()
    r = gcs(None, "arm", "--connect", f"tcp:127.0.0.1:{port}", "--timeout", "3")
    assert r.returncode == 1 and "cannot connect" in one_line(r.stderr)
    assert time.monotonic() - start < 60
