"""PNG figures from a recording (matplotlib, Agg backend, no display needed).

Two sets, drawn from whatever the recording holds (absent data is skipped and reported):
- the paper's set, from sim truth: angular rates, x/y/z position, roll/pitch/yaw, rotor
  speeds, forces and moments;
- a flight-review set, from decoded telemetry: attitude vs setpoint, rates vs setpoint,
  altitude/climb vs setpoint, position vs setpoint, motor outputs, battery, vibration,
  plus one figure per /fcu/<controller> topic. Flight modes shade every time axis.
Angles are plotted in degrees, everything else in SI units.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from logs.info import summarize
from logs.reader import Recording

_MODE_COLOURS = ["#dbe9f6", "#fde2c8", "#d7f0d2", "#f6d5e5", "#e8e0f5", "#f9f1c6"]


@dataclass
class PlotReport:
    """Files written and figures skipped (with the reason)."""

    written: list[Path] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)


class _Data:
    """Time series extracted once from a recording: topic -> list of (t_s, message)."""

    def __init__(self, rec: Recording) -> None:
        self.t0 = rec.start_ns
        self.by_topic: dict[str, list[tuple[float, dict]]] = defaultdict(list)
        wanted = [
            t
            for t in rec.topics()
            if t == "/sim/truth" or t.startswith("/fcu/") or t.startswith("/mavlink/decoded/")
        ]
        for ch, t, msg in rec.json_messages(topics=wanted):
            if isinstance(msg, dict):
                if (
                    ch.topic.startswith("/mavlink/decoded/")
                    and msg.get("header", {}).get("direction") != "tx"
                ):
                    continue  # setpoints and telemetry the vehicle sent
                self.by_topic[ch.topic].append(((t - self.t0) / 1e9, msg))
        self.modes = summarize(rec).modes
        self.end_s = rec.duration_s

    def series(self, topic: str, get: Callable[[dict], Any]) -> tuple[np.ndarray, np.ndarray]:
        ts, vs = [], []
        for t, msg in self.by_topic.get(topic, []):
            try:
                v = get(msg)
            except (KeyError, IndexError, TypeError):
                continue
            if v is None:
                continue
            ts.append(t)
            vs.append(v)
        arr = np.array(vs, dtype=float) if vs else np.zeros((0,))
        return np.array(ts, dtype=float), arr


def _euler_deg(q: Sequence[float]) -> list[float]:
    """(w, x, y, z) body->NED -> roll, pitch, yaw in degrees (ZYX)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return [math.degrees(roll), math.degrees(pitch), math.degrees(yaw)]


def _shade(ax: Any, data: _Data) -> None:
    names = sorted({m for _t, m in data.modes})
    for i, (t, name) in enumerate(data.modes):
        t_end = data.modes[i + 1][0] if i + 1 < len(data.modes) else data.end_s
        ax.axvspan(
            t,
            t_end,
            color=_MODE_COLOURS[names.index(name) % len(_MODE_COLOURS)],
            alpha=0.5,
            lw=0,
            label=None,
        )


Panel = tuple[str, list[tuple[str, str, Callable[[dict], Any]]]]  # (ylabel, [(label, topic, get)])


def _figure(data: _Data, title: str, panels: list[Panel], out: Path, report: PlotReport) -> None:
    drawn = []
    for ylabel, lines in panels:
        curves = []
        for label, topic, get in lines:
            t, v = data.series(topic, get)
            if len(t):
                curves.append((label, t, v))
        if curves:
            drawn.append((ylabel, curves))
    if not drawn:
        report.skipped[out.stem] = "no data in this recording"
        return
    fig, axes = plt.subplots(
        len(drawn), 1, sharex=True, figsize=(10, 2.4 * len(drawn) + 0.8), squeeze=False
    )
    for ax, (ylabel, curves) in zip(axes[:, 0], drawn, strict=True):
        _shade(ax, data)
        for label, t, v in curves:
            if v.ndim == 1:
                ax.plot(t, v, label=label, lw=1)
            else:
                for j in range(v.shape[1]):
                    ax.plot(t, v[:, j], label=f"{label}{j + 1}", lw=1)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1, 0].set_xlabel("sim time [s]")
    if data.modes:
        axes[0, 0].set_title(
            title + "   modes: " + ", ".join(f"{m}@{t:.1f}s" for t, m in data.modes[:8]), fontsize=9
        )
    else:
        axes[0, 0].set_title(title)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    report.written.append(out)


def _vec(key: str, i: int, scale: float = 1.0) -> Callable[[dict], float]:
    return lambda m: m[key][i] * scale


def _key(key: str, scale: float = 1.0) -> Callable[[dict], float]:
    return lambda m: m[key] * scale


def _truth_euler(i: int) -> Callable[[dict], float]:
    return lambda m: _euler_deg(m["q_wxyz"])[i]


def _q_target_euler(i: int) -> Callable[[dict], float]:
    return lambda m: _euler_deg(m["q"])[i]


TRUTH = "/sim/truth"
D = "/mavlink/decoded/"


