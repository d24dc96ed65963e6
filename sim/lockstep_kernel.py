"""One numba call per lockstep step: physics, sensors and the step's HIL frames, packed in place.

Why: in lockstep the sim is half of the pair's cycle, and the pair shares one CPU with the
autopilot, so each step runs on caches the other process just cooled. Done as Python glue
around three kernels (advance, health check, sensor sample), reading objects per step and
`struct` packing with a few dozen `round`/clip calls for the 100 Hz frames, the numeric part
cost ~2x the kernels themselves. `lockstep_step` does the whole of a common step in one call:
`advance_mem` (the RK4 sub-steps), the divergence check and energy count of `SimWorld.step`,
`_sample_kernel` (every sensor), then HIL_STATE_QUATERNION + DEBUG_FLOAT_ARRAY "TRUTH",
BATTERY_STATUS and ESC_TELEMETRY_1_TO_4 when due (100 / 10 / 100 Hz) and the HIL_SENSOR that
closes the step, each one an unsigned MAVLink 2 frame (trailing zeros trimmed, X.25 CRC)
written into the session's preallocated send buffer. A GPS step (10 Hz) returns `SLOW` after
sampling: the session builds the GPS reading and packs HIL_GPS in Python (its ground speed is
CPython's `math.hypot`, which numba's does not reproduce bit for bit), then `lockstep_pack`
packs the rest behind it. The HilSession keeps the general Python path for the rare turns: a
refused command or a model prepared for another step (`NOT_STEPPED`: nothing done), a diverged
state (`DIVERGED`: stepped, not sampled), signing and the pymavlink reference encoder. The
physics noise refill (`NEED_NOISE`) is done by the session, which then calls again.

Bit identity: the bytes equal `HilEncoder`'s (and so pymavlink's) for the same numbers, and
the numbers are the same arithmetic in the same order: numba does no reassociation or FMA
contraction without fastmath; `round` is `np.rint` (half to even) and struct's 'f' is the
float64 -> float32 cast (where struct would raise OverflowError, a finite value beyond float32,
which the divergence guard and the sensor clipping keep out of these frames, the kernel writes
inf, as the TRUTH frame's numpy fallback does). One trap: LLVM turns `x ** 2.0` with a
constant exponent into x * x, while CPython's `x ** 2` calls libm's `pow`, which differs in the
last bit for ~0.1 % of inputs; so the geodetic and airspeed code reads its exponents (2 and
1/3) from the `geo` vector, which LLVM cannot fold.

`clean_answer` decodes the lockstep answer (HIL_ACTUATOR_CONTROLS) in the server's receive
buffer, in place (`HilSession.receive_from`). Arrays reach the kernels as one vector of
addresses (`kernel_addresses`, see below). `tests/unit/sim/test_lockstep_kernel.py` checks
the conversions against the Python ones on random inputs and
`tests/unit/sim/test_hil_wire_digest.py` pins the wire bytes.
"""

from __future__ import annotations

import math
import struct

import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.geo import _EP2, WGS84_A_M, WGS84_B_M, WGS84_E2, LocalTangentFrame
from sim.hil_codec import CRC_LEN, HEADER_LEN, MAGIC_V2
from sim.hil_messages import (
    _RAD_S_TO_RPM,
    _TRUTH_VIEW_INDEX,
    FIELDS_ACCEL,
    FIELDS_BARO,
    FIELDS_GYRO,
    FIELDS_MAG,
    TRUTH_ARRAY_ID,
    TRUTH_DATA_LEN,
    TRUTH_FIELDS,
    TRUTH_NAME,
)
from sim.physics import layout as L
from sim.physics.dynamics import ADVANCE_NEED_NOISE, ADVANCE_OK, advance_mem
from sim.physics.entry import entry_point
from sim.sensors import (
    _F_BARO,
    _F_GPS,
    _F_IMU,
    _F_MAG,
    _F_OUT,
    _I_STALE,
    _O_BARO_ALT,
    _O_IMU,
    _O_MAG,
    _O_PRESSURE,
    _O_TEMP,
    G0_M_S2,
    _sample_kernel,
)
from sim.world import _view_health

# numba types of the kernels' arguments: every helper has one explicit signature, so each is
# compiled once (a helper typed per call site compiles once per literal / integer type mix:
# ~60 specialisations and ~20 s of cold compile here)
_I8 = types.int64
_F8 = types.float64
_U8 = types.uint8[::1]
_F4 = types.float32[::1]
_V = types.float64[::1]
_A = types.int64[::1]

