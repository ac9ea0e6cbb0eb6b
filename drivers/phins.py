"""iXblue PHINS / Octans / ROVINS INS, "Standard" output protocol: a cycle of ``$HEHDT``
and ``$PIXSE,<name>`` sentences -> one :class:`~drivers.messages.ImuSample` per cycle.

The layouts (docs/protocols.md, iXblue PHINS): ``$HEHDT,heading,T``; ``$PIXSE,ATITUD,roll,
pitch``; ``POSITI,lat,lon,altitude``; ``SPEED_,east,north,up``; ``UTMWGS,band,zone,east,
north,altitude``; ``HEAVE_,surge,sway,heave``; ``TIME__,hhmmss.ssssss``; ``STDHRP,heading,
roll,pitch`` (1 sigma, degrees); ``STDPOS,north,east,altitude`` (m); ``STDSPD,north,east,
up`` (m/s); ``ALGSTS,lsb,msb`` (algorithm status, 2 x 32 bits hex), ``STATUS,lsb,msb``
(system status), ``HT_STS,word`` (user status), as parsed by the rock driver
(rock-drivers/drivers-phins_ixsea ``src/PhinsStandardParser.cpp``) and WHOI's
(GSO-soslab/whoi_ds ``ds_sensors/src/ds_sensors/phins.cpp``) [C]; the status bit tables
are WHOI's ``ds_nmea_msgs`` PixseAlgsts/PixseStatus/PixseHtsts (after the PHINS interface
manual's tables V-3..V-5) and agree with ``phinstdv3.h`` [C]. The field tables are data
(:data:`SENTENCES`).

Conventions: iXblue reports roll positive *port up* (= starboard down) and pitch positive
*bow down* (iXblue's own ROS driver, ixblue/ixblue_ins_stdbin_driver ``ins.msg``; WHOI and
rock build their FLU quaternions from the values as they are): navd's roll is the INS's,
navd's pitch its negative; the heading is true, 0..360 clockwise. The wire values are in
``reported`` (keyed by sentence name), as on the wire.

A cycle starts at ``$HEHDT`` and is complete at the sentence ``cycle_end`` (default
``HT_STS``, the last of the Standard protocol): the sample goes out as soon as the cycle is
complete, not one cycle later. A cycle still open when the next ``$HEHDT`` (or a second
copy of a sentence it already has) arrives is emitted then, counted
(``phins.cycle_closed_early``): a lost or unconfigured last sentence costs one cycle of
latency, never a sample. ``cycle_end: ATITUD`` gives the lowest latency; the sentences
after it then form a cycle without attitude (counted, not emitted) whose sigmas and status
words apply from then on. The sigmas (STDHRP) and the status words persist until the next
ones: a sample carries the latest known.

``aligning`` is True while ALGSTS says the INS is in coarse or fine alignment (LSB bits 1,
2); the real capture (a unit on a bench) has ALGSTS 0x45 = navigation + fine alignment +
zero altitude, so it is aligning. STATUS MSB bit 17 (HRP not valid) makes roll, pitch and
heading None (the values stay in ``reported``). ``status_word`` is the 64-bit ALGSTS.

Time: ``t_rx`` is the arrival of the cycle's first sentence; ``t_valid`` is TIME__ (the
date: the receive time's, the nearest day) when ``time_source`` is ``"sensor"``, or
``"auto"`` (the default) and the INS says its clock is UTC (STATUS MSB bit 9, UTC
detected; without STATUS, HT_STS bit 28, no UTC sync, clear); else ``t_rx - latency_s``.
The real capture's TIME__ (00:33:56) is a free-running clock: its HT_STS says no UTC sync.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Literal

from drivers.base import (
    NmeaLineDecoder,
    fast_new,
    finite_float,
    nmea_frame,
    parse_time_of_day_us,
    utc_near,
)
from drivers.messages import ImuSample, Message

# ALGSTS LSB [C PixseAlgsts, phinstdv3.h algorithm w1]
ALG_NAVIGATION = 0x00000001
ALG_ALIGNMENT = 0x00000002
ALG_FINE_ALIGNMENT = 0x00000004
# STATUS MSB [C PixseStatus, phinstdv3.h system w2]
SYS_UTC_DETECTED = 0x00000200
SYS_HRP_DEGRADED = 0x00010000
SYS_HRP_NOT_VALID = 0x00020000
# HT_STS [C PixseHtsts]
USER_ALIGNMENT_IN_PROGRESS = 0x00000002
USER_NO_UTC_SYNC = 0x10000000


def _hex32(s: str) -> int:
    if len(s) != 8:
        raise ValueError(f"expected 8 hex digits, got {s[:12]!r}")
    return int(s, 16)


def _band(s: str) -> str:
    if len(s) != 1 or not s.isalpha():
        raise ValueError(f"bad UTM latitude band {s[:8]!r}")
    return s


def _zone(s: str) -> int:
    z = int(s)
    if not 1 <= z <= 60:
        raise ValueError(f"UTM zone {z}")
    return z


def _true(s: str) -> str:
    if s != "T":
        raise ValueError(f"HDT must be true (T), got {s[:8]!r}")
    return s


def _tod(s: str) -> int:
    v = parse_time_of_day_us(s)
    if v is None:
        raise ValueError("empty time")
    return v


_f = finite_float
#: one field of a sentence: (converter, how the encoder writes it: decimals, "hex8",
#: "str", "int", "time", "T")
Spec = tuple[Callable[[str], Any], int | str]
F3: Spec = (_f, 3)

#: sentence name -> its fields [C PhinsStandardParser.cpp, phins.cpp]; the order is the
#: Standard protocol's (and the encoder's)
SENTENCES: dict[str, tuple[Spec, ...]] = {
    "HEHDT": (F3, (_true, "T")),
    "ATITUD": (F3, F3),
    "POSITI": ((_f, 8), (_f, 8), F3),
    "SPEED_": (F3, F3, F3),
    "UTMWGS": ((_band, "str"), (_zone, "int"), F3, F3, F3),
    "HEAVE_": (F3, F3, F3),
    "TIME__": ((_tod, "time"),),
    "STDHRP": (F3, F3, F3),
    "STDPOS": ((_f, 2), (_f, 2), (_f, 2)),
    "STDSPD": (F3, F3, F3),
    "ALGSTS": ((_hex32, "hex8"), (_hex32, "hex8")),
    "STATUS": ((_hex32, "hex8"), (_hex32, "hex8")),
    "HT_STS": ((_hex32, "hex8"),),
}
ORDER = tuple(SENTENCES)

_new_imu = fast_new(ImuSample)


class PhinsDecoder(NmeaLineDecoder):
    """Streaming decoder of the iXblue Standard protocol (``feed(data, t_rx)``).

    Options: ``latency_s``; ``require_checksum`` (default True); ``cycle_end`` (the
    sentence that completes a cycle: one of :data:`ORDER`, default ``HT_STS``);
    ``time_source`` ``"auto"`` (TIME__ when the INS says it has UTC), ``"sensor"``
    (always TIME__) or ``"rx"`` (never).
    """

    name: ClassVar[str] = "phins"

    def __init__(
        self,
        latency_s: float = 0.0,
        require_checksum: bool = True,
        cycle_end: str = "HT_STS",
        time_source: Literal["auto", "sensor", "rx"] = "auto",
    ) -> None:
        super().__init__(latency_s=latency_s, require_checksum=require_checksum)
        if cycle_end not in SENTENCES:
            raise ValueError(f"cycle_end must be one of {', '.join(ORDER)}, got {cycle_end!r}")
        if time_source not in ("auto", "sensor", "rx"):
            raise ValueError(f"time_source must be auto, sensor or rx, got {time_source!r}")
        self.cycle_end = cycle_end
        self.time_source = time_source
        self._cycle: dict[str, tuple[Any, ...]] | None = None
        self._t0 = 0.0  # t_rx of the open cycle's first sentence
        self._hrp_sigma: tuple[Any, ...] | None = None
        self._algsts: tuple[int, int] | None = None
        self._status: tuple[int, int] | None = None
        self._htsts: int | None = None

    def _sentence(self, fields: list[str], t_rx: float) -> list[Message]:
        addr = fields[0]
        if addr == "PIXSE" and len(fields) > 1:
            name, values = fields[1], fields[2:]
        elif len(addr) == 5 and addr.endswith("HDT"):
            name, values = "HEHDT", fields[1:]
        else:
            name, values = "", []
        specs = SENTENCES.get(name)
        if specs is None:
            self.stats.unknown_records += 1
            self.stats.count(f"unknown:{addr[:8]}{',' + fields[1][:6] if addr == 'PIXSE' else ''}")
            return []
        if len(values) < len(specs):
            raise ValueError(f"{name}: {len(values)} fields, need {len(specs)}")
        vals = tuple(conv(values[i].strip()) for i, (conv, _fmt) in enumerate(specs))
        out: list[Message] = []
        cyc = self._cycle
        if cyc is not None and (name == "HEHDT" or name in cyc):
            self.stats.count("phins.cycle_closed_early")
            out += self._emit()
            cyc = None
        if cyc is None:
            cyc = self._cycle = {}
            self._t0 = t_rx
        cyc[name] = vals
        if name == "STDHRP":
            self._hrp_sigma = vals
        elif name == "ALGSTS":
            self._algsts = (vals[0], vals[1])
        elif name == "STATUS":
            self._status = (vals[0], vals[1])
        elif name == "HT_STS":
            self._htsts = vals[0]
        if name == self.cycle_end:
            out += self._emit()
        return out

    def _utc_ok(self) -> bool:
        if self.time_source != "auto":
            return self.time_source == "sensor"
        if self._status is not None:
            return bool(self._status[1] & SYS_UTC_DETECTED)
        if self._htsts is not None:
            return not self._htsts & USER_NO_UTC_SYNC
        return True

    def _emit(self) -> list[Message]:
        cyc, self._cycle = self._cycle, None
        if not cyc:
            return []
        hdt, att = cyc.get("HEHDT"), cyc.get("ATITUD")
        if hdt is None and att is None:
            self.stats.count("phins.cycle_without_attitude")
            return []
        t_rx = self._t0
        t_ref = self.t_valid_rx(t_rx)
        tod = cyc.get("TIME__")
        utc = utc_near(tod[0], t_ref) if tod is not None else None
        t_valid = utc if utc is not None and self._utc_ok() else t_ref
        heading = hdt[0] if hdt is not None else None
        roll = att[0] if att is not None else None
        pitch = -att[1] if att is not None else None
        if heading is not None and not 0.0 <= heading <= 360.0:
            self.stats.invalid_values += 1
            self.stats.count("phins.heading_out_of_range")
            heading = None
        alg = self._algsts
        status = self._status
        if status is not None and status[1] & SYS_HRP_NOT_VALID:
            self.stats.count("phins.hrp_not_valid")
            roll = pitch = heading = None
        aligning = alg is not None and bool(alg[0] & (ALG_ALIGNMENT | ALG_FINE_ALIGNMENT))
        if aligning:
            self.stats.count("phins.aligning")
        sig = self._hrp_sigma
        return [
            _new_imu(
                t_rx=t_rx,
                t_valid=t_valid,
                utc_unix=utc,
                roll_deg=roll,
                pitch_deg=pitch,
                heading_deg=heading,
                status_word=None if alg is None else alg[1] << 32 | alg[0],
                reported_frame="iXblue",
                reported=cyc,
                heading_sigma_deg=sig[0] if sig is not None else None,
                roll_sigma_deg=sig[1] if sig is not None else None,
                pitch_sigma_deg=sig[2] if sig is not None else None,
                aligning=aligning,
            )
        ]


# --------------------------------------------------------------------------- encoder


def _field(v: Any, fmt: int | str) -> str:
    if fmt == "hex8":
        return f"{int(v):08X}"
    if fmt == "time":
        us = int(v)
        hh, rem = divmod(us, 3_600_000_000)
        mm, rem = divmod(rem, 60_000_000)
        ss, frac = divmod(rem, 1_000_000)
        return f"{hh:02d}{mm:02d}{ss:02d}.{frac:06d}"
    if fmt in ("str", "T"):
        return str(v)
    if fmt == "int":
        return f"{int(v):d}"
    assert isinstance(fmt, int)
    return f"{float(v):.{fmt}f}"


def encode_sentence(name: str, values: Sequence[Any]) -> bytes:
    """One Standard-protocol sentence from its values as on the wire (``reported``)."""
    specs = SENTENCES[name]
    if len(values) != len(specs):
        raise ValueError(f"{name} takes {len(specs)} values, got {len(values)}")
    text = ",".join(_field(v, fmt) for v, (_c, fmt) in zip(values, specs, strict=True))
    return nmea_frame(f"HEHDT,{text}" if name == "HEHDT" else f"PIXSE,{name},{text}")


def _tod_us(t: float) -> int:
    """Microseconds since UTC midnight of ``t`` (rounded to the microsecond)."""
    return round(t * 1e6) % 86_400_000_000


def encode(msg: ImuSample) -> bytes:
    """One Standard-protocol cycle for an ``ImuSample``, in the protocol's order: HEHDT
    (``heading_deg``), ATITUD (``roll_deg``, -``pitch_deg``), TIME__ (``utc_unix``),
    STDHRP (the three sigmas) from the fields, every other sentence from ``reported``
    (which also gives the sentences a field is None for). The real capture re-encodes
    byte for byte. TypeError for another message."""
    if not isinstance(msg, ImuSample):
        raise TypeError(f"PHINS cannot encode {type(msg).__name__}")
    rep = msg.reported
    vals: dict[str, Sequence[Any]] = {}
    if msg.heading_deg is not None:
        vals["HEHDT"] = (msg.heading_deg, "T")
    if msg.roll_deg is not None and msg.pitch_deg is not None:
        vals["ATITUD"] = (msg.roll_deg, -msg.pitch_deg)
    if msg.utc_unix is not None:
        vals["TIME__"] = (_tod_us(msg.utc_unix),)
    sig = (msg.heading_sigma_deg, msg.roll_sigma_deg, msg.pitch_sigma_deg)
    if all(s is not None and math.isfinite(s) for s in sig):
        vals["STDHRP"] = sig
    out = bytearray()
    for name in ORDER:
        v = vals.get(name, rep.get(name))
        if v is not None:
            out += encode_sentence(name, v)
    return bytes(out)


__all__ = ["ORDER", "SENTENCES", "PhinsDecoder", "encode", "encode_sentence"]