def _paper_set(data: _Data, out: Path, report: PlotReport) -> None:
    deg = math.degrees(1.0)
    axes = "xyz"
    _figure(
        data,
        "Angular rates (truth, body FRD)",
        [
            (f"{'pqr'[i]} [deg/s]", [(f"omega_{axes[i]}", TRUTH, _vec("omega_frd_rad_s", i, deg))])
            for i in range(3)
        ],
        out / "paper_angular_rates.png",
        report,
    )
    _figure(
        data,
        "Position (truth, NED)",
        [(f"{'NED'[i]} [m]", [(f"pos_{'ned'[i]}", TRUTH, _vec("pos_ned_m", i))]) for i in range(3)],
        out / "paper_position.png",
        report,
    )
    _figure(
        data,
        "Attitude (truth)",
        [
            (f"{n} [deg]", [(n, TRUTH, _truth_euler(i))])
            for i, n in enumerate(("roll", "pitch", "yaw"))
        ],
        out / "paper_attitude.png",
        report,
    )
    _figure(
        data,
        "Rotor speeds (truth)",
        [("omega [rad/s]", [("motor", TRUTH, lambda m: m["motor_omega_rad_s"])])],
        out / "paper_rotor_speeds.png",
        report,
    )
    _figure(
        data,
        "Forces and moments (truth, body FRD)",
        [
            ("force [N]", [("F", TRUTH, lambda m: m["force_frd_n"][:3])]),
            ("moment [N m]", [("M", TRUTH, lambda m: m["moment_frd_nm"][:3])]),
            ("rotor thrust [N]", [("T", TRUTH, lambda m: m["rotor_thrust_n"])]),
        ],
        out / "paper_forces_moments.png",
        report,
    )


def _review_set(data: _Data, out: Path, report: PlotReport) -> None:
    deg = math.degrees(1.0)
    att, tgt = D + "ATTITUDE", D + "ATTITUDE_TARGET"
    lpos, ptgt = D + "LOCAL_POSITION_NED", D + "POSITION_TARGET_LOCAL_NED"
    _figure(
        data,
        "Attitude vs setpoint",
        [
            (f"{n} [deg]", [(n, att, _key(n, deg)), (f"{n}_sp", tgt, _q_target_euler(i))])
            for i, n in enumerate(("roll", "pitch", "yaw"))
        ],
        out / "review_attitude.png",
        report,
    )
    _figure(
        data,
        "Rates vs setpoint",
        [
            (
                f"{n} [deg/s]",
                [(n, att, _key(n + "speed", deg)), (f"{n}_sp", tgt, _key(f"body_{n}_rate", deg))],
            )
            for n in ("roll", "pitch", "yaw")
        ],
        out / "review_rates.png",
        report,
    )
    _figure(
        data,
        "Altitude and climb vs setpoint",
        [
            (
                "altitude [m]",
                [
                    ("alt", lpos, _key("z", -1.0)),
                    ("alt_sp", ptgt, _key("z", -1.0)),
                    ("alt_truth", TRUTH, _vec("pos_ned_m", 2, -1.0)),
                ],
            ),
            (
                "climb [m/s]",
                [("climb", lpos, _key("vz", -1.0)), ("climb_sp", ptgt, _key("vz", -1.0))],
            ),
        ],
        out / "review_altitude.png",
        report,
    )
    _figure(
        data,
        "Position vs setpoint",
        [(f"{ax} [m]", [(ax, lpos, _key(ax)), (f"{ax}_sp", ptgt, _key(ax))]) for ax in "xy"],
        out / "review_position.png",
        report,
    )
    _figure(
        data,
        "Motor outputs",
        [
            (
                "PWM [us]",
                [
                    (
                        "servo",
                        D + "SERVO_OUTPUT_RAW",
                        lambda m: [m[f"servo{i}_raw"] for i in range(1, 5)],
                    )
                ],
            ),
            ("ESC [rpm]", [("rpm", D + "ESC_STATUS", lambda m: m["rpm"][:4])]),
        ],
        out / "review_motors.png",
        report,
    )
    _figure(
        data,
        "Battery",
        [
            (
                "voltage [V]",
                [
                    ("V", D + "BATTERY_STATUS", lambda m: m["voltages"][0] / 1000.0),
                    ("V_sys", D + "SYS_STATUS", lambda m: m["voltage_battery"] / 1000.0),
                ],
            ),
            ("current [A]", [("I", D + "BATTERY_STATUS", lambda m: m["current_battery"] / 100.0)]),
            ("remaining [%]", [("rem", D + "BATTERY_STATUS", _key("battery_remaining"))]),
        ],
        out / "review_battery.png",
        report,
    )
    _figure(
        data,
        "Vibration",
        [
            (
                "vibration [m/s^2]",
                [(f"vib_{a}", D + "VIBRATION", _key(f"vibration_{a}")) for a in "xyz"],
            ),
            ("clipping", [(f"clip{i}", D + "VIBRATION", _key(f"clipping_{i}")) for i in range(3)]),
        ],
        out / "review_vibration.png",
        report,
    )
    for topic in sorted(t for t in data.by_topic if t.startswith("/fcu/")):
        sample = data.by_topic[topic][0][1]
        panels: list[Panel] = []
        for k, v in sample.items():
            if isinstance(v, bool) or not (
                isinstance(v, int | float)
                or (isinstance(v, list) and v and all(isinstance(x, int | float) for x in v))
            ):
                continue
            panels.append((k, [(k, topic, (lambda key: lambda m: m[key])(k))]))
        name = topic.strip("/").replace("/", "_")
        if panels:
            _figure(data, f"Controller internals {topic}", panels[:8], out / f"{name}.png", report)
        else:
            report.skipped[name] = "no numeric fields"


def plot_recording(rec: Recording, out_dir: Path | str) -> PlotReport:
    """Write every figure the recording has data for into `out_dir`; report what was skipped."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = _Data(rec)
    report = PlotReport()
    _paper_set(data, out, report)
    _review_set(data, out, report)
    return report
