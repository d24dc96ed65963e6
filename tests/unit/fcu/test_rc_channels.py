"""RC_CHANNELS reports the sticks with ArduPilot's PWM senses: an override reads back as sent."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.unit.fcu.test_link_gcs import Fcu

_M = mavlink2
IGNORE = 65535


def test_rc_channels_echoes_an_override_with_pitch_high_pwm_nose_up(tmp_path):
    fcu = Fcu(tmp_path)
    try:
        fcu.run_s(1.0)
        # channel 2 at 1800: stick back, nose up (ArduCopter RC2 not reversed)
        fcu.send(_M.MAVLink_rc_channels_override_message(1, 1, 1400, 1800, 1500, 1600,
                                                         *[IGNORE] * 4, *[0] * 10))  # fmt: skip
        fcu.cycles(2)
        assert fcu.ap.ctx.pilot.pitch > 0.5  # the core read it as nose up
        fcu.clear()
        req = _M.MAV_CMD_REQUEST_MESSAGE
        assert fcu.command(req, _M.MAVLINK_MSG_ID_RC_CHANNELS) == _M.MAV_RESULT_ACCEPTED
        fcu.cycles(2)
        (rc,) = fcu.of_type("RC_CHANNELS")[-1:]
        sent = (1400, 1800, 1500, 1600)
        got = (rc.chan1_raw, rc.chan2_raw, rc.chan3_raw, rc.chan4_raw)
        # the sticks after the core's dead band, not the raw PWM: within 25 us, same sense
        assert all(abs(g - s) <= 25 for g, s in zip(got, sent, strict=True)), got
        assert rc.chan2_raw > 1750 and rc.chan1_raw < 1500 and rc.chan4_raw > 1500
    finally:
        fcu.close()