# ---- results -------------------------------------------------------------------------------
#: Nothing done (a command that is not finite, or the physics noise block needs a refill).
NOT_STEPPED = -1
#: The physics stepped to a diverged state; nothing sampled or packed.
DIVERGED = -2
#: Nothing done but the command loaded: the physics noise block needs a refill
#: (`VehicleModel.refill_noise`), then call again.
NEED_NOISE = -3
#: Results <= SLOW: stepped and sampled (sensor flags = SLOW - result), nothing packed: the step
#: carries HIL_GPS or BATTERY_STATUS, packed by the Python path.
SLOW = -4
#: A packed step returns end << END_SHIFT | seq << SEQ_SHIFT | sensor flags.
END_SHIFT = 14
SEQ_SHIFT = 6
FLAGS_MASK = (1 << SEQ_SHIFT) - 1

# ---- the session's integer schedule vector (int64) -----------------------------------------
S_TRUTH_NEXT, S_TRUTH_PERIOD = 0, 1  # next due sim time, period (µs): HIL_STATE_Q + TRUTH
S_BATT_NEXT, S_BATT_PERIOD = 2, 3  # BATTERY_STATUS
S_ESC_NEXT, S_ESC_PERIOD = 4, 5  # ESC_TELEMETRY_1_TO_4
S_EXTRAS_NEXT = 6  # the earliest of the three
S_SYSID, S_COMPID = 7, 8
S_SENSOR_START, S_SENSOR_END = 9, 10  # where the latest HIL_SENSOR frame sits in the buffer
S_N = 11

# ---- the world's float vector ----------------------------------------------------------------
W_CONSUMED_MAH, W_CONSUMED_J = 0, 1  # battery charge and energy drawn since the last reset
W_DT_S = 2  # the step, s
W_RATE_LIMIT_SQ = 3  # divergence: squared body-rate limit, (rad/s)^2
W_SUBSTEPS = 4  # RK4 sub-steps per step and their length (s) the model memory must be set for
W_SUBSTEP_S = 5
W_N = 6

# ---- the geodetic vector (float64): the home frame and the opaque exponents ------------------
G_ORIGIN = 0  # 0..2 home in ECEF, m
G_ROT = 3  # 3..11 NED -> ECEF rotation, row-major (LocalTangentFrame._r)
G_TWO = 12  # 2.0, read at run time (see the module doc)
G_THIRD = 13  # 1.0 / 3.0
G_N = 14


def geo_vector(frame: LocalTangentFrame) -> np.ndarray:
    """The `geo` argument of the kernels for a home frame."""
    g = np.zeros(G_N)
    g[G_ORIGIN : G_ORIGIN + 3] = frame._origin
    g[G_ROT : G_ROT + 9] = [v for row in frame._r for v in row]
    g[G_TWO] = 2.0
    g[G_THIRD] = 1.0 / 3.0
    return g


# ---- wire layouts, checked against pymavlink's -------------------------------------------------
_SENSOR = mavlink2.MAVLink_hil_sensor_message
_STATE_Q = mavlink2.MAVLink_hil_state_quaternion_message
_FLOAT_ARRAY = mavlink2.MAVLink_debug_float_array_message
_ESC = mavlink2.MAVLink_esc_telemetry_1_to_4_message
_BATTERY = mavlink2.MAVLink_battery_status_message
assert _BATTERY.unpacker.format == "<iih10HhBBBbiB4HBI"
assert _SENSOR.unpacker.format == "<QfffffffffffffIB"
assert _STATE_Q.unpacker.format == "<Q4ffffiiihhhHHhhh"
assert _FLOAT_ARRAY.unpacker.format == "<QH10s58f"
assert _ESC.unpacker.format == "<4H4H4H4H4H4B"
SENSOR_ID, SENSOR_EXTRA, SENSOR_LEN = _SENSOR.id, _SENSOR.crc_extra, 65
STATE_Q_ID, STATE_Q_EXTRA, STATE_Q_LEN = _STATE_Q.id, _STATE_Q.crc_extra, 64
TRUTH_ID, TRUTH_EXTRA, TRUTH_LEN = _FLOAT_ARRAY.id, _FLOAT_ARRAY.crc_extra, 252
ESC_ID, ESC_EXTRA, ESC_LEN = _ESC.id, _ESC.crc_extra, 44
BATTERY_ID, BATTERY_EXTRA, BATTERY_LEN = _BATTERY.id, _BATTERY.crc_extra, 54
_BATTERY_FUNCTION = mavlink2.MAV_BATTERY_FUNCTION_ALL
_BATTERY_TYPE = mavlink2.MAV_BATTERY_TYPE_LIPO
assert struct.calcsize(_BATTERY.unpacker.format) == BATTERY_LEN
assert struct.calcsize(_SENSOR.unpacker.format) == SENSOR_LEN
assert struct.calcsize(_STATE_Q.unpacker.format) == STATE_Q_LEN
assert struct.calcsize(_FLOAT_ARRAY.unpacker.format) == TRUTH_LEN
assert struct.calcsize(_ESC.unpacker.format) == ESC_LEN
assert len(TRUTH_FIELDS) == 41 and TRUTH_DATA_LEN == 58
_TRUTH_NAME = np.frombuffer(TRUTH_NAME.encode("ascii").ljust(10, b"\0"), dtype=np.uint8).copy()
_TRUTH_INDEX = _TRUTH_VIEW_INDEX.astype(np.int64)
#: Bytes the kernel may write in one step: every frame it packs, untrimmed.
MAX_STEP_BYTES = sum(
    n + HEADER_LEN + CRC_LEN for n in (SENSOR_LEN, STATE_Q_LEN, TRUTH_LEN, ESC_LEN, BATTERY_LEN)
)
_K_MG = 1000.0 / G0_M_S2  # m/s^2 -> milli-g, as HilEncoder computes it
_I32_MIN, _I32_MAX = -(2**31), 2**31 - 1
_U16_UNKNOWN = 65535


