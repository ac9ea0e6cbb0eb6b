"""Sonardyne Ranger 2 USBL: ``$PSONLLD`` (beacon latitude, longitude, depth and their
uncertainty) and ``$PSONALL`` (the same in grid coordinates, with the vessel's attitude).

Layouts (no public Sonardyne document; docs/protocols.md, Sonardyne): ``$PSONLLD`` from
WHOI's Ranger 2 parser (GSO-soslab/whoi_ds, ``ds_sensors/src/ds_sensors/sonardyne_usbl.cpp``:
time of validity, beacon, status, latitude, longitude, depth, error-ellipse semi-major and
semi-minor axes (1 sd), ellipse direction, depth error (1 sd); four trailing fields of
unknown meaning, empty in every line seen); ``$PSONALL`` from udp4all's protocol notes
(jrenken/udp4all: name, offset, time, easting, northing, depth, heading, course made good,
heading type, pitch, roll, velocity, position accuracy, depth accuracy) [C].

- ``$PSONLLD`` -> :class:`~drivers.messages.UsblFix`: signed decimal degrees, depth (m,
  + down), ``sigma_major_m``/``sigma_minor_m``/``ellipse_orientation_deg`` (the major
  axis' direction, taken as from true north clockwise [?]: every line seen has a circle,
  direction 0.00) and ``sigma_depth_m``. ``t_valid`` is the sentence's time (WHOI: "ToV",
  time of validity; no date: the receive time's, the nearest day). A status other than
  ``A`` without a position -> :class:`~drivers.messages.UsblNoFix`.
- ``$PSONALL`` -> :class:`~drivers.messages.UsblFix` from the grid position when the
  decoder knows the grid (``utm_zone``, ``utm_hemisphere``; through pyproj), with
  ``reference_point`` the offset it is of (``CRP``, ``Transducer``); the position
  accuracy is taken as the radial (drms) error: ``sigma_major_m = sigma_minor_m =
  accuracy / sqrt(2)`` [?] (beacon 2401's 7.521 m against PSONLLD's 5.33 m semi-axes:
  5.33 * sqrt(2) = 7.54). Without ``utm_zone`` the position is counted
  (``psonall.utm_zone_not_set``) and not decoded. The vessel's line (heading given) also
  gives a :class:`~drivers.messages.UsblShipHeading` (heading, pitch, roll, velocity).

Beacons: the Ranger 2 name (``ALVIN 914``, ``2401``, ``Ship 1``) is kept as
``beacon_name``; ``beacon_id`` is ``beacon_ids[name]``, else 0 for the vessel
(``ship_name``, default ``Ship 1``), else the name's trailing number, else -1.
"""

from __future__ import annotations

import math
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
    sigma_float,
)
from drivers.kongsberg import beacon_number, check_beacon_ids
from drivers.messages import Message, UsblFix, UsblNoFix, UsblShipHeading

_new_UsblFix = fast_new(UsblFix)
_new_UsblNoFix = fast_new(UsblNoFix)
_new_UsblShipHeading = fast_new(UsblShipHeading)


SQRT2 = math.sqrt(2.0)


def _name(s: str) -> str:
    if len(s) > 40 or not s.isprintable():
        raise ValueError(f"bad name {s[:12]!r}")
    return s


def _status(s: str) -> str:
    if len(s) != 1 or not s.isalpha():
        raise ValueError(f"bad status {s[:8]!r}")
    return s


def _lat(s: str) -> float:
    v = float(s)
    if not -90.0 <= v <= 90.0:  # NaN fails every comparison
        raise ValueError(f"latitude {v}")
    return v


def _lon(s: str) -> float:
    v = float(s)
    if not -180.0 <= v <= 180.0:
        raise ValueError(f"longitude {v}")
    return v


#: $PSONLLD after the address [C whoi_ds sonardyne_usbl.cpp]
PSONLLD_FIELDS: tuple[Field, ...] = (
    ("time_us", parse_time_of_day_us, True),
    ("name", _name, False),
    ("status", _status, False),
    ("lat_deg", _lat, True),
    ("lon_deg", _lon, True),
    ("depth_m", finite_float, True),
    ("sigma_major_m", sigma_float, True),
    ("sigma_minor_m", sigma_float, True),
    ("ellipse_orientation_deg", finite_float, True),
    ("sigma_depth_m", sigma_float, True),
)
PSONLLD_REQUIRED = 3

