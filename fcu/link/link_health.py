"""Link health counters to the GCS: bad frames and refused commands, as NAMED_VALUE_INT at 1 Hz.

Choice (documented for users): once a link has seen any bad input, it gets, every second of sim
time, NAMED_VALUE_INT "rx_bad" (frames that link's parser rejected: bad CRC, garbage bytes,
bad length) and "cmd_bad" (commands DENIED because a parameter was NaN where a number is needed
or ±inf anywhere, counted over all links). Nothing is sent while both are zero, so a clean link
looks exactly like ArduCopter's. The counters are also in `LinkCounters` / `CommandProtocol`
for tests and the log.

With MAVLink 2 signing on (`fcu.link.signing`), a link that has refused frames also gets, at the
same rate, "sig_unsign" (unsigned frames), "sig_badsig" (wrong key or altered) and "sig_replay"
(a timestamp already seen, or a new stream over a minute old): frames that never reached a
handler. They go out signed, so only the key holder's ground station can trust them.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.sensors import SensorFrame
from fcu.link.commands import CommandProtocol
from fcu.link.gcs import GcsEndpoint

REPORT_PERIOD_US = 1_000_000


class LinkHealthReporter:
    """Sends the per-link bad-input counters while any is non-zero."""

    def __init__(self, gcs: GcsEndpoint, commands: CommandProtocol) -> None:
        self.gcs = gcs
        self.commands = commands
        self._next_us = 0
        gcs.on_due(self._on_cycle)

    def _on_cycle(self, frame: SensorFrame) -> int:
        t = frame.time_us
        if t < self._next_us:
            return self._next_us
        self._next_us = t + REPORT_PERIOD_US
        time_boot_ms = (t // 1000) & 0xFFFFFFFF
        cmd_bad = min(self.commands.nonfinite_refused, 2**31 - 1)
        for link in self.gcs.links:
            c = link.counters
            rx_bad = min(c.rx_bad, 2**31 - 1)
            if rx_bad != 0 or cmd_bad != 0:
                link.send(mavlink2.MAVLink_named_value_int_message(time_boot_ms, b"rx_bad", rx_bad))
                link.send(
                    mavlink2.MAVLink_named_value_int_message(time_boot_ms, b"cmd_bad", cmd_bad)
                )
            if c.rx_signing_refused != 0:
                for name, value in (
                    (b"sig_unsign", c.rx_unsigned),
                    (b"sig_badsig", c.rx_bad_signature),
                    (b"sig_replay", c.rx_replay),
                ):
                    value = min(value, 2**31 - 1)
                    link.send(mavlink2.MAVLink_named_value_int_message(time_boot_ms, name, value))
        return self._next_us
