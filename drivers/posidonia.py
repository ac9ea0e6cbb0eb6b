"""iXblue (Ixsea) Posidonia / GAPS USBL telegrams, "DATA STANDARD" protocol.

Layouts from the GAPS User Guide MU-GAPS-AN-005-H (Nov 2019): ``$PTSAG`` I.4.1 p.186 and
the field tables p.198, ``$PTSAX`` p.194, the DATA LEGACY ``$PTSAX`` (manualshive p.192);
``$PTSAH`` only from the oplab_pipeline protocol doc [?]; docs/protocols.md (Posidonia).
NMEA framing with XOR checksum (:class:`drivers.base.NmeaLineDecoder`; hex
compared case-insensitively; sentences without checksum digits, including a bare ``*``,
only with ``require_checksum=False``).

- ``$PTSAG`` -> :class:`~drivers.messages.UsblFix`. ``t_valid`` is the telegram's own UTC
  time and date (the key to fusing the fix at its time of validity); an impossible date
  falls back to ``t_rx - latency_s`` (counted as ``invalid_time``). Beacon 0 is the ship
  (GAPS antenna), 1..128 transponders, negative = unknown transponder.
- ``$PTSAX`` -> :class:`~drivers.messages.UsblRelative` (x forward, y starboard, metres, in
  the axes of the GAPS acoustic array). The DATA LEGACY form (no frame number, time or
  date, integer metres) is recognised by its first field lacking the ``#``; its
  ``t_valid`` is ``t_rx - latency_s`` and ``frame_number`` is None.
- ``$PTSAH`` -> :class:`~drivers.messages.UsblShipHeading` (heading, speed: the unit of the
  speed field is not documented [?]); ``t_valid = t_rx - latency_s``.
- ``$PTSAY`` -> :class:`~drivers.messages.UsblNorthEast`: the same layout as ``$PTSAX``
  with the axes geographic, **X = east, Y = north** (from the acoustic array,
  ``relative_to="acoustic_array"``) [V: no manual page found; docs/protocols.md shows
  how the real PTSAX/PTSAY/PTSAQ of one ping fix it].
- ``$PTSAQ`` -> :class:`~drivers.messages.UsblQuality`: time, date, beacon, then the
  fix's error-ellipse semi-major and semi-minor axes (m, 1 sigma), the major axis'
  direction (degrees from true north, clockwise) and the depth sigma (m) [V, as PTSAY].
  It follows the fix it qualifies (same time and beacon) and is emitted on its own: a
  streaming decoder cannot wait for it (a GAPS not sending it would hold every fix until
  the next telegram, 4 s later); the consumer pairs them by (``t_valid``, ``beacon_id``).
- Anything else (``$PTSAZ``, ``$PIX*``, other talkers' sentences) is counted in
  ``stats.unknown_records`` and skipped.

Policies:

- Hydrophone validity (hex digit, 0xF = all OK) is reported as is and never used to drop a
  fix: the manual says "all output positions are valid" and three hydrophones suffice.
  Fixes with a degraded mask are counted under ``ptsag.hydrophones_degraded``.
- Depth validity 0 ("no depth") makes both ``depth_m`` and ``sensor_depth_m`` None (the
  wire then carries ``0000.0`` fillers); a sensor depth of 9999 (the manual's "no depth
  sensor") is None.
- The optional 15th ``$PTSAG`` field (transponder altitude, listed only in the p.198
  table) is decoded when present, by field count.

The encoder writes the manual's layout; its keyword options (defaults = the manual's
examples) reproduce the other public variants (2-decimal time, 4-decimal minutes, 1-decimal
depths, 2-digit beacon id) byte for byte.
"""

from __future__ import annotations

import calendar
import time
from collections.abc import Callable
from typing import Any, ClassVar

from drivers.base import (
    DispatchLineDecoder,
    Field,
    fast_new,
    finite_float,
    nmea_frame,
    parse_fields,
    sigma_float,
)
from drivers.messages import (
    Message,
    UsblFix,
    UsblNorthEast,
    UsblQuality,
    UsblRelative,
    UsblShipHeading,
)

_new_UsblFix = fast_new(UsblFix)
_new_UsblRelative = fast_new(UsblRelative)
_new_UsblNorthEast = fast_new(UsblNorthEast)
_new_UsblQuality = fast_new(UsblQuality)
_new_UsblShipHeading = fast_new(UsblShipHeading)

# --------------------------------------------------------------------------- converters

NO_SENSOR_DEPTH = 9999.0  # "transponder has no depth sensor" [M p.194]

UtcTime = tuple[int, int, int, int, int]  # hh, mm, ss, fraction digits as int, decimals


