"""The fcu process loop: HIL link in, one control cycle per sensor frame, GCS links served.

This is the only place where the fcu touches sockets and the wall clock. Behaviour runs on sim
time (the last `HIL_SENSOR.time_usec`); the wall clock is used for exactly two things: how long
to wait in `select` and when to retry a lost sim link (and to keep heartbeats going meanwhile,
so a GCS can see the fcu is alive while the sim is away).

Per cycle, the actuator answer goes out first, so the sim (on the other core) integrates the next
step while this process serves the GCS links and the recorder.
"""

from __future__ import annotations

import select
import sys
import time
from collections.abc import Callable

from fcu.link.hil import HilDecoder, actuator_message
from fcu.link.transports import Received, TcpClientLink

SIM_RETRY_S = 0.5
SELECT_TIMEOUT_S = 0.1


class FcuRuntime:
    """Wires the control core to the links. `run()` returns when `should_stop()` is true."""

    def __init__(
        self,
        autopilot,
        hil: TcpClientLink,
        gcs,
        *,
        on_ready: Callable[[], None] | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.autopilot = autopilot
        self.hil = hil
        self.gcs = gcs
        self.decoder = HilDecoder()
        self.sim_time_us = 0
        self._on_ready = on_ready
        self._ready_announced = False
        self._log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self._sim_was_connected = False
        self._next_retry_wall = 0.0
        self.cycles = 0
        self.last_outputs = None
        self.protocols: dict[str, object] = {}

    # -- one pass --------------------------------------------------------------------------
    def _handle_hil(self, rx: Received) -> None:
        frame = self.decoder.feed(rx)
        if frame is None:
            if rx.msg.get_type() == "PARAM_VALUE":
                self.gcs.on_sim_param(rx.msg)
            return
        self.sim_time_us = frame.time_us
        outputs = self.autopilot.step(frame)
        self.hil.send(actuator_message(frame.time_us, outputs.motor_cmd_norm, outputs.armed))
        self.last_outputs = outputs
        self.cycles += 1
        self.gcs.on_cycle(frame)
        if not self._ready_announced:
            self._ready_announced = True
            if self._on_ready is not None:
                self._on_ready()

    def _ensure_sim(self) -> None:
        if self.hil.connected:
            return
        if self._sim_was_connected:
            self._sim_was_connected = False
            self.gcs.sim_link_changed(connected=False)
            self._log(f"fcu: sim link lost ({self.hil.remote[0]}:{self.hil.remote[1]}), retrying")
        now = time.monotonic()
        if now < self._next_retry_wall:
            return
        self._next_retry_wall = now + SIM_RETRY_S
        if self.hil.connect(timeout_s=SIM_RETRY_S):
            self._sim_was_connected = True
            self.decoder = HilDecoder()
            self.gcs.sim_link_changed(connected=True)
            self._log(f"fcu: connected to sim at tcp:{self.hil.remote[0]}:{self.hil.remote[1]}")

    def run_once(self, timeout_s: float = SELECT_TIMEOUT_S) -> None:
        self._ensure_sim()
        socks = self.hil.fileno_list() + self.gcs.sockets()
        if socks:
            try:
                select.select(socks, [], [], timeout_s)
            except (OSError, ValueError):
                pass  # a socket closed under us; the polls below notice
        else:
            time.sleep(timeout_s)
        for rx in self.hil.poll():
            self._handle_hil(rx)
        self.gcs.poll()
        if not self.hil.connected:
            self.gcs.idle_tick(time.monotonic())

    def run(self, should_stop: Callable[[], bool]) -> None:
        while not should_stop():
            self.run_once()
