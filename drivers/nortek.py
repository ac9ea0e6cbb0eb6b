"""Nortek DVL1000 / DVL500 binary output: the ``0xA5`` datagram and its bottom-track record
(data format DF21, record ID ``0x1B``): streaming decoder and byte-exact encoder.

Layout (little-endian; docs/protocols.md, Nortek DVL):

- **Header** (10 bytes), Nortek "Signature Integrator's Guide" (2017) section 6.1, "C-style
  Header Struct Definition": ``sync 0xA5 | hdrSize u8 (10) | ID u8 | family u8 | dataSize
  u16 | dataChecksum u16 | hdrChecksum u16``. **Checksum** (section 6.1.1): the 16-bit sum
  of the little-endian 16-bit words, initialised to ``0xB58C``, an odd last byte added as
  ``byte << 8``; the header checksum covers the header's first 8 bytes, the data checksum
  the ``dataSize`` data bytes. The WHOI vectors obey both.
- **Bottom-track record** (ID ``0x1B``, 212 bytes; :data:`BT_FIELDS`): version, offset of
  data (36: the velocity array's offset), serial number, date and time (``struct tm``:
  years since 1900, months from 0) with 100-µs counts, number of beams, error word, status
  word, sound speed (m/s), temperature (°C), pressure (bar), then float32 per beam:
  velocity (m/s), distance (m), figure of merit (m/s), DT1 (trigger to the centre of the
  bottom echo, s), DT2 (start of the output to the centre of the bottom echo, s), duration
  of the velocity estimate (s); and the same six for X, Y, Z1, Z2. The field order is the
  Nortek DVL Integrator's Guide "DVL Bottom Track Data Record (DF21)" as WHOI's ds_sensors
  (``nortekdvl1000_structs.h``) and the open ``DVLformat21_t`` parsers implement it; the
  status bits (:data:`STATUS_BITS`) are those parsers' ``DVLstatus`` bitfield. The
  capture confirms the sizes (24 + 47 x 4 = 212 bytes), the offset of data and the values
  (1500.0 m/s, 21.96 °C, the -32.768 invalid velocity, FOM 10.0 without bottom lock).
- **Invalid values**: a velocity of -32.768 m/s (``INVALID_VELOCITY``) or a cleared
  status bit marks a component invalid; a distance of 0 or a cleared bit, a beam without
  a distance; a FOM of 10.0 or more (the capture's "no estimate") or a cleared bit, no FOM.

Sign and frame: Nortek's "DVL" operations manual (2017), section 6.2 "Coordinate System":
beam velocities are positive when the motion is towards the transducer, and "a positive
velocity in the X-direction goes in the direction of the X-axis arrow": the DVL reports
its own motion (like PD6, unlike PD0 bottom track), so ``vel_mps`` is NOT negated. XYZ is
the instrument's own right-handed frame (X along the arrow on the housing, Z along the
instrument axis out of the transducer face, Nortek's convention "independent of whether
the instrument points up or down"): ``vel_frame = "instrument"``, with ``vel_mps = (X,
Y, (Z1 + Z2) / 2)`` (the mean of the valid ones; Z1 from beams 1 and 3, Z2 from 2 and 4).
A down-looking unit with its X arrow forward has instrument = body axes (mounting
``rotation_deg (0, 0, 0)``). The sign is the manual's; the one public capture has no
bottom lock, so ``tests/test_nortek.py`` checks the valid bits, offsets and sign on bytes
laid out from an independent DF21 parser's documented offsets and bit numbers.

Validity: ``vel_mps`` is valid when X, Y and at least one of Z1/Z2 are (status bits 12-15
and a value other than -32.768). ``range_m``: per-beam distances (the distance along the
instrument axis, WHOI: ``range = distBeam / cos(beam angle)``); ``altitude_m`` their mean
over the valid beams. ``sigma_mps``: the largest FOM of the components used (the FOM is
Nortek's estimate of the velocity's standard deviation, m/s): a 1-sigma per axis that
does not understate any axis.

**Invalid sound speed.** A DVL's velocities and distances scale with the sound speed it
used. A record whose sound speed is not finite or outside ``[min_sound_speed_mps,
max_sound_speed_mps]`` (1300..1700 by default; seawater and fresh water are 1400..1600)
has its velocity, ranges, altitude and sigma **refused** (None), counted
(``nortek.sound_speed_invalid``, ``invalid_values``); its ensemble keeps the wire value so
the navigator sees why. The WHOI "badsoundspeed" vector is not such a record: its sound
speed (1499.5) is plausible but was edited into the datagram without recomputing the data
checksum (0xFD0C computed, 0x0D0C carried), so it is refused as a checksum error. WHOI's
own parser accepts it because its checksum routine always returns non-zero.

Time of validity, option ``clock``:

- ``"rx"`` (default): ``t_valid = t_rx + DT2 - latency_s``, DT2 of X (start of the output
  to the centre of the bottom echo, negative: -0.135 s in the capture): the echo time on
  the host's clock, whatever the DVL's clock says. A DT2 that is not finite or outside
  [-10, 0] s falls back to ``t_rx - latency_s`` (counted ``nortek.dt2_invalid``).
- ``"sensor"``: the record's own date and time (``DvlEnsemble.rtc_unix``), which is UTC
  only if someone set the DVL's clock; an impossible date falls back to rx (counted
  ``nortek.rtc_invalid``).

Messages per bottom-track record: :class:`DvlEnsemble` (temperature, sound speed,
``pressure_dbar`` = 10 x the wire's bar, ``rtc_unix``, ``num_beams``, ``bit_result`` = the
error word; no attitude: DF21 carries none) then :class:`DvlVelocity` ``kind="bottom"``
(``reported_mps`` = X, Y, Z1, Z2 as on the wire, None for -32.768). Every field of the
last record is in :attr:`NortekDecoder.last_record` (:class:`BottomTrack`). Other record
IDs (water track, current profile, string replies) are counted (``nortek.id_0xNN``) and
skipped. A processing-capacity bit (bits 20-22, "idles less than 3/6/12 %") is counted
(``nortek.proc_idle_N``): the DVL is running out of time.
"""