# ---- byte-level helpers ------------------------------------------------------------------------
@njit(_I8(_U8, _I8, _I8, _I8), cache=True)
def _x25(buf, start: int, end: int, extra: int) -> int:
    """MAVLink's X.25 CRC (CRC-16/MCRF4XX) of buf[start:end] followed by the CRC_EXTRA byte."""
    crc = 0xFFFF
    for i in range(start, end + 1):
        b = extra if i == end else buf[i]
        tmp = (b ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@njit(types.void(_U8, _I8, _I8, _I8), cache=True)
def _put(buf, off: int, value: int, nbytes: int) -> None:
    """`value` as a little-endian integer of `nbytes` (two's complement) at buf[off]."""
    for k in range(nbytes):
        buf[off + k] = (value >> (8 * k)) & 0xFF


@njit(types.void(_U8, _I8, _F4, _I8), cache=True)
def _put_f32(buf, off: int, s32, n: int) -> None:
    """The first `n` float32 of the staging vector `s32` at buf[off] (struct's '<f' bytes)."""
    s8 = s32.view(np.uint8)
    for k in range(4 * n):
        buf[off + k] = s8[k]


@njit(_I8(_U8, _I8, _I8, _I8, _I8, _I8, _I8, _I8), cache=True)
def _seal(buf, off: int, plen: int, msg_id: int, extra: int, seq: int, sysid: int, compid: int):
    """Header, trailing-zero trim (one payload byte kept) and CRC of the frame whose untrimmed
    `plen`-byte payload is at buf[off + HEADER_LEN]; returns the offset after the frame."""
    start = off + HEADER_LEN
    end = start + plen
    while end > start + 1 and buf[end - 1] == 0:
        end -= 1
    buf[off] = MAGIC_V2
    buf[off + 1] = end - start
    buf[off + 2] = 0
    buf[off + 3] = 0
    buf[off + 4] = seq
    buf[off + 5] = sysid
    buf[off + 6] = compid
    _put(buf, off + 7, msg_id, 3)
    crc = _x25(buf, off + 1, end, extra)
    buf[end] = crc & 0xFF
    buf[end + 1] = crc >> 8
    return end + CRC_LEN


@njit(_I8(_F8, _I8, _I8), cache=True)
def clip_int(value: float, lo: int, hi: int) -> int:
    """`sim.hil_messages._clip_int`: round half to even, clip to lo..hi; NaN and inf -> 0."""
    if not math.isfinite(value):
        return 0
    v = np.rint(value)
    if v < lo:
        return lo
    if v > hi:
        return hi
    return int(v)


@njit(_I8(_F8), cache=True)
def u16_cm(value_m: float) -> int:
    """`sim.hil_messages._u16_cm`: metres -> uint16 cm, non-finite -> UINT16_UNKNOWN."""
    if not math.isfinite(value_m):
        return _U16_UNKNOWN
    return clip_int(value_m * 100.0, 0, _U16_UNKNOWN - 1)


# ---- geodetic (sim.geo, same arithmetic in the same order) -------------------------------------
@njit(types.UniTuple(_F8, 3)(_F8, _F8, _F8, _V), cache=True)
def ned_to_geodetic(n: float, e: float, d: float, geo):
    """`LocalTangentFrame.ned_to_geodetic` + `ecef_to_geodetic`: (lat deg, lon deg, alt m)."""
    two = geo[G_TWO]
    r = G_ROT
    x = geo[G_ORIGIN] + geo[r] * n + geo[r + 1] * e + geo[r + 2] * d
    y = geo[G_ORIGIN + 1] + geo[r + 3] * n + geo[r + 4] * e + geo[r + 5] * d
    z = geo[G_ORIGIN + 2] + geo[r + 6] * n + geo[r + 7] * e + geo[r + 8] * d
    a2 = WGS84_A_M * WGS84_A_M
    b2 = WGS84_B_M * WGS84_B_M
    e2 = WGS84_E2
    p2 = x * x + y * y
    p = math.sqrt(p2)
    f = 54.0 * b2 * z * z
    g = p2 + (1.0 - e2) * z * z - e2 * (a2 - b2)
    c = e2 * e2 * f * p2 / (g * g * g)
    s = (1.0 + c + math.sqrt(c * c + 2.0 * c)) ** geo[G_THIRD]
    k = s + 1.0 + 1.0 / s
    pp = f / (3.0 * k * k * g * g)
    q = math.sqrt(1.0 + 2.0 * e2 * e2 * pp)
    inner = 0.5 * a2 * (1.0 + 1.0 / q) - pp * (1.0 - e2) * z * z / (q * (1.0 + q)) - 0.5 * pp * p2
    r0 = -(pp * e2 * p) / (1.0 + q) + math.sqrt(inner if inner > 0.0 else 0.0)
    u = math.sqrt((p - e2 * r0) ** two + z * z)
    v = math.sqrt((p - e2 * r0) ** two + (1.0 - e2) * z * z)
    z0 = b2 * z / (WGS84_A_M * v)
    h = u * (1.0 - b2 / (WGS84_A_M * v))
    lat = math.atan2(z + _EP2 * z0, p)
    lon = math.atan2(y, x)
    return math.degrees(lat), math.degrees(lon), h


# ---- the frames ----------------------------------------------------------------------------------
@njit(_I8(_U8, _I8, _V, _I8, _V, _F4, _I8, _I8, _I8), cache=True)
def _write_state_quaternion(buf, off, v, time_us, geo, s32, seq, sysid, compid) -> int:
    """HIL_STATE_QUATERNION from the view vector `v` (`HilEncoder.write_state_quaternion`)."""
    two = geo[G_TWO]
    p0 = off + HEADER_LEN
    _put(buf, p0, time_us, 8)
    for k in range(4):
        s32[k] = v[L.V_QUAT + k]
    for k in range(3):
        s32[4 + k] = v[L.V_OMEGA + k]
    _put_f32(buf, p0 + 8, s32, 7)
    lat, lon, alt = ned_to_geodetic(v[L.V_POS], v[L.V_POS + 1], v[L.V_POS + 2], geo)
    _put(buf, p0 + 36, clip_int(lat * 1e7, -900_000_000, 900_000_000), 4)
    _put(buf, p0 + 40, clip_int(lon * 1e7, -1_800_000_000, 1_800_000_000), 4)
    _put(buf, p0 + 44, clip_int(alt * 1000.0, _I32_MIN, _I32_MAX), 4)
    vn = v[L.V_VEL]
    ve = v[L.V_VEL + 1]
    vd = v[L.V_VEL + 2]
    _put(buf, p0 + 48, clip_int(vn * 100.0, -32767, 32767), 2)
    _put(buf, p0 + 50, clip_int(ve * 100.0, -32767, 32767), 2)
    _put(buf, p0 + 52, clip_int(vd * 100.0, -32767, 32767), 2)
    wn = v[L.V_WIND_NED]
    we = v[L.V_WIND_NED + 1]
    wd = v[L.V_WIND_NED + 2]
    airspeed_cm = u16_cm(math.sqrt((vn - wn) ** two + (ve - we) ** two + (vd - wd) ** two))
    _put(buf, p0 + 54, airspeed_cm, 2)
    _put(buf, p0 + 56, airspeed_cm, 2)
    sf = L.V_SPECIFIC_FORCE
    _put(buf, p0 + 58, clip_int(v[sf] * _K_MG, -32767, 32767), 2)
    _put(buf, p0 + 60, clip_int(v[sf + 1] * _K_MG, -32767, 32767), 2)
    _put(buf, p0 + 62, clip_int(v[sf + 2] * _K_MG, -32767, 32767), 2)
    return _seal(buf, off, STATE_Q_LEN, STATE_Q_ID, STATE_Q_EXTRA, seq, sysid, compid)


@njit(_I8(_U8, _I8, _V, _I8, _F4, _I8, _I8, _I8), cache=True)
def _write_truth(buf, off, v, time_us, s32, seq, sysid, compid) -> int:
    """DEBUG_FLOAT_ARRAY "TRUTH" from the view vector `v` (`HilEncoder.write_truth`)."""
    p0 = off + HEADER_LEN
    _put(buf, p0, time_us, 8)
    _put(buf, p0 + 8, TRUTH_ARRAY_ID, 2)
    for k in range(10):
        buf[p0 + 10 + k] = _TRUTH_NAME[k]
    n = _TRUTH_INDEX.shape[0]
    for k in range(n):
        s32[k] = v[_TRUTH_INDEX[k]]
    s32[n] = 1.0 if v[L.V_ON_GROUND] > 0.5 else 0.0
    _put_f32(buf, p0 + 20, s32, n + 1)
    for k in range(p0 + 20 + 4 * (n + 1), p0 + TRUTH_LEN):
        buf[k] = 0
    return _seal(buf, off, TRUTH_LEN, TRUTH_ID, TRUTH_EXTRA, seq, sysid, compid)


@njit(_I8(_U8, _I8, _V, _I8, _I8, _I8), cache=True)
def _write_esc(buf, off, v, seq, sysid, compid) -> int:
    """ESC_TELEMETRY_1_TO_4 from the view vector `v` (`HilEncoder.write_esc_telemetry`)."""
    p0 = off + HEADER_LEN
    cv = clip_int(v[L.V_BATT_V] * 100.0, 0, 65535)
    for k in range(4):
        _put(buf, p0 + 2 * k, cv, 2)
        _put(buf, p0 + 8 + 2 * k, clip_int(v[L.V_MOTOR_I + k] * 100.0, 0, 65535), 2)
        _put(buf, p0 + 16 + 2 * k, 0, 2)
        _put(buf, p0 + 24 + 2 * k, clip_int(v[L.V_MOTOR_W + k] * _RAD_S_TO_RPM, 0, 65535), 2)
        _put(buf, p0 + 32 + 2 * k, 0, 2)
        buf[p0 + 40 + k] = 0
    return _seal(buf, off, ESC_LEN, ESC_ID, ESC_EXTRA, seq, sysid, compid)


@njit(_I8(_U8, _I8, _V, _V, _I8, _I8, _I8), cache=True)
def _write_battery(buf, off, v, wst, seq, sysid, compid) -> int:
    """BATTERY_STATUS from the view vector `v` and the world's consumed charge and energy
    (`HilEncoder.battery_status_fields`: the voltage split over cells above 65.534 V)."""
    p0 = off + HEADER_LEN
    _put(buf, p0, clip_int(wst[W_CONSUMED_MAH], -1, _I32_MAX), 4)
    _put(buf, p0 + 4, clip_int(wst[W_CONSUMED_J] / 100.0, -1, _I32_MAX), 4)  # hJ
    _put(buf, p0 + 8, 32767, 2)  # INT16_MAX: temperature unknown
    total_mv = clip_int(v[L.V_BATT_V] * 1000.0, 0, 1 << 62)  # max(0, round(V * 1000))
    i = 0
    while total_mv > 0 and i < 10:
        part = min(total_mv, _U16_UNKNOWN - 1)
        _put(buf, p0 + 10 + 2 * i, part, 2)
        total_mv -= part
        i += 1
    if i == 0:
        _put(buf, p0 + 10, 0, 2)
        i = 1
    for k in range(i, 10):
        _put(buf, p0 + 10 + 2 * k, _U16_UNKNOWN, 2)
    _put(buf, p0 + 30, clip_int(v[L.V_BATT_I] * 100.0, -1, 32767), 2)
    buf[p0 + 32] = 0  # id
    buf[p0 + 33] = _BATTERY_FUNCTION
    buf[p0 + 34] = _BATTERY_TYPE
    buf[p0 + 35] = clip_int(v[L.V_BATT_SOC] * 100.0, 0, 100)
    for k in range(p0 + 36, p0 + BATTERY_LEN):  # time_remaining .. fault_bitmask: zero
        buf[k] = 0
    return _seal(buf, off, BATTERY_LEN, BATTERY_ID, BATTERY_EXTRA, seq, sysid, compid)


@njit(_I8(_U8, _I8, _I8, _I8, _V, _F4, _I8, _I8, _I8), cache=True)
def _write_sensor(buf, off, time_us, flags, f, s32, seq, sysid, compid) -> int:
    """HIL_SENSOR (id 0) with every sensor's latest value from the sample kernel's out vector
    and the updated bits of `flags` (`HilEncoder.write_hil_sensor`)."""
    o = _F_OUT
    p0 = off + HEADER_LEN
    _put(buf, p0, time_us, 8)
    for k in range(6):
        s32[k] = f[o + _O_IMU + k]
    for k in range(3):
        s32[6 + k] = f[o + _O_MAG + k]
    s32[9] = f[o + _O_PRESSURE] * 0.01  # hPa
    s32[10] = 0.0  # no airspeed sensor
    s32[11] = f[o + _O_BARO_ALT]
    s32[12] = f[o + _O_TEMP]
    _put_f32(buf, p0 + 8, s32, 13)
    bits = FIELDS_ACCEL | FIELDS_GYRO if flags & _F_IMU else 0
    if flags & _F_MAG:
        bits |= FIELDS_MAG
    if flags & _F_BARO:
        bits |= FIELDS_BARO
    _put(buf, p0 + 60, bits, 4)
    buf[p0 + 64] = 0
    return _seal(buf, off, SENSOR_LEN, SENSOR_ID, SENSOR_EXTRA, seq, sysid, compid)


@njit(_I8(_I8, _I8, _I8), cache=True)
def _next_due(next_us: int, period_us: int, time_us: int) -> int:
    """`sim.hil_server._next_due`."""
    next_us += period_us
    return next_us if next_us > time_us else time_us + period_us


# ---- the kernel's arguments: one vector of addresses and sizes ----------------------------------
# Each array a compiled function receives from Python costs an owner object (an allocation, a
# reference, a free) per call; the step needs eleven arrays. So the session passes one int64
# vector with their data addresses and sizes (`kernel_addresses`), kept alive by the session,
# and the kernel makes owner-less arrays of them (`carray`), valid for the call only.
A_MEM, A_NOISE, A_VIEW, A_F, A_IST, A_HIST, A_WST, A_SCHED, A_GEO, A_BUF, A_S32 = range(0, 33, 3)
A_N = 33  # per array: address, rows, columns (1 for vectors)


#: dtype and dimensions of each array of the step's address vector, in order
STEP_ARRAYS = (
    (np.float64, 2), (np.float64, 2), (np.float64, 1), (np.float64, 1), (np.int64, 1),
    (np.float64, 2), (np.float64, 1), (np.int64, 1), (np.float64, 1), (np.uint8, 1),
    (np.float32, 1),
)  # fmt: skip


def kernel_addresses(arrays: tuple, kinds: tuple = STEP_ARRAYS) -> np.ndarray:
    """The address vector of (mem, noise, view, f, ist, hist, wst, sched, geo, buf, s32), or of
    other arrays of the given (dtype, ndim) `kinds`; the caller keeps the arrays alive (and
    makes a new vector when one is replaced): the kernels read them by address."""
    out = np.zeros(3 * len(arrays), dtype=np.int64)
    if len(arrays) != len(kinds):
        raise ValueError(f"expected {len(kinds)} arrays, got {len(arrays)}")
    for k, (a, (dtype, ndim)) in enumerate(zip(arrays, kinds, strict=True)):
        if a.dtype != dtype or a.ndim != ndim or not a.flags.c_contiguous:
            raise ValueError(f"kernel array {k} must be a C-contiguous {ndim}-d {dtype.__name__}")
        out[3 * k] = a.ctypes.data
        out[3 * k + 1] = a.shape[0]
        out[3 * k + 2] = a.shape[1] if a.ndim == 2 else 1
    return out


def _pointer_intrinsic(dtype):
    @intrinsic
    def pointer(typingctx, address):
        """The int64 `address` as a pointer to `dtype` (for `carray`)."""
        sig = types.CPointer(dtype)(types.int64)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

        return sig, codegen

    return pointer


_f8_at = _pointer_intrinsic(types.float64)
_i8_at = _pointer_intrinsic(types.int64)
_u1_at = _pointer_intrinsic(types.uint8)
_f4_at = _pointer_intrinsic(types.float32)


@njit(types.float64[:, ::1](_A, _I8), cache=True)
def _matrix(a, k):
    return carray(_f8_at(a[k]), (a[k + 1], a[k + 2]))


@njit(_V(_A, _I8), cache=True)
def _vector(a, k):
    return carray(_f8_at(a[k]), a[k + 1])


@njit(_I8(_A, _I8, _I8, _I8, _I8), cache=True)
def _pack(a, t: int, seq: int, off: int, flags: int) -> int:
    """The step's frames from `off` on: HIL_STATE_QUATERNION + TRUTH, BATTERY_STATUS and ESC
    when due, then the HIL_SENSOR; returns end << END_SHIFT | next seq << SEQ_SHIFT | flags."""
    v = _vector(a, A_VIEW)
    f = _vector(a, A_F)
    wst = _vector(a, A_WST)
    geo = _vector(a, A_GEO)
    sched = carray(_i8_at(a[A_SCHED]), a[A_SCHED + 1])
    buf = carray(_u1_at(a[A_BUF]), a[A_BUF + 1])
    s32 = carray(_f4_at(a[A_S32]), a[A_S32 + 1])
    sysid = sched[S_SYSID]
    compid = sched[S_COMPID]
    if t >= sched[S_EXTRAS_NEXT]:
        if t >= sched[S_TRUTH_NEXT]:
            sched[S_TRUTH_NEXT] = _next_due(sched[S_TRUTH_NEXT], sched[S_TRUTH_PERIOD], t)
            off = _write_state_quaternion(buf, off, v, t, geo, s32, seq, sysid, compid)
            seq = (seq + 1) & 0xFF
            off = _write_truth(buf, off, v, t, s32, seq, sysid, compid)
            seq = (seq + 1) & 0xFF
        if t >= sched[S_BATT_NEXT]:
            sched[S_BATT_NEXT] = _next_due(sched[S_BATT_NEXT], sched[S_BATT_PERIOD], t)
            off = _write_battery(buf, off, v, wst, seq, sysid, compid)
            seq = (seq + 1) & 0xFF
        if t >= sched[S_ESC_NEXT]:
            sched[S_ESC_NEXT] = _next_due(sched[S_ESC_NEXT], sched[S_ESC_PERIOD], t)
            off = _write_esc(buf, off, v, seq, sysid, compid)
            seq = (seq + 1) & 0xFF
        sched[S_EXTRAS_NEXT] = min(sched[S_TRUTH_NEXT], sched[S_BATT_NEXT], sched[S_ESC_NEXT])
    sched[S_SENSOR_START] = off
    off = _write_sensor(buf, off, t, flags, f, s32, seq, sysid, compid)
    sched[S_SENSOR_END] = off
    seq = (seq + 1) & 0xFF
    return (off << END_SHIFT) | (seq << SEQ_SHIFT) | flags


@njit(_I8(_A, _F8, _F8, _F8, _F8, _I8, _I8), cache=True)
def lockstep_step(a, c0, c1, c2, c3, t, seq):
    """One lockstep step at sim time `t` (µs) with the command c0..c3 held; see the module doc.

    `a`: the address vector (`kernel_addresses`) of the model memory and its noise block
    (`advance_mem`), the world's view vector, the sensor kernel's arrays
    (`SensorSuite.kernel_arrays`), the world's float vector (W_*), the session's schedule
    (S_*), the home frame (G_*), the send buffer and a float32 staging vector (>= 41); `seq`:
    the MAVLink sequence number of the first frame. Returns NOT_STEPPED, NEED_NOISE, DIVERGED,
    SLOW - sensor flags (a GPS step: sampled, nothing packed; `lockstep_pack` packs after the
    caller's HIL_GPS) or end << END_SHIFT | next seq << SEQ_SHIFT | sensor flags.
    """
    mem = _matrix(a, A_MEM)
    v = _vector(a, A_VIEW)
    wst = _vector(a, A_WST)
    hdr = mem[L.M_HDR]
    if hdr[L.M_N_STEPS] != wst[W_SUBSTEPS] or hdr[L.M_DT] != wst[W_SUBSTEP_S]:
        return NOT_STEPPED  # the model was last prepared for another duration
    status = advance_mem(mem, _matrix(a, A_NOISE), v, c0, c1, c2, c3)
    if status != ADVANCE_OK:
        return NEED_NOISE if status == ADVANCE_NEED_NOISE else NOT_STEPPED
    diverged, current_a, voltage_v = _view_health(v, wst[W_RATE_LIMIT_SQ])
    if diverged:
        return DIVERGED
    if math.isfinite(current_a):
        dt_s = wst[W_DT_S]
        wst[W_CONSUMED_MAH] += current_a * dt_s / 3.6
        wst[W_CONSUMED_J] += current_a * voltage_v * dt_s
    ist = carray(_i8_at(a[A_IST]), a[A_IST + 1])
    flags, _accel, _gyro = _sample_kernel(v, t, _vector(a, A_F), ist, _matrix(a, A_HIST))
    ist[_I_STALE] |= flags & (_F_IMU | _F_BARO | _F_MAG)
    if flags & _F_GPS:
        return SLOW - flags
    return _pack(a, t, seq, 0, flags)


@njit(_I8(_A, _I8, _I8, _I8, _I8), cache=True)
def lockstep_pack(a, t, seq, off, flags):
    """The rest of a GPS step after the caller packed its HIL_GPS at buf[:off] (`seq`: the
    next sequence number; `flags`: the sample's); returns as `lockstep_step`."""
    return _pack(a, t, seq, off, flags)


# the kernels' compiled wrappers without the dispatcher's type resolution (sim.physics.entry):
# the session passes only its own address vector (and numbers)
lockstep_entry = entry_point(lockstep_step)
lockstep_pack_entry = entry_point(lockstep_pack)


# ---- the lockstep answer, decoded where it landed ----------------------------------------------
_ACTUATOR = mavlink2.MAVLink_hil_actuator_controls_message
assert _ACTUATOR.unpacker.format == "<QQ16fB" and _ACTUATOR.id < 256
ACTUATOR_ID, ACTUATOR_EXTRA, ACTUATOR_LEN = _ACTUATOR.id, _ACTUATOR.crc_extra, 81
_ACTUATOR_HEAD_LEN = 32  # time_usec, flags, controls[0..3]
R_BUF, R_F32 = 0, 3  # the receive buffer and a float32 staging vector (>= 12)
R_N = 6


def rx_addresses(buf: bytearray, staging: np.ndarray) -> np.ndarray:
    """The address vector of `clean_answer` for a receive buffer (kept alive by the caller)."""
    return kernel_addresses(
        (np.frombuffer(buf, dtype=np.uint8), staging), ((np.uint8, 1), (np.float32, 1))
    )


_ANSWER_SIG = types.Tuple((_I8, _F8, _F8, _F8, _F8, _I8, _I8))(_A, _I8)


@njit(_ANSWER_SIG, cache=True)
def clean_answer(a, n):
    """`sim.hil_codec.clean_actuator_frame` of the first `n` bytes of the buffer in `a`
    (`rx_addresses`) plus `HilDecoder.clean_actuator`'s range check of the four commands:
    (time_us, c0, c1, c2, c3, lockstep flag, mode) of one clean, unsigned MAVLink 2
    HIL_ACTUATOR_CONTROLS with a good CRC whose commands are in 0..1 and time below 2**63;
    time_us = -1 for anything else (the caller parses it the general way)."""
    buf = carray(_u1_at(a[R_BUF]), a[R_BUF + 1])
    s32 = carray(_f4_at(a[R_F32]), a[R_F32 + 1])
    plen = n - HEADER_LEN - CRC_LEN
    no = (-1, 0.0, 0.0, 0.0, 0.0, 0, 0)
    if plen < 1 or plen > ACTUATOR_LEN or n > buf.shape[0]:
        return no
    if (
        buf[0] != MAGIC_V2
        or buf[1] != plen
        or buf[2] != 0
        or buf[7] != ACTUATOR_ID
        or buf[8] != 0
        or buf[9] != 0
    ):
        return no
    if _x25(buf, 1, n - 2, ACTUATOR_EXTRA) != buf[n - 2] | (buf[n - 1] << 8):
        return no
    # the payload's first 32 bytes (a trimmed payload reads as zeros) at staging bytes 16..47:
    # time_usec, flags, then the four controls as float32 s32[8..11]
    s8 = s32.view(np.uint8)
    for k in range(_ACTUATOR_HEAD_LEN):
        s8[16 + k] = buf[HEADER_LEN + k] if k < plen else 0
    if s8[23] >= 0x80:
        return no  # time_usec >= 2**63: not an int64 here
    time_us = 0
    for k in range(8):
        time_us |= np.int64(s8[16 + k]) << (8 * k)
    lockstep = s8[24] & 1
    c0 = np.float64(s32[8])
    c1 = np.float64(s32[9])
    c2 = np.float64(s32[10])
    c3 = np.float64(s32[11])
    if not (0.0 <= c0 <= 1.0 and 0.0 <= c1 <= 1.0 and 0.0 <= c2 <= 1.0 and 0.0 <= c3 <= 1.0):
        return no  # NaN or out of range: the general path zeroes or clamps it and counts it
    mode = buf[HEADER_LEN + ACTUATOR_LEN - 1] if plen == ACTUATOR_LEN else 0
    return time_us, c0, c1, c2, c3, np.int64(lockstep), np.int64(mode)


clean_answer_entry = entry_point(clean_answer)