#: $PSONALL after the address [C udp4all protocol notes]
PSONALL_FIELDS: tuple[Field, ...] = (
    ("name", _name, False),
    ("offset", _name, True),
    ("time_us", parse_time_of_day_us, True),
    ("easting_m", finite_float, True),
    ("northing_m", finite_float, True),
    ("depth_m", finite_float, True),
    ("heading_deg", finite_float, True),
    ("cmg_deg", finite_float, True),
    ("heading_type", _name, True),
    ("pitch_deg", finite_float, True),
    ("roll_deg", finite_float, True),
    ("velocity", finite_float, True),
    ("accuracy_m", sigma_float, True),
    ("depth_accuracy_m", sigma_float, True),
)
PSONALL_REQUIRED = 3


class SonardyneDecoder(DispatchLineDecoder):
    """Streaming decoder for ``$PSONLLD`` / ``$PSONALL`` (``feed(data, t_rx)``).

    Options: ``latency_s``; ``require_checksum`` (default True); ``beacon_ids`` (Ranger 2
    name -> navd beacon id); ``ship_name`` (the vessel's name: beacon 0); ``utm_zone``
    and ``utm_hemisphere`` (the grid of ``$PSONALL``); ``time_source`` ``"sensor"``
    (default) or ``"rx"``.
    """

    name: ClassVar[str] = "sonardyne"

    def __init__(
        self,
        latency_s: float = 0.0,
        require_checksum: bool = True,
        beacon_ids: dict[str, int] | None = None,
        ship_name: str = "Ship 1",
        utm_zone: int | None = None,
        utm_hemisphere: Literal["N", "S"] = "N",
        time_source: Literal["sensor", "rx"] = "sensor",
    ) -> None:
        super().__init__(latency_s, require_checksum, time_source)
        utm.check_option(utm_zone, utm_hemisphere)
        if not isinstance(ship_name, str):
            raise ValueError(f"ship_name must be a string, got {ship_name!r}")
        self.beacon_ids = check_beacon_ids(beacon_ids)
        self.beacon_ids.setdefault(ship_name, 0)
        self.utm_zone = utm_zone
        self.utm_hemisphere = utm_hemisphere
        self.handlers = {"PSONLLD": self._lld, "PSONALL": self._all}

    def _lld(self, fields: list[str], t_rx: float) -> list[Message]:
        v = parse_fields(PSONLLD_FIELDS, fields, PSONLLD_REQUIRED)
        name, status = v["name"], v["status"]
        t_valid = self.sentence_time(v["time_us"], t_rx)
        beacon = beacon_number(name, self.beacon_ids)
        lat, lon = v["lat_deg"], v["lon_deg"]
        if lat is None and lon is None:
            self.stats.count("psonlld.no_position")
            return [_new_UsblNoFix(t_rx, t_valid, beacon, beacon_name=name, status=status)]
        if lat is None or lon is None:
            raise ValueError("one of latitude/longitude is empty")
        if status != "A":
            self.stats.count(f"psonlld.status:{status}")
        depth = v["depth_m"]
        return [
            _new_UsblFix(
                t_rx, t_valid, 0, beacon, lat, lon, 0xF, depth, 1 if depth is not None else 0,
                None, sigma_major_m=v["sigma_major_m"], sigma_minor_m=v["sigma_minor_m"],
                ellipse_orientation_deg=v["ellipse_orientation_deg"],
                sigma_depth_m=v["sigma_depth_m"], beacon_name=name, status=status,
            )
        ]  # fmt: skip

    def _all(self, fields: list[str], t_rx: float) -> list[Message]:
        v = parse_fields(PSONALL_FIELDS, fields, PSONALL_REQUIRED)
        name = v["name"]
        t_valid = self.sentence_time(v["time_us"], t_rx)
        beacon = beacon_number(name, self.beacon_ids)
        out: list[Message] = []
        e, n = v["easting_m"], v["northing_m"]
        if (e is None) != (n is None):
            raise ValueError("one of easting/northing is empty")
        if e is not None and n is not None:
            if self.utm_zone is None:
                self.stats.invalid_values += 1
                self.stats.count("psonall.utm_zone_not_set")
            else:
                lat, lon = utm.to_geodetic(e, n, self.utm_zone, self.utm_hemisphere)
                acc = v["accuracy_m"]
                sigma = acc / SQRT2 if acc is not None else None
                depth = v["depth_m"]
                out.append(_new_UsblFix(
                    t_rx, t_valid, 0, beacon, lat, lon, 0xF, depth,
                    1 if depth is not None else 0, None, sigma_major_m=sigma,
                    sigma_minor_m=sigma, sigma_depth_m=v["depth_accuracy_m"], beacon_name=name,
                    reference_point=v["offset"],
                ))  # fmt: skip
        hdg = v["heading_deg"]
        if hdg is not None:
            if not 0.0 <= hdg <= 360.0:
                raise ValueError(f"heading {hdg}")
            out.append(_new_UsblShipHeading(
                t_rx, t_valid, hdg, v["velocity"], roll_deg=v["roll_deg"],
                pitch_deg=v["pitch_deg"], beacon_name=name,
            ))  # fmt: skip
        return out