from __future__ import annotations

import calendar
import math
import struct
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import ClassVar
from zlib import adler32

from drivers.base import Decoder, fast_new
from drivers.messages import DvlEnsemble, DvlVelocity, Message

__all__ = [
    "BT_FIELDS",
    "BT_ID",
    "HEADER_SIZE",
    "INVALID_VELOCITY",
    "STATUS_BITS",
    "SYNC",
    "BottomTrack",
    "NortekDecoder",
    "bottom_track_from_messages",
    "checksum",
    "encode",
    "encode_datagram",
    "encode_record",
    "f32",
    "parse_bottom_track",
    "status_flags",
]

# --------------------------------------------------------------------------- protocol tables

SYNC = 0xA5
HEADER_SIZE = 10
#: record ID of the DVL bottom-track data record (DF21); family byte of the DVL output
BT_ID = 0x1B
FAMILY = 0x10
#: the checksum's initial value (Signature Integrator's Guide 6.1.1)
CHECKSUM_SEED = 0xB58C
#: the value of an invalid velocity (m/s); float32 of -32.768
INVALID_VELOCITY = -32.768
#: a figure of merit at or above this means "no estimate" (10.0 in the WHOI capture)
FOM_INVALID = 10.0

#: the DF21 record, in wire order: (field, struct code, count). Units in the names.
BT_FIELDS: tuple[tuple[str, str, int], ...] = (
    ("version", "B", 1),
    ("offset_of_data", "B", 1),
    ("serial_number", "I", 1),
    ("year", "B", 1),  # years since 1900
    ("month", "B", 1),  # 0 = January
    ("day", "B", 1),
    ("hour", "B", 1),
    ("minute", "B", 1),
    ("second", "B", 1),
    ("microsec100", "H", 1),  # 100-µs counts
    ("num_beams", "H", 1),
    ("error", "I", 1),
    ("status", "I", 1),
    ("sound_speed_mps", "f", 1),
    ("temperature_c", "f", 1),
    ("pressure_bar", "f", 1),
    ("vel_beam_mps", "f", 4),
    ("dist_beam_m", "f", 4),
    ("fom_beam_mps", "f", 4),
    ("dt1_beam_s", "f", 4),
    ("dt2_beam_s", "f", 4),
    ("vel_est_beam_s", "f", 4),
    ("vel_xyz_mps", "f", 4),  # X, Y, Z1, Z2
    ("fom_xyz_mps", "f", 4),
    ("dt1_xyz_s", "f", 4),
    ("dt2_xyz_s", "f", 4),
    ("vel_est_xyz_s", "f", 4),
)
_BT = struct.Struct("<" + "".join(f"{n}{c}" if n > 1 else c for _f, c, n in BT_FIELDS))
BT_SIZE = _BT.size  # 212
#: offset of the first velocity (``offsetOfData``): after the 12 leading fields
OFFSET_OF_DATA = 36