_float = finite_float


def _int(s: str) -> int:
    return int(s)


def _hex_digit(s: str) -> int:
    """The hydrophone / position validity mask: one hex digit 0..F."""
    if len(s) != 1:
        raise ValueError(f"validity must be one hex digit, got {s!r}")
    return int(s, 16)


def _frame_number(s: str) -> int:
    """``#16068`` (variable width) -> 16068; the ``#`` is tolerated missing."""
    digits = s[1:] if s.startswith("#") else s
    if not digits.isdigit():
        raise ValueError(f"bad frame number {s!r}")
    return int(digits)


def _hhmmss(s: str) -> UtcTime:
    """``hhmmss[.s...]`` -> (hh, mm, ss, fraction as an integer, number of decimals)."""
    head, dot, frac = s.partition(".")
    if len(head) != 6 or not head.isdigit() or (dot and not frac.isdigit()):
        raise ValueError(f"bad UTC time {s!r}")
    hh, mm, ss = int(head[0:2]), int(head[2:4]), int(head[4:6])
    if hh > 23 or mm > 59 or ss > 59:
        raise ValueError(f"bad UTC time {s!r}")
    return hh, mm, ss, int(frac or "0"), len(frac)


def _ddmm(s: str) -> float:
    """``ddmm.mmmmm`` / ``dddmm.mmmmm`` (any number of decimals) -> unsigned degrees."""
    dot = s.find(".")
    if dot < 0:
        dot = len(s)
    deg_s, min_s = s[: dot - 2], s[dot - 2 :]
    if not deg_s.isdigit() or not min_s.replace(".", "", 1).isdigit():
        raise ValueError(f"bad ddmm.mmm angle {s!r}")
    minutes = float(min_s)
    if minutes >= 60.0:
        raise ValueError(f"minutes >= 60 in {s!r}")
    return int(deg_s) + minutes / 60


def _hemisphere(pos: str, neg: str) -> Callable[[str], int]:
    def conv(s: str) -> int:
        if s == pos:
            return 1
        if s == neg:
            return -1
        raise ValueError(f"hemisphere must be {pos}/{neg}, got {s!r}")

    return conv


def _sensor_depth(s: str) -> float | None:
    v = _float(s)
    return None if v == NO_SENSOR_DEPTH else v


# --------------------------------------------------------------------------- telegram tables

#: $PTSAG [M GAPS p.186, p.198]; the 15th field (altitude) is optional
PTSAG_FIELDS: tuple[Field, ...] = (
    ("frame_number", _frame_number, False),
    ("time_utc", _hhmmss, False),
    ("day", _int, False),
    ("month", _int, False),
    ("year", _int, False),
    ("beacon_id", _int, False),
    ("lat_unsigned_deg", _ddmm, False),
    ("lat_sign", _hemisphere("N", "S"), False),
    ("lon_unsigned_deg", _ddmm, False),
    ("lon_sign", _hemisphere("E", "W"), False),
    ("hydrophone_flags", _hex_digit, False),
    ("depth_m", _float, True),
    ("depth_validity", _int, False),
    ("sensor_depth_m", _sensor_depth, True),
    ("altitude_m", _float, True),
)
PTSAG_REQUIRED = 14

#: $PTSAX standard form [M GAPS p.194]
PTSAX_FIELDS: tuple[Field, ...] = (
    ("frame_number", _frame_number, False),
    ("time_utc", _hhmmss, False),
    ("day", _int, False),
    ("month", _int, False),
    ("year", _int, False),
    ("beacon_id", _int, False),
    ("x_fwd_m", _float, False),
    ("y_stbd_m", _float, False),
    ("validity_flags", _hex_digit, False),
    ("depth_m", _float, True),
    ("depth_validity", _int, False),
    ("sensor_depth_m", _sensor_depth, True),
)

#: $PTSAY: the PTSAX layout, geographic axes X = east, Y = north [V]
PTSAY_FIELDS: tuple[Field, ...] = tuple(
    {"x_fwd_m": ("east_m", _float, False), "y_stbd_m": ("north_m", _float, False)}.get(f[0], f)
    for f in PTSAX_FIELDS
)


#: $PTSAQ: time, date, beacon, ellipse semi-major / semi-minor (m), major-axis direction
#: (deg from north), depth sigma (m) [V]
PTSAQ_FIELDS: tuple[Field, ...] = (
    ("time_utc", _hhmmss, False),
    ("day", _int, False),
    ("month", _int, False),
    ("year", _int, False),
    ("beacon_id", _int, False),
    ("sigma_major_m", sigma_float, False),
    ("sigma_minor_m", sigma_float, False),
    ("ellipse_orientation_deg", _float, False),
    ("sigma_depth_m", sigma_float, False),
)

