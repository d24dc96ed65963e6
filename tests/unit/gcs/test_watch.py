"""TelemetryView: pymavlink messages in, the plain-text snapshot `gcs watch --once` prints out."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.watch import TelemetryView

_M = mavlink2


def wire(msg, sysid: int = 1, compid: int = 1):
    """`msg` as a receiver sees it: packed by pymavlink as (sysid, compid), then parsed back."""
    mav = _M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return _M.MAVLink(None).decode(bytearray(msg.pack(mav)))


ENC = _M.MAVLink(None)
ARMED = _M.MAV_MODE_FLAG_SAFETY_ARMED | _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def heartbeat(custom_mode: int = 4, base_mode: int = ARMED, sysid: int = 1):
    return wire(
        ENC.heartbeat_encode(
            _M.MAV_TYPE_QUADROTOR, _M.MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode, custom_mode,
            _M.MAV_STATE_ACTIVE,
        ),
        sysid,
    )  # fmt: skip


def statustext(text: str, severity: int = 6, chunk_id: int = 0, seq: int = 0):
    return wire(ENC.statustext_encode(severity, text.encode(), chunk_id, seq))


def full_view() -> TelemetryView:
    view = TelemetryView()
    view.update(heartbeat())
    view.update(wire(ENC.sys_status_encode(0, 0, _M.MAV_SYS_STATUS_PREARM_CHECK, 0, 12345, 1530,
                                           87, 0, 0, 0, 0, 0, 0)))  # fmt: skip
    view.update(wire(ENC.gps_raw_int_encode(0, 3, 473977419, 85455938, 500000, 121, 0xFFFF, 0,
                                            0, 11)))  # fmt: skip
    view.update(wire(ENC.global_position_int_encode(
        12_500, 473977419, 85455938, 498_250, 10_250, 150, -220, 35, 27_000,
    )))  # fmt: skip
    view.update(wire(ENC.attitude_encode(12_400, math.radians(5.0), math.radians(-2.5),
                                         math.radians(-90.0), 0, 0, 0)))  # fmt: skip
    return view


def lines_of(view: TelemetryView) -> dict[str, str]:
    out = {}
    for line in view.render_text().splitlines():
        if line.startswith("messages:"):
            break
        label, _, value = line.partition("  ")
        out[label.strip()] = value.strip()
    return out


def test_before_any_heartbeat_the_view_says_it_is_waiting():
    assert TelemetryView().render_text() == "vehicle  waiting for HEARTBEAT"


def test_snapshot_shows_mode_armed_battery_gps_position_attitude():
    rows = lines_of(full_view())
    assert rows["vehicle"] == "sysid 1  t=12.5 s"  # newest time_boot_ms wins (GPI 12.5 s)
    assert rows["mode"] == "GUIDED  ARMED  ACTIVE"
    assert rows["battery"] == "12.35 V  15.3 A  87 %"
    assert rows["pre-arm"] == "ok"
    assert rows["GPS"] == "3D  11 sats  hdop 1.21"
    assert rows["position"] == "47.3977419 8.5455938  alt 10.25 m rel, 498.2 m AMSL"
    assert rows["velocity"] == "N +1.50  E -2.20  D +0.35 m/s  hdg 270 deg"
    assert rows["attitude"] == "roll +5.0  pitch -2.5  yaw 270.0 deg"


def test_disarmed_unknown_mode_and_unknown_battery_values_show_as_such():
    view = TelemetryView()
    view.update(heartbeat(custom_mode=99, base_mode=_M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED))
    view.update(wire(ENC.sys_status_encode(0, 0, 0, 0, 0xFFFF, -1, -1, 0, 0, 0, 0, 0, 0)))
    rows = lines_of(view)
    assert rows["mode"] == "MODE99  disarmed  ACTIVE"
    assert rows["battery"] == "-  -  -"
    assert rows["pre-arm"] == "failing"


def test_battery_status_alone_with_unknown_remaining_shows_a_dash():
    view = TelemetryView()
    view.update(heartbeat())
    view.update(wire(ENC.battery_status_encode(0, 0, 0, 0, [0xFFFF] * 10, -1, -1, -1, -1)))
    assert lines_of(view)["battery"] == "-"


def test_messages_from_other_systems_and_ground_stations_are_ignored():
    view = TelemetryView(sysid=1)
    view.update(heartbeat(custom_mode=6, sysid=2))
    view.update(
        wire(ENC.heartbeat_encode(_M.MAV_TYPE_GCS, _M.MAV_AUTOPILOT_INVALID, 0, 0, 0), 1, 190)
    )
    assert not view.has("HEARTBEAT")
    view.update(heartbeat(custom_mode=5))
    assert lines_of(view)["mode"].startswith("LOITER")
    assert view.counts == {"HEARTBEAT": 1}


def test_statustext_log_keeps_the_newest_eight_in_arrival_order_with_severity_and_time():
    view = full_view()
    for i in range(10):
        view.update(statustext(f"note {i}", severity=4 if i == 9 else 6))
    text = view.render_text()
    log = text.split("messages:\n", 1)[1].splitlines()
    assert [line.split()[-1] for line in log] == [str(i) for i in range(2, 10)]
    assert log[0] == "  [INFO]      12.5 s  note 2"
    assert log[-1] == "  [WARN]      12.5 s  note 9"


def test_long_statustext_chunks_show_as_one_message():
    view = TelemetryView()
    view.update(statustext("B" * 50, chunk_id=3, seq=0))
    view.update(statustext("end", chunk_id=3, seq=1))
    view.update(statustext("next"))
    assert [t for _, _, t in view.texts] == ["B" * 50 + "end", "next"]