#: status word bits: name -> (first bit, number of bits) [DVLstatus bitfield]
STATUS_BITS: dict[str, tuple[int, int]] = {
    "beam_velocity_valid": (0, 4),  # bit k: beam k+1
    "beam_distance_valid": (4, 4),
    "beam_fom_valid": (8, 4),
    "xyz_velocity_valid": (12, 4),  # X, Y, Z1, Z2
    "xyz_fom_valid": (16, 4),
    "proc_idle_3": (20, 1),  # the processor idles less than 3 % of the time
    "proc_idle_6": (21, 1),
    "proc_idle_12": (22, 1),
    "wakeup_state": (28, 4),  # Signature guide: 0 bad power, 1 power applied, 2 break, 3 RTC
}
_X_VALID, _Y_VALID, _Z1_VALID, _Z2_VALID = (1 << 12, 1 << 13, 1 << 14, 1 << 15)
_PROC_BITS = ((1 << 20, "nortek.proc_idle_3"), (1 << 21, "nortek.proc_idle_6"),
              (1 << 22, "nortek.proc_idle_12"))  # fmt: skip
_PROC_MASK = 0x700000

_HDR = struct.Struct("<BBBBHHH")
_U16_STRUCTS: dict[int, struct.Struct] = {}
CLOCKS = ("rx", "sensor")
#: the largest data size accepted by default (a DF21 record is 212 bytes)
DEFAULT_MAX_DATA_BYTES = 2048
#: a DT2 outside this range (s) is not the time from the echo to the output
_DT2_RANGE = (-10.0, 0.0)

_new_velocity = fast_new(DvlVelocity)
_new_ensemble = fast_new(DvlEnsemble)


def checksum(data: bytes | bytearray | memoryview) -> int:
    """Nortek checksum of ``data``: 0xB58C + the sum of its little-endian u16 words (an
    odd last byte counts as ``byte << 8``), mod 65536 [Signature Integrator's Guide 6.1.1]."""
    size = len(data)
    m = size - (size & 1)  # the bytes that make whole words
    if m <= 512:
        # the words' sum is their low bytes' sum + 256 x their high bytes' sum; each of
        # at most 256 bytes is Adler-32's first half minus 1 exactly (below 65521: RFC
        # 1950, 8.2), in C: no tuple of words
        b = data if type(data) is bytes else bytes(data)
        s = (CHECKSUM_SEED + (adler32(b[0:m:2]) & 0xFFFF) - 1
             + (((adler32(b[1:m:2]) & 0xFFFF) - 1) << 8))
    else:
        n = m // 2
        st = _U16_STRUCTS.get(n)
        if st is None:
            st = _U16_STRUCTS.setdefault(n, struct.Struct(f"<{n}H"))
        s = CHECKSUM_SEED + sum(st.unpack_from(data))
    if size & 1:
        s += data[-1] << 8
    return s & 0xFFFF


_F32 = struct.Struct("<f")


def f32(x: float) -> float:
    """``x`` rounded to the nearest float32 (the values a record can hold)."""
    v: float = _F32.unpack(_F32.pack(x))[0]
    return v


def status_flags(status: int) -> dict[str, int]:
    """The status word split into :data:`STATUS_BITS` fields."""
    return {k: (status >> b) & ((1 << n) - 1) for k, (b, n) in STATUS_BITS.items()}


