"""The fcu process loop: HIL link in, one control cycle per sensor frame, GCS links served.

This is the only place where the fcu touches sockets and the wall clock. Behaviour runs on sim
time (the last `HIL_SENSOR.time_usec`); the wall clock is used for exactly two things: how long
to wait in `select` and when to retry a lost sim link (and to keep heartbeats going meanwhile,
so a GCS can see the fcu is alive while the sim is away).

Per cycle, the actuator answer goes out first, so the sim (on the other core) integrates the next
step while this process serves the GCS links and the recorder. `output_filters` may replace
the core's motor answer before it goes out (the DO_MOTOR_TEST override while disarmed).

Reboot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN): `request_reboot()` only sets a flag, so the COMMAND_ACK
goes out first; at the end of that pass `rebooter` builds a fresh core, parameter store (reloaded
from the file) and protocol set over the same links and sim connection, and `install()` swaps
them in. Sim time runs on: the new core starts on the next sensor frame.
"""

from __future__ import annotations

import select
import sys
import time
from collections.abc import Callable

from fcu.core.status import MotorOutputs
from fcu.link.hil import HilDecoder, actuator_message
from fcu.link.transports import Received, TcpClientLink

OutputFilter = Callable[[int, MotorOutputs], MotorOutputs]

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
        self.output_filters: list[OutputFilter] = []
        self.rebooter: Callable[[], None] | None = None
        self.reboots = 0
        self._reboot_requested = False
        self._sim_reconnected = False

    # -- reboot ----------------------------------------------------------------------------
    def request_reboot(self) -> bool:
        """Ask for a reboot after this pass (False if this runtime cannot reboot)."""
        if self.rebooter is None:
            return False
        self._reboot_requested = True
        return True

    def install(self, autopilot, gcs, protocols: dict[str, object], output_filters) -> None:
        """Swap in a (re)built core, GCS endpoint and protocols; tell them the sim link state."""
        self.autopilot = autopilot
        self.gcs = gcs
        self.protocols = protocols
        self.output_filters = list(output_filters)
        self.last_outputs = None
        if self.hil.connected:
            gcs.sim_link_changed(connected=True)

    def _reboot(self) -> None:
        self._reboot_requested = False
        assert self.rebooter is not None
        self.rebooter()
        self.reboots += 1
        self._log(f"fcu: rebooted (core and parameters reloaded), reboot #{self.reboots}")

    # -- one pass --------------------------------------------------------------------------
    def _handle_hil(self, rx: Received) -> None:
        frame = self.decoder.feed(rx)
        if frame is None:
            if rx.msg.get_type() == "PARAM_VALUE":
                self.gcs.on_sim_param(rx.msg)
            return
        self.run_cycle(frame)

    def run_cycle(self, frame) -> None:
        """One control cycle on a decoded sensor frame: step, answer the sim, serve the hooks."""
        if self._sim_reconnected:
            self._sim_reconnected = False
            if frame.time_us < self.sim_time_us and self.rebooter is not None:
                # A new sim process started its clock again: the old core's state (and its
                # monotonic clock) belong to the old world. Start a fresh core, as a reboot.
                self._log("fcu: sim time went back (sim restarted): rebooting the core")
                self._reboot()
        self.sim_time_us = frame.time_us
        outputs = self.autopilot.step(frame)
        for output_filter in self.output_filters:
            outputs = output_filter(frame.time_us, outputs)
        self.hil.send(actuator_message(frame.time_us, outputs.motor_cmd_norm, outputs.armed))
        self.last_outputs = outputs
        self.cycles += 1
        self.gcs.on_cycle(frame)
        if not self._ready_announced:
            self._ready_announced = True
            if self._on_ready is not None:
                self._on_ready()

    def service_links(self) -> None:
        """Handle what the GCS links received; reboot afterwards if a command asked for it."""
        self.gcs.poll()
        if self._reboot_requested:
            self._reboot()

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
            self._sim_reconnected = self.cycles > 0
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
        self.service_links()
        if not self.hil.connected:
            self.gcs.idle_tick(time.monotonic())

    def run(self, should_stop: Callable[[], bool]) -> None:
        while not should_stop():
            self.run_once()
