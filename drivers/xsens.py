"""Xsens MTi Xbus driver: MTData2 (MID 0x36) frames -> :class:`~drivers.messages.ImuSample`.

Wire format (docs/protocols.md, Xbus; Xsens MT Low-Level Communication Protocol; einride/xsens-go
``message.go``, ``precision.go``, ``fixedpoint.go``, ``dataidentifier.go``)::

    standard : FA | BID | MID | LEN             | DATA[LEN] | CS     LEN 0..254
    extended : FA | BID | MID | FF | LENH LENL  | DATA[LEN] | CS     LEN 255..2048 (u16 BE)

``sum(BID..CS) & 0xFF == 0``. Multi-byte fields are BIG-endian. BID is 0xFF for everything
the MT sends on its own (MTData2 always), so only BID 0xFF is accepted: that halves the false
syncs on the 0xFA bytes that occur inside payloads. The bound is the protocol's: extended
length at most 2048 data bytes (einride ``maxLengthOfExtendedData``, the LLCP limit), an
extended header announcing < 255 is a length error; so a frame is at most 2055 bytes and a
false sync makes the decoder wait at most that long before its checksum fails.

MTData2 data = packets ``XDI (u16 BE) | size (u8) | data[size]``, any subset, any order.
XDI bits 1:0 = precision (0 Float32, 1 FP12.20, 2 FP16.32, 3 Float64), bits 3:2 = the
local frame of orientation / free acceleration / velocity (0x0 ENU, 0x4 NED, 0x8 NWU); the
type is ``XDI & 0xFFF0``. FP12.20 = int32 / 2^20; FP16.32 = u32 fraction FIRST, then int16
integer part (einride ``fixedpoint.go``, checked on ``F9 C3 C6 08`` -> -99.764 and
``7A D5 00 00 FF 9C`` -> -99.52018). RotationMatrix is sent column-major (a, b, c = first
column): checked on testdata_5, where it equals R(Quaternion) transposed only if read
row-major. UtcTime = ns u32, year u16, month, day, hour, minute, second u8, flags u8
(checked on testdata_1: ``07440BE0 07E3 01 14 0D 2F 18 37`` = 2019-01-20T13:47:24.1219Z, as
output.golden); flags bit 2 (0x04) = UTC valid (bit 0 time of week, bit 1 week number valid).

Frames
------
``S``: the MT's sensor frame, printed on the housing; navd assumes it is mounted x forward,
y left, z up. ``b``: navd body, x forward, y starboard, z down, so ``v_b = D v_S`` with
``D = diag(1, -1, -1)`` (180 deg about x). ``L``: the local frame the XDI's coordinate bits
select; orientation is ``R_LS`` (S -> L), Euler Z-Y-X, ``R_LS = Rz(yaw) Ry(pitch) Rx(roll)``
(checked on testdata_1: Acceleration = ``R_LS^T (0, 0, g)``). ``n`` = NED, ``v_n = P_L v_L``::

    P_ENU = [[0,1,0],[1,0,0],[0,0,-1]]   P_NED = I   P_NWU = diag(1,-1,-1)

Xsens applies the coordinate bits to L quantities only (orientation, free acceleration,
velocity); Acceleration, RateOfTurn, DeltaV, DeltaQ, MagneticField stay in S whatever the
bits say (MTi User Manual MT0605P 5.2.2: "dq and dv ... in the same coordinate system as
calibrated inertial data"; its "NWU and NED reference coordinate frames" section makes NED
the RotLocal ``[[0,1,0],[1,0,0],[0,0,-1]]`` applied to ENU, i.e. ``P_ENU``, and NWU
``[[0,1,0],[-1,0,0],[0,0,1]]``: the local frame turns, S does not).

Derivation, ``R_nb = P_L R_LS D``:

- ENU: ``P_ENU = Rx(pi) Rz(-pi/2)`` and ``Rx(pi) Rz(a) Ry(t) = Rz(-a) Ry(-t) Rx(pi)``, so
  ``R_nb = Rz(pi/2 - yaw) Ry(-pitch) Rx(roll)``: roll = roll, pitch = -pitch,
  heading = 90 - yaw (mod 360).
- NED: ``R_nb = Rz(yaw) Ry(pitch) Rx(roll + pi)``: roll + 180 (wrapped), pitch, heading = yaw
  (a level MT in NED mode reads roll 180: its z axis is up).
- NWU: ``R_nb = Rx(pi) Rz(yaw) Ry(pitch) Rx(roll) Rx(pi) = Rz(-yaw) Ry(-pitch) Rx(roll)``.
- Quaternion ``q_nb = q_P * q_LS * q_D`` with ``q_D = (0, 1, 0, 0)``,
  ``q_P(ENU) = (0, 1/sqrt2, 1/sqrt2, 0)`` (180 deg about (1,1,0)), ``q_P(NWU) = q_D``:
  ENU ``(w+z, x+y, x-y, w-z)/sqrt2``, NED ``(x, -w, -z, y)``, NWU ``(w, x, -y, -z)``; the sign
  is then chosen so that ``w >= 0``. Each map is its own inverse (q_P, q_D are half turns), so
  the encoder uses the same functions.
- RotationMatrix: ``R_nb = P_L R_LS D`` (rows permuted/negated by P, columns 1, 2 negated).
- Acceleration, RateOfTurn, DeltaV: ``(x, -y, -z)``; DeltaQ (a rotation in S):
  ``q_D^* dq q_D = (w, x, -y, -z)``; FreeAcceleration: ``P_L v`` (ENU -> ``(y, x, -z)``).

``roll_deg/pitch_deg/heading_deg`` come from EulerAngles, else from Quaternion, else from
RotationMatrix; ``quat_nb`` from Quaternion, else RotationMatrix (never from Euler).
``reported`` keeps every decoded packet exactly as on the wire (vendor frame and units,
fixed point already scaled) as a tuple keyed by XDI name, in wire order; ``reported_frame``
is the frame of the first local-frame packet. GNSS packets are kept as ``(raw_bytes,)``.

Capture facts (einride testdata_1/5, MTi-G-710): GNSS PVT / SatInfo arrive in MTData2 frames
of their own (GNSS + time packets only) whose SampleTimeFine is the earlier PVT epoch, so
SampleTimeFine is not monotonic across frames; PacketCounter is. UtcTime flags read 0x37.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Callable, Iterable, Sequence
from typing import Any, ClassVar
from zlib import adler32

from drivers.base import Decoder, fast_new
from drivers.messages import ImuSample, Message

PREAMBLE = 0xFA
BID_MASTER = 0xFF
MID_MTDATA2 = 0x36
MAX_DATA_LEN = 2048  # extended-length maximum (Xsens LLCP; einride maxLengthOfExtendedData)
#: frames up to this long (preamble included) are checksummed with Adler-32 (see _decode)
_ADLER_MAX = 257
#: frame layouts kept as plans (by length; a device sends one or a few, a log of several
#: configurations more: the two MTi-G-710 captures of the tests hold 12)
_MAX_PLANS = 32
MAX_FRAME_LEN = 6 + MAX_DATA_LEN + 1

#: other MIDs (counted under ``reasons["xbus.mid_XX"]`` and skipped)
#: [MT Low-Level Communication Protocol, "Xbus message structure"]
MID_NAMES: dict[int, str] = {
    0x10: "GoToMeasurement",
    0x11: "GoToMeasurementAck",
    0x30: "GoToConfig",
    0x31: "GoToConfigAck",
    0x42: "Error",
    0xC0: "SetOutputConfiguration",
    0xC1: "SetOutputConfigurationAck",
}

PRECISIONS: dict[str, int] = {"float32": 0, "fp1220": 1, "fp1632": 2, "float64": 3}
FRAMES: dict[str, int] = {"ENU": 0x0, "NED": 0x4, "NWU": 0x8}
_FRAME_OF_BITS = {bits: name for name, bits in FRAMES.items()}
UTC_VALID = 0x04  # UtcTime flags bit 2

# value kinds
_FLOAT, _U8, _U16, _U32, _UTC, _RAW = "float", "u8", "u16", "u32", "utc", "raw"
# frame class of a packet: "S" sensor, "L" local (coordinate bits apply), "" neither
#: XDI type (XDI & 0xFFF0) -> (name, number of values, kind, frame class)
#: [MT Low-Level Communication Protocol, "MTData2"; Scottapotamas xsens_constants.h;
#: einride dataidentifier.go]
XDI_TABLE: dict[int, tuple[str, int, str, str]] = {
    0x0810: ("Temperature", 1, _FLOAT, ""),
    0x1010: ("UtcTime", 8, _UTC, ""),
    0x1020: ("PacketCounter", 1, _U16, ""),
    0x1060: ("SampleTimeFine", 1, _U32, ""),
    0x1070: ("SampleTimeCoarse", 1, _U32, ""),
    0x2010: ("Quaternion", 4, _FLOAT, "L"),
    0x2020: ("RotationMatrix", 9, _FLOAT, "L"),
    0x2030: ("EulerAngles", 3, _FLOAT, "L"),
    0x3010: ("BaroPressure", 1, _U32, ""),
    0x4010: ("DeltaV", 3, _FLOAT, "S"),
    0x4020: ("Acceleration", 3, _FLOAT, "S"),
    0x4030: ("FreeAcceleration", 3, _FLOAT, "L"),
    0x5020: ("AltitudeEllipsoid", 1, _FLOAT, ""),
    0x5030: ("PositionEcef", 3, _FLOAT, ""),
    0x5040: ("LatLon", 2, _FLOAT, ""),
    0x7010: ("GnssPvtData", 0, _RAW, ""),
    0x7020: ("GnssSatInfo", 0, _RAW, ""),
    0x8020: ("RateOfTurn", 3, _FLOAT, "S"),
    0x8030: ("DeltaQ", 4, _FLOAT, "S"),
    0xC020: ("MagneticField", 3, _FLOAT, "S"),
    0xD010: ("VelocityXYZ", 3, _FLOAT, "L"),
    0xE010: ("StatusByte", 1, _U8, ""),
    0xE020: ("StatusWord", 1, _U32, ""),
}
XDI_OF_NAME: dict[str, int] = {v[0]: k for k, v in XDI_TABLE.items()}

_FIXED_STRUCT = {
    _U8: struct.Struct(">B"),
    _U16: struct.Struct(">H"),
    _U32: struct.Struct(">I"),
    _UTC: struct.Struct(">IHBBBBBB"),
}
_FLOAT_WIDTH = (4, 4, 6, 8)
_2M20 = 2.0**-20
_2M32 = 2.0**-32
_FP1220_MAX = 2048.0
_FP1632_MAX = 32768.0

Unpack = Callable[[Any, int], tuple[Any, ...]]


def _float_unpacker(n: int, prec: int) -> tuple[Unpack, struct.Struct]:
    """Unpacker ``(buffer, offset) -> values`` for ``n`` values of precision ``prec``."""
    if prec == 0:
        st = struct.Struct(f">{n}f")
        return st.unpack_from, st
    if prec == 3:
        st = struct.Struct(f">{n}d")
        return st.unpack_from, st
    if prec == 1:
        st = struct.Struct(f">{n}i")
        raw = st.unpack_from
        return (lambda b, o: tuple([v * _2M20 for v in raw(b, o)])), st
    st = struct.Struct(">" + "Ih" * n)  # FP16.32: fraction u32 first, then int16
    raw2 = st.unpack_from

    def fp1632(b: Any, o: int) -> tuple[float, ...]:
        r = raw2(b, o)
        return tuple([(r[k + 1] * 4294967296 + r[k]) * _2M32 for k in range(0, len(r), 2)])

    return fp1632, st


# slots: where a decoded packet lands in the per-frame scratch list
_SLOT_NAMES = (
    "PacketCounter",
    "SampleTimeFine",
    "UtcTime",
    "StatusWord",
    "EulerAngles",
    "Quaternion",
    "RotationMatrix",
    "RateOfTurn",
    "Acceleration",
    "FreeAcceleration",
    "DeltaV",
    "DeltaQ",
)
_SLOT = {name: i for i, name in enumerate(_SLOT_NAMES)}
_NSLOT = len(_SLOT_NAMES)
_NO_SLOT = -1
(
    S_PC,
    S_STF,
    S_UTC,
    S_SW,
    S_EUL,
    S_QUAT,
    S_ROTM,
    S_ROT,
    S_ACC,
    S_FACC,
    S_DV,
    S_DQ,
) = range(_NSLOT)

# full XDI (with precision/coordinate bits) -> (name, unpack, expected size or -1, slot,
# frame name or None). Built once: no masking or dict building per packet.
_Entry = tuple[str, Unpack | None, int, int, str | None]
_DISPATCH: dict[int, _Entry] = {}
for _base, (_name, _n, _kind, _fcls) in XDI_TABLE.items():
    _slot = _SLOT.get(_name, _NO_SLOT)
    if _kind == _FLOAT:
        for _cbits, _fname in _FRAME_OF_BITS.items():
            for _prec in range(4):
                _unp, _st = _float_unpacker(_n, _prec)
                _DISPATCH[_base | _cbits | _prec] = (
                    _name,
                    _unp,
                    _st.size,
                    _slot,
                    _fname if _fcls == "L" else None,
                )
    elif _kind == _RAW:
        _DISPATCH[_base] = (_name, None, -1, _slot, None)
    else:
        _st = _FIXED_STRUCT[_kind]
        _DISPATCH[_base] = (_name, _st.unpack_from, _st.size, _slot, None)



def _raw_unpacker(size: int) -> Unpack:
    """The unpacker of a packet kept as raw bytes, ``size`` long."""
    return lambda b, o: (bytes(b[o : o + size]),)


# --------------------------------------------------------------------------- frame maths

#: v_n[i] = sign * v_L[src] for each row i: the P_L matrices above, as (src, sign) rows
_P_ROWS: dict[str, tuple[tuple[int, float], ...]] = {
    "ENU": ((1, 1.0), (0, 1.0), (2, -1.0)),
    "NED": ((0, 1.0), (1, 1.0), (2, 1.0)),
    "NWU": ((0, 1.0), (1, -1.0), (2, -1.0)),
}
#: Euler L -> navd: roll = roll + off (wrapped), pitch = sign * pitch, heading = h0 + hs * yaw
_EULER_MAP: dict[str, tuple[float, float, float, float]] = {
    "ENU": (0.0, -1.0, 90.0, -1.0),
    "NED": (180.0, 1.0, 0.0, 1.0),
    "NWU": (0.0, -1.0, 0.0, -1.0),
}
_R = 1.0 / math.sqrt(2.0)
Quat = tuple[float, float, float, float]
Vec = tuple[float, float, float]


def _q_enu(q: Sequence[float]) -> Quat:
    w, x, y, z = q
    return ((w + z) * _R, (x + y) * _R, (x - y) * _R, (w - z) * _R)


def _q_ned(q: Sequence[float]) -> Quat:
    w, x, y, z = q
    return (x, -w, -z, y)


def _q_nwu(q: Sequence[float]) -> Quat:
    w, x, y, z = q
    return (w, x, -y, -z)


#: q_nb = q_P * q_LS * q_D per frame; each is an involution (up to sign), used both ways
QUAT_MAP: dict[str, Callable[[Sequence[float]], Quat]] = {
    "ENU": _q_enu,
    "NED": _q_ned,
    "NWU": _q_nwu,
}


def _canon(q: Quat) -> Quat:
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def quat_local_to_ned(q_ls: Sequence[float], frame: str) -> Quat:
    """Xsens quaternion ``q_LS`` (w, x, y, z) in ``frame`` -> navd ``q_nb`` (w >= 0)."""
    return _canon(QUAT_MAP[frame](q_ls))


def quat_ned_to_local(q_nb: Sequence[float], frame: str) -> Quat:
    """navd ``q_nb`` -> the Xsens quaternion ``q_LS`` in ``frame`` (w >= 0)."""
    return _canon(QUAT_MAP[frame](q_nb))


def _wrap180(a: float) -> float:
    """Angle in degrees -> (-180, 180]."""
    if -180.0 < a <= 180.0:
        return a
    a = math.fmod(a, 360.0)
    if a > 180.0:
        a -= 360.0
    elif a <= -180.0:
        a += 360.0
    return a


def _wrap360(a: float) -> float:
    """Angle in degrees -> [0, 360)."""
    if 0.0 <= a < 360.0:
        return a
    a %= 360.0
    return 0.0 if a >= 360.0 else a


def euler_local_to_ned(rpy: Sequence[float], frame: str) -> Vec:
    """Xsens (roll, pitch, yaw) deg in ``frame`` -> navd (roll, pitch, heading) deg."""
    off, ps, h0, hs = _EULER_MAP[frame]
    r = rpy[0] + off if off else rpy[0]
    return (_wrap180(r), ps * rpy[1], _wrap360(h0 + hs * rpy[2]))


def euler_ned_to_local(roll: float, pitch: float, heading: float, frame: str) -> Vec:
    """navd (roll, pitch, heading) deg -> Xsens (roll, pitch, yaw) deg in ``frame``."""
    off, ps, h0, hs = _EULER_MAP[frame]
    return (_wrap180(roll - off), ps * pitch, _wrap180(hs * (heading - h0)))


def vec_local_to_ned(v: Sequence[float], frame: str) -> Vec:
    """A vector in L (``frame``) -> NED: ``P_L v`` (P_L is symmetric and its own inverse)."""
    (a, sa), (b, sb), (c, sc) = _P_ROWS[frame]
    return (sa * v[a], sb * v[b], sc * v[c])


vec_ned_to_local = vec_local_to_ned


def _s_to_b(v: Sequence[float]) -> Vec:
    return (v[0], -v[1], -v[2])


def matrix_local_to_ned(colmajor: Sequence[float], frame: str) -> list[list[float]]:
    """Xsens RotationMatrix (9 values, column-major ``R_LS``) -> ``R_nb`` (row lists)."""
    rows = _P_ROWS[frame]
    out = []
    for src, sign in rows:
        # row ``src`` of R_LS is (v[src], v[3+src], v[6+src]); D negates columns 1 and 2
        out.append([sign * colmajor[src], -sign * colmajor[3 + src], -sign * colmajor[6 + src]])
    return out


def matrix_ned_to_local(r_nb: Sequence[Sequence[float]], frame: str) -> tuple[float, ...]:
    """``R_nb`` -> Xsens column-major ``R_LS`` in ``frame`` (``R_LS = P_L R_nb D``)."""
    m = [[0.0] * 3 for _ in range(3)]
    for i, (src, sign) in enumerate(_P_ROWS[frame]):
        row = r_nb[src]
        m[i] = [sign * row[0], -sign * row[1], -sign * row[2]]
    return tuple(m[r][c] for c in range(3) for r in range(3))


def quat_to_matrix(q: Sequence[float]) -> list[list[float]]:
    """Unit quaternion (w, x, y, z) -> rotation matrix (rows)."""
    w, x, y, z = q
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]


def matrix_to_quat(m: Sequence[Sequence[float]]) -> Quat:
    """Rotation matrix (rows) -> unit quaternion (w >= 0), Shepperd's method."""
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = (0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s)
    elif m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = math.sqrt(max(1.0 + m[0][0] - m[1][1] - m[2][2], 1e-300)) * 2.0
        q = ((m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s)
    elif m[1][1] > m[2][2]:
        s = math.sqrt(max(1.0 + m[1][1] - m[0][0] - m[2][2], 1e-300)) * 2.0
        q = ((m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s)
    else:
        s = math.sqrt(max(1.0 + m[2][2] - m[0][0] - m[1][1], 1e-300)) * 2.0
        q = ((m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s)
    return _canon(q)


def euler_from_matrix(m: Sequence[Sequence[float]]) -> Vec:
    """``R_nb`` (rows) -> (roll, pitch, heading) deg, Z-Y-X."""
    s = -m[2][0]
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return (
        math.degrees(math.atan2(m[2][1], m[2][2])),
        math.degrees(math.asin(s)),
        _wrap360(math.degrees(math.atan2(m[1][0], m[0][0]))),
    )


def euler_from_quat(q: Sequence[float]) -> Vec:
    """``q_nb`` -> (roll, pitch, heading) deg, Z-Y-X (the quaternion need not be unit)."""
    w, x, y, z = q
    s = 2.0 * (w * y - z * x) / (w * w + x * x + y * y + z * z)
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return (
        math.degrees(math.atan2(2.0 * (w * x + y * z), w * w - x * x - y * y + z * z)),
        math.degrees(math.asin(s)),
        _wrap360(math.degrees(math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z))),
    )


def quat_from_euler(roll: float, pitch: float, heading: float) -> Quat:
    """(roll, pitch, heading) deg -> ``q_nb`` (w >= 0), Z-Y-X."""
    cr, sr = math.cos(math.radians(roll) / 2), math.sin(math.radians(roll) / 2)
    cp, sp = math.cos(math.radians(pitch) / 2), math.sin(math.radians(pitch) / 2)
    cy, sy = math.cos(math.radians(heading) / 2), math.sin(math.radians(heading) / 2)
    return _canon(
        (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        )
    )


# --------------------------------------------------------------------------- UTC

_MDAYS = (31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31)


def _days_from_civil(y: int, m: int, d: int) -> int:
    """Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's algorithm)."""
    y -= m <= 2
    era = y // 400
    yoe = y - era * 400
    doy = (153 * (m - 3 if m > 2 else m + 9) + 2) // 5 + d - 1
    return era * 146097 + yoe * 365 + yoe // 4 - yoe // 100 + doy - 719468


def _civil_from_days(z: int) -> tuple[int, int, int]:
    z += 719468
    era = z // 146097
    doe = z - era * 146097
    yoe = (doe - doe // 1460 + doe // 36524 - doe // 146096) // 365
    doy = doe - (365 * yoe + yoe // 4 - yoe // 100)
    mp = (5 * doy + 2) // 153
    d = doy - (153 * mp + 2) // 5 + 1
    m = mp + 3 if mp < 10 else mp - 9
    return yoe + era * 400 + (m <= 2), m, d


def utc_to_unix(utc: Sequence[int]) -> float | None:
    """UtcTime tuple (ns, year, month, day, hour, minute, second, flags) -> UNIX s, or None
    when the flags do not mark UTC valid or a field is out of range."""
    ns, year, month, day, hour, minute, sec, flags = utc
    if not flags & UTC_VALID:
        return None
    if not (1 <= month <= 12 and day >= 1 and hour < 24 and minute < 60 and sec <= 60):
        return None
    leap = month == 2 and (year % 4 == 0 and (year % 100 != 0 or year % 400 == 0))
    if day > _MDAYS[month - 1] + leap or ns >= 1_000_000_000:
        return None
    return _days_from_civil(year, month, day) * 86400 + hour * 3600 + minute * 60 + sec + ns * 1e-9


def unix_to_utc(t: float, flags: int = 0x07) -> tuple[int, ...]:
    """UNIX s -> UtcTime tuple (ns rounded to the nearest nanosecond)."""
    sec = math.floor(t)
    ns = round((t - sec) * 1e9)
    if ns >= 1_000_000_000:
        sec, ns = sec + 1, ns - 1_000_000_000
    days, rem = divmod(int(sec), 86400)
    y, m, d = _civil_from_days(days)
    return (ns, y, m, d, rem // 3600, rem // 60 % 60, rem % 60, flags)


# --------------------------------------------------------------------------- decoder


#: ``clock`` option values
CLOCKS = ("rx", "utc", "sample_time_fine")
STF_HZ = 10_000  # SampleTimeFine ticks per second [MT Low Level Communication Protocol]
STF_WRAP = 1 << 32
STF_DRIFT = 1e-4  # the envelope may rise 100 ppm: MT crystal vs host clock
STF_REANCHOR_S = 5.0  # a frame this much later than the envelope: the MT clock jumped


_new_imu = fast_new(ImuSample)
_IMU_ORDER = (
    "t_rx", "t_valid", "packet_counter", "sample_time_fine", "utc_unix", "roll_deg",
    "pitch_deg", "heading_deg", "quat_nb", "rate_body_radps", "accel_body_mps2",
    "free_accel_ned_mps2", "delta_v_body_mps", "delta_q", "status_word", "reported_frame",
    "reported",
)  # fmt: skip
if tuple(f.name for f in dataclasses.fields(ImuSample))[: len(_IMU_ORDER)] != _IMU_ORDER:
    raise TypeError("ImuSample's fields moved: update XsensDecoder._sample's call")


class XsensDecoder(Decoder):
    """Streaming Xbus decoder; one :class:`ImuSample` per checksum-valid MTData2 frame.

    Options: ``latency_s`` (port latency for ``t_valid`` from ``t_rx``), ``clock``:
    ``"rx"`` (default, ``t_valid = t_rx - latency_s``), ``"utc"`` (the frame's UtcTime
    when present and flagged valid, else the rx time, counted as ``xbus.utc_fallback``) or
    ``"sample_time_fine"`` (the MT's 10 kHz sample clock anchored to the host clock, which
    removes the UART read jitter: several frames of one read get their true spacing; see
    :meth:`_stf_time`). ``sample_time_fine`` is always passed on in the message.

    Stats: ``frames`` = every checksum-valid Xbus frame; other MIDs are counted under
    ``reasons["xbus.mid_XX"]`` (an Error 0x42 also under ``xbus.error_XX``); unknown XDIs in
    ``unknown_records`` and ``reasons["xbus.xdi_XXXX"]``; a checksum-valid MTData2 frame
    whose packets do not tile its payload exactly is a false sync (``parse_errors``,
    resync one byte on).
    """

    name: ClassVar[str] = "xsens_mtdata2"
    max_frame: ClassVar[int] = MAX_FRAME_LEN

    def __init__(self, latency_s: float = 0.0, clock: str = "rx") -> None:
        super().__init__(latency_s=latency_s)
        if clock not in CLOCKS:
            raise ValueError(f"clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
        self.clock_utc = clock == "utc"
        self.clock_stf = clock == "sample_time_fine"
        self._stf_last: int | None = None  # last raw SampleTimeFine (u32)
        self._stf_ticks = 0  # unwrapped SampleTimeFine
        #: MTData2 length -> the plan of the last frame of that length (see _keep_plan)
        self._plans: dict[int, tuple[Any, ...]] = {}
        self._stf_offset: float | None = None  # host UTC - sensor time, lower envelope

    def _stf_time(self, stf: int, t_rx: float) -> float:
        """``t_valid`` from SampleTimeFine (10 kHz ticks of the MT's own clock), anchored to
        the host clock by the lower envelope of ``t_rx - sensor time``: a frame can arrive
        late (queued behind others in a UART read, a busy host) but never early, so the
        smallest offset seen is the transport delay floor. The envelope rises by at most
        ``STF_DRIFT`` s/s (crystal drift between the MT and the host) and re-anchors after
        a jump of the MT's clock (a restart). Deterministic: a function of bytes and t_rx.
        """
        if self._stf_last is None:
            self._stf_ticks = stf
        else:
            d = (stf - self._stf_last) % STF_WRAP
            if d >= STF_WRAP // 2:
                d -= STF_WRAP  # an earlier sample (GNSS frames carry their fix time)
            self._stf_ticks += d
            if d > 0 and self._stf_offset is not None:
                self._stf_offset += STF_DRIFT * d / STF_HZ
        self._stf_last = stf
        ts = self._stf_ticks / STF_HZ
        cand = t_rx - ts
        off = self._stf_offset
        if off is None or cand < off or cand - off > STF_REANCHOR_S:
            if off is not None and cand - off > STF_REANCHOR_S:
                self.stats.count("xbus.stf_reanchor")
            self._stf_offset = off = cand
        return ts + off

    def _decode(self) -> list[Message]:
        buf = self.buf
        data = buf.data
        n = len(data)
        # the usual pass that completes nothing: a frame's first bytes at the buffer's
        # start (a read ends mid-frame): what the scan below concludes, without it
        if n >= 4 and data[0] == PREAMBLE and data[1] == BID_MASTER and data[3] != 0xFF:
            end = data[3] + 5
            if end > n:
                buf.need = end
                return []
        stats = self.stats
        out: list[Message] = []
        pos = 0
        skipped = 0
        need = 0  # bytes the frame at pos needs before it can be judged
        while True:
            i = data.find(PREAMBLE, pos)
            if i < 0:
                skipped += n - pos
                pos = n
                break
            skipped += i - pos
            pos = i
            if n - i < 4:
                need = 4
                break
            if data[i + 1] != BID_MASTER:
                pos = i + 1
                skipped += 1
                continue
            length = data[i + 3]
            hdr = 4
            if length == 0xFF:
                if n - i < 6:
                    need = 6
                    break
                length = (data[i + 4] << 8) | data[i + 5]
                hdr = 6
                if length < 255 or length > MAX_DATA_LEN:
                    stats.length_errors += 1
                    pos = i + 1
                    skipped += 1
                    continue
            end = i + hdr + length + 1
            if end > n:
                need = end - i
                break
            body = data[i + 1 : end]
            # the byte sum mod 256 must be 0; up to 256 bytes the sum is Adler-32's first
            # half minus 1 exactly (it stays below 65521: RFC 1950, 8.2), in C
            if ((adler32(body) & 0xFFFF) - 1 if end - i <= _ADLER_MAX else sum(body)) & 0xFF:
                stats.checksum_errors += 1
                pos = i + 1
                skipped += 1
                continue
            mid = data[i + 2]
            if mid == MID_MTDATA2:
                msg = self._mtdata2(data, i + hdr, end - 1, buf.t_at(i))
                if msg is None:  # checksum-valid but not a tiling of packets: false sync
                    pos = i + 1
                    skipped += 1
                    continue
                out.append(msg)
            else:
                key = f"xbus.mid_{mid:02X}"
                stats.reasons[key] = stats.reasons.get(key, 0) + 1
                if mid == 0x42 and length >= 1:
                    stats.count(f"xbus.error_{data[i + hdr]:02X}")
            stats.frames += 1
            pos = end
        if skipped:
            stats.discarded_bytes += skipped
        buf.consume(pos)
        buf.need = need
        return out

    def _mtdata2(self, data: bytearray, j: int, endp: int, t_rx: float) -> ImuSample | None:
        """Parse MTData2 packets in ``data[j:endp]``; None when they do not tile it."""
        plan = self._plans.get(endp - j)
        if plan is not None:
            heads, want, unpackers, names, slot_of, frames, rframe = plan
            if heads(data, j) == want:  # the packets (XDI, size) of the frame before
                vals = [unpack(data, j + o) for unpack, o in unpackers]
                slots: list[Any] = [None] * _NSLOT
                for k, slot in slot_of:
                    slots[slot] = vals[k]
                reported = dict(zip(names, vals, strict=True))
                return self._sample(slots, frames, reported, rframe, t_rx)
        return self._mtdata2_walk(data, j, endp, t_rx)

    def _mtdata2_walk(
        self, data: bytearray, j: int, endp: int, t_rx: float
    ) -> ImuSample | None:
        """:meth:`_mtdata2` packet by packet; a frame whose packets are all known and of
        their size leaves its layout as the plan for the next frame of its length."""
        stats = self.stats
        j0 = j
        layout: list[tuple[int, int, int, _Entry]] | None = []  # payload offset, XDI, size, entry
        slots: list[Any] = [None] * _NSLOT
        frames: list[str | None] = [None] * _NSLOT
        reported: dict[str, Any] = {}
        rframe: str | None = None
        dispatch = _DISPATCH
        while j < endp:
            if j + 3 > endp:
                stats.parse_errors += 1
                stats.count("xbus.packet_tiling")
                return None
            xdi = (data[j] << 8) | data[j + 1]
            size = data[j + 2]
            j += 3
            if j + size > endp:
                stats.parse_errors += 1
                stats.count("xbus.packet_tiling")
                return None
            ent = dispatch.get(xdi)
            if ent is None:
                stats.unknown_records += 1
                stats.count(f"xbus.xdi_{xdi:04X}")
                j += size
                layout = None
                continue
            name, unpack, want, slot, fname = ent
            if want < 0:
                vals: tuple[Any, ...] = (bytes(data[j : j + size]),)
            elif size != want:
                stats.parse_errors += 1
                stats.count(f"xbus.size_{name}")
                j += size
                layout = None
                continue
            else:
                vals = unpack(data, j)  # type: ignore[misc]
            if layout is not None:
                layout.append((j - j0, xdi, size, ent))
            j += size
            reported[name] = vals
            if slot >= 0:
                slots[slot] = vals
                frames[slot] = fname
            if fname is not None and rframe is None:
                rframe = fname
        if layout is not None and len(set(name for *_, (name, *_) in layout)) == len(layout):
            self._keep_plan(endp - j0, layout, frames, rframe)
        return self._sample(slots, frames, reported, rframe, t_rx)

    def _keep_plan(
        self,
        length: int,
        layout: list[tuple[int, int, int, _Entry]],
        frames: list[str | None],
        rframe: str | None,
    ) -> None:
        """The plan of a frame ``length`` bytes long: one struct reading every packet's
        XDI and size (compared with these), each packet's unpacker at its offset."""
        fmt = ">" + "".join(f"HB{size}x" for _, _, size, _ in layout)
        want = tuple(v for _, xdi, size, _ in layout for v in (xdi, size))
        unpackers: list[tuple[Unpack, int]] = []
        for off, _, size, (_, unpack, wsize, _, _) in layout:
            if wsize < 0:  # raw bytes: the packet as it is
                unpackers.append((_raw_unpacker(size), off))
            else:
                unpackers.append((unpack, off))  # type: ignore[arg-type]
        names = tuple(ent[0] for *_, ent in layout)
        slot_of = tuple((k, ent[3]) for k, (*_, ent) in enumerate(layout) if ent[3] >= 0)
        if len(self._plans) >= _MAX_PLANS:
            self._plans.clear()
        self._plans[length] = (
            struct.Struct(fmt).unpack_from, want, unpackers, names, slot_of, frames, rframe
        )

    def _sample(
        self,
        slots: list[Any],
        frames: list[str | None],
        reported: dict[str, Any],
        rframe: str | None,
        t_rx: float,
    ) -> ImuSample:
        isfinite = math.isfinite
        bad = 0
        pc = slots[S_PC]
        stf = slots[S_STF]
        sw = slots[S_SW]
        utc = slots[S_UTC]
        utc_unix = utc_to_unix(utc) if utc is not None else None
        roll = pitch = heading = None
        quat = None
        v = slots[S_QUAT]
        if v is not None:
            # a unit quaternion; NaN fails the test, and the bound keeps the frame maps
            # and euler_from_quat (which divides by the norm) finite
            if 0.25 < v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3] < 4.0:
                quat = _canon(QUAT_MAP[frames[S_QUAT]](v))  # type: ignore[index]
            else:
                bad += 1
        rot_nb = None
        v = slots[S_ROTM]
        if v is not None:
            if all(-1.5 <= x <= 1.5 for x in v):  # a rotation matrix; NaN fails
                rot_nb = matrix_local_to_ned(v, frames[S_ROTM])  # type: ignore[arg-type]
                if quat is None:
                    quat = matrix_to_quat(rot_nb)
            else:
                bad += 1
        v = slots[S_EUL]
        if v is not None:
            if isfinite(v[0] + v[1] + v[2]):
                roll, pitch, heading = euler_local_to_ned(v, frames[S_EUL])  # type: ignore[arg-type]
            else:
                bad += 1
        if heading is None:
            if quat is not None:
                roll, pitch, heading = euler_from_quat(quat)
            elif rot_nb is not None:
                roll, pitch, heading = euler_from_matrix(rot_nb)
        vecs: list[Vec | None] = [None, None, None, None]
        for k, slot in enumerate((S_ROT, S_ACC, S_DV, S_FACC)):
            v = slots[slot]
            if v is None:
                continue
            if not isfinite(v[0] + v[1] + v[2]):
                bad += 1
            elif slot == S_FACC:
                vecs[k] = vec_local_to_ned(v, frames[slot])  # type: ignore[arg-type]
            else:
                vecs[k] = (v[0], -v[1], -v[2])
        dq = None
        v = slots[S_DQ]
        if v is not None:
            if isfinite(v[0] + v[1] + v[2] + v[3]):
                dq = (v[0], v[1], -v[2], -v[3])
            else:
                bad += 1
        if bad:
            self.stats.invalid_values += bad
        t_valid = t_rx - self.latency_s
        if self.clock_utc:
            if utc_unix is not None:
                t_valid = utc_unix
            else:
                self.stats.count("xbus.utc_fallback")
        elif self.clock_stf:
            if stf is not None:
                t_valid = self._stf_time(stf[0], t_rx) - self.latency_s
            else:
                self.stats.count("xbus.stf_fallback")
        # positional, in ImuSample's field order (checked at import): keywords cost more
        return _new_imu(
            t_rx, t_valid, pc[0] if pc is not None else None,
            stf[0] if stf is not None else None, utc_unix, roll, pitch, heading, quat,
            vecs[0], vecs[1], vecs[3], vecs[2], dq, sw[0] if sw is not None else None, rframe,
            reported,
        )  # fmt: skip


# --------------------------------------------------------------------------- encoder


def encode_frame(mid: int, data: bytes, bid: int = BID_MASTER) -> bytes:
    """One Xbus frame ``FA BID MID LEN [LENH LENL] DATA CS`` (extended when len > 254)."""
    n = len(data)
    if n > MAX_DATA_LEN:
        raise ValueError(f"Xbus data of {n} bytes exceeds the {MAX_DATA_LEN}-byte maximum")
    bid &= 0xFF
    mid &= 0xFF
    head = bytes((bid, mid, n)) if n < 255 else bytes((bid, mid, 0xFF, n >> 8, n & 0xFF))
    body = head + bytes(data)
    return b"\xfa" + body + bytes(((-sum(body)) & 0xFF,))


def _pack_floats(vals: Sequence[float], prec: int) -> bytes:
    n = len(vals)
    try:
        if prec == 0:
            return struct.pack(f">{n}f", *vals)
        if prec == 3:
            return struct.pack(f">{n}d", *vals)
        if prec == 1:
            ints = []
            for v in vals:
                if not -_FP1220_MAX <= v < _FP1220_MAX:
                    raise ValueError(f"{v!r} is outside the FP12.20 range")
                ints.append(min(round(v * 2**20), 2**31 - 1))
            return struct.pack(f">{n}i", *ints)
        parts: list[int] = []
        for v in vals:
            if not -_FP1632_MAX <= v < _FP1632_MAX:
                raise ValueError(f"{v!r} is outside the FP16.32 range")
            i = min(round(v * 2**32), 2**47 - 1)
            parts += (i & 0xFFFFFFFF, i >> 32)
        return struct.pack(">" + "Ih" * n, *parts)
    except (OverflowError, struct.error) as exc:
        raise ValueError(f"cannot encode {vals!r}: {exc}") from None


def _need3(v: Any) -> Vec | None:
    return None if v is None else (v[0], v[1], v[2])


#: navd field(s) -> vendor values in ``frame`` (None when the sample lacks them)
_FROM_NAVD: dict[str, Callable[[ImuSample, str], tuple[Any, ...] | None]] = {
    "PacketCounter": lambda m, f: None if m.packet_counter is None else (m.packet_counter,),
    "SampleTimeFine": lambda m, f: None if m.sample_time_fine is None else (m.sample_time_fine,),
    "UtcTime": lambda m, f: None if m.utc_unix is None else unix_to_utc(m.utc_unix),
    "StatusWord": lambda m, f: None if m.status_word is None else (m.status_word,),
    "EulerAngles": lambda m, f: (
        None
        if m.roll_deg is None or m.pitch_deg is None or m.heading_deg is None
        else euler_ned_to_local(m.roll_deg, m.pitch_deg, m.heading_deg, f)
    ),
    "Quaternion": lambda m, f: None if m.quat_nb is None else quat_ned_to_local(m.quat_nb, f),
    "RotationMatrix": lambda m, f: (
        None if m.quat_nb is None else matrix_ned_to_local(quat_to_matrix(m.quat_nb), f)
    ),
    "RateOfTurn": lambda m, f: None if m.rate_body_radps is None else _s_to_b(m.rate_body_radps),
    "Acceleration": lambda m, f: None if m.accel_body_mps2 is None else _s_to_b(m.accel_body_mps2),
    "DeltaV": lambda m, f: None if m.delta_v_body_mps is None else _s_to_b(m.delta_v_body_mps),
    "FreeAcceleration": lambda m, f: (
        None if m.free_accel_ned_mps2 is None else vec_ned_to_local(m.free_accel_ned_mps2, f)
    ),
    "DeltaQ": lambda m, f: (
        None if m.delta_q is None else (m.delta_q[0], m.delta_q[1], -m.delta_q[2], -m.delta_q[3])
    ),
}
#: packet order for a sample without ``reported`` (the order testdata_1 is configured in)
DEFAULT_OUTPUTS: tuple[str, ...] = (
    "PacketCounter",
    "SampleTimeFine",
    "UtcTime",
    "StatusWord",
    "EulerAngles",
    "Quaternion",
    "Acceleration",
    "FreeAcceleration",
    "DeltaV",
    "RateOfTurn",
    "DeltaQ",
)


def encode(
    msg: ImuSample,
    *,
    precision: str = "float32",
    frame: str | None = None,
    outputs: Iterable[str] | None = None,
    use_reported: bool = True,
) -> bytes:
    """Encode ``msg`` as one MTData2 frame (``FA FF 36 ...``, extended length when needed).

    - ``precision``: ``"float32"`` (default), ``"fp1220"``, ``"fp1632"`` or ``"float64"``,
      for every floating-point packet (integer packets have one format).
    - ``frame``: ``"ENU"`` (Xsens default), ``"NED"`` or ``"NWU"``: the local frame of the
      orientation / free-acceleration packets; default ``msg.reported_frame`` or ENU.
    - ``outputs``: XDI names (``XDI_TABLE``) in wire order. Default: the packets of
      ``msg.reported`` in their order (so a decoded sample re-encodes to the same packet
      set), or, for a sample with empty ``reported``, one packet per non-None field in
      ``DEFAULT_OUTPUTS`` order. Names the sample has no value for are left out.
    - Values: with ``use_reported`` (default) a packet in ``msg.reported`` is sent as
      reported (local-frame packets only when ``frame == msg.reported_frame``), so
      ``encode(decode(frame))`` gives the frame back byte for byte; otherwise it is derived
      from the navd fields by the inverse conversions of the module docstring. Packets
      with no navd field (Temperature, MagneticField, BaroPressure, GNSS...) come only from
      ``reported``. After editing the navd fields of a decoded sample
      (``dataclasses.replace``), pass ``use_reported=False`` or the old values win.

    The simulator: ``encode(ImuSample(t, t, packet_counter=k, sample_time_fine=..., roll_deg=...,
    pitch_deg=..., heading_deg=..., rate_body_radps=..., accel_body_mps2=...))`` per 10 ms.
    Raises ValueError for an unknown option, an out-of-range value or data over 2048 bytes.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {sorted(PRECISIONS)}, got {precision!r}")
    frame = frame or msg.reported_frame or "ENU"
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {sorted(FRAMES)}, got {frame!r}")
    prec = PRECISIONS[precision]
    rep = msg.reported if use_reported else {}
    same_frame = msg.reported_frame == frame
    names: Iterable[str]
    if outputs is not None:
        names = outputs
    elif rep:
        names = list(rep)
    else:
        names = DEFAULT_OUTPUTS
    payload = bytearray()
    for name in names:
        base = XDI_OF_NAME.get(name)
        if base is None:
            raise ValueError(f"unknown MTData2 output {name!r}")
        _, _n, kind, fcls = XDI_TABLE[base]
        vals: tuple[Any, ...] | None = None
        if name in rep and (fcls != "L" or same_frame):
            vals = tuple(rep[name])
        elif name in _FROM_NAVD:
            vals = _FROM_NAVD[name](msg, frame)
        if vals is None:
            continue
        xdi = base
        if kind == _FLOAT:
            if len(vals) != _n:
                raise ValueError(f"{name} needs {_n} values, got {len(vals)}")
            xdi |= prec | (FRAMES[frame] if fcls == "L" else 0)
            body = _pack_floats(vals, prec)
        elif kind == _RAW:
            body = bytes(vals[0])
        else:
            try:
                body = _FIXED_STRUCT[kind].pack(*vals)
            except struct.error as exc:
                raise ValueError(f"cannot encode {name} {vals!r}: {exc}") from None
        if len(body) > 255:
            raise ValueError(f"{name} packet of {len(body)} bytes exceeds 255")
        payload += bytes((xdi >> 8, xdi & 0xFF, len(body)))
        payload += body
    return encode_frame(MID_MTDATA2, bytes(payload))


__all__ = [
    "DEFAULT_OUTPUTS",
    "FRAMES",
    "PRECISIONS",
    "XDI_TABLE",
    "XsensDecoder",
    "encode",
    "encode_frame",
    "euler_from_quat",
    "euler_local_to_ned",
    "euler_ned_to_local",
    "matrix_local_to_ned",
    "matrix_ned_to_local",
    "quat_from_euler",
    "quat_local_to_ned",
    "quat_ned_to_local",
    "quat_to_matrix",
    "unix_to_utc",
    "utc_to_unix",
    "vec_local_to_ned",
]