# --------------------------------------------------------------------------- the record


@dataclass(frozen=True, slots=True)
class BottomTrack:
    """Every field of a DF21 bottom-track record, as on the wire (floats are the float32
    values; tuples per beam 1..4, or X, Y, Z1, Z2)."""

    version: int
    offset_of_data: int
    serial_number: int
    year: int
    month: int
    day: int
    hour: int
    minute: int
    second: int
    microsec100: int
    num_beams: int
    error: int
    status: int
    sound_speed_mps: float
    temperature_c: float
    pressure_bar: float
    vel_beam_mps: tuple[float, float, float, float]
    dist_beam_m: tuple[float, float, float, float]
    fom_beam_mps: tuple[float, float, float, float]
    dt1_beam_s: tuple[float, float, float, float]
    dt2_beam_s: tuple[float, float, float, float]
    vel_est_beam_s: tuple[float, float, float, float]
    vel_xyz_mps: tuple[float, float, float, float]
    fom_xyz_mps: tuple[float, float, float, float]
    dt1_xyz_s: tuple[float, float, float, float]
    dt2_xyz_s: tuple[float, float, float, float]
    vel_est_xyz_s: tuple[float, float, float, float]

    def time_unix(self) -> float | None:
        """The record's date and time as UNIX seconds (None for an impossible date)."""
        return _record_time(self)


_new_record = fast_new(BottomTrack)


def parse_bottom_track(data: bytes | bytearray | memoryview) -> BottomTrack:
    """The first :data:`BT_SIZE` bytes of a record's data -> :class:`BottomTrack`
    (``struct.error`` if shorter)."""
    v = _BT.unpack_from(data)
    return _new_record(
        *v[:16],
        v[16:20], v[20:24], v[24:28], v[28:32], v[32:36], v[36:40],
        v[40:44], v[44:48], v[48:52], v[52:56], v[56:60],
    )  # fmt: skip


def _record_time(r: BottomTrack) -> float | None:
    if not (r.month < 12 and 1 <= r.day <= 31 and r.hour < 24 and r.minute < 60
            and r.second < 60 and r.microsec100 < 10_000):  # fmt: skip
        return None
    year, month = 1900 + r.year, r.month + 1
    if r.day > calendar.monthrange(year, month)[1]:
        return None
    t = calendar.timegm((year, month, r.day, r.hour, r.minute, r.second))
    return t + r.microsec100 / 10_000


def _f(x: float) -> float | None:
    return x if math.isfinite(x) else None


# --------------------------------------------------------------------------- decoder


