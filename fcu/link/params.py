"""MAVLink parameter protocol on the GCS links: list, read, set — ArduCopter 4.5 behaviour.

PARAM_REQUEST_LIST is answered *paced*: the request queues the whole list for the asking link and
peer only, and the per-cycle hook sends `per_cycle` PARAM_VALUEs each control cycle (8 at 400
cycles/s: ~170 parameters in ~22 cycles, 55 ms of sim time at --speed 1), so a download never
floods a UDP socket and never stalls the control loop. While the sim is away (no cycles) the idle
hook sends `idle_per_tick` per tick instead. param_count and param_index are fixed for a list:
the fcu's own parameters in `param_defs` order, then the simulator's SIM_* parameters.

Values go out with the parameter's MAV_PARAM_TYPE; integer types are C-cast encoded
(ArduPilot's PARAM_ENCODE_C_CAST: the float *value* equals the integer, not its bytes — so INT32
values beyond 2**24 lose precision on the wire, exactly as on ArduPilot).

Errors, chosen and documented:
- PARAM_REQUEST_READ of an unknown name or index: ArduPilot 4.5 sends nothing. We send nothing a
  4.5-era GCS would see either, but since pymavlink's dialect has PARAM_ERROR (id 345) we answer
  the asker with PARAM_ERROR(MAV_PARAM_ERROR_DOES_NOT_EXIST); GCSs that do not know it drop it.
- PARAM_SET refused by the store (out of range, not an integer, NaN): not applied; the asker's GCS
  gets, on all links, PARAM_VALUE with the *unchanged* value (as ArduPilot does) plus a STATUSTEXT
  naming the reason, and the asker gets PARAM_ERROR(VALUE_OUT_OF_RANGE).
- PARAM_SET of an unknown name: STATUSTEXT + PARAM_ERROR(DOES_NOT_EXIST); no PARAM_VALUE (there is
  no value to report).

SIM_* parameters belong to the simulator. When the HIL link comes up the fcu asks the sim for its
list (PARAM_REQUEST_LIST through `sim_forward`) and caches the PARAM_VALUEs it gets back; once the
cache is complete (the sim's param_count reached) they are part of the fcu's list. A PARAM_SET
for a SIM_* name is forwarded to the sim and the sim's PARAM_VALUE answer is relayed to every GCS
link with the fcu's count and index. A read of a SIM_* name is answered from the cache. The cache is
dropped when the sim link goes down (sim absent: the list has only the fcu's own parameters).

Changes made inside the fcu (e.g. MOT_THST_HOVER learnt at disarm) are broadcast too, as
ArduPilot does, so every GCS's copy stays current.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.param_defs import ParamType
from fcu.core.params import ParamError, ParameterStore, ParamSaveError
from fcu.core.sensors import SensorFrame
from fcu.link.gcs import GcsEndpoint, Request
from fcu.link.heartbeat import statustext_messages
from fcu.link.transports import Link, Peer

_M = mavlink2
PARAMS_PER_CYCLE = 8
PARAMS_PER_IDLE_TICK = 64
PARAM_ID_LEN = 16
SIM_PREFIX = "SIM_"
REAL32 = _M.MAV_PARAM_TYPE_REAL32

SimForward = Callable[[mavlink2.MAVLink_message], None]


def decode_param_id(raw: object) -> str:
    """Parameter name from a PARAM_* `param_id` (str or bytes, NUL-padded or not, <= 16 chars)."""
    if isinstance(raw, bytes | bytearray):
        text = bytes(raw).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    elif isinstance(raw, str):
        text = raw.split("\x00", 1)[0]
    else:
        return ""
    return text[:PARAM_ID_LEN].strip()


def encode_param_id(name: str) -> bytes:
    """16-byte NUL-padded ASCII name as MAVLink carries it (exactly 16 chars: no terminator)."""
    data = name.encode("ascii", errors="replace")[:PARAM_ID_LEN]
    return data.ljust(PARAM_ID_LEN, b"\x00")


def _float32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def wire_value(value: float, param_type: int) -> float:
    """The float PARAM_VALUE carries: C-cast for integer types (the integer as a float)."""
    if param_type == REAL32:
        return float(value)
    return float(int(value))


def from_wire(param_type: ParamType, value: float, lo: float, hi: float) -> float:
    """A PARAM_SET value back to the store's domain.

    Integer limits that float32 cannot represent (INT32 max 2**31-1 arrives as 2**31) are mapped
    back to the limit, so a GCS writing back the value it read is not refused.
    """
    if param_type is ParamType.FLOAT or not math.isfinite(value):
        return value
    for limit in (lo, hi):
        if value != limit and _float32(value) == _float32(limit):
            return limit
    return value


def param_value_message(
    name: str, value: float, param_type: int, count: int, index: int
) -> mavlink2.MAVLink_param_value_message:
    return _M.MAVLink_param_value_message(
        encode_param_id(name), wire_value(value, param_type), param_type, count, index
    )


@dataclass(slots=True)
class _SimParam:
    value: float
    param_type: int
    sim_index: int


@dataclass(slots=True)
class _ListJob:
    """One paced PARAM_REQUEST_LIST answer: what is left to send to whom."""

    link: Link
    peer: Peer
    names: list[str]
    count: int
    sim_generation: int
    pos: int = 0


class ParamProtocol:
    """PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET over the GCS links, SIM_* merged."""

    def __init__(
        self,
        gcs: GcsEndpoint,
        store: ParameterStore,
        sim_forward: SimForward | None = None,
        *,
        per_cycle: int = PARAMS_PER_CYCLE,
        idle_per_tick: int = PARAMS_PER_IDLE_TICK,
    ) -> None:
        if per_cycle < 1 or idle_per_tick < 1:
            raise ValueError("per_cycle and idle_per_tick must be >= 1")
        self.gcs = gcs
        self.store = store
        self.sim_forward = sim_forward
        self.per_cycle = per_cycle
        self.idle_per_tick = idle_per_tick
        self._own_names: list[str] = list(store)
        self._jobs: dict[tuple[int, Peer], _ListJob] = {}
        self._sim: dict[str, _SimParam] = {}
        self._sim_count = 0  # the sim's param_count, 0 = unknown
        self._sim_generation = 0  # bumped when the cache is dropped
        self._sim_connected = False
        self._sim_pending_sets: set[str] = set()
        self._in_set: str | None = None
        self._echoed = False
        # counters for tests and the report
        self.sent_values = 0
        self.refused_sets = 0
        self.unknown_requests = 0
        gcs.on("PARAM_REQUEST_LIST", self._on_request_list)
        gcs.on("PARAM_REQUEST_READ", self._on_request_read)
        gcs.on("PARAM_SET", self._on_set)
        self._wake = gcs.on_due(self._on_cycle)
        gcs.on_idle(self._on_idle)
        gcs.on_sim_link(self._on_sim_link)
        gcs.on_sim_param_value(self._on_sim_param_value)
        store.subscribe(self._on_store_change)

    # -- the merged table ------------------------------------------------------------------------
    @property
    def own_count(self) -> int:
        return len(self._own_names)

    @property
    def sim_ready(self) -> bool:
        """True when the sim's whole list is cached (then SIM_* are part of our list)."""
        return self._sim_count > 0 and len(self._sim) >= self._sim_count

    @property
    def param_count(self) -> int:
        return self.own_count + (self._sim_count if self.sim_ready else 0)

    def names(self) -> list[str]:
        """Every name in param_index order (own, then SIM_* when the cache is complete)."""
        return self._own_names + (self._sim_names() if self.sim_ready else [])

    def _sim_names(self) -> list[str]:
        return [n for n, _ in sorted(self._sim.items(), key=lambda kv: kv[1].sim_index)]

    def _message_for(self, name: str) -> mavlink2.MAVLink_message | None:
        """PARAM_VALUE of `name` with the current count and its index, None if unknown."""
        count = self.param_count
        if name in self.store:
            d = self.store.definition(name)
            return param_value_message(
                name, self.store.get(name), int(d.type), count, self.store.index_of(name)
            )
        sp = self._sim.get(name)
        if sp is None:
            return None
        sim_count = self.own_count + self._sim_count  # also while the cache is still filling
        return param_value_message(
            name, sp.value, sp.param_type, sim_count, self.own_count + sp.sim_index
        )

    def _name_at(self, index: int) -> str | None:
        if 0 <= index < self.own_count:
            return self._own_names[index]
        if self.sim_ready:
            sim_index = index - self.own_count
            for name, sp in self._sim.items():
                if sp.sim_index == sim_index:
                    return name
        return None

    # -- sending helpers -------------------------------------------------------------------------
    def _send_text(self, severity: int, text: str) -> None:
        for msg in statustext_messages(severity, text):
            self.gcs.broadcast(msg)

    def _param_error(self, req: Request, name: str, index: int, error: int) -> None:
        self.gcs.reply(
            req,
            _M.MAVLink_param_error_message(
                req.src_system, req.src_component, encode_param_id(name), index, error
            ),
        )

    def _broadcast_value(self, name: str) -> None:
        msg = self._message_for(name)
        if msg is not None:
            self.sent_values += 1
            self.gcs.broadcast(msg)

    # -- PARAM_REQUEST_LIST ----------------------------------------------------------------------
    def _on_request_list(self, req: Request) -> None:
        names = self.names()
        self._jobs[(id(req.link), req.peer)] = _ListJob(
            req.link, req.peer, names, len(names), self._sim_generation
        )
        self._wake(0)  # the list goes out from the next cycle on

    def pending_list_values(self) -> int:
        """PARAM_VALUEs still queued for list requests (all askers)."""
        return sum(len(job.names) - job.pos for job in self._jobs.values())

    def _pump(self, budget: int) -> None:
        """Send up to `budget` queued list entries, shared round-robin between askers."""
        while budget > 0 and self._jobs:
            for key, job in list(self._jobs.items()):
                if budget <= 0:
                    break
                if job.pos >= len(job.names):
                    del self._jobs[key]
                    continue
                name = job.names[job.pos]
                index = job.pos
                job.pos += 1
                msg = self._list_message(job, name, index)
                if msg is not None:
                    job.link.send(msg, job.peer)
                    self.sent_values += 1
                    budget -= 1
                if job.pos >= len(job.names):
                    del self._jobs[key]

    def _list_message(
        self, job: _ListJob, name: str, index: int
    ) -> mavlink2.MAVLink_message | None:
        if name in self.store:
            d = self.store.definition(name)
            return param_value_message(name, self.store.get(name), int(d.type), job.count, index)
        sp = self._sim.get(name)
        if sp is None or job.sim_generation != self._sim_generation:
            return None  # the sim went away mid-list: its entries are skipped
        return param_value_message(name, sp.value, sp.param_type, job.count, index)

    def _on_cycle(self, frame: SensorFrame) -> int | None:
        """Pump the queued lists; due again next cycle while any is left (None: none)."""
        if self._jobs:
            self._pump(self.per_cycle)
        return frame.time_us + 1 if self._jobs else None

    def _on_idle(self, wall_s: float) -> None:
        if self._jobs:
            self._pump(self.idle_per_tick)

    # -- PARAM_REQUEST_READ ----------------------------------------------------------------------
    def _on_request_read(self, req: Request) -> None:
        m = req.msg
        index = int(m.param_index)
        name = self._name_at(index) if index >= 0 else decode_param_id(m.param_id)
        msg = self._message_for(name) if name else None
        if msg is None:
            self.unknown_requests += 1
            self._param_error(
                req, "" if index >= 0 else (name or ""), index, _M.MAV_PARAM_ERROR_DOES_NOT_EXIST
            )
            return
        self.sent_values += 1
        self.gcs.reply(req, msg)

    # -- PARAM_SET -------------------------------------------------------------------------------
    def _on_set(self, req: Request) -> None:
        m = req.msg
        name = decode_param_id(m.param_id)
        value = float(m.param_value)
        if name in self.store:
            self._set_own(req, name, value)
        elif self._is_sim_name(name):
            self._set_sim(name, value, req)
        else:
            self.unknown_requests += 1
            self._send_text(_M.MAV_SEVERITY_WARNING, f"Param set refused: unknown {name}")
            self._param_error(req, name, -1, _M.MAV_PARAM_ERROR_DOES_NOT_EXIST)

    def _set_own(self, req: Request, name: str, value: float) -> None:
        d = self.store.definition(name)
        self._in_set, self._echoed = name, False
        try:
            self.store.set(name, from_wire(d.type, value, d.min, d.max))
        except ParamSaveError as exc:  # applied, echoed by the callback, but not persisted
            self._send_text(_M.MAV_SEVERITY_CRITICAL, f"Param {name} not saved: {exc}")
            return
        except ParamError as exc:
            self.refused_sets += 1
            self._broadcast_value(name)  # the unchanged value, as ArduPilot answers
            self._send_text(_M.MAV_SEVERITY_WARNING, f"Param set refused: {exc}")
            self._param_error(req, name, -1, _M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
            return
        finally:
            self._in_set = None
        if not self._echoed:  # same value as before: the store did not notify, echo anyway
            self._broadcast_value(name)

    def _on_store_change(self, name: str, value: float) -> None:
        if name == self._in_set:
            self._echoed = True
        self._broadcast_value(name)

    def _is_sim_name(self, name: str) -> bool:
        """A name the sim owns: cached, or SIM_* while the sim's list is not (yet) complete."""
        if name in self._sim:
            return True
        return name.startswith(SIM_PREFIX) and not self.sim_ready

    def _set_sim(self, name: str, value: float, req: Request) -> None:
        if self.sim_forward is None or not self._sim_connected:
            self._send_text(_M.MAV_SEVERITY_WARNING, f"Param set refused: {name}: no sim")
            self._param_error(req, name, -1, _M.MAV_PARAM_ERROR_COMPONENT_NOT_FOUND)
            return
        self._sim_pending_sets.add(name)
        self.sim_forward(_M.MAVLink_param_set_message(0, 0, encode_param_id(name), value, REAL32))

    # -- the sim's parameters --------------------------------------------------------------------
    def _on_sim_link(self, connected: bool) -> None:
        self._sim.clear()
        self._sim_count = 0
        self._sim_generation += 1
        self._sim_pending_sets.clear()
        self._sim_connected = connected
        if connected and self.sim_forward is not None:
            self.sim_forward(_M.MAVLink_param_request_list_message(0, 0))

    def _on_sim_param_value(self, msg: mavlink2.MAVLink_message) -> None:
        name = decode_param_id(getattr(msg, "param_id", ""))
        value = float(getattr(msg, "param_value", math.nan))
        index = int(getattr(msg, "param_index", -1))
        count = int(getattr(msg, "param_count", 0))
        if not name or name in self.store or not math.isfinite(value) or not 0 <= index < count:
            return  # never let the sim shadow an fcu parameter or poison the table
        old = self._sim.get(name)
        self._sim[name] = _SimParam(value, int(getattr(msg, "param_type", REAL32)), index)
        self._sim_count = count
        if name in self._sim_pending_sets:
            self._sim_pending_sets.discard(name)
            self._broadcast_value(name)
        elif old is not None and old.value != value:
            self._broadcast_value(name)  # changed inside the sim: keep every GCS current
