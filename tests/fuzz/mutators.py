"""Seeded input mutators for the fuzz tests: random bytes, mutated MAVLink frames, file damage.

Every mutator draws from an explicit `numpy.random.Generator`, so a failing case is replayed by
its seed and index. MAVLink frames are always built by pymavlink (the real encoder); the
mutations are then applied to field values before packing (NaN/±inf floats, out-of-range enums,
wrong target ids, huge counts and indices) or to the packed bytes (bad CRC, truncated, oversized,
bit flips). Counts scale with `QUADSITL_FUZZ_SCALE` (default 1) for a long run on demand.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

FUZZ_SCALE_ENV = "QUADSITL_FUZZ_SCALE"

_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
_FLOAT_EDGES = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-45, -0.0)
_STX_V2 = 0xFD
_STX_V1 = 0xFE


def fuzz_scale() -> int:
    """The count multiplier from QUADSITL_FUZZ_SCALE (>= 1); a clear error on a bad value."""
    text = os.environ.get(FUZZ_SCALE_ENV, "1").strip() or "1"
    try:
        scale = int(text)
    except ValueError:
        raise ValueError(f"{FUZZ_SCALE_ENV} must be a positive integer, got {text!r}") from None
    if scale < 1:
        raise ValueError(f"{FUZZ_SCALE_ENV} must be a positive integer, got {text!r}")
    return scale


def scaled(count: int) -> int:
    """`count` iterations times the fuzz scale."""
    return count * fuzz_scale()


@dataclass(frozen=True, slots=True)
class Mutant:
    """One fuzz input: its bytes and how it was made (for the failure message and the tally)."""

    kind: str
    data: bytes


def _field_length(cls: type, name: str) -> int:
    return int(cls.array_lengths[cls.ordered_fieldnames.index(name)])


class FrameMutator:
    """Builds MAVLink 2 (and 1) frames of real message types with mutated fields.

    `types` limits the message types drawn (e.g. the ones a handler table serves); `commands`
    the MAV_CMD ids put in COMMAND_LONG/COMMAND_INT; `param_names` real parameter names put in
    PARAM_SET (with non-finite values) so the refusal path of real parameters is exercised.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        *,
        types: Sequence[str] | None = None,
        commands: Sequence[int] = (),
        param_names: Sequence[str] = (),
        target_system: int = 1,
        target_component: int = 1,
        src_system: int = 255,
        src_component: int = 190,
    ) -> None:
        self.rng = rng
        by_name = {cls.msgname: cls for cls in mavlink2.mavlink_map.values()}
        names = sorted(by_name) if types is None else [t for t in types if t in by_name]
        if not names:
            raise ValueError("no known MAVLink message types to fuzz")
        self.classes = [by_name[n] for n in names]
        self.commands = list(commands) or sorted(mavlink2.enums["MAV_CMD"].keys())
        self.param_names = list(param_names)
        self.target_system = target_system
        self.target_component = target_component
        self.v2 = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self._seq = 0

    # -- field values ----------------------------------------------------------------------
    def _scalar(self, ftype: str, name: str, cls: type, *, edge: bool) -> object:
        rng = self.rng
        if ftype in ("float", "double"):
            if edge:
                return float(_FLOAT_EDGES[rng.integers(len(_FLOAT_EDGES))])
            return float(rng.normal(0.0, 10.0 ** rng.integers(0, 7)))
        lo, hi = _INT_RANGES[ftype]
        if name == "target_system":
            return self.target_system if not edge else (0, 2, 254, 255)[int(rng.integers(4))]
        if name == "target_component":
            return self.target_component if not edge else (0, 2, 100, 255)[int(rng.integers(4))]
        if name == "command" and cls.msgname.startswith("COMMAND_"):
            return int(self.commands[rng.integers(len(self.commands))]) & 0xFFFF
        if name in cls.fieldenums_by_name and not edge:
            values = sorted(mavlink2.enums.get(cls.fieldenums_by_name[name], {}).keys())
            values = [v for v in values if lo <= v <= hi]
            if values:
                return int(values[rng.integers(len(values))])
        if edge:  # out-of-range enum, huge count or index, the extremes of the type
            edges = (lo, hi, hi - 1, lo + 1 if lo < 0 else 1, 0)
            return edges[int(rng.integers(len(edges)))]
        return (
            int(rng.integers(lo, min(hi, 2**62), endpoint=True))
            if hi > 255
            else int(rng.integers(lo, hi, endpoint=True))
        )

    def _char(self, n: int, *, edge: bool) -> bytes:
        rng = self.rng
        if self.param_names and rng.random() < 0.5:
            text = self.param_names[rng.integers(len(self.param_names))].encode()
        elif edge:
            text = bytes(rng.integers(0, 256, size=n, dtype=np.uint8))
        else:
            text = bytes(rng.integers(32, 127, size=rng.integers(0, n + 1), dtype=np.uint8))
        return text[:n]

    def message(self, *, edge_prob: float = 0.3) -> tuple[mavlink2.MAVLink_message, bool]:
        """A message of a drawn type; each field is an edge value with `edge_prob`.

        Returns (message, mutated) where mutated says whether any field got an edge value.
        """
        rng = self.rng
        cls = self.classes[rng.integers(len(self.classes))]
        args = []
        mutated = False
        for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
            n = _field_length(cls, name)
            edge = bool(rng.random() < edge_prob)
            mutated |= edge
            if ftype == "char":
                args.append(self._char(max(n, 1), edge=edge))
            elif n:
                args.append([self._scalar(ftype, name, cls, edge=edge) for _ in range(n)])
            else:
                args.append(self._scalar(ftype, name, cls, edge=edge))
        if cls.msgname == "PARAM_SET" and self.param_names and rng.random() < 0.7:
            idx = cls.fieldnames.index("param_value")
            args[idx] = float(_FLOAT_EDGES[rng.integers(3)])  # a real name with NaN/±inf
            mutated = True
        return cls(*args), mutated

    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        """MAVLink 2 bytes of `msg` (pymavlink encoder; sequence numbers run on)."""
        return bytes(msg.pack(self.v2))

    # -- byte-level mutations --------------------------------------------------------------
    def random_bytes(self, max_len: int = 300) -> bytes:
        """Noise, sometimes starting with a MAVLink start byte so the parser commits to it."""
        rng = self.rng
        data = bytearray(rng.integers(0, 256, size=rng.integers(1, max_len), dtype=np.uint8))
        if rng.random() < 0.5:
            data[0] = _STX_V2 if rng.random() < 0.7 else _STX_V1
        return bytes(data)

    def bad_crc(self, raw: bytes) -> bytes:
        """The frame with its checksum broken (one of the two CRC bytes inverted)."""
        b = bytearray(raw)
        tail = len(b) - 2 - (13 if b[0] == _STX_V2 and b[2] & 0x01 else 0)
        b[tail + int(self.rng.integers(2))] ^= 0xFF
        return bytes(b)

    def truncated(self, raw: bytes) -> bytes:
        """The frame cut short anywhere (at least the start byte remains)."""
        return raw[: int(self.rng.integers(1, max(2, len(raw))))]

    def oversized(self, raw: bytes) -> bytes:
        """The frame with a length byte larger than its payload, or junk appended."""
        b = bytearray(raw)
        if self.rng.random() < 0.5:
            b[1] = min(255, b[1] + int(self.rng.integers(1, 200)))
        else:
            b += bytes(
                self.rng.integers(0, 256, size=int(self.rng.integers(1, 600)), dtype=np.uint8)
            )
        return bytes(b)

    def bit_flips(self, raw: bytes, n: int | None = None) -> bytes:
        """`n` random bits flipped (1..4 if not given)."""
        return flip_bits(raw, self.rng, n)

    def mavlink1(self, msg: mavlink2.MAVLink_message) -> bytes:
        """The same message as a MAVLink 1 frame (if its id fits in one byte), else as v2."""
        if msg.id > 255:
            return self.pack(msg)
        v1 = mavlink2.MAVLink(None, srcSystem=self.v2.srcSystem, srcComponent=self.v2.srcComponent)
        v1.WIRE_PROTOCOL_VERSION = "1.0"
        try:
            return bytes(msg.pack(v1, force_mavlink1=True))
        except Exception:  # a v2-only field set: fall back to v2
            return self.pack(msg)

    def mutant(self) -> Mutant:
        """One input of a drawn kind (the kinds the fuzz brief lists, in fixed proportions)."""
        rng = self.rng
        r = rng.random()
        if r < 0.12:
            return Mutant("random_bytes", self.random_bytes())
        msg, mutated = self.message()
        raw = self.pack(msg)
        if r < 0.27:
            return Mutant("bad_crc", self.bad_crc(raw))
        if r < 0.39:
            return Mutant("truncated", self.truncated(raw))
        if r < 0.49:
            return Mutant("oversized", self.oversized(raw))
        if r < 0.57:
            return Mutant("bit_flips", self.bit_flips(raw))
        if r < 0.62:
            return Mutant("mavlink1", self.mavlink1(msg))
        if r < 0.66:
            return Mutant("concatenated", raw + self.pack(self.message()[0]))
        return Mutant("fields_mutated" if mutated else "fields_random", raw)


