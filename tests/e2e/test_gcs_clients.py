"""Real ground-station software against the real stack: MAVSDK-Python (4.x) and MAVProxy.

Both share one stack (MAVSDK on the API UDP port, MAVProxy on the TCP server); each test leaves
the vehicle landed and disarmed. Waits are on the clients' own notion of state, with wall-clock
guards against hangs only.
"""

from __future__ import annotations

import asyncio
import re
import shutil
import time

import pexpect
import pytest

from tests.e2e.stack import Stack

pytestmark = pytest.mark.e2e
GUARD_S = 120.0  # hang guard for a whole client session


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    s = Stack(tmp_path_factory.mktemp("clients")).start()
    yield s
    s.stop()


async def _until(probe, what: str, guard_s: float = 60.0):
    """Poll `probe()` (async) until it returns a truthy value; that value is returned."""
    deadline = time.monotonic() + guard_s
    last = None
    while time.monotonic() < deadline:
        last = await probe()
        if last:
            return last
        await asyncio.sleep(0.2)
    raise AssertionError(f"{what} never happened (last: {last!r})")


async def _mavsdk_session(port: int) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.info import InfoAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    out: dict = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=20)
        tel, action = TelemetryAsync(system), ActionAsync(system)
        param, info = ParamAsync(system), InfoAsync(system)
        out["version"] = await info.get_version()

        async def healthy():
            h = await tel.health()
            out["health"] = h
            flags = [
                h.is_gyrometer_calibration_ok, h.is_accelerometer_calibration_ok,
                h.is_magnetometer_calibration_ok, h.is_local_position_ok,
                h.is_global_position_ok, h.is_home_position_ok, h.is_armable,
            ]  # fmt: skip
            return all(flags)

        try:
            await _until(healthy, "all MAVSDK health flags true")
        except AssertionError as exc:
            raise AssertionError(f"{exc}; health: {out.get('health')}") from None
        out["p_gain"] = await param.get_param_float("ATC_RAT_RLL_P")
        await param.set_param_float("PSC_VELXY_P", 1.75)
        out["velxy_p"] = await param.get_param_float("PSC_VELXY_P")
        await param.set_param_int("BATT_CAPACITY", 5100)
        out["capacity"] = await param.get_param_int("BATT_CAPACITY")
        try:
            await param.get_param_float("BATT_CAPACITY")  # an INT32: wrong type must fail
            out["wrong_type_refused"] = False
        except Exception:
            out["wrong_type_refused"] = True
        await action.set_takeoff_altitude(3.0)
        await action.arm()
        await action.takeoff()

        async def up():
            p = await tel.position()
            return p.relative_altitude_m > 2.5 and p.relative_altitude_m

        out["max_alt_m"] = await _until(up, "takeoff to 3 m")
        await action.land()

        async def disarmed():
            return not await tel.armed()

        await _until(disarmed, "land and disarm", 90.0)
        out["final_alt_m"] = (await tel.position()).relative_altitude_m
    return out


def test_mavsdk_discovers_is_healthy_sets_params_flies_and_disarms(stack):
    out = asyncio.run(asyncio.wait_for(_mavsdk_session(stack.api_udp_port), GUARD_S))
    assert out["version"].flight_sw_major == 4 and out["version"].flight_sw_minor == 5
    assert out["p_gain"] > 0.0
    assert out["velxy_p"] == pytest.approx(1.75)
    assert out["capacity"] == 5100
    assert out["wrong_type_refused"]
    assert 2.5 < out["max_alt_m"] < 4.0
    assert abs(out["final_alt_m"]) < 0.5


def test_mavproxy_fetches_params_switches_mode_arms_takes_off_and_lists_waypoints(stack, tmp_path):
    exe = shutil.which("mavproxy.py")
    assert exe is not None, "MAVProxy is part of the test environment (./dev installs it)"
    child = pexpect.spawn(
        exe,
        ["--master", f"tcp:127.0.0.1:{stack.tcp_port}", "--source-system", "250",
         "--state-basedir", str(tmp_path)],
        cwd=str(tmp_path), encoding="utf-8", timeout=60,
    )  # fmt: skip
    log = (tmp_path / "mavproxy.out").open("w")
    child.logfile_read = log
    try:
        t0 = time.monotonic()
        child.expect(r"Received (\d+) parameters")
        fetch_s = time.monotonic() - t0
        n_params = int(child.match.group(1))
        assert n_params > 100
        assert fetch_s < 30.0, "parameter download stalled (FTP fallback?)"
        for command, acked in (
            ("mode guided", "DO_SET_MODE"),
            ("arm throttle", "COMPONENT_ARM_DISARM"),
        ):
            for _attempt in range(30):  # until the EKF is ready (GUIDED needs a position)
                child.sendline(command)
                if child.expect([f"{acked}: ACCEPTED", f"{acked}: (FAILED|DENIED)"]) == 0:
                    break
                time.sleep(1.0)
            else:
                raise AssertionError(f"{command!r} never accepted")
        child.expect(r"ARMED")
        child.sendline("takeoff 3")
        child.expect(r"NAV_TAKEOFF: ACCEPTED")
        child.sendline("wp list")
        child.expect(r"Requesting (\d+) waypoints")
        child.expect(r"Saved (\d+) waypoints", timeout=30)
        child.sendline("mode land")
        child.expect(r"DO_SET_MODE: ACCEPTED")
        child.expect(r"DISARMED", timeout=90)
    finally:
        child.sendline("exit")
        child.terminate(force=True)
        log.close()
    text = (tmp_path / "mavproxy.out").read_text()
    assert re.search(r"ArduCopter V4\.5\.\d", text)