def check_options(clock: str, min_sound_speed_mps: float, max_sound_speed_mps: float) -> None:
    """The options the binary and the NMEA Nortek decoders share (ValueError if bad)."""
    if clock not in CLOCKS:
        raise ValueError(f"clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
    if not (math.isfinite(min_sound_speed_mps) and math.isfinite(max_sound_speed_mps)
            and 0.0 < min_sound_speed_mps < max_sound_speed_mps):  # fmt: skip
        raise ValueError(
            "need 0 < min_sound_speed_mps < max_sound_speed_mps, got "
            f"{min_sound_speed_mps!r}, {max_sound_speed_mps!r}"
        )


class NortekDecoder(Decoder):
    """Nortek DVL1000 / DVL500 ``0xA5`` datagrams -> DvlEnsemble + DvlVelocity per
    bottom-track record.

    Options: ``clock`` (``"rx"``: ``t_rx + DT2 - latency_s``, default; ``"sensor"``: the
    record's date and time), ``min_sound_speed_mps`` / ``max_sound_speed_mps`` (outside:
    velocity refused, see the module docstring), ``max_data_bytes`` (the largest record
    accepted, default 2048; a larger size is a false sync), ``latency_s``.

    Reasons counted: ``nortek.no_sync`` (bytes skipped looking for ``0xA5``),
    ``nortek.header_size``, ``nortek.header_checksum``,
    ``nortek.data_size``, ``nortek.data_checksum``, ``nortek.id_0xNN``, ``nortek.bt_short``,
    ``nortek.sound_speed_invalid``, ``nortek.dt2_invalid``, ``nortek.rtc_invalid``,
    ``nortek.proc_idle_N``.
    """

    name: ClassVar[str] = "nortek"
    #: the buffer's bound: a header + the largest data size the u16 field allows;
    #: ``max_data_bytes`` is enforced by the framer itself (see _decode)
    max_frame: ClassVar[int] = HEADER_SIZE + 65535

    def __init__(
        self,
        clock: str = "rx",
        min_sound_speed_mps: float = 1300.0,
        max_sound_speed_mps: float = 1700.0,
        max_data_bytes: int = DEFAULT_MAX_DATA_BYTES,
        latency_s: float = 0.0,
    ) -> None:
        super().__init__(latency_s=latency_s)
        check_options(clock, min_sound_speed_mps, max_sound_speed_mps)
        if not BT_SIZE <= max_data_bytes <= 65535:
            raise ValueError(f"max_data_bytes must be {BT_SIZE}..65535, got {max_data_bytes!r}")
        self.clock = clock
        self.min_sound_speed_mps = float(min_sound_speed_mps)
        self.max_sound_speed_mps = float(max_sound_speed_mps)
        self.max_data_bytes = int(max_data_bytes)
        #: the last bottom-track record decoded, every field as on the wire
        self.last_record: BottomTrack | None = None
        self._minute: dict[tuple[int, int, int, int, int], float] = {}

    def _decode(self) -> list[Message]:
        out: list[Message] = []
        buf = self.buf
        data = buf.data
        stats = self.stats
        while data:
            i = data.find(SYNC)
            if i < 0:
                stats.count("nortek.no_sync", len(data))
                self.discard(len(data))
                break
            if i:
                stats.count("nortek.no_sync", i)
                self.discard(i)
            if len(data) < HEADER_SIZE:
                buf.need = HEADER_SIZE
                break
            _s, hsize, rid, _fam, dsize, dck, hck = _HDR.unpack_from(data)
            if hsize != HEADER_SIZE:
                stats.length_errors += 1
                stats.count("nortek.header_size")
                self.discard(1)
                continue
            if checksum(memoryview(data)[:8]) != hck:
                stats.checksum_errors += 1
                stats.count("nortek.header_checksum")
                self.discard(1)
                continue
            if dsize > self.max_data_bytes:
                stats.length_errors += 1
                stats.count("nortek.data_size")
                self.discard(1)
                continue
            end = HEADER_SIZE + dsize
            if len(data) < end:
                buf.need = end
                break
            payload = bytes(data[HEADER_SIZE:end])
            if checksum(payload) != dck:
                stats.checksum_errors += 1
                stats.count("nortek.data_checksum")
                self.discard(1)
                continue
            t_rx = buf.t_at(0)
            buf.consume(end)
            stats.frames += 1
            if rid != BT_ID:
                stats.unknown_records += 1
                stats.count(f"nortek.id_0x{rid:02x}")
                continue
            if dsize < BT_SIZE:
                stats.length_errors += 1
                stats.count("nortek.bt_short")
                continue
            rec = parse_bottom_track(payload)
            self.last_record = rec
            out.extend(self._messages(rec, t_rx))
        return out

    def _record_time(self, r: BottomTrack) -> float | None:
        """:func:`_record_time`, the minute's UNIX time cached (one per record otherwise)."""
        key = (r.year, r.month, r.day, r.hour, r.minute)
        base = self._minute.get(key)
        if base is None:
            if len(self._minute) > 64:
                self._minute.clear()
            t = _record_time(r)
            if t is None:
                return None
            base = self._minute[key] = t - r.second - r.microsec100 / 10_000
        if r.second >= 60 or r.microsec100 >= 10_000:
            return None
        return base + r.second + r.microsec100 / 10_000

    def _messages(self, r: BottomTrack, t_rx: float) -> tuple[DvlEnsemble, DvlVelocity]:
        stats = self.stats
        status = r.status
        if status & _PROC_MASK:
            for bit, reason in _PROC_BITS:
                if status & bit:
                    stats.count(reason)
        rtc = self._record_time(r)
        if self.clock == "sensor" and rtc is not None:
            t_valid = rtc
        elif self.clock == "sensor":
            stats.count("nortek.rtc_invalid")
            t_valid = t_rx - self.latency_s
        else:
            dt2 = r.dt2_xyz_s[0]
            if -10.0 <= dt2 <= 0.0:  # _DT2_RANGE; False for NaN
                t_valid = t_rx + dt2 - self.latency_s
            else:
                stats.count("nortek.dt2_invalid")
                t_valid = t_rx - self.latency_s
        c = r.sound_speed_mps
        c_ok = self.min_sound_speed_mps <= c <= self.max_sound_speed_mps
        if not c_ok:
            stats.invalid_values += 1
            stats.count("nortek.sound_speed_invalid")
        temp, p = r.temperature_c, r.pressure_bar * 10.0
        ens = _new_ensemble(
            t_rx, t_valid, None, "instrument", None, None, None,
            temp if temp - temp == 0.0 else None, None, c if c - c == 0.0 else None, None,
            p if p - p == 0.0 else None, rtc, r.error, None, None, None, None, None, None,
            None, r.num_beams,
        )  # fmt: skip
        # velocities: X, Y, Z1, Z2 as on the wire (None where marked invalid; v - v == 0
        # is False for NaN and infinities)
        x, y, z1, z2 = r.vel_xyz_mps
        bad = _INVALID_F32
        rx = x if status & _X_VALID and x != bad and x - x == 0.0 else None
        ry = y if status & _Y_VALID and y != bad and y - y == 0.0 else None
        rz1 = z1 if status & _Z1_VALID and z1 != bad and z1 - z1 == 0.0 else None
        rz2 = z2 if status & _Z2_VALID and z2 != bad and z2 - z2 == 0.0 else None
        vel: tuple[float, float, float] | None = None
        sigma: float | None = None
        if c_ok and rx is not None and ry is not None and (rz1 is not None or rz2 is not None):
            fx, fy, f1, f2 = r.fom_xyz_mps
            fom_ok = status & 0x30000 == 0x30000 and 0.0 <= fx < FOM_INVALID and (
                0.0 <= fy < FOM_INVALID)
            if rz1 is None:
                assert rz2 is not None
                vel = (rx, ry, rz2)
                fom_ok = fom_ok and status & 0x80000 != 0 and 0.0 <= f2 < FOM_INVALID
                fz = f2
            elif rz2 is None:
                vel = (rx, ry, rz1)
                fom_ok = fom_ok and status & 0x40000 != 0 and 0.0 <= f1 < FOM_INVALID
                fz = f1
            else:
                vel = (rx, ry, (rz1 + rz2) / 2)
                fom_ok = fom_ok and status & 0xC0000 == 0xC0000 and 0.0 <= f1 < FOM_INVALID and (
                    0.0 <= f2 < FOM_INVALID)
                fz = f1 if f1 > f2 else f2
            if fom_ok:
                sigma = max(fx, fy, fz)
        rng: tuple[float | None, float | None, float | None, float | None] | None = None
        alt: float | None = None
        if c_ok:
            d0, d1, d2, d3 = r.dist_beam_m
            inf = math.inf
            rng = (
                d0 if status & 0x10 and 0.0 < d0 < inf else None,
                d1 if status & 0x20 and 0.0 < d1 < inf else None,
                d2 if status & 0x40 and 0.0 < d2 < inf else None,
                d3 if status & 0x80 and 0.0 < d3 < inf else None,
            )
            good = [v for v in rng if v is not None]
            if good:
                alt = sum(good) / len(good)
        velocity = _new_velocity(
            t_rx, t_valid, "bottom", "instrument", (rx, ry, rz1, rz2), vel, "instrument", None,
            rng, alt, None, None, None, None, sigma,
        )  # fmt: skip
        return ens, velocity


_INVALID_F32 = f32(INVALID_VELOCITY)


# --------------------------------------------------------------------------- encoder


def encode_datagram(record_id: int, data: bytes, family: int = FAMILY) -> bytes:
    """A complete ``0xA5`` datagram: header (with both checksums) + ``data``."""
    if not 0 <= record_id <= 255 or not 0 <= family <= 255:
        raise ValueError("record_id and family are bytes")
    if len(data) > 65535:
        raise ValueError(f"data of {len(data)} bytes does not fit the u16 size")
    head = struct.pack("<BBBBHH", SYNC, HEADER_SIZE, record_id, family, len(data),
                       checksum(data))  # fmt: skip
    return head + struct.pack("<H", checksum(head)) + data


def encode_record(rec: BottomTrack) -> bytes:
    """A :class:`BottomTrack` -> its datagram, byte for byte (the inverse of the decoder's
    :func:`parse_bottom_track` on a 212-byte record)."""
    data = _BT.pack(
        rec.version, rec.offset_of_data, rec.serial_number, rec.year, rec.month, rec.day,
        rec.hour, rec.minute, rec.second, rec.microsec100, rec.num_beams, rec.error,
        rec.status, rec.sound_speed_mps, rec.temperature_c, rec.pressure_bar,
        *rec.vel_beam_mps, *rec.dist_beam_m, *rec.fom_beam_mps, *rec.dt1_beam_s,
        *rec.dt2_beam_s, *rec.vel_est_beam_s, *rec.vel_xyz_mps, *rec.fom_xyz_mps,
        *rec.dt1_xyz_s, *rec.dt2_xyz_s, *rec.vel_est_xyz_s,
    )  # fmt: skip
    return encode_datagram(BT_ID, data)


#: beam azimuths from +X (deg, counter-clockwise seen from the transducer face towards
#: +Z) and the tilt from Z the encoder uses to write plausible beam velocities: beams 1
#: and 3 (Z1), 2 and 4 (Z2) opposite, as WHOI's driver has them
BEAM_AZIMUTH_DEG = (45.0, -45.0, -135.0, 135.0)
BEAM_ANGLE_DEG = 25.0


def _rtc_fields(t: float) -> tuple[int, int, int, int, int, int, int]:
    counts = round(t * 10_000)
    sec, us100 = divmod(counts, 10_000)
    d = datetime.fromtimestamp(sec, UTC)
    if not 1900 <= d.year <= 2155:
        raise ValueError(f"time {t!r} is outside the record's 1900..2155 years")
    return d.year - 1900, d.month - 1, d.day, d.hour, d.minute, d.second, us100


def bottom_track_from_messages(
    vel: DvlVelocity,
    ensemble: DvlEnsemble | None = None,
    *,
    serial_number: int = 0,
    status_extra: int = 0x2000_0000,
    beam_angle_deg: float = BEAM_ANGLE_DEG,
) -> BottomTrack:
    """The record a DVL1000 would send for ``vel`` (``kind="bottom"``, instrument frame)
    and its ``ensemble`` (temperature, sound speed, pressure, time, error word; defaults
    1500 m/s, 0 °C, 0 bar, ``vel.t_valid``, 0).

    X, Y from ``vel_mps``; Z1, Z2 from ``reported_mps`` when they average to
    ``vel_mps[2]``, else both ``vel_mps[2]``; an invalid velocity writes the reported
    values (None -> -32.768). FOM = ``sigma_mps`` for every valid component (10.0 where
    there is none). Distances from ``range_m`` (None -> 0). DT2 = ``t_valid - t_rx`` (the
    decoder's ``clock="rx"`` gives back ``t_valid`` with ``latency_s`` 0), DT1 the two-way
    travel time of the mean distance. Beam velocities are the XYZ velocity projected on
    :data:`BEAM_AZIMUTH_DEG` beams tilted ``beam_angle_deg`` (invalid for a beam whose
    ``range_m`` is None). ``status_extra`` is OR-ed into
    the status word (default: wakeup state 2, "break", as in the WHOI capture)."""
    if vel.kind != "bottom" or vel.vel_frame != "instrument":
        raise ValueError("a Nortek bottom-track record holds instrument-frame bottom track")
    e = ensemble
    c = e.sound_speed_mps if e is not None and e.sound_speed_mps is not None else 1500.0
    temp = e.temperature_c if e is not None and e.temperature_c is not None else 0.0
    p_bar = e.pressure_dbar / 10.0 if e is not None and e.pressure_dbar is not None else 0.0
    t_rec = e.rtc_unix if e is not None and e.rtc_unix is not None else vel.t_valid
    err = e.bit_result if e is not None and e.bit_result is not None else 0
    nb = e.num_beams if e is not None and e.num_beams is not None else 4
    rep = vel.reported_mps
    status = status_extra & ~0xFFFFF
    inv = INVALID_VELOCITY
    if vel.vel_mps is not None:
        vx, vy, vz = vel.vel_mps
        z1, z2 = rep[2], rep[3]
        if z1 is not None and z2 is not None and (z1 + z2) / 2 == vz:
            zs: tuple[float | None, float | None] = (z1, z2)
        elif z1 is not None and z2 is None and z1 == vz:
            zs = (z1, None)
        elif z2 is not None and z1 is None and z2 == vz:
            zs = (None, z2)
        else:
            zs = (vz, vz)
        xyz: list[float | None] = [vx, vy, *zs]
    else:
        xyz = list(rep)
    fom = vel.sigma_mps if vel.vel_mps is not None and vel.sigma_mps is not None else None
    xyz_w = [inv if v is None else v for v in xyz]
    fom_xyz = [FOM_INVALID if v is None or fom is None else fom for v in xyz]
    for k, v in enumerate(xyz):
        if v is not None:
            status |= 1 << (12 + k)
            if fom is not None:
                status |= 1 << (16 + k)
    rng = vel.range_m or (None, None, None, None)
    dist = [0.0 if v is None else v for v in rng]
    for k, v in enumerate(rng):
        if v is not None:
            status |= 1 << (4 + k)
    # beam velocities (DVL motion along each beam) from a full XYZ velocity
    th = math.radians(beam_angle_deg)
    beams: list[float] = [inv] * 4
    if vel.vel_mps is not None:
        vx, vy, vz = vel.vel_mps
        for k, az in enumerate(BEAM_AZIMUTH_DEG):
            if vel.range_m is not None and vel.range_m[k] is None:
                continue  # a beam without a bottom has no velocity
            a = math.radians(az)
            beams[k] = vx * math.sin(th) * math.cos(a) + vy * math.sin(th) * math.sin(a) + (
                vz * math.cos(th))
            status |= 1 << k
            if fom is not None:
                status |= 1 << (8 + k)
    fom_beam = [FOM_INVALID if b == inv or fom is None else fom for b in beams]
    dt2 = vel.t_valid - vel.t_rx
    if not _DT2_RANGE[0] <= dt2 <= _DT2_RANGE[1]:
        raise ValueError(f"t_valid - t_rx = {dt2!r} s is not a DT2 in {_DT2_RANGE}")
    good = [v for v in rng if v is not None]
    dt1 = 2.0 * (sum(good) / len(good)) / math.cos(th) / c if good and c > 0 else 0.0
    y, mo, d, h, mi, s, us = _rtc_fields(t_rec)
    f4 = (0.0, 0.0, 0.0, 0.0)
    return BottomTrack(
        1, OFFSET_OF_DATA, serial_number, y, mo, d, h, mi, s, us, nb, err, status, c, temp,
        p_bar, _t4(beams), _t4(dist), _t4(fom_beam), (dt1,) * 4, (dt2,) * 4, f4, _t4(xyz_w),
        _t4(fom_xyz), (dt1,) * 4, (dt2,) * 4, f4,
    )  # fmt: skip


def _t4(v: list[float]) -> tuple[float, float, float, float]:
    return (v[0], v[1], v[2], v[3])


def encode(msg: Message, ensemble: DvlEnsemble | None = None, **options: object) -> bytes:
    """A bottom-track :class:`DvlVelocity` (and its :class:`DvlEnsemble`) -> the DVL1000
    datagram (:func:`bottom_track_from_messages` with ``options``)."""
    if not isinstance(msg, DvlVelocity):
        raise ValueError(f"{type(msg).__name__} has no Nortek DVL encoding")
    rec = bottom_track_from_messages(msg, ensemble, **options)  # type: ignore[arg-type]
    try:
        return encode_record(rec)
    except (struct.error, OverflowError) as exc:
        raise ValueError(f"not encodable as a DF21 record: {exc}") from None
