"""TIMESYNC replies: a GCS (MAVSDK, MAVROS) estimates its clock offset to the vehicle.

A request has tc1 == 0; the answer carries tc1 = our clock in ns and ts1 echoed, sent to the
asker only (ArduPilot GCS_MAVLINK::handle_timesync). Our clock is sim time — the fcu's only
clock — so an offset estimated against it is an offset to sim time. Frames with tc1 != 0 are
answers to someone else's request and are ignored.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.link.gcs import GcsEndpoint, Request


class TimesyncProtocol:
    """Answers TIMESYNC requests with the sim time in nanoseconds."""

    def __init__(self, gcs: GcsEndpoint, now_us: Callable[[], int]) -> None:
        self.gcs = gcs
        self._now_us = now_us
        self.answered = 0
        gcs.on("TIMESYNC", self._on_timesync)

    def _on_timesync(self, req: Request) -> None:
        m = req.msg
        if m.tc1 != 0:
            return
        tc1_ns = int(self._now_us()) * 1000
        self.answered += 1
        self.gcs.reply(req, mavlink2.MAVLink_timesync_message(tc1_ns, int(m.ts1)))