#: $PTSAX DATA LEGACY form [M GAPS manualshive p.192]: id, X, Y integer metres
PTSAX_LEGACY_FIELDS: tuple[Field, ...] = (
    ("beacon_id", _int, False),
    ("x_fwd_m", _float, False),
    ("y_stbd_m", _float, False),
    ("validity_flags", _hex_digit, False),
    ("depth_m", _float, True),
    ("depth_validity", _int, False),
    ("sensor_depth_m", _sensor_depth, True),
)

#: $PTSAH [C oplab_pipeline][?]: a leading field of unknown meaning (``0``), heading, speed
PTSAH_FIELDS: tuple[Field, ...] = (
    ("unknown_raw", _int, True),
    ("heading_deg", _float, True),
    ("speed", _float, True),
)


def utc_unix(t: UtcTime, day: int, month: int, year: int) -> float | None:
    """Telegram time + date -> UNIX seconds, exact in the telegram's decimals; None for an
    impossible date."""
    if not (1 <= month <= 12 and 1970 <= year <= 9999):
        return None
    if not 1 <= day <= calendar.monthrange(year, month)[1]:
        return None
    hh, mm, ss, frac, dec = t
    secs = calendar.timegm((year, month, day, hh, mm, ss, 0, 0, 0))
    return (secs * 10**dec + frac) / 10**dec


def _depths(v: dict[str, Any]) -> tuple[float | None, float | None]:
    if v["depth_validity"] == 0:
        return None, None
    return v["depth_m"], v["sensor_depth_m"]


# --------------------------------------------------------------------------- decoder


def _as_list(
    handler: Callable[[list[str], float], Message],
) -> Callable[[list[str], float], list[Message]]:
    def listed(fields: list[str], t_rx: float) -> list[Message]:
        return [handler(fields, t_rx)]

    return listed


class PosidoniaDecoder(DispatchLineDecoder):
    """Streaming decoder for Posidonia / GAPS telegrams (``feed(data, t_rx)``).

    Options: ``latency_s`` (for the telegrams without their own time), and
    ``require_checksum`` (default True: a sentence without ``*hh`` is rejected and counted).
    """

    name: ClassVar[str] = "posidonia"

    def __init__(self, latency_s: float = 0.0, require_checksum: bool = True) -> None:
        super().__init__(latency_s=latency_s, require_checksum=require_checksum)
        one: dict[str, Callable[[list[str], float], Message]] = {
            "PTSAG": self._ptsag,
            "PTSAX": self._ptsax,
            "PTSAH": self._ptsah,
            "PTSAY": self._ptsay,
            "PTSAQ": self._ptsaq,
        }
        self.handlers = {k: _as_list(h) for k, h in one.items()}

    def _time(self, v: dict[str, Any], t_rx: float) -> float:
        t = utc_unix(v["time_utc"], v["day"], v["month"], v["year"])
        if t is None:
            self.stats.invalid_values += 1
            self.stats.count("invalid_time")
            return self.t_valid_rx(t_rx)
        return t

    def _ptsag(self, fields: list[str], t_rx: float) -> Message:
        v = parse_fields(PTSAG_FIELDS, fields, PTSAG_REQUIRED)
        lat = v["lat_sign"] * v["lat_unsigned_deg"]
        lon = v["lon_sign"] * v["lon_unsigned_deg"]
        if abs(lat) > 90.0 or abs(lon) > 180.0:
            raise ValueError(f"position out of range: {lat}, {lon}")
        if v["hydrophone_flags"] != 0xF:
            self.stats.count("ptsag.hydrophones_degraded")
        depth, sensor_depth = _depths(v)
        return _new_UsblFix(
            t_rx=t_rx,
            t_valid=self._time(v, t_rx),
            frame_number=v["frame_number"],
            beacon_id=v["beacon_id"],
            lat_deg=lat,
            lon_deg=lon,
            hydrophone_flags=v["hydrophone_flags"],
            depth_m=depth,
            depth_validity=v["depth_validity"],
            sensor_depth_m=sensor_depth,
            altitude_m=v["altitude_m"],
        )

    def _ptsax(self, fields: list[str], t_rx: float) -> Message:
        legacy = bool(fields) and not fields[0].startswith("#")
        if legacy:
            v = parse_fields(PTSAX_LEGACY_FIELDS, fields)
            frame, t_valid = None, self.t_valid_rx(t_rx)
            self.stats.count("ptsax.legacy")
        else:
            v = parse_fields(PTSAX_FIELDS, fields)
            frame, t_valid = v["frame_number"], self._time(v, t_rx)
        depth, sensor_depth = _depths(v)
        return _new_UsblRelative(
            t_rx=t_rx,
            t_valid=t_valid,
            frame_number=frame,
            beacon_id=v["beacon_id"],
            x_fwd_m=v["x_fwd_m"],
            y_stbd_m=v["y_stbd_m"],
            validity_flags=v["validity_flags"],
            depth_m=depth,
            depth_validity=v["depth_validity"],
            sensor_depth_m=sensor_depth,
        )

    def _ptsay(self, fields: list[str], t_rx: float) -> Message:
        v = parse_fields(PTSAY_FIELDS, fields)
        depth, sensor_depth = _depths(v)
        return _new_UsblNorthEast(
            t_rx=t_rx,
            t_valid=self._time(v, t_rx),
            beacon_id=v["beacon_id"],
            north_m=v["north_m"],
            east_m=v["east_m"],
            depth_m=depth,
            relative_to="acoustic_array",
            frame_number=v["frame_number"],
            validity_flags=v["validity_flags"],
            depth_validity=v["depth_validity"],
            sensor_depth_m=sensor_depth,
        )

    def _ptsaq(self, fields: list[str], t_rx: float) -> Message:
        v = parse_fields(PTSAQ_FIELDS, fields)
        return _new_UsblQuality(
            t_rx=t_rx,
            t_valid=self._time(v, t_rx),
            beacon_id=v["beacon_id"],
            sigma_major_m=v["sigma_major_m"],
            sigma_minor_m=v["sigma_minor_m"],
            ellipse_orientation_deg=v["ellipse_orientation_deg"],
            sigma_depth_m=v["sigma_depth_m"],
        )

    def _ptsah(self, fields: list[str], t_rx: float) -> Message:
        v = parse_fields(PTSAH_FIELDS, fields)
        if v["unknown_raw"] not in (0, None):
            self.stats.count("ptsah.first_field_nonzero")
        return _new_UsblShipHeading(
            t_rx=t_rx,
            t_valid=self.t_valid_rx(t_rx),
            heading_deg=v["heading_deg"],
            speed=v["speed"],
        )


