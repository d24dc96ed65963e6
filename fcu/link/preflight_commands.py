"""Ground and emergency commands: flight termination, calibration, reboot, motor test.

- MAV_CMD_DO_FLIGHTTERMINATION (param1 > 0.5): disarm at once, motors off, even in the air
  (ArduCopter without advanced failsafe). param1 <= 0.5 (cancel) is FAILED: nothing to undo.
- MAV_CMD_PREFLIGHT_CALIBRATION: disarmed only (armed: DENIED). Gyro (param1 = 1), barometer
  ground pressure (param3 = 1) and board level (param5 = 2) complete at once and are ACCEPTED
  with ArduPilot's status texts; the estimator already tracks gyro bias and baro offset online,
  so no state changes. Compass (param2), radio (param4), full or simple accel (param5 = 1, 4),
  compassmot/airspeed (param6) and ESC (param7) calibrations need interaction this vehicle does
  not have: UNSUPPORTED. All zero: UNSUPPORTED (nothing asked).
- MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: param1 = 1 reboots the autopilot: ACK first, then the
  runtime rebuilds the core and reloads the parameter file (`FcuRuntime.request_reboot`).
  Refused while armed (FAILED, as ArduPilot). Shutdown / bootloader (param1 = 2, 3): UNSUPPORTED;
  param1 = 0 with param2 (companion computer) only: ACCEPTED, nothing to do.
- MAV_CMD_DO_MOTOR_TEST: see `motor_test`; while a test runs, arming is TEMPORARILY_REJECTED.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.commands import CommandResult
from fcu.link.commands import (
    ACCEPTED,
    DENIED,
    FAILED,
    UNSUPPORTED,
    Command,
    CommandProtocol,
    Result,
    finite,
)
from fcu.link.gcs import Request
from fcu.link.motor_test import MotorTest

_M = mavlink2
TextSink = Callable[[int, str], None]


class PreflightCommands:
    """Registers the four handlers; the motor test's `apply` goes into the runtime's filters."""

    def __init__(
        self,
        commands: CommandProtocol,
        autopilot,
        send_text: TextSink,
        request_reboot: Callable[[], bool],
        now_us: Callable[[], int],
        motor_test: MotorTest,
    ) -> None:
        self.ap = autopilot
        self.send_text = send_text
        self.request_reboot = request_reboot
        self.now_us = now_us
        self.motor_test = motor_test
        commands.register(_M.MAV_CMD_DO_FLIGHTTERMINATION, self.flight_termination)
        commands.register(_M.MAV_CMD_PREFLIGHT_CALIBRATION, self.calibration)
        commands.register(_M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, self.reboot)
        commands.register(_M.MAV_CMD_DO_MOTOR_TEST, self.do_motor_test)
        arm = commands.handlers.get(_M.MAV_CMD_COMPONENT_ARM_DISARM)
        if arm is not None:
            commands.register(_M.MAV_CMD_COMPONENT_ARM_DISARM, self._guard_arm(arm))

    def _guard_arm(self, arm):
        def guarded(c: Command, req: Request) -> Result:
            if self.motor_test.active and c.p1 == 1.0:
                self.send_text(_M.MAV_SEVERITY_CRITICAL, "Arm: Motor test running")
                return _M.MAV_RESULT_TEMPORARILY_REJECTED
            return arm(c, req)

        return guarded

    def flight_termination(self, c: Command, req: Request) -> Result:
        if not math.isfinite(c.p1):
            return DENIED
        if c.p1 <= 0.5:
            return FAILED
        self.motor_test.stop()
        if self.ap.armed:
            self.send_text(_M.MAV_SEVERITY_CRITICAL, "Flight termination: motors off")
            result = self.ap.disarm(force=True)
            return ACCEPTED if result is CommandResult.ACCEPTED else int(result)
        return ACCEPTED

    def calibration(self, c: Command, req: Request) -> Result:
        params = (c.p1, c.p2, c.p3, c.p4, c.p5, c.p6, c.p7)
        if not finite(*params) or not all(v.is_integer() for v in params):
            return DENIED
        if self.ap.armed:
            self.send_text(_M.MAV_SEVERITY_CRITICAL, "Calibration: disarm first")
            return DENIED
        gyro, mag, baro, radio, accel, other, esc = (int(v) for v in params)
        if mag or radio or other or esc or accel in (1, 4):
            return UNSUPPORTED
        if accel not in (0, 2) or gyro not in (0, 1) or baro not in (0, 1):
            return DENIED
        if not (gyro or baro or accel):
            return UNSUPPORTED
        if gyro:
            self.send_text(_M.MAV_SEVERITY_INFO, "Gyro calibration complete")
        if baro:
            self.send_text(_M.MAV_SEVERITY_INFO, "Barometer calibration complete")
        if accel == 2:
            self.send_text(_M.MAV_SEVERITY_INFO, "Trim OK: level calibration complete")
        return ACCEPTED

    def reboot(self, c: Command, req: Request) -> Result:
        if not finite(c.p1, c.p2) or not c.p1.is_integer():
            return DENIED
        what = int(c.p1)
        if what == 0:
            return ACCEPTED  # only a companion computer was addressed: nothing here
        if what != 1:
            return UNSUPPORTED
        if self.ap.armed:
            self.send_text(_M.MAV_SEVERITY_CRITICAL, "Reboot refused: vehicle armed")
            return FAILED
        self.motor_test.stop()
        return ACCEPTED if self.request_reboot() else FAILED

    def do_motor_test(self, c: Command, req: Request) -> Result:
        result = self.motor_test.start(
            armed=bool(self.ap.armed), now_us=int(self.now_us()), instance=c.p1,
            throttle_type=c.p2, throttle=c.p3, timeout_s=c.p4, count=c.p5, order=c.p6,
        )  # fmt: skip
        if result is CommandResult.ACCEPTED:
            self.send_text(_M.MAV_SEVERITY_INFO, f"Motor test: motor {int(c.p1)} for {c.p4:g} s")
        elif self.ap.armed:
            self.send_text(_M.MAV_SEVERITY_CRITICAL, "Motor test: disarm first")
        return int(result)