# -- file damage ------------------------------------------------------------------------------
def flip_bits(data: bytes, rng: np.random.Generator, n: int | None = None) -> bytes:
    """`data` with `n` random bits flipped (1..4 if not given); empty data stays empty."""
    if not data:
        return data
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 5)) if n is None else n):
        i = int(rng.integers(len(b)))
        b[i] ^= 1 << int(rng.integers(8))
    return bytes(b)


def damage(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    """A damaged copy of a file's bytes: truncated, bit-flipped, spliced, zeroed or shuffled."""
    n = len(data)
    r = rng.random()
    if n == 0:
        return "random", bytes(rng.integers(0, 256, size=int(rng.integers(1, 64)), dtype=np.uint8))
    if r < 0.25:
        return "truncated", data[: int(rng.integers(0, n))]
    if r < 0.5:
        return "bit_flips", flip_bits(data, rng, int(rng.integers(1, 17)))
    if r < 0.6:
        i, j = sorted(int(v) for v in rng.integers(0, n, size=2))
        return "zeroed", data[:i] + bytes(j - i) + data[j:]
    if r < 0.7:
        i, j = sorted(int(v) for v in rng.integers(0, n, size=2))
        return "chunk_dropped", data[:i] + data[j:]
    if r < 0.8:
        i, j = sorted(int(v) for v in rng.integers(0, n, size=2))
        return "chunk_duplicated", data[:j] + data[i:j] + data[j:]
    if r < 0.9:
        i = int(rng.integers(0, n))
        junk = bytes(rng.integers(0, 256, size=int(rng.integers(1, 256)), dtype=np.uint8))
        return "junk_inserted", data[:i] + junk + data[i:]
    return "truncated_and_flipped", flip_bits(data[: int(rng.integers(1, n + 1))], rng, 3)


_TEXT_EDGES = (
    "nan", "inf", "-inf", "1e999", "-1e999", "NaN", "0x10", "", " ", "\x00", "\ufeff", "\u202e",
    "99999999999999999999999", "-1", "1.5", "[]", "{}", "null", "true", '"', ",", "\t", "\n",
)  # fmt: skip


def mutate_text(text: str, rng: np.random.Generator) -> str:
    """Token-level damage of a text file: a token replaced, dropped or duplicated, or a line cut."""
    tokens = text.replace("\n", " \n ").split(" ")
    if not tokens:
        return _TEXT_EDGES[int(rng.integers(len(_TEXT_EDGES)))]
    for _ in range(int(rng.integers(1, 4))):
        i = int(rng.integers(len(tokens)))
        r = rng.random()
        if r < 0.5:
            tokens[i] = _TEXT_EDGES[int(rng.integers(len(_TEXT_EDGES)))]
        elif r < 0.7:
            del tokens[i]
            if not tokens:
                tokens = [""]
        elif r < 0.85:
            tokens.insert(i, tokens[i])
        else:
            tokens[i] = tokens[i][: int(rng.integers(0, len(tokens[i]) + 1))]
    return " ".join(tokens).replace(" \n ", "\n")
