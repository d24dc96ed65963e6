"""Battery and GCS-heartbeat failsafes (ArduCopter AP_BattMonitor / failsafe_gcs_check).

Each returns an event once when it triggers; the Autopilot announces it as a CRITICAL
STATUSTEXT and carries out the configured action (mode change or disarm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum


class FailsafeAction(IntEnum):
    """What to do when a failsafe triggers (after mapping BATT_FS_*_ACT / FS_GCS_ENABLE)."""

    NONE = 0
    LAND = 1
    RTL = 2
    TERMINATE = 3


def battery_action(value: int) -> FailsafeAction:
    """BATT_FS_*_ACT: 0 none, 1 land, 2 RTL, 3 SmartRTL->RTL, 4 SmartRTL->land, 5 terminate."""
    return {
        1: FailsafeAction.LAND,
        2: FailsafeAction.RTL,
        3: FailsafeAction.RTL,
        4: FailsafeAction.LAND,
        5: FailsafeAction.TERMINATE,
    }.get(value, FailsafeAction.NONE)


def gcs_action(value: int) -> FailsafeAction:
    """FS_GCS_ENABLE: 1/2/3 RTL (no AUTO/SmartRTL yet), 4/5 land, 0 disabled."""
    return {
        1: FailsafeAction.RTL,
        2: FailsafeAction.RTL,
        3: FailsafeAction.RTL,
        4: FailsafeAction.LAND,
        5: FailsafeAction.LAND,
    }.get(value, FailsafeAction.NONE)


@dataclass(frozen=True, slots=True)
class FailsafeEvent:
    """One trigger: text for STATUSTEXT and the action to take."""

    kind: str  # "battery_low", "battery_critical", "gcs"
    text: str
    action: FailsafeAction


class BatteryMonitor:
    """Voltage filter, consumed mAh, low/critical detection with BATT_LOW_TIMER."""

    __slots__ = (
        "_crit_s",
        "_low_s",
        "consumed_mah",
        "current_a",
        "level",
        "remaining_pct",
        "voltage_v",
    )

    def __init__(self) -> None:
        self.voltage_v: float | None = None
        self.current_a = 0.0
        self.remaining_pct = -1.0
        self.consumed_mah = 0.0
        self.level: str | None = None  # None, "low", "critical"
        self._low_s = 0.0
        self._crit_s = 0.0

    def sample(self, voltage_v: float, current_a: float, remaining_pct: float) -> None:
        """New BATTERY_STATUS values (non-finite values are ignored)."""
        if math.isfinite(voltage_v) and voltage_v >= 0.0:
            self.voltage_v = voltage_v
        if math.isfinite(current_a):
            self.current_a = current_a
        if math.isfinite(remaining_pct):
            self.remaining_pct = remaining_pct

    def count_charge(self, dt_s: float) -> None:
        """Add the charge drawn at the present current over `dt_s` to consumed_mah (what
        `update` does first; the Autopilot calls it before a new current sample replaces the
        one that flowed since its last check, and passes `charge_dt_s=0` there)."""
        self.consumed_mah += self.current_a * dt_s / 3.6

    def steady(self, dt_s: float, low_v: float, crit_v: float, timer_s: float, *,
               charge_dt_s: float | None = None) -> bool:  # fmt: skip
        """The fast path of `update`: when the voltage is above both levels with the timers
        idle (or unknown), all `update` would do is count the charge (over `charge_dt_s`,
        default `dt_s`); do that and return True. Otherwise change nothing and return False
        (call `update`)."""
        v = self.voltage_v
        if v is not None and (
            self._low_s != 0.0 or self._crit_s != 0.0 or timer_s <= 0.0
            or (low_v > 0.0 and v < low_v) or (crit_v > 0.0 and v < crit_v)
        ):  # fmt: skip
            return False
        self.consumed_mah += self.current_a * (dt_s if charge_dt_s is None else charge_dt_s) / 3.6
        return True

    def update(
        self, dt_s: float, *, low_v: float, crit_v: float, timer_s: float,
        low_act: int, crit_act: int, charge_dt_s: float | None = None,
    ) -> FailsafeEvent | None:  # fmt: skip
        """Advance timers by `dt_s` (and the charge by `charge_dt_s`, default `dt_s`); returns
        an event on the step a level is entered."""
        self.consumed_mah += self.current_a * (dt_s if charge_dt_s is None else charge_dt_s) / 3.6
        v = self.voltage_v
        if v is None:
            return None
        self._low_s = self._low_s + dt_s if (low_v > 0.0 and v < low_v) else 0.0
        self._crit_s = self._crit_s + dt_s if (crit_v > 0.0 and v < crit_v) else 0.0
        if self.level != "critical" and crit_v > 0.0 and self._crit_s >= timer_s:
            self.level = "critical"
            return FailsafeEvent(
                "battery_critical",
                f"Battery 1 is critical {v:.2f}V used {self.consumed_mah:.0f} mAh",
                battery_action(crit_act),
            )
        if self.level is None and low_v > 0.0 and self._low_s >= timer_s:
            self.level = "low"
            return FailsafeEvent(
                "battery_low",
                f"Battery 1 is low {v:.2f}V used {self.consumed_mah:.0f} mAh",
                battery_action(low_act),
            )
        return None


class GcsFailsafe:
    """Heartbeat-loss detection: triggers when armed and no SYSID_MYGCS heartbeat for timeout."""

    __slots__ = ("active", "last_heartbeat_us")

    def __init__(self) -> None:
        self.last_heartbeat_us: int | None = None
        self.active = False

    def heartbeat(self, time_us: int) -> bool:
        """Record a heartbeat; returns True if this clears an active failsafe."""
        self.last_heartbeat_us = time_us
        if self.active:
            self.active = False
            return True
        return False

    def update(
        self, time_us: int, *, enable: int, timeout_s: float, armed: bool
    ) -> FailsafeEvent | None:
        """Returns an event when the failsafe triggers (never before a first heartbeat)."""
        if enable <= 0 or self.last_heartbeat_us is None or self.active or not armed:
            return None
        if (time_us - self.last_heartbeat_us) * 1e-6 > timeout_s:
            self.active = True
            return FailsafeEvent("gcs", "GCS Failsafe", gcs_action(enable))
        return None


def rc_action(value: int) -> FailsafeAction:
    """FS_THR_ENABLE: 1 RTL, 2 RTL (AUTO continues), 3 land, 4 SmartRTL->RTL, 5 SmartRTL->land,
    6 DO_LAND_START->RTL; 0 disabled."""
    return {
        1: FailsafeAction.RTL,
        2: FailsafeAction.RTL,
        3: FailsafeAction.LAND,
        4: FailsafeAction.RTL,
        5: FailsafeAction.LAND,
        6: FailsafeAction.RTL,
    }.get(value, FailsafeAction.NONE)


class RcFailsafe:
    """Pilot input loss: RC_CHANNELS_OVERRIDE / MANUAL_CONTROL stopped for RC_OVERRIDE_TIME.

    Only armed, and only once a stream was seen (a vehicle flown from a GCS alone never had
    sticks). Cleared when input resumes.
    """

    __slots__ = ("active", "last_input_us")

    def __init__(self) -> None:
        self.last_input_us: int | None = None
        self.active = False

    def input(self, time_us: int) -> bool:
        """Record pilot input; returns True if this clears an active failsafe."""
        self.last_input_us = time_us
        if self.active:
            self.active = False
            return True
        return False

    def update(
        self, time_us: int, *, enable: int, timeout_s: float, armed: bool
    ) -> FailsafeEvent | None:
        """Returns an event when the failsafe triggers."""
        if self.last_input_us is None or self.active or timeout_s <= 0.0:
            return None
        if (time_us - self.last_input_us) * 1e-6 <= timeout_s:
            return None
        self.active = True
        if not armed or enable <= 0:
            return FailsafeEvent("rc", "Radio Failsafe", FailsafeAction.NONE)
        return FailsafeEvent("rc", "Radio Failsafe", rc_action(enable))
