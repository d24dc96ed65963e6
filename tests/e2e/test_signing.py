"""MAVLink 2 signing against the real stack: MAVProxy sets it up and flies signed; unsigned,
wrong-key and replayed frames are refused; `gcs signing setup` and the stored key.

MAVProxy talks to the fcu's GCS UDP link through a small in-test forwarder that keeps a copy of
every frame MAVProxy sends, so a real signed ARM command from MAVProxy can be replayed byte for
byte. Counters come from the vehicle's own NAMED_VALUE_INT health report (signed).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import socket
import stat
import subprocess
import sys
import threading
import time

import pexpect
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.e2e.stack import REPO, WALL_GUARD_S, Stack

pytestmark = pytest.mark.e2e
_M = mavlink2
PASSPHRASE = "quadsitl-e2e-passphrase"
KEY = hashlib.sha256(PASSPHRASE.encode("ascii")).digest()  # what MAVProxy derives
ARM = _M.MAV_CMD_COMPONENT_ARM_DISARM
ATTACKS = 3  # frames sent by each kind of attacker


class Forwarder:
    """UDP between the fcu's GCS link and MAVProxy, keeping MAVProxy's frames (wall thread)."""

    def __init__(self, fcu_out_port: int) -> None:
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", fcu_out_port))  # where the fcu streams to
        self.gcs_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs_side.bind(("127.0.0.1", 0))
        self.port = self.gcs_side.getsockname()[1]
        self.fcu_addr: tuple[str, int] | None = None
        self.gcs_addr: tuple[str, int] | None = None
        self.from_gcs: list[bytes] = []
        self.from_vehicle = _M.MAVLink(None)  # checks the vehicle's signatures
        self.from_vehicle.signing.secret_key = KEY
        self.from_vehicle.signing.allow_unsigned_callback = lambda _mav, _msg_id: False
        self.from_vehicle.robust_parsing = True
        self.vehicle_msgs: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import select

        socks = [self.vehicle_side, self.gcs_side]
        while not self._stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.1)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                if s is self.vehicle_side:
                    self.fcu_addr = addr
                    self.vehicle_msgs.extend(self.from_vehicle.parse_buffer(data) or [])
                    if self.gcs_addr is not None:
                        self.gcs_side.sendto(data, self.gcs_addr)
                else:
                    self.gcs_addr = addr
                    self.from_gcs.append(data)
                    if self.fcu_addr is not None:
                        self.vehicle_side.sendto(data, self.fcu_addr)

    def replay(self, raw: bytes) -> None:
        assert self.fcu_addr is not None
        self.vehicle_side.sendto(raw, self.fcu_addr)  # the same path MAVProxy's frames take

    def report(self) -> dict[str, int]:
        """The latest signed NAMED_VALUE_INT values from the vehicle, by name."""
        return {
            m.name: m.value
            for m in list(self.vehicle_msgs)
            if m.get_type() == "NAMED_VALUE_INT" and m.get_signed()
        }

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.vehicle_side.close()
        self.gcs_side.close()


def client(stack: Stack, key: bytes | None, source_system: int, *, verify: bool = True):
    """A pymavlink MAVLink 2 connection on the fcu's TCP server, signing with `key`.

    `verify=False`: sign, but take every incoming frame (an attacker reading the telemetry).
    """
    os.environ["MAVLINK20"] = "1"  # MAVLink 2 from the first frame (signing needs it)
    conn = mavutil.mavlink_connection(
        f"tcp:127.0.0.1:{stack.tcp_port}", source_system=source_system, source_component=190,
        autoreconnect=False, dialect="ardupilotmega",
    )  # fmt: skip
    if key is not None:
        allow = (lambda *_: False) if verify else (lambda *_: True)
        conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=allow)
    return conn


def drain_types(conn) -> list[str]:
    """Types of everything queued on `conn` (non-blocking)."""
    out = []
    while (msg := conn.recv_match(blocking=False)) is not None:
        out.append(msg.get_type())
    return out


def arm_frame(mav) -> bytes:
    msg = _M.MAVLink_command_long_message(1, 1, ARM, 0, 1, 2989, 0, 0, 0, 0, 0)  # force arm
    raw = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return raw


def read_until(conn, predicate, what: str, guard_s: float = 60.0) -> list:
    """Messages from `conn` until `predicate(msg)`; all of them returned (wall guard only)."""
    got: list = []
    deadline = time.monotonic() + guard_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(blocking=True, timeout=0.5)
        if msg is None:
            continue
        got.append(msg)
        if predicate(msg):
            return got
    raise AssertionError(f"{what} never happened ({len(got)} messages)")


def verified(msg) -> bool:
    """pymavlink checked the signature, or (ids it does not know, which it never checks) we do."""
    if msg.get_signed():
        return True
    buf = bytes(msg.get_msgbuf())
    if not msg.get_type().startswith("UNKNOWN_") or not buf[2] & 0x01:
        return False
    return hashlib.sha256(KEY + buf[:-6]).digest()[:6] == buf[-6:]


def is_armed(msg) -> bool:
    return bool(msg.base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED)


def vehicle_heartbeat(msg) -> bool:
    return msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1 and msg.type != 6


def test_mavproxy_sets_up_signing_and_arms_while_forged_frames_are_refused(tmp_path):
    exe = shutil.which("mavproxy.py")
    assert exe is not None, "MAVProxy is part of the test environment (./dev installs it)"
    stack = Stack(tmp_path).start()
    fwd = Forwarder(stack.gcs_udp_port)
    child = pexpect.spawn(
        exe,
        ["--master", f"udpout:127.0.0.1:{fwd.port}", "--source-system", "250",
         "--state-basedir", str(tmp_path), "--default-modules", "signing,arm,mode,cmdlong"],
        cwd=str(tmp_path), encoding="utf-8", timeout=60,
        env=dict(os.environ, HOME=str(tmp_path)),  # no ~/.mavproxy/signing.keys of the user
    )  # fmt: skip
    log = (tmp_path / "mavproxy.out").open("w")
    child.logfile_read = log
    conns: list = []
    try:
        child.expect(r"online system 1")
        child.sendline(f"signing setup {PASSPHRASE}")
        child.expect(r"Setup signing key")
        # The vehicle now talks signed to everyone: a key holder on TCP verifies it.
        peer = client(stack, KEY, 240)
        conns.append(peer)
        read_until(peer, lambda m: vehicle_heartbeat(m) and m.get_signed(), "a signed HEARTBEAT")
        assert (tmp_path / "params.parm.signing").exists()  # stored beside the parameters

        # MAVProxy flies signed: GUIDED, arm (retried until the EKF is ready), disarm.
        for command, acked in (("mode guided", "DO_SET_MODE"), ("arm throttle", "ARM_DISARM")):
            for _attempt in range(30):
                child.sendline(command)
                if child.expect([f"{acked}: ACCEPTED", f"{acked}: (FAILED|DENIED)"]) == 0:
                    break
                time.sleep(1.0)
            else:
                raise AssertionError(f"{command!r} never accepted")
        child.expect(r"ARMED")
        read_until(peer, lambda m: vehicle_heartbeat(m) and is_armed(m), "armed (signed peer)")
        child.sendline("disarm force")
        child.expect(r"ARM_DISARM: ACCEPTED")
        read_until(peer, lambda m: vehicle_heartbeat(m) and not is_armed(m), "disarmed")
        parser = _M.MAVLink(None)
        parser.robust_parsing = True
        captured = [
            bytes(m.get_msgbuf())
            for raw in list(fwd.from_gcs)
            for m in parser.parse_buffer(raw) or []
            if m.get_type() == "COMMAND_LONG" and m.command == ARM and m.param1 == 1
        ]
        assert captured and all(f[2] & 0x01 for f in captured), "MAVProxy's ARM was not signed"

        # Three attackers, ATTACKS frames each: unsigned, wrong key, MAVProxy's ARM replayed.
        unsigned = client(stack, None, 241)
        wrong = client(stack, hashlib.sha256(b"not the key").digest(), 242, verify=False)
        conns += [unsigned, wrong]
        for _ in range(ATTACKS):
            unsigned.write(arm_frame(unsigned.mav))
            wrong.write(arm_frame(wrong.mav))
            fwd.replay(captured[-1])
            time.sleep(0.05)
        # The signed peer keeps listening until the link-health report has counted every attack
        # and then for 3 s of sim time more. (Starting the 3 s at the first message after the
        # attacks could end them before the once-per-sim-second report at 10-20x real time.)
        first_ms: list[int] = []
        reported: dict[str, int] = {}

        def reported_then_three_sim_seconds(msg) -> bool:
            t_ms = getattr(msg, "time_boot_ms", None)
            if t_ms is None:
                return False
            if msg.get_type() == "NAMED_VALUE_INT":
                reported[msg.name] = msg.value
            if not first_ms:
                if reported.get("sig_unsign") == ATTACKS and reported.get("sig_badsig") == ATTACKS:
                    first_ms[:] = [t_ms]
                return False
            return t_ms - first_ms[0] >= 3000

        after = read_until(
            peer, reported_then_three_sim_seconds, "the attack report, then 3 s of sim time",
            WALL_GUARD_S,
        )  # fmt: skip
        heartbeats = [m for m in after if vehicle_heartbeat(m)]
        assert len(heartbeats) >= 3 and not any(is_armed(m) for m in heartbeats)
        unverified = [m.get_type() for m in after if not verified(m)]
        assert len(after) > 100 and not unverified, unverified  # verified with the key
        for attacker in (unsigned, wrong):  # 0 accepted: not even an ACK came back
            seen = drain_types(attacker)
            assert "HEARTBEAT" in seen and "COMMAND_ACK" not in seen
        tcp_report = {m.name: m.value for m in after if m.get_type() == "NAMED_VALUE_INT"}
        assert tcp_report.get("sig_unsign") == ATTACKS, tcp_report
        assert tcp_report.get("sig_badsig") == ATTACKS, tcp_report
        udp_report = fwd.report()
        assert udp_report.get("sig_replay") == ATTACKS, udp_report
        print(
            f"\nsigning e2e: refused unsigned {tcp_report['sig_unsign']}, bad signature "
            f"{tcp_report['sig_badsig']}, replay {udp_report['sig_replay']}; signed peer got "
            f"{len(after)} verified messages, 0 unverified"
        )
    finally:
        child.sendline("exit")
        child.terminate(force=True)
        log.close()
        for conn in conns:
            conn.close()
        fwd.close()
        stack.stop()


def gcs(stack: Stack, config: os.PathLike, *args: str, timeout_s: float = 60.0):
    cmd = [sys.executable, "-m", "gcs", *args]
    cmd += ["--connect", f"tcp:127.0.0.1:{stack.tcp_port}", "--timeout", str(timeout_s)]
    env = dict(os.environ, QUADSITL_CONFIG_DIR=str(config))
    return subprocess.run(
        cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=240, check=False
    )


def test_gcs_signing_setup_stores_a_key_the_other_commands_fly_with(tmp_path):
    stack = Stack(tmp_path).start()
    config = tmp_path / "cfg"
    try:
        r = gcs(stack, config, "signing", "setup")
        assert r.returncode == 0, r.stderr
        assert "signing enabled on vehicle 1" in r.stdout
        key_file = config / "signing" / "1.key"
        assert stat.S_IMODE(os.stat(key_file).st_mode) == 0o600
        key = bytes.fromhex(key_file.read_text().strip())
        assert len(key) == 32 and key.hex() not in r.stdout + r.stderr
        fcu_key = (tmp_path / "params.parm.signing").read_text()
        assert key.hex() in fcu_key  # the vehicle stored the same key

        r = gcs(stack, tmp_path / "empty", "arm", "--force", timeout_s=5)  # no key here
        assert r.returncode == 1 and "no COMMAND_ACK" in r.stderr, r.stderr
        r = gcs(stack, config, "takeoff", "4", "--arm", "--wait", timeout_s=90)
        assert r.returncode == 0, r.stderr
        r = gcs(stack, config, "land", "--wait", timeout_s=120)
        assert r.returncode == 0, r.stderr

        # Key rotation: the change is sent signed with the stored key, then the new one is used.
        r = gcs(stack, config, "signing", "setup", "--passphrase", PASSPHRASE)
        assert r.returncode == 0, r.stderr
        assert bytes.fromhex(key_file.read_text().strip()) == KEY
        assert KEY.hex() in (tmp_path / "params.parm.signing").read_text()

        r = gcs(stack, config, "signing", "disable")
        assert r.returncode == 0, r.stderr
        assert not key_file.exists() and not (tmp_path / "params.parm.signing").exists()
        r = gcs(stack, tmp_path / "empty", "mode", "GUIDED")  # unsigned works again
        assert r.returncode == 0, r.stderr
    finally:
        stack.stop()
