"""DO_MOTOR_TEST: spin one motor (or several in turn) while disarmed, ArduCopter style.

Pure (sim time in, motor outputs out). The test overrides the core's motor answer on its way to
the sim (`FcuRuntime.output_filters`), so the core itself stays disarmed and untouched: the test
runs only while the core is disarmed and stops the moment it arms. Motor numbering follows
MAV_CMD_DO_MOTOR_TEST / ArduCopter:
- order DEFAULT (0) or SEQUENCE (1): param1 is the test sequence, clockwise from the front
  (X: 1 front-right, 2 rear-right, 3 rear-left, 4 front-left; +: 1 front, 2 right, 3 back,
  4 left), mapped to ArduCopter motor numbers with AP_MotorsMatrix's test order;
- order BOARD (2): param1 is the output (motor) number.
Throttle: PERCENT (0..100 of the ESC range) or PWM (1000..2000 µs). PILOT and COMPASS_CAL
throttle types need an RC input this vehicle does not have: UNSUPPORTED. With param5 (count)
> 1 the motors from param1 on are tested one after another, `timeout` seconds each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.commands import CommandResult
from fcu.core.status import MotorOutputs

_M = mavlink2
MOTOR_COUNT = 4
MAX_TIMEOUT_S = 600.0  # ArduCopter MOTOR_TEST_TIMEOUT_MAX
PWM_MIN, PWM_MAX = 1000.0, 2000.0

#: test sequence number (1-based) -> motor index (0-based, ArduCopter motor order)
TEST_ORDER: dict[str, dict[int, int]] = {
    "X": {1: 0, 2: 3, 3: 1, 4: 2},
    "+": {1: 2, 2: 0, 3: 3, 4: 1},
}


@dataclass(frozen=True, slots=True)
class MotorTestRun:
    """One motor's slot in a test: which output, how hard, until when (sim µs)."""

    motor_index: int
    cmd_norm: float
    start_us: int
    end_us: int


class MotorTest:
    """Motor test state; `apply` is the output filter."""

    def __init__(self, frame: str = "X") -> None:
        self.frame = "+" if frame == "+" else "X"
        self._runs: list[MotorTestRun] = []

    @property
    def active(self) -> bool:
        return bool(self._runs)

    def stop(self) -> None:
        self._runs = []

    def start(
        self, *, armed: bool, now_us: int, instance: float, throttle_type: float,
        throttle: float, timeout_s: float, count: float, order: float,
    ) -> CommandResult:  # fmt: skip
        """Validate MAV_CMD_DO_MOTOR_TEST parameters and schedule the test."""
        try:
            values = tuple(
                float(v) for v in (instance, throttle_type, throttle, timeout_s, count, order)
            )
        except (TypeError, ValueError):
            return CommandResult.DENIED
        if not all(math.isfinite(v) for v in values):
            return CommandResult.DENIED
        instance, throttle_type, throttle, timeout_s, count, order = values
        if armed:
            return CommandResult.DENIED
        if not (instance.is_integer() and throttle_type.is_integer() and order.is_integer()):
            return CommandResult.DENIED
        if not count.is_integer() or count < 0:
            return CommandResult.DENIED
        ttype = int(throttle_type)
        if ttype == _M.MOTOR_TEST_THROTTLE_PERCENT:
            if not 0.0 <= throttle <= 100.0:
                return CommandResult.DENIED
            cmd = throttle / 100.0
        elif ttype == _M.MOTOR_TEST_THROTTLE_PWM:
            if not PWM_MIN <= throttle <= PWM_MAX:
                return CommandResult.DENIED
            cmd = (throttle - PWM_MIN) / (PWM_MAX - PWM_MIN)
        elif ttype in (_M.MOTOR_TEST_THROTTLE_PILOT, _M.MOTOR_TEST_COMPASS_CAL):
            return CommandResult.UNSUPPORTED
        else:
            return CommandResult.DENIED
        if not 0.0 < timeout_s <= MAX_TIMEOUT_S:
            return CommandResult.DENIED
        n = max(1, int(count))
        first = int(instance)
        if first < 1 or first + n - 1 > MOTOR_COUNT:
            return CommandResult.DENIED
        order_i = int(order)
        if order_i == _M.MOTOR_TEST_ORDER_BOARD:
            indices = [first - 1 + k for k in range(n)]
        elif order_i in (_M.MOTOR_TEST_ORDER_DEFAULT, _M.MOTOR_TEST_ORDER_SEQUENCE):
            indices = [TEST_ORDER[self.frame][first + k] for k in range(n)]
        else:
            return CommandResult.DENIED
        period_us = int(round(timeout_s * 1e6))
        self._runs = [
            MotorTestRun(i, cmd, now_us + k * period_us, now_us + (k + 1) * period_us)
            for k, i in enumerate(indices)
        ]
        return CommandResult.ACCEPTED

    def apply(self, now_us: int, outputs: MotorOutputs) -> MotorOutputs:
        """Output filter: the test's motor command while it runs and the core is disarmed."""
        if not self._runs:
            return outputs
        if outputs.armed:
            self.stop()
            return outputs
        while self._runs and now_us >= self._runs[0].end_us:
            self._runs.pop(0)
        if not self._runs or now_us < self._runs[0].start_us:
            return outputs
        run = self._runs[0]
        motors = [0.0] * MOTOR_COUNT
        motors[run.motor_index] = run.cmd_norm
        # armed=True towards the sim (its ESCs only spin armed); the core stays disarmed.
        return MotorOutputs(tuple(motors), True)  # type: ignore[arg-type]