# --------------------------------------------------------------------------- encoder


def _fmt_time_date(t: float, decimals: int) -> str:
    """UNIX seconds -> ``hhmmss.sss,dd,mm,yyyy``."""
    total = round(t * 10**decimals)
    secs, frac = divmod(total, 10**decimals)
    tm = time.gmtime(secs)
    hms = f"{tm.tm_hour:02d}{tm.tm_min:02d}{tm.tm_sec:02d}"
    if decimals:
        hms += f".{frac:0{decimals}d}"
    return f"{hms},{tm.tm_mday:02d},{tm.tm_mon:02d},{tm.tm_year:04d}"


def _fmt_angle(deg: float, deg_digits: int, decimals: int, hemis: str) -> str:
    """Signed degrees -> ``dd[d]mm.mmmmm,H`` with integer rounding (no ``60.000`` minutes)."""
    scale = 10**decimals
    total = round(abs(deg) * 60 * scale)
    d, rem = divmod(total, 60 * scale)
    mi, frac = divmod(rem, scale)
    text = f"{d:0{deg_digits}d}{mi:02d}"
    if decimals:
        text += f".{frac:0{decimals}d}"
    return f"{text},{hemis[0] if deg >= 0 else hemis[1]}"


def _fmt_depth(v: float | None, decimals: int, fill: float | None) -> str:
    """``dddd.dd`` zero-padded; None -> ``fill`` (0 or 9999), or an empty field."""
    if v is None:
        if fill is None:
            return ""
        v = fill
    return f"{v:0{5 + decimals if decimals else 4}.{decimals}f}"


