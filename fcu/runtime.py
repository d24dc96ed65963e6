"""The fcu process loop: HIL link in, one control cycle per sensor frame, GCS links served.

This is the only place where the fcu touches sockets and the wall clock. Behaviour runs on sim
time (the last `HIL_SENSOR.time_usec`); the wall clock is used for exactly two things: how long
to wait in `select` and when to retry a lost sim link (and to keep heartbeats going meanwhile,
so a GCS can see the fcu is alive while the sim is away).

Per cycle, the actuator answer goes out first, so the sim (on the other core) integrates the next
step while this process serves the GCS links and the recorder. `output_filters` may replace
the core's motor answer before it goes out (the DO_MOTOR_TEST override while disarmed).

Lockstep fast path: while sensor frames keep coming, the loop blocks on the sim socket alone (one
`recv_into` with a receive timeout: `HilClientLink.receive`; the sensor frame is decoded from the
buffer straight into a `SensorFrame`: `HilClientLink.await_frame`), runs the cycles of one GCS
poll period in one tight loop (`_lockstep_pass`) and looks at the GCS sockets once per
`GCS_POLL_PERIOD_US` of *sim* time (a zero-timeout `poll` on a poll object registered once,
then the links' polls if any is readable): on a 10 ms sim-time grid, so when a command takes
effect depends on wall timing no more than before (it did already: on whichever cycle the loop
happened to look), and a fast sim does not pay a dozen syscalls per step. When no sensor
frame comes within `HIL_WAIT_S` of wall time (the sim is held at SIM_STOP_AT, paced slowly,
or gone) the loop falls back to one `select` over every socket, so the GCS links are served at
once, as they are while the sim is away.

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
from fcu.link.hil import HilDecoder
from fcu.link.hil_transport import HilClientLink
from fcu.link.transports import Received

OutputFilter = Callable[[int, MotorOutputs], MotorOutputs]

SIM_RETRY_S = 0.5
SELECT_TIMEOUT_S = 0.1
#: GCS sockets are looked at on this sim-time grid while lockstep frames keep coming.
GCS_POLL_PERIOD_US = 10_000
#: Wall time to wait for the next sensor frame before serving every socket with one select.
HIL_WAIT_S = 0.02
#: Most cycles one lockstep pass runs before the loop looks at `should_stop` again (a poll
#: period holds 4 at 400 Hz; the bound matters only if sim time stalls or jumps).
MAX_PASS_CYCLES = 64


class FcuRuntime:
    """Wires the control core to the links. `run()` returns when `should_stop()` is true."""

    def __init__(
        self,
        autopilot,
        hil: HilClientLink,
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
        self._next_gcs_poll_us = 0
        self._sim_streaming = False  # sensor frames keep coming: take the lockstep fast path
        self._gcs_poller = None  # a select.poll() with the GCS sockets registered (lockstep)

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
        self._gcs_poller = None
        if self.hil.connected:
            gcs.sim_link_changed(connected=True)

    def _reboot(self) -> None:
        self._reboot_requested = False
        assert self.rebooter is not None
        self.rebooter()
        self.reboots += 1
        self._log(f"fcu: rebooted (core and parameters reloaded), reboot #{self.reboots}")

    # -- one pass --------------------------------------------------------------------------
    def _on_sim_message(self, rx: Received) -> None:
        """A message from the sim that is not sensor data (the decoder counted it)."""
        if rx.msg.get_type() == "PARAM_VALUE":
            self.gcs.on_sim_param(rx.msg)

    def _run_received(self) -> bool:
        """Run a cycle on every sensor frame the HIL link has buffered. True if any came."""
        hil, on_other = self.hil, self._on_sim_message
        frame = hil.next_frame(self.decoder, on_other)
        if frame is None:
            return False
        while frame is not None:
            self.run_cycle(frame)
            frame = hil.next_frame(self.decoder, on_other)
        return True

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
        self.hil.send_actuator(frame.time_us, outputs.motor_cmd_norm, outputs.armed)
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
        self._gcs_poller = None  # the socket set may have changed
        if self._reboot_requested:
            self._reboot()

    def _ensure_sim(self) -> None:
        if self.hil.connected:
            return
        if self._sim_was_connected:
            self._sim_was_connected = False
            self.gcs.sim_link_changed(connected=False)
            self._log(f"fcu: sim link lost ({self.hil.describe()}), retrying")
        now = time.monotonic()
        if now < self._next_retry_wall:
            return
        self._next_retry_wall = now + SIM_RETRY_S
        if self.hil.connect(timeout_s=SIM_RETRY_S):
            self._sim_was_connected = True
            self._sim_reconnected = self.cycles > 0
            self.decoder = HilDecoder()
            self.gcs.sim_link_changed(connected=True)
            self._log(f"fcu: connected to sim at {self.hil.describe()}")

    def _lockstep_pass(self) -> bool:
        """Run cycles on the sim's frames, waiting on the sim socket alone, up to the next GCS
        poll on the sim-time grid (then poll). False if no frame came in time.

        The steady cycle (`run_cycle` without its once-only checks) is spelled out in the loop,
        with the parts bound once per pass: a pass runs a GCS poll period of cycles (at most
        `MAX_PASS_CYCLES`; sim time going back, a restarted sim, polls at once), and nothing
        inside one swaps the core, the links or the filters (a reboot happens after the poll;
        a reconnect only in `_ensure_sim`).
        """
        hil = self.hil
        await_frame, send_actuator = hil.await_frame, hil.send_actuator
        decoder, on_other = self.decoder, self._on_sim_message
        next_poll_us = self._next_gcs_poll_us
        frame = await_frame(decoder, on_other)
        if frame is None:
            return False  # nothing within HIL_WAIT_S, a closed link, a partial frame, ...
        if self._sim_reconnected or not self._ready_announced:
            self.run_cycle(frame)  # with the once-only checks (and perhaps a reboot)
            frame = None
        step, on_cycle, filters = self.autopilot.step, self.gcs.on_cycle, self.output_filters
        poll_from_us = next_poll_us - GCS_POLL_PERIOD_US  # sim time before this: it went back
        for _ in range(MAX_PASS_CYCLES):
            if frame is not None:
                t = frame.time_us
                self.sim_time_us = t
                outputs = step(frame)
                for output_filter in filters:
                    outputs = output_filter(t, outputs)
                send_actuator(t, outputs.motor_cmd_norm, outputs.armed)
                self.last_outputs = outputs
                self.cycles += 1
                on_cycle(frame)
            t = self.sim_time_us
            if t >= next_poll_us or t < poll_from_us or self._reboot_requested:
                break
            frame = await_frame(decoder, on_other)
            if frame is None:
                break  # no frame in time, a closed link, ...: the next pass finds out
        t = self.sim_time_us
        if t >= next_poll_us or t < poll_from_us or self._reboot_requested:
            self._next_gcs_poll_us = (t // GCS_POLL_PERIOD_US + 1) * GCS_POLL_PERIOD_US
            self._poll_gcs()
            if self._reboot_requested:
                self._reboot()
        return True

    def _poll_gcs(self) -> None:
        """Handle what the GCS sockets hold, if any is readable: one zero-timeout `poll` on a
        poll object registered once. The GCS socket set changes only inside `gcs.poll()` (a
        TCP client accepted or gone) or when a send finds a client gone (its closed socket
        shows as POLLNVAL, which leads to `gcs.poll()`): registered again after each."""
        poller = self._gcs_poller
        if poller is None:
            poller = self._gcs_poller = select.poll()
            for sock in self.gcs.sockets():
                try:
                    poller.register(sock, select.POLLIN)
                except (OSError, ValueError):
                    continue  # closed under us; the next poll of the links notices
        try:
            ready = poller.poll(0)
        except (OSError, ValueError):
            ready = True
        if ready:
            self.gcs.poll()
            self._gcs_poller = None

    def run_once(self, timeout_s: float = SELECT_TIMEOUT_S) -> None:
        self._ensure_sim()
        if self._sim_streaming:
            if self.hil.connected and self._lockstep_pass():
                return
            self._sim_streaming = False
        socks = self.hil.fileno_list() + self.gcs.sockets()
        if socks:
            try:
                select.select(socks, [], [], timeout_s)
            except (OSError, ValueError):
                pass  # a socket closed under us; the polls below notice
        else:
            time.sleep(timeout_s)
        self.hil.receive(wait=False)
        if self._run_received():
            self._sim_streaming = True
        self.service_links()
        if not self.hil.connected:
            self.gcs.idle_tick(time.monotonic())

    def run(self, should_stop: Callable[[], bool]) -> None:
        while not should_stop():
            self.run_once()
