"""NMEA inside PD0 files: WinRiver II's GNSS blocks, to and from navd's GNSS messages.

WinRiver II (the river-survey program of Teledyne RDI) writes the sentences of the boat's
GNSS into the PD0 ensembles it records: every sentence received since the previous
ensemble as a 0x2022 block (:data:`~drivers.rdi_pd0_layout.WINRIVER_NMEA`: a header with
the delta time to the ensemble, then a binary structure, sentence 104 GGA / 105 VTG / 106
DBT / 107 HDT, or the sentence as text, 204-207), and one sentence per type as text in
0x2100-0x2104 (:data:`~drivers.rdi_pd0_layout.WINRIVER_TEXT_IDS`). Layouts as USGS QRev
(``Classes/Pd0TRDI.py``) and dolfyn (``dolfyn/io/rdi.py``) read them, GGA checked on
winriver02.PD0 (docs/real-captures.md). :class:`drivers.rdi_pd0.Pd0Decoder` finds the
blocks and hands them to :class:`EmbeddedNmea`; text sentences go through
:mod:`drivers.nmea`.

The binary GGA carries its time of day as text and latitude / longitude as doubles in
degrees; float32 fields (HDOP, altitude, geoid separation, DGPS age, VTG's course and
speeds) are given as the shortest decimal that reads back as the same float32 (5.029, not
5.0289998054504395), so :func:`winriver_section` writes back the same bytes.

The fixes are the *vehicle's* own GNSS (``GnssFix.antenna == "vehicle"``): the antenna is
on the boat that carries the ADCP, not on a support ship.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from drivers.base import DecoderStats, nmea_start, split_nmea
from drivers.messages import GnssFix, GnssVelocity, Heading, Message
from drivers.rdi_pd0_layout import (
    WINRIVER_GGA,
    WINRIVER_HDT,
    WINRIVER_NMEA,
    WINRIVER_VTG,
    Layout,
)

__all__ = ["BINARY", "EmbeddedNmea", "decode_binary", "nmea_text_section", "winriver_section"]

_F32 = struct.Struct("<f")
_U16 = struct.Struct("<H")
#: whose GNSS the embedded fixes are (the boat carrying the ADCP)
ANTENNA = "vehicle"
_ADDRESS = re.compile(rb"\$([A-Z]{2})(GGA|VTG|HDT)\x00\Z")

#: sentence id of the 0x2022 block -> its binary layout
BINARY: dict[int, Layout] = {104: WINRIVER_GGA, 105: WINRIVER_VTG, 107: WINRIVER_HDT}


def _f32(x: float) -> float | None:
    """A float32 from the wire as its shortest decimal (None for NaN / infinity)."""
    if not math.isfinite(x):
        return None
    for digits in range(6, 10):
        y = float(f"{x:.{digits}g}")
        if _F32.unpack(_F32.pack(y))[0] == x:
            return y
    return x


def _address(raw: bytes, kind: str) -> str:
    """The talker of a ``$ttKKK`` + NUL address of sentence type ``kind``."""
    m = _ADDRESS.match(raw)
    if m is None or m[2].decode() != kind:
        raise ValueError(f"not a {kind} address: {raw!r}")
    return m[1].decode()


def _letter(raw: bytes, allowed: bytes) -> bytes:
    if len(raw) != 1 or raw not in allowed:
        raise ValueError(f"expected one of {allowed!r}, got {raw!r}")
    return raw


def _gga(v: dict[str, Any], t_rx: float, near: float) -> GnssFix:
    from drivers.base import parse_time_of_day_us, utc_near

    talker = _address(v["address"], "GGA")
    tod_text = v["utc_time_of_day"].split(b"\0", 1)[0].decode("ascii")
    tod = parse_time_of_day_us(tod_text)
    ns = _letter(v["lat_hemisphere"], b"NS")
    ew = _letter(v["lon_hemisphere"], b"EW")
    lat, lon = v["lat_deg"], v["lon_deg"]
    if not (0.0 <= lat <= 90.0 and 0.0 <= lon <= 180.0):  # also refuses NaN
        raise ValueError(f"position out of range: {lat}, {lon}")
    quality = v["quality"]
    alt = _f32(v["alt_msl_m"])
    lat_deg: float | None = -lat if ns == b"S" else lat
    lon_deg: float | None = -lon if ew == b"W" else lon
    if quality == 0:  # no fix: no position (drivers.nmea does the same)
        lat_deg = lon_deg = alt = None
    return GnssFix(
        t_rx=t_rx,
        t_valid=near if tod is None else utc_near(tod, near),
        antenna=ANTENNA,
        lat_deg=lat_deg,
        lon_deg=lon_deg,
        quality=quality,
        num_sats=v["num_sats"],
        hdop=_f32(v["hdop"]),
        alt_msl_m=alt,
        geoid_sep_m=_f32(v["geoid_sep_m"]),
        dgps_age_s=_f32(v["dgps_age_s"]),
        dgps_station=f"{v['dgps_station']:04d}",
        talker=talker,
        sentence="GGA",
    )


def _vtg(v: dict[str, Any], t_rx: float, near: float) -> GnssVelocity:
    from drivers.nmea import KMH_MPS, KNOT_MPS

    talker = _address(v["address"], "VTG")
    mode = v["mode"].decode("ascii", "replace")
    kn, kmh = _f32(v["speed_kn"]), _f32(v["speed_kmh"])
    sog = kn * KNOT_MPS if kn is not None else (None if kmh is None else kmh * KMH_MPS)
    valid = mode != "N"
    return GnssVelocity(
        t_rx=t_rx,
        t_valid=near,
        sog_mps=sog if valid else None,
        cog_deg=_f32(v["course_true_deg"]) if valid else None,
        valid=valid,
        talker=talker,
        sentence="VTG",
    )


def _hdt(v: dict[str, Any], t_rx: float, near: float) -> Heading:
    talker = _address(v["address"], "HDT")
    hdg = v["heading_deg"]
    return Heading(
        t_rx=t_rx,
        t_valid=near,
        heading_deg=hdg if math.isfinite(hdg) else None,
        talker=talker,
        sentence="HDT",
    )


_DECODERS: dict[int, Callable[[dict[str, Any], float, float], Message]] = {
    104: _gga,
    105: _vtg,
    107: _hdt,
}


def decode_binary(kind: int, values: dict[str, Any], t_rx: float, near: float) -> Message:
    """The message of binary sentence ``kind`` (104, 105, 107) from its decoded layout;
    ``near``: the UTC (UNIX s) to date a time of day by, and the time of a sentence
    without one. ValueError when the block does not hold such a sentence (winriver02.PD0
    has 0x2022 blocks full of stale bytes)."""
    return _DECODERS[kind](values, t_rx, near)


# --------------------------------------------------------------------------- blocks


class EmbeddedNmea:
    """Reads the NMEA blocks of one ensemble after another into GNSS messages, counting
    in the PD0 decoder's stats (reasons ``pd0.nmea.*``, see :class:`~drivers.rdi_pd0.
    Pd0Decoder`). Holds the :class:`drivers.nmea.NmeaDecoder` that parses text sentences
    (imported on first use: pynmea2 is not a cost every PD0 stream pays)."""

    def __init__(self) -> None:
        self._nmea: Any = None

    def decode(
        self,
        stats: DecoderStats,
        data: bytearray,
        blocks: list[tuple[int, int, int]],
        t_rx: float,
        near: float,
        out: list[Message],
    ) -> None:
        """Append to ``out`` the messages of ``blocks`` (ID, start, length in ``data``), in
        block order, a repeat of one already decoded (same type and time) dropped;
        ``near``: the ensemble's time (UTC estimate, UNIX s)."""
        seen: set[tuple[str, str, float]] = set()
        for sid, start, length in blocks:
            if sid == WINRIVER_NMEA.section_id:
                msgs = self._block(stats, data, start, length, t_rx, near)
            else:  # [WINRIVER_TEXT_IDS] u16 byte count, then the sentence as text
                n = data[start + 2] | (data[start + 3] << 8) if length >= 4 else 0
                text = bytes(data[start + 4 : start + 4 + min(n, length - 4)])
                msgs = self._text(stats, text, t_rx, near, f"0x{sid:04X}")
            for m in msgs:
                key = (type(m).__name__, getattr(m, "sentence", ""), m.t_valid)
                if key in seen:
                    stats.count("pd0.nmea.repeat")
                    continue
                seen.add(key)
                out.append(m)

    def _block(
        self,
        stats: DecoderStats,
        data: bytearray,
        start: int,
        length: int,
        t_rx: float,
        near: float,
    ) -> list[Message]:
        """One 0x2022 block [WINRIVER_NMEA]: a binary sentence (104 GGA, 105 VTG, 107 HDT)
        or a text one (204-207)."""
        if length < WINRIVER_NMEA.size:
            return _invalid(stats, "0x2022")
        _, kind, size, delta_s = WINRIVER_NMEA.unpack(data, start, length)
        if -86_400.0 < delta_s < 86_400.0:  # a stale or broken block's may be anything
            near -= delta_s
        off = start + WINRIVER_NMEA.size
        size = min(size, length - WINRIVER_NMEA.size)
        layout = BINARY.get(kind)
        if layout is not None:
            if size < layout.size:
                return _invalid(stats, f"0x2022:{kind}")
            try:
                return [decode_binary(kind, layout.decode(data, off, size), t_rx, near)]
            except ValueError:
                return _invalid(stats, f"0x2022:{kind}")
        if 204 <= kind <= 207:
            return self._text(stats, bytes(data[off : off + size]), t_rx, near, f"0x2022:{kind}")
        if kind in (102, 106):  # DBT, old and new form: no navd message for a water depth
            stats.count("pd0.nmea.unsupported:DBT")
        else:
            stats.count(f"pd0.nmea.winriver_id:{kind}")
        return []

    def _text(
        self, stats: DecoderStats, text: bytes, t_rx: float, near: float, where: str
    ) -> list[Message]:
        """One sentence stored as text, parsed by :class:`drivers.nmea.NmeaDecoder` (its
        checksum checked when there is one: WinRiver stores none)."""
        line = text.split(b"\0", 1)[0].rstrip(b"\r\n ")
        k = nmea_start(line)
        if k < 0:
            stats.count("pd0.nmea.no_sentence")
            return []
        body, status = split_nmea(line[k:], require_checksum=False)
        if body is None:
            return _invalid(stats, f"{where}:{status}")
        if self._nmea is None:
            from drivers.nmea import NmeaDecoder

            self._nmea = NmeaDecoder()
        inner = self._nmea.stats
        try:
            msgs: list[Message] = self._nmea.parse(body, t_rx, near)
        except (ValueError, IndexError, OverflowError, ArithmeticError):
            msgs = _invalid(stats, f"{where}:{body[:6]}")
        msgs = [replace(m, antenna=ANTENNA) if type(m) is GnssFix else m for m in msgs]
        for reason, count in inner.reasons.items():  # its own counts, under our prefix
            stats.count(f"pd0.nmea.{reason}", count)
        inner.reasons.clear()
        return msgs


def _invalid(stats: DecoderStats, where: str) -> list[Message]:
    stats.invalid_values += 1
    stats.count(f"pd0.nmea.invalid:{where}")
    return []


# --------------------------------------------------------------------------- encoder


def _addr(talker: str, kind: str) -> bytes:
    t = talker or "GP"
    if len(t) != 2 or not t.isascii() or not t.isalpha() or not t.isupper():
        raise ValueError(f"bad talker {talker!r}")
    return f"${t}{kind}".encode() + b"\0"


def _nan(x: float | None) -> float:
    return math.nan if x is None else x


def winriver_section(msg: Message, delta_time_s: float = 0.0) -> bytes:
    """A 0x2022 block holding ``msg`` as WinRiver's binary sentence: GnssFix (GGA, 104),
    GnssVelocity (VTG, 105), Heading (HDT, 107). ``delta_time_s``: the ensemble's time
    minus the sentence's. A GGA's time of day is ``msg.t_valid`` to 0.01 s; a fix without
    a position must have quality 0 (the structure has no empty fields); None float32
    fields are written NaN (read back as None)."""
    from drivers.nmea import KMH_MPS, KNOT_MPS, format_time_of_day

    if isinstance(msg, GnssFix) and msg.sentence == "GGA":
        kind = 104
        no_pos = msg.lat_deg is None or msg.lon_deg is None
        if no_pos and msg.quality != 0:
            raise ValueError("a WinRiver GGA cannot hold a fix without a position")
        lat = 0.0 if msg.lat_deg is None else msg.lat_deg
        lon = 0.0 if msg.lon_deg is None else msg.lon_deg
        station = 0 if msg.dgps_station is None else int(msg.dgps_station)
        body = WINRIVER_GGA.encode(
            {
                "address": _addr(msg.talker, "GGA"),
                "utc_time_of_day": format_time_of_day(msg.t_valid).encode() + b"\0",
                "lat_deg": abs(lat),
                "lat_hemisphere": b"S" if lat < 0 else b"N",
                "lon_deg": abs(lon),
                "lon_hemisphere": b"W" if lon < 0 else b"E",
                "quality": msg.quality,
                "num_sats": msg.num_sats,
                "hdop": _nan(msg.hdop),
                "alt_msl_m": _nan(msg.alt_msl_m),
                "geoid_sep_m": _nan(msg.geoid_sep_m),
                "dgps_age_s": _nan(msg.dgps_age_s),
                "dgps_station": station,
            }
        )
    elif isinstance(msg, GnssVelocity) and msg.sentence == "VTG":
        kind = 105
        kn = None if msg.sog_mps is None else msg.sog_mps / KNOT_MPS
        body = WINRIVER_VTG.encode(
            {
                "address": _addr(msg.talker, "VTG"),
                "course_true_deg": _nan(msg.cog_deg),
                "course_magnetic_deg": math.nan,
                "speed_kn": _nan(kn),
                "speed_kmh": _nan(None if msg.sog_mps is None else msg.sog_mps / KMH_MPS),
                "mode": b"A" if msg.valid else b"N",
            }
        )
    elif isinstance(msg, Heading) and msg.sentence == "HDT":
        kind = 107
        body = WINRIVER_HDT.encode(
            {"address": _addr(msg.talker, "HDT"), "heading_deg": _nan(msg.heading_deg)}
        )
    else:
        raise ValueError(f"WinRiver stores GGA, VTG and HDT, not {type(msg).__name__}")
    head = {"sentence_id": kind, "size": len(body), "delta_time_s": delta_time_s}
    return WINRIVER_NMEA.encode(head) + body


def nmea_text_section(sentence: bytes, section_id: int = 0x2101) -> bytes:
    """A WinRiver text block (0x2100-0x2104) holding one sentence (``$...`` with its
    CR LF; WinRiver stores them without a checksum)."""
    if not 0x2100 <= section_id <= 0x2104:
        raise ValueError(f"text NMEA blocks are 0x2100..0x2104, not 0x{section_id:04X}")
    return _U16.pack(section_id) + _U16.pack(len(sentence)) + sentence