def encode(
    msg: Message,
    *,
    frame_width: int = 5,
    time_decimals: int = 3,
    beacon_width: int = 1,
    minute_decimals: int = 5,
    depth_decimals: int = 2,
    xy_decimals: int = 2,
    heading_decimals: int = 3,
    speed_decimals: int = 3,
    altitude_decimals: int = 1,
) -> bytes:
    """The telegram for a USBL message, ``$...*HH\\r\\n``.

    ``UsblFix`` -> ``$PTSAG``; ``UsblRelative`` -> ``$PTSAX`` (the DATA LEGACY form when
    ``frame_number`` is None: integer metres, 2-digit id); ``UsblNorthEast`` ->
    ``$PTSAY``; ``UsblQuality`` -> ``$PTSAQ`` (sigmas ``06.42``, orientation ``192.98``);
    ``UsblShipHeading`` -> ``$PTSAH``. The defaults give the manual's layout, e.g.
    ``$PTSAG,#16068,124544.449,18,12,2017,1,4305.25355,N,00631.76852,E,F,1013.10,1,9999.00*23``.
    When ``depth_validity`` is 0, None depths are written as zeros (as the ship lines do);
    otherwise a None calculated depth is an empty field and a None sensor depth is 9999.
    Raises TypeError for a message that is not a USBL telegram.
    """
    if isinstance(msg, UsblFix):
        zero = 0.0 if msg.depth_validity == 0 else None
        body = [
            "PTSAG",
            f"#{msg.frame_number:0{frame_width}d}",
            _fmt_time_date(msg.t_valid, time_decimals),
            f"{msg.beacon_id:0{beacon_width}d}",
            _fmt_angle(msg.lat_deg, 2, minute_decimals, "NS"),
            _fmt_angle(msg.lon_deg, 3, minute_decimals, "EW"),
            f"{msg.hydrophone_flags:X}",
            _fmt_depth(msg.depth_m, depth_decimals, zero),
            f"{msg.depth_validity:d}",
            _fmt_depth(msg.sensor_depth_m, depth_decimals, zero if zero is not None else 9999.0),
        ]
        if msg.altitude_m is not None:
            body.append(f"{msg.altitude_m:.{altitude_decimals}f}")
        return nmea_frame(",".join(body))
    if isinstance(msg, UsblRelative):
        validity = msg.depth_validity if msg.depth_validity is not None else 0
        zero = 0.0 if validity == 0 else None
        if msg.frame_number is None:  # DATA LEGACY
            body = [
                "PTSAX",
                f"{msg.beacon_id:02d}",
                f"{round(msg.x_fwd_m):05d}",
                f"{round(msg.y_stbd_m):05d}",
                f"{msg.validity_flags:X}",
                _fmt_depth(msg.depth_m, 0, zero),
                f"{validity:d}",
                _fmt_depth(msg.sensor_depth_m, 0, zero if zero is not None else 9999.0),
            ]
        else:
            body = [
                "PTSAX",
                f"#{msg.frame_number:0{frame_width}d}",
                _fmt_time_date(msg.t_valid, time_decimals),
                f"{msg.beacon_id:0{beacon_width}d}",
                f"{msg.x_fwd_m:.{xy_decimals}f}",
                f"{msg.y_stbd_m:.{xy_decimals}f}",
                f"{msg.validity_flags:X}",
                _fmt_depth(msg.depth_m, depth_decimals, zero),
                f"{validity:d}",
                _fmt_depth(
                    msg.sensor_depth_m, depth_decimals, zero if zero is not None else 9999.0
                ),
            ]
        return nmea_frame(",".join(body))
    if isinstance(msg, UsblNorthEast):
        validity = msg.depth_validity if msg.depth_validity is not None else 0
        zero = 0.0 if validity == 0 else None
        body = [
            "PTSAY",
            f"#{(msg.frame_number or 0):0{frame_width}d}",
            _fmt_time_date(msg.t_valid, time_decimals),
            f"{msg.beacon_id:0{beacon_width}d}",
            f"{msg.east_m:.{xy_decimals}f}",
            f"{msg.north_m:.{xy_decimals}f}",
            f"{(msg.validity_flags if msg.validity_flags is not None else 0xF):X}",
            _fmt_depth(msg.depth_m, depth_decimals, zero),
            f"{validity:d}",
            _fmt_depth(msg.sensor_depth_m, depth_decimals, zero if zero is not None else 9999.0),
        ]
        return nmea_frame(",".join(body))
    if isinstance(msg, UsblQuality):
        body = [
            "PTSAQ",
            _fmt_time_date(msg.t_valid, time_decimals),
            f"{msg.beacon_id:0{beacon_width}d}",
            f"{msg.sigma_major_m:05.2f}",
            f"{msg.sigma_minor_m:05.2f}",
            f"{msg.ellipse_orientation_deg:06.2f}",
            f"{msg.sigma_depth_m:05.2f}",
        ]
        return nmea_frame(",".join(body))
    if isinstance(msg, UsblShipHeading):
        hdg = "" if msg.heading_deg is None else f"{msg.heading_deg:.{heading_decimals}f}"
        spd = "" if msg.speed is None else f"{msg.speed:.{speed_decimals}f}"
        return nmea_frame(f"PTSAH,0,{hdg},{spd}")
    raise TypeError(f"Posidonia cannot encode {type(msg).__name__}")


__all__ = ["PTSAG_FIELDS", "PosidoniaDecoder", "encode", "parse_fields", "utc_unix"]
