"""Kongsberg HiPAP / HPR 400 / APOS USBL: ``$PSIMSSB`` (SSBL position), ``$PSIMSNS``
(the sensor values the transceiver used).

Layouts from Kongsberg Simrad's *NMEA 0183 sentences, HiPAP/HPR 400 System* (rev. E,
12.12.02), chapter 2: "SSB - SSBL position" (the field table, the error-code table, the
"X_coordinate, Y_coordinate, Co-ordinate system, Orientation" table, the Additional_info
table) and "SNS - Sensor values" (the field table, the Parameters bits); notes in
docs/protocols.md (Kongsberg). NMEA framing with XOR checksum
(:class:`drivers.base.NmeaLineDecoder`; the document allows an empty checksum, accepted
only with ``require_checksum=False``).

``$PSIMSSB`` -> by its coordinate system and orientation (data: :data:`COORDINATES`):

- ``P,H`` (horizontal range, bearing from the bow) and ``C,H`` (**x = starboard, y =
  forward**) -> :class:`~drivers.messages.UsblRelative` (x forward, y starboard from the
  vessel's reference point, ``relative_to="vessel_reference_point"``);
- ``C,N`` (north, east) and ``C,E`` (east, north) -> :class:`~drivers.messages.UsblNorthEast`;
- ``U,N`` (northing, easting) and ``U,E`` (easting, northing) -> :class:`~drivers.messages.UsblFix`
  through pyproj (:mod:`drivers.utm`); the zone and hemisphere are decoder options
  (``utm_zone``, ``utm_hemisphere``): the sentence does not carry them;
- empty position fields (status ``V``: no reply, ambiguity) -> :class:`~drivers.messages.UsblNoFix`.

Status, error code and the measured/filtered/predicted flag are kept on every message
(``status``, ``error_code``, ``fix_source``). The expected accuracy ("the statistical sum
of the major and minor semi-axes of the error ellipse") is kept as ``expected_accuracy_m``
and gives ``sigma_major_m = sigma_minor_m = expected_accuracy / sqrt(2)`` (the sentence
gives neither the ellipse's shape nor its orientation); a value <= 0 (the document's
examples carry 0.00 and -128.45) gives no sigma. Additional info ``T`` is the one-way
travel time transponder -> transducer (``travel_time_s``); ``C``/``I``/``D`` a compass /
inclinometer / depth transponder's readings (``transponder_sensor``).

Time: the sentence's time is the time of *reception* (no date: the date is the receive
time's, the nearest day, :func:`drivers.base.utc_near`), so ``t_valid`` = that time minus
the travel time. An empty time field (the document's examples), or ``time_source="rx"``
(an APOS clock in local time), gives ``t_valid = t_rx - latency_s - travel time``.

What the real lines showed (captures win): status ``A`` with error code ``NRy`` and
filtered (``F``) positions, against the document's table (``NRy`` -> ``V``, no
position): with its filter on, APOS reports the filter's output at a ping without reply
(once as 0, 0, 0 with 20 m expected accuracy). The decoder reports what the line says;
``UsblFix``'s docstring says which positions are fresh measurements.

Beacon ids: the transponder code's number (``M17`` -> 17), or ``beacon_ids`` (a mapping
code -> id) where the codes of two channels share a number; -1 when neither applies.

``$PSIMSNS`` -> :class:`~drivers.messages.UsblShipHeading` with roll (+ starboard down),
pitch (+ bow up), heave, heading and the bookkeeping fields; its time is the position's
time of validity (the reception, when it belongs to a position).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any, ClassVar, Literal

from drivers import utm
from drivers.base import (
    DispatchLineDecoder,
    Field,
    fast_new,
    finite_float,
    format_time_of_day,
    nmea_frame,
    parse_fields,
    parse_time_of_day_us,
)
from drivers.messages import (
    Message,
    UsblFix,
    UsblNoFix,
    UsblNorthEast,
    UsblRelative,
    UsblShipHeading,
)

_new_UsblFix = fast_new(UsblFix)
_new_UsblRelative = fast_new(UsblRelative)
_new_UsblNorthEast = fast_new(UsblNorthEast)
_new_UsblNoFix = fast_new(UsblNoFix)
_new_UsblShipHeading = fast_new(UsblShipHeading)

SQRT2 = math.sqrt(2.0)

#: "C,N" -> (message kind, name of X_coordinate, name of Y_coordinate) [M SSB, table]
COORDINATES: dict[str, tuple[str, str, str]] = {
    "P,H": ("relative", "range_m", "bearing_deg"),
    "C,H": ("relative", "starboard_m", "forward_m"),
    "C,N": ("north_east", "north_m", "east_m"),
    "C,E": ("north_east", "east_m", "north_m"),
    "U,N": ("utm", "northing_m", "easting_m"),
    "U,E": ("utm", "easting_m", "northing_m"),
}

#: error code -> (explanation, status the document gives it) [M SSB, error-code table]
ERROR_CODES: dict[str, tuple[str, str]] = {
    "NRy": ("no reply received, no position calculated", "V"),
    "AmX": ("ambiguity error in the X direction, no position calculated", "V"),
    "AmY": ("ambiguity error in the Y direction, no position calculated", "V"),
    "Rej": ("measured OK, but rejected by the SW filter", "A"),
    "Mi2": ("second pulse of the reply missing", "A/V"),
    "Mi3": ("third pulse of the reply missing", "A"),
    "Pre": ("no position measured: predicted by the Kalman filter", "A"),
    "VRU": ("the VRU reported an error: roll and pitch not correct", "V"),
    "GYR": ("the gyro reported an error: heading not correct", "V"),
    "ATT": ("the attitude sensor reported an error", "V"),
    "ExD": ("external depth used in the position", "A"),
    "ExM": ("external depth wanted but not received", "V"),
    "???": ("unknown error", "V"),
}

#: SW_filter letters [M SSB]
FIX_SOURCES = {"M": "measured", "F": "filtered", "P": "predicted"}
#: Additional_info letters [M SSB, Additional_info table]; T = travel time
ADDITIONAL_INFO = {"N": "none", "C": "compass", "I": "inclinometer", "D": "depth", "T": "time"}


def _letter(allowed: str) -> Callable[[str], str]:
    def conv(s: str) -> str:
        if len(s) != 1 or s not in allowed:
            raise ValueError(f"expected one of {allowed}, got {s[:8]!r}")
        return s

    return conv


def _code(s: str) -> str:
    if len(s) > 8 or not s.isprintable():
        raise ValueError(f"bad code {s[:12]!r}")
    return s


def _opt_int(s: str) -> int:
    return int(s)


def _hex(s: str) -> int:
    if len(s) > 8:
        raise ValueError(f"bad hex field {s[:12]!r}")
    return int(s, 16)


#: $PSIMSSB after the address [M SSB]
PSIMSSB_FIELDS: tuple[Field, ...] = (
    ("time_us", parse_time_of_day_us, True),
    ("tp_code", _code, False),
    ("status", _letter("AV"), False),
    ("error_code", _code, True),
    ("coordinate_system", _letter("CPU"), False),
    ("orientation", _letter("HNE"), False),
    ("fix_source", _letter("MFP"), True),
    ("x", finite_float, True),
    ("y", finite_float, True),
    ("depth_m", finite_float, True),
    ("expected_accuracy_m", finite_float, True),
    ("additional_info", _letter("NCIDT"), True),
    ("add1", finite_float, True),
    ("add2", finite_float, True),
)
PSIMSSB_REQUIRED = 11

#: $PSIMSNS after the address [M SNS]
PSIMSNS_FIELDS: tuple[Field, ...] = (
    ("time_us", parse_time_of_day_us, True),
    ("pos_item", _code, True),
    ("transceiver", _opt_int, True),
    ("transducer", _opt_int, True),
    ("roll_deg", finite_float, True),
    ("pitch_deg", finite_float, True),
    ("heave_m", finite_float, True),
    ("heading_deg", finite_float, True),
    ("tag", _code, True),
    ("flags", _hex, True),
    ("time_age_s", finite_float, True),
    ("spare", _code, True),
    ("station", _code, True),
)
PSIMSNS_REQUIRED = 8

_TP_NUMBER = re.compile(r"(\d+)\Z")


def beacon_number(name: str, table: dict[str, int]) -> int:
    """navd's beacon id of a USBL's beacon name: the table's, else the name's trailing
    number (``M17`` -> 17, ``ALVIN 914`` -> 914), else -1 (unknown)."""
    if name in table:
        return table[name]
    m = _TP_NUMBER.search(name)
    return int(m[1]) if m else -1


def check_beacon_ids(beacon_ids: dict[str, int] | None) -> dict[str, int]:
    """The ``beacon_ids`` option, checked: a mapping name -> integer id."""
    if beacon_ids is None:
        return {}
    if not isinstance(beacon_ids, dict):
        raise ValueError(f"beacon_ids must be a mapping name -> id, got {beacon_ids!r}")
    for k, v in beacon_ids.items():
        if not isinstance(k, str) or isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"beacon_ids: {k!r}: {v!r} is not name -> integer id")
    return dict(beacon_ids)


def sigma_from_accuracy(acc: float | None) -> float | None:
    """Equal 1-sigma semi-axes whose statistical sum is the expected accuracy; None for a
    missing or non-positive accuracy."""
    return acc / SQRT2 if acc is not None and acc > 0.0 else None


class KongsbergDecoder(DispatchLineDecoder):
    """Streaming decoder for ``$PSIMSSB`` / ``$PSIMSNS`` (``feed(data, t_rx)``).

    Options: ``latency_s``; ``require_checksum`` (default True); ``utm_zone`` (1..60) and
    ``utm_hemisphere`` (``N``/``S``) for the ``U`` coordinate system; ``beacon_ids``
    (transponder code -> navd beacon id); ``time_source`` ``"sensor"`` (the sentence's
    time, default) or ``"rx"`` (ignore it: an APOS clock not in UTC).
    """

    name: ClassVar[str] = "kongsberg"

    def __init__(
        self,
        latency_s: float = 0.0,
        require_checksum: bool = True,
        utm_zone: int | None = None,
        utm_hemisphere: Literal["N", "S"] = "N",
        beacon_ids: dict[str, int] | None = None,
        time_source: Literal["sensor", "rx"] = "sensor",
    ) -> None:
        super().__init__(latency_s, require_checksum, time_source)
        utm.check_option(utm_zone, utm_hemisphere)
        self.utm_zone = utm_zone
        self.utm_hemisphere = utm_hemisphere
        self.beacon_ids = check_beacon_ids(beacon_ids)
        self.handlers = {"PSIMSSB": self._ssb, "PSIMSNS": self._sns}

    def _ssb(self, fields: list[str], t_rx: float) -> list[Message]:
        v = parse_fields(PSIMSSB_FIELDS, fields, PSIMSSB_REQUIRED)
        axes = f"{v['coordinate_system']},{v['orientation']}"
        layout = COORDINATES.get(axes)
        if layout is None:
            raise ValueError(f"coordinate system {axes} is not in the document's table")
        kind, x_name, y_name = layout
        info, add1, add2 = v["additional_info"], v["add1"], v["add2"]
        travel = add1 if info == "T" else None
        if travel is not None and not 0.0 <= travel < 60.0:
            raise ValueError(f"travel time {travel} s")
        sensor = (info, add1, add2) if info in ("C", "I", "D") else None
        t_valid = self.sentence_time(v["time_us"], t_rx) - (travel or 0.0)
        tp = v["tp_code"]
        error = v["error_code"]
        acc = v["expected_accuracy_m"]
        if error is not None:
            self.stats.count(f"psimssb.error:{error}")
        common: dict[str, Any] = dict(
            beacon_name=tp,
            status=v["status"],
            error_code=error,
            fix_source=v["fix_source"],
            travel_time_s=travel,
            expected_accuracy_m=acc,
            transponder_sensor=sensor,
        )
        beacon = beacon_number(tp, self.beacon_ids)
        x, y = v["x"], v["y"]
        if x is None and y is None:
            self.stats.count("psimssb.no_position")
            return [_new_UsblNoFix(t_rx, t_valid, beacon, coordinates=axes, **common)]
        if x is None or y is None:
            raise ValueError("one of X/Y_coordinate is empty")
        xy = {x_name: x, y_name: y}
        sigma = sigma_from_accuracy(acc)
        if acc is not None and sigma is None:
            self.stats.count("psimssb.accuracy_not_positive")
        sig: dict[str, Any] = dict(sigma_major_m=sigma, sigma_minor_m=sigma)
        depth = v["depth_m"]
        if kind == "relative":
            if "range_m" in xy:
                rng, brg = xy["range_m"], math.radians(xy["bearing_deg"])
                fwd, stbd = rng * math.cos(brg), rng * math.sin(brg)
            else:
                fwd, stbd = xy["forward_m"], xy["starboard_m"]
            return [_new_UsblRelative(
                t_rx, t_valid, None, beacon, fwd, stbd, 0xF, depth, None, None,
                relative_to="vessel_reference_point", **common, **sig,
            )]  # fmt: skip
        if kind == "north_east":
            return [_new_UsblNorthEast(
                t_rx, t_valid, beacon, xy["north_m"], xy["east_m"], depth, **common, **sig
            )]  # fmt: skip
        if self.utm_zone is None:
            self.stats.invalid_values += 1
            self.stats.count("psimssb.utm_zone_not_set")
            return []
        lat, lon = utm.to_geodetic(xy["easting_m"], xy["northing_m"], self.utm_zone,
                                   self.utm_hemisphere)  # fmt: skip
        return [_new_UsblFix(
            t_rx, t_valid, 0, beacon, lat, lon, 0xF, depth, 1 if depth is not None else 0,
            None, **common, **sig,
        )]  # fmt: skip

    def _sns(self, fields: list[str], t_rx: float) -> list[Message]:
        v = parse_fields(PSIMSNS_FIELDS, fields, PSIMSNS_REQUIRED)
        if v["tag"] is not None:
            self.stats.count("psimsns.tag_not_kept")
        hdg = v["heading_deg"]
        if hdg is not None and not 0.0 <= hdg <= 360.0:
            raise ValueError(f"heading {hdg}")
        return [_new_UsblShipHeading(
            t_rx=t_rx,
            t_valid=self.sentence_time(v["time_us"], t_rx),
            heading_deg=hdg,
            speed=None,
            roll_deg=v["roll_deg"],
            pitch_deg=v["pitch_deg"],
            heave_m=v["heave_m"],
            beacon_name=v["pos_item"],
            transceiver=v["transceiver"],
            transducer=v["transducer"],
            flags=v["flags"],
            time_age_s=v["time_age_s"],
            station=v["station"],
        )]  # fmt: skip


# --------------------------------------------------------------------------- encoder


def _num(x: float | None, decimals: int) -> str:
    return "" if x is None else f"{x:.{decimals}f}"


def _txt(s: str | None) -> str:
    return "" if s is None else s


def _xy(msg: Message, kind: str, zone: int | None, hemisphere: str) -> dict[str, float]:
    if kind == "relative":
        assert isinstance(msg, UsblRelative)
        f, s = msg.x_fwd_m, msg.y_stbd_m
        brg = math.degrees(math.atan2(s, f)) % 360.0
        return {"forward_m": f, "starboard_m": s, "range_m": math.hypot(f, s), "bearing_deg": brg}
    if kind == "north_east":
        assert isinstance(msg, UsblNorthEast)
        return {"north_m": msg.north_m, "east_m": msg.east_m}
    assert isinstance(msg, UsblFix)
    if zone is None:
        zone, hemisphere = utm.zone_of(msg.lon_deg), "N" if msg.lat_deg >= 0 else "S"
    e, n = utm.from_geodetic(msg.lat_deg, msg.lon_deg, zone, hemisphere)
    return {"easting_m": e, "northing_m": n}


_DEFAULT_AXES: dict[type, str] = {
    UsblRelative: "C,H",
    UsblNorthEast: "C,N",
    UsblFix: "U,N",
    UsblNoFix: "C,N",
}


def encode(
    msg: Message,
    *,
    coordinates: str | None = None,
    utm_zone: int | None = None,
    utm_hemisphere: str = "N",
    decimals: int = 3,
    time_decimals: int = 3,
    travel_time_decimals: int = 6,
    with_time: bool = True,
    angle_decimals: int = 2,
) -> bytes:
    """The sentence for a message, ``$...*HH\\r\\n``: ``$PSIMSSB`` for a USBL position
    (``UsblRelative`` as ``C,H`` unless ``coordinates="P,H"``, ``UsblNorthEast`` as ``C,N``
    or ``C,E``, ``UsblFix`` as ``U,N`` or ``U,E`` in ``utm_zone`` (default: the fix's
    own zone), ``UsblNoFix`` with its ``coordinates``), ``$PSIMSNS`` for a
    ``UsblShipHeading``. The time field is ``t_valid`` + travel time (the reception),
    empty with ``with_time=False``. Defaults reproduce the real lines byte for byte
    (``decimals=2`` and ``with_time=False`` the document's examples). TypeError for
    another message; ValueError for coordinates that do not fit the message.
    """
    if isinstance(msg, UsblShipHeading):
        flags = "" if msg.flags is None else f"{msg.flags:02x}"
        t = format_time_of_day(msg.t_valid, time_decimals) if with_time else ""
        body = [
            "PSIMSNS", t, _txt(msg.beacon_name),
            "" if msg.transceiver is None else str(msg.transceiver),
            "" if msg.transducer is None else str(msg.transducer),
            _num(msg.roll_deg, angle_decimals), _num(msg.pitch_deg, angle_decimals),
            _num(msg.heave_m, angle_decimals), _num(msg.heading_deg, angle_decimals),
            "", flags, _num(msg.time_age_s, 3), "", _txt(msg.station),
        ]  # fmt: skip
        return nmea_frame(",".join(body))
    if not isinstance(msg, (UsblRelative, UsblNorthEast, UsblFix, UsblNoFix)):
        raise TypeError(f"Kongsberg cannot encode {type(msg).__name__}")
    axes = (msg.coordinates if isinstance(msg, UsblNoFix) else coordinates) or _DEFAULT_AXES[
        type(msg)
    ]
    layout = COORDINATES.get(axes or "")
    if layout is None:
        raise ValueError(f"unknown coordinates {axes!r}; valid: {', '.join(COORDINATES)}")
    kind, x_name, y_name = layout
    if isinstance(msg, UsblNoFix):
        x = y = depth = ""
    else:
        want = {UsblRelative: "relative", UsblNorthEast: "north_east", UsblFix: "utm"}[type(msg)]
        if kind != want:
            raise ValueError(f"{type(msg).__name__} cannot be sent as {axes}")
        xy = _xy(msg, kind, utm_zone, utm_hemisphere)
        xd = angle_decimals if x_name == "bearing_deg" else decimals
        yd = angle_decimals if y_name == "bearing_deg" else decimals
        x, y = _num(xy[x_name], xd), _num(xy[y_name], yd)
        depth = _num(msg.depth_m, decimals)
    travel = msg.travel_time_s
    t = format_time_of_day(msg.t_valid + (travel or 0.0), time_decimals) if with_time else ""
    sensor = msg.transponder_sensor
    if travel is not None:
        add = ["T", _num(travel, travel_time_decimals), ""]
    elif sensor is not None:
        add = [sensor[0], _num(sensor[1], decimals), _num(sensor[2], decimals)]
    else:
        add = ["N", "", ""]
    cs, orient = axes.split(",")
    body = [
        "PSIMSSB", t, _txt(msg.beacon_name), _txt(msg.status), _txt(msg.error_code), cs,
        orient, _txt(msg.fix_source), x, y, depth, _num(msg.expected_accuracy_m, decimals),
        *add,
    ]  # fmt: skip
    return nmea_frame(",".join(body))


__all__ = [
    "COORDINATES",
    "ERROR_CODES",
    "KongsbergDecoder",
    "beacon_number",
    "check_beacon_ids",
    "encode",
    "sigma_from_accuracy",
]