# --------------------------------------------------------------------------- encoder


def _num(x: float | None, decimals: int) -> str:
    return "" if x is None else f"{x:.{decimals}f}"


def encode(
    msg: Message,
    *,
    time_decimals: int = 2,
    lat_decimals: int = 7,
    lon_decimals: int = 8,
    depth_decimals: int = 3,
    sigma_decimals: int = 2,
) -> bytes:
    """``$PSONLLD`` for a ``UsblFix`` (or a ``UsblNoFix``) with a ``beacon_name``; the
    defaults reproduce the real lines (7 decimals of latitude, 8 of longitude, 2 of the
    sigmas, the four trailing empty fields). TypeError for another message."""
    if not isinstance(msg, (UsblFix, UsblNoFix)):
        raise TypeError(f"Sonardyne cannot encode {type(msg).__name__}")
    name = msg.beacon_name if msg.beacon_name is not None else str(msg.beacon_id)
    t = format_time_of_day(msg.t_valid, time_decimals)
    if isinstance(msg, UsblNoFix):
        pos = ["", "", "", "", "", "", ""]
    else:
        pos = [
            _num(msg.lat_deg, lat_decimals), _num(msg.lon_deg, lon_decimals),
            _num(msg.depth_m, depth_decimals), _num(msg.sigma_major_m, sigma_decimals),
            _num(msg.sigma_minor_m, sigma_decimals),
            _num(msg.ellipse_orientation_deg, sigma_decimals),
            _num(msg.sigma_depth_m, sigma_decimals),
        ]  # fmt: skip
    status = msg.status if msg.status is not None else "A"
    body: list[Any] = ["PSONLLD", t, name, status, *pos, "", "", "", ""]
    return nmea_frame(",".join(body))


def encode_psonall(
    fix: UsblFix | None,
    heading: UsblShipHeading | None = None,
    *,
    utm_zone: int,
    utm_hemisphere: str = "N",
    heading_type: str = "G",
    time_decimals: int = 3,
    grid_decimals: int = 2,
    angle_decimals: int = 2,
    accuracy_decimals: int = 3,
) -> bytes:
    """``$PSONALL`` for a grid fix and/or the vessel's attitude of the same line (what
    :class:`SonardyneDecoder` makes of one), in ``utm_zone``; the defaults reproduce the
    real lines. ``heading_type`` is written as given (the decoder does not keep it)."""
    if fix is None and heading is None:
        raise ValueError("nothing to encode")
    src = fix if fix is not None else heading
    assert src is not None
    name = src.beacon_name if src.beacon_name is not None else ""
    if fix is not None:
        e, n = utm.from_geodetic(fix.lat_deg, fix.lon_deg, utm_zone, utm_hemisphere)
        acc = None if fix.sigma_major_m is None else fix.sigma_major_m * SQRT2
        grid = [_num(e, grid_decimals), _num(n, grid_decimals), _num(fix.depth_m, grid_decimals)]
        tail = [_num(acc, accuracy_decimals), _num(fix.sigma_depth_m, accuracy_decimals)]
        offset = fix.reference_point or ""
    else:
        grid, tail, offset = ["", "", ""], ["", ""], ""
    if heading is not None:
        att = [
            _num(heading.heading_deg, angle_decimals), "", heading_type,
            _num(heading.pitch_deg, angle_decimals), _num(heading.roll_deg, angle_decimals),
            _num(heading.speed, angle_decimals),
        ]  # fmt: skip
    else:
        att = ["", "", heading_type, "", "", ""]
    t = format_time_of_day(src.t_valid, time_decimals)
    return nmea_frame(",".join(["PSONALL", name, offset, t, *grid, *att, *tail]))


__all__ = ["PSONALL_FIELDS", "PSONLLD_FIELDS", "SonardyneDecoder", "encode", "encode_psonall"]
