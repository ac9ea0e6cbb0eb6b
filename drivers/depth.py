"""Depth / pressure sensors: Paroscientific Digiquartz and Valeport miniIPS / miniIPS2.

Both are ASCII, one reading per ``<CR><LF>`` line, without a clock of their own
(``t_valid = t_rx - latency_s``). Both decoders emit :class:`drivers.messages.Depth`:

- ``pressure_dbar``: the sensor's pressure converted to dbar, *as the sensor reads it*
  (absolute or gauge); None when the sensor outputs a depth instead of a pressure;
- ``depth_m`` (+ down): UNESCO 1983 (``drivers.seawater``) of the sea pressure
  ``pressure_dbar - atmospheric_dbar`` at ``latitude_deg``, or the sensor's own depth when
  it outputs one (unit m / ft);
- ``reported_value`` / ``reported_unit``: the number and the unit as on the wire (for
  Paroscientific the unit is the configured ``unit`` option, the wire carries none).

**Absolute vs gauge.** A gauge sensor (Valeport miniIPS, most "depth" transducers) reads
0 at the surface: keep ``atmospheric_dbar=0``. An absolute sensor (Paroscientific
Digiquartz are usually absolute, psia) reads ~10.1325 dbar at the surface: set
``atmospheric_dbar`` to the atmospheric pressure (10.1325 standard, better the value
measured on deck before the dive).

Formats (docs/protocols.md, depth gauges):

- Paroscientific "intelligent" transmitter replies ``*DDSS<value>``: ``*`` + 2-digit
  destination (host ``00``) + 2-digit source (the unit id, ``01``), then the value in the
  unit set with the ``UN`` command (psi by default), e.g. ``*0001100.00000``. The 8CB
  series answers the pressure commands ``P3`` / ``P4`` with ``*DDSSP4=<pressure>,<temperature
  °C>`` (the WHOI capture ends with ``*0001P4=16.7509,23.01532``; WHOI's ds_sensors
  ``parodigiquartz.cpp`` reads the same layout): a reading with ``temperature_c``, the
  temperature optional. Replies to parameter queries (``*0001PR=238``) are not readings:
  counted (``paros:reply:PR``), skipped. Lines from other addresses (e.g. host commands
  echoed on an RS-485 bus, ``*0100P4``) are counted (``paros:address:0100``) and skipped.
- Valeport "Valeport CSV" (miniIPS2 ``#013;0``, manual MANUAL-383434403 §6.2):
  ``xxxx.xxx,y`` with ``y`` the unit token of ``#018`` (§5.6: ``m`` mBar, ``d`` dBar,
  ``B`` Bar, ``M`` metres, ``f`` feet, ``P`` PSI; the manual's ``#026`` example also shows
  ``dBar`` spelled out). With the unit character disabled (``#020;0``) the line is a bare
  number, interpreted with the ``unit`` option (no option: counted ``valeport:no_unit``).
  The delimiter is the ``delimiter`` option (``#026``).
- Valeport ``$PVIPS2,aa,bbbbb,p.ppp,d,d.ddd,y*zz`` (``#013;8``, §6.5): address, serial,
  pressure in dBar, ``d``, the reading in the ``#018`` units, their token (empty when
  disabled); the manual's own example has a lower-case checksum (``*2c``), accepted.
  ``depth_m`` is computed from the pressure unless ``use_sensor_depth=True`` and the
  reading is in m / ft.
- The power-on welcome message (miniIPS manual §5.1: ``You are connected to a Valeport
  Mini IPS Sensor``, a version/date line, ``Copyright ...``) and any other text line are
  counted (``valeport:banner`` / ``valeport:text``) and skipped.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any, ClassVar

from drivers.base import Decoder, nmea_checksum, nmea_start, split_nmea
from drivers.messages import Depth, Message
from drivers.seawater import depth_from_pressure, pressure_from_depth

#: pressure unit -> dbar per unit (1 dbar = 1e4 Pa). psi = 6894.757293168 Pa (NIST SP 811),
#: inHg / mmHg conventional (0 °C), mH2O conventional (9806.65 Pa).
PRESSURE_UNITS_DBAR: dict[str, float] = {
    "dbar": 1.0,
    "bar": 10.0,
    "mbar": 0.01,
    "hPa": 0.01,
    "kPa": 0.1,
    "MPa": 100.0,
    "Pa": 1e-4,
    "psi": 0.6894757293168361,
    "inHg": 0.3386389,
    "mmHg": 0.0133322387415,
    "mH2O": 0.980665,
}
#: |sea pressure| beyond which no depth is computed (2x the deepest ocean; UNESCO 1983 is
#: fitted to 10,000 dbar and its quartic overflows to -inf for absurd pressures)
MAX_SEA_PRESSURE_DBAR = 25_000.0
#: depth unit (the sensor did the pressure -> depth itself) -> metres per unit
DEPTH_UNITS_M: dict[str, float] = {"m": 1.0, "ft": 0.3048}

#: Valeport unit tokens (miniIPS2 manual §5.6 ``#018``; case matters: m = mBar, M = metres)
VALEPORT_UNITS: dict[str, str] = {
    "m": "mbar",
    "d": "dbar",
    "dBar": "dbar",
    "B": "bar",
    "M": "m",
    "f": "ft",
    "P": "psi",
}
#: the token the Valeport encoder writes for a unit
VALEPORT_TOKENS: dict[str, str] = {
    "mbar": "m",
    "dbar": "dBar",
    "bar": "B",
    "m": "M",
    "ft": "f",
    "psi": "P",
}

_NUMBER = re.compile(rb"\s*([+-]?(?:\d+\.?\d*|\.\d+))\s*\Z")
_PAROS_HEADER = re.compile(rb"\*(\d{2})(\d{2})")
_PAROS_REPLY = re.compile(rb"([A-Z][A-Z0-9])=")
#: the replies that carry a reading: ``<pressure>[,<temperature °C>]`` (8CB series)
PAROS_READING_REPLIES = frozenset({b"P3", b"P4"})
_BANNER = (
    re.compile(rb"You are connected to a Valeport"),
    re.compile(rb"[0-9A-Fa-f]{8} \d\d/\d\d/\d{4}"),
    re.compile(rb"Copyright"),
)


def _check_unit(unit: str) -> None:
    if unit not in PRESSURE_UNITS_DBAR and unit not in DEPTH_UNITS_M:
        valid = ", ".join([*PRESSURE_UNITS_DBAR, *DEPTH_UNITS_M])
        raise ValueError(f"unknown unit {unit!r}; valid: {valid}")


def _num(b: bytes) -> float | None:
    m = _NUMBER.match(b)
    return float(m[1]) if m else None


class _DepthDecoder(Decoder):
    """Shared options and the value -> Depth conversion."""

    max_frame: ClassVar[int] = 256

    def __init__(
        self,
        latitude_deg: float = 45.0,
        atmospheric_dbar: float = 0.0,
        latency_s: float = 0.0,
        full_scale_dbar: float | None = None,
        accuracy_fraction: float = 1e-4,
    ) -> None:
        super().__init__(latency_s=latency_s)
        if not -90.0 <= latitude_deg <= 90.0:
            raise ValueError(f"latitude_deg must be in [-90, 90], got {latitude_deg!r}")
        if not math.isfinite(atmospheric_dbar):
            raise ValueError(f"atmospheric_dbar must be finite, got {atmospheric_dbar!r}")
        if full_scale_dbar is not None and not 0.0 < full_scale_dbar <= MAX_SEA_PRESSURE_DBAR:
            raise ValueError(f"full_scale_dbar must be in (0, {MAX_SEA_PRESSURE_DBAR:g}], "
                             f"got {full_scale_dbar!r}")
        if not 0.0 < accuracy_fraction < 0.1:
            raise ValueError(f"accuracy_fraction must be in (0, 0.1), got {accuracy_fraction!r}")
        self.latitude_deg = float(latitude_deg)
        self.atmospheric_dbar = float(atmospheric_dbar)
        self._sensor_depth = False  # prefer a depth reading over UNESCO of the pressure
        #: the gauge's datasheet sigma in metres: its accuracy (a fraction of its full
        #: scale, 0.01 % for a Digiquartz) as depth at half scale
        self.sigma_m: float | None = None
        if full_scale_dbar is not None:
            sigma_dbar = accuracy_fraction * full_scale_dbar
            half = 0.5 * full_scale_dbar
            self.sigma_m = (depth_from_pressure(half + sigma_dbar, self.latitude_deg)
                            - depth_from_pressure(half, self.latitude_deg))

    def _depth(
        self,
        t_rx: float,
        value: float,
        unit: str | None,
        reported_unit: str | None,
        pressure_dbar: float | None = None,
        temperature_c: float | None = None,
    ) -> Depth:
        """``value`` in ``unit`` (None: unknown, PVIPS2 with units disabled) -> Depth;
        a separately reported ``pressure_dbar`` (PVIPS2) takes precedence."""
        depth: float | None
        if pressure_dbar is None and unit in PRESSURE_UNITS_DBAR:
            pressure_dbar = value * PRESSURE_UNITS_DBAR[unit]
        if unit in DEPTH_UNITS_M and (pressure_dbar is None or self._sensor_depth):
            depth = value * DEPTH_UNITS_M[unit]
        elif pressure_dbar is not None and abs(pressure_dbar - self.atmospheric_dbar) <= (
            MAX_SEA_PRESSURE_DBAR
        ):
            depth = depth_from_pressure(pressure_dbar - self.atmospheric_dbar, self.latitude_deg)
        elif pressure_dbar is not None:  # beyond any ocean (and the UNESCO fit): no depth
            self.stats.invalid_values += 1
            self.stats.count("depth:pressure_out_of_range")
            depth = None
        else:
            depth = None
        return Depth(
            t_rx=t_rx,
            t_valid=self.t_valid_rx(t_rx),
            depth_m=depth,
            pressure_dbar=pressure_dbar,
            reported_value=value,
            reported_unit=reported_unit,
            temperature_c=temperature_c,
            sigma_m=self.sigma_m,
        )

    def _skip(self, reason: str, n_bytes: int = 0) -> None:
        self.stats.unknown_records += 1
        self.stats.count(reason)
        self.stats.discarded_bytes += n_bytes


class ParoscientificDecoder(_DepthDecoder):
    """Paroscientific Digiquartz ``*DDSS<value>`` replies (P3 single / P4 continuous
    pressure) -> Depth.

    Options: ``unit`` (the transmitter's ``UN`` setting, default ``"psi"``; any key of
    :data:`PRESSURE_UNITS_DBAR` or ``"m"``/``"ft"`` for a depth output), ``unit_id``
    (source address, default 1), ``host_id`` (destination, default 0), ``latitude_deg``,
    ``atmospheric_dbar``, ``latency_s``, ``full_scale_dbar`` and ``accuracy_fraction``
    (the datasheet's: each Depth then carries ``sigma_m``, e.g. 0.2 m for a 2,000 dbar
    Digiquartz at 0.01 %). Temperature replies (Q3) look like pressure
    replies on the wire, so the unit is assumed to be in a pressure mode.
    """

    name: ClassVar[str] = "paroscientific"

    def __init__(
        self,
        unit: str = "psi",
        unit_id: int = 1,
        host_id: int = 0,
        latitude_deg: float = 45.0,
        atmospheric_dbar: float = 0.0,
        latency_s: float = 0.0,
        full_scale_dbar: float | None = None,
        accuracy_fraction: float = 1e-4,
    ) -> None:
        super().__init__(latitude_deg, atmospheric_dbar, latency_s, full_scale_dbar,
                         accuracy_fraction)
        _check_unit(unit)
        for what, v in (("unit_id", unit_id), ("host_id", host_id)):
            if not 0 <= v <= 99:
                raise ValueError(f"{what} must be 0..99, got {v!r}")
        self.unit = unit
        self.unit_id = int(unit_id)
        self.host_id = int(host_id)

    def _decode(self) -> list[Message]:
        return self._decode_lines(_paros_start)

    def _handle_line(self, line: bytes, t_rx: float, out: list[Message]) -> None:
        start = _paros_start(line)
        m = _PAROS_HEADER.match(line, max(start, 0))
        if m is None:
            self.stats.parse_errors += 1
            self.stats.count("paros:no_header")
            self.stats.discarded_bytes += len(line)
            return
        if start > 0:
            self.stats.count("garbage_before_start")
            self.stats.discarded_bytes += start
        self.stats.frames += 1
        body = line[m.end() :]
        dest, src = int(m[1]), int(m[2])
        if dest != self.host_id or src != self.unit_id:
            self._skip(f"paros:address:{m[1].decode()}{m[2].decode()}")
            return
        value = _num(body)
        if value is not None:
            out.append(self._depth(t_rx, value, self.unit, self.unit))
            return
        reply = _PAROS_REPLY.match(body)
        if reply and reply[1] in PAROS_READING_REPLIES:
            pressure, sep, temp = body[reply.end() :].partition(b",")
            value, temperature = _num(pressure), _num(temp) if sep else None
            if value is not None and (temperature is not None or not sep):
                out.append(self._depth(t_rx, value, self.unit, self.unit,
                                       temperature_c=temperature))  # fmt: skip
            else:
                self.stats.parse_errors += 1
                self.stats.count(f"paros:bad_{reply[1].decode()}")
        elif reply:
            self._skip(f"paros:reply:{reply[1].decode()}")
        else:
            self.stats.parse_errors += 1
            self.stats.count("paros:bad_value")


def _paros_start(line: bytes) -> int:
    """The last ``*``: a reply's header (garbage before it is skipped)."""
    return line.rfind(b"*")


class ValeportDecoder(_DepthDecoder):
    """Valeport miniIPS / miniIPS2: "Valeport CSV" lines and ``$PVIPS2`` sentences (both
    accepted on one port) -> Depth.

    Options: ``unit`` (for CSV lines without a unit token: a key of
    :data:`PRESSURE_UNITS_DBAR` or ``"m"``/``"ft"``; default None = such lines are
    counted and skipped), ``delimiter`` (CSV, default ``","``), ``use_sensor_depth``
    (PVIPS2: take the sensor's depth reading instead of UNESCO of the pressure),
    ``latitude_deg``, ``atmospheric_dbar``, ``latency_s``, ``full_scale_dbar`` and
    ``accuracy_fraction`` (the datasheet's: each Depth carries ``sigma_m``).
    """

    name: ClassVar[str] = "valeport"

    def __init__(
        self,
        unit: str | None = None,
        delimiter: str = ",",
        use_sensor_depth: bool = False,
        latitude_deg: float = 45.0,
        atmospheric_dbar: float = 0.0,
        latency_s: float = 0.0,
        full_scale_dbar: float | None = None,
        accuracy_fraction: float = 1e-4,
    ) -> None:
        super().__init__(latitude_deg, atmospheric_dbar, latency_s, full_scale_dbar,
                         accuracy_fraction)
        if unit is not None:
            _check_unit(unit)
        if len(delimiter) != 1 or not delimiter.isascii() or delimiter in "\r\n$.+-0123456789":
            raise ValueError(f"bad delimiter {delimiter!r}")
        self.unit = unit
        self.delimiter = delimiter.encode("ascii")
        self._sensor_depth = bool(use_sensor_depth)

    def _decode(self) -> list[Message]:
        return self._decode_lines(nmea_start)

    def _handle_line(self, line: bytes, t_rx: float, out: list[Message]) -> None:
        start = nmea_start(line)
        if start >= 0:
            if start > 0:
                self.stats.count("garbage_before_start")
                self.stats.discarded_bytes += start
            out.extend(self._sentence(line[start:], t_rx))
        else:
            out.extend(self._csv(line, t_rx))

    def _csv(self, line: bytes, t_rx: float) -> list[Message]:
        value_b, sep, token_b = line.partition(self.delimiter)
        value = _num(value_b)
        if value is None:
            banner = any(p.search(line) for p in _BANNER)
            self._skip("valeport:banner" if banner else "valeport:text", len(line))
            return []
        token = token_b.strip().decode("ascii", "replace") if sep else ""
        if token:
            unit = VALEPORT_UNITS.get(token)
            if unit is None:
                self.stats.parse_errors += 1
                self.stats.count("valeport:bad_unit")
                self.stats.discarded_bytes += len(line)
                return []
            reported: str | None = token
        elif self.unit is not None:
            unit, reported = self.unit, None
        else:
            self._skip("valeport:no_unit", len(line))
            return []
        self.stats.frames += 1
        return [self._depth(t_rx, value, unit, reported)]

    def _sentence(self, line: bytes, t_rx: float) -> list[Message]:
        text, status = split_nmea(line, require_checksum=True)
        if text is None:
            if status == "checksum":
                self.stats.checksum_errors += 1
            else:
                self.stats.parse_errors += 1
            self.stats.count(status)
            self.stats.discarded_bytes += len(line)
            return []
        self.stats.frames += 1
        fields = text.split(",")
        if fields[0] != "PVIPS2":
            self._skip(f"valeport:{fields[0][:8]}")
            return []
        if len(fields) != 7 or fields[4] != "d":
            self.stats.parse_errors += 1
            self.stats.count("pvips2:layout")
            return []
        pressure = _num(fields[3].encode())
        reading = _num(fields[5].encode())
        token = fields[6].strip()
        if pressure is None or reading is None or (token and token not in VALEPORT_UNITS):
            self.stats.parse_errors += 1
            self.stats.count("pvips2:value")
            return []
        unit = VALEPORT_UNITS[token] if token else None
        return [self._depth(t_rx, reading, unit, token or None, pressure_dbar=pressure)]


# --------------------------------------------------------------------------- encoders


def _reading(msg: Depth, unit: str, latitude_deg: float, atmospheric_dbar: float) -> float:
    """The value to put on the wire in ``unit``: ``reported_value`` when it is that
    unit's reading of the message (the decoder's own conversion gives back exactly its
    ``pressure_dbar`` / ``depth_m``), else from ``pressure_dbar``, else from ``depth_m``
    (UNESCO inverse)."""
    _check_unit(unit)
    v = msg.reported_value
    if v is not None:
        if unit in PRESSURE_UNITS_DBAR and v * PRESSURE_UNITS_DBAR[unit] == msg.pressure_dbar:
            return v
        if (
            unit in DEPTH_UNITS_M
            and msg.pressure_dbar is None
            and v * DEPTH_UNITS_M[unit] == msg.depth_m
        ):
            return v
    if unit in DEPTH_UNITS_M:
        if msg.depth_m is not None:
            return msg.depth_m / DEPTH_UNITS_M[unit]
        if msg.pressure_dbar is not None:
            d = depth_from_pressure(msg.pressure_dbar - atmospheric_dbar, latitude_deg)
            return d / DEPTH_UNITS_M[unit]
    else:
        if msg.pressure_dbar is not None:
            return msg.pressure_dbar / PRESSURE_UNITS_DBAR[unit]
        if msg.depth_m is not None:
            p = pressure_from_depth(msg.depth_m, latitude_deg) + atmospheric_dbar
            return p / PRESSURE_UNITS_DBAR[unit]
    raise ValueError("Depth message carries no value to encode")


def _fixed(x: float, decimals: int, width: int = 0) -> str:
    if not math.isfinite(x):
        raise ValueError(f"{x!r} is not finite")
    return f"{x:0{width}.{decimals}f}"


def encode_paroscientific(
    msg: Depth,
    *,
    unit: str = "psi",
    unit_id: int = 1,
    host_id: int = 0,
    decimals: int = 5,
    latitude_deg: float = 45.0,
    atmospheric_dbar: float = 0.0,
    reply: str | None = None,
    temperature_decimals: int = 5,
) -> bytes:
    """Depth -> ``*DDSS<value>\\r\\n`` (e.g. ``*0001100.00000``), the value in ``unit``
    with ``decimals`` decimals; with ``reply="P4"`` (or ``"P3"``) the 8CB form
    ``*DDSSP4=<value>,<temperature>`` (the temperature with ``temperature_decimals``,
    omitted when ``msg.temperature_c`` is None). ``latitude_deg``/``atmospheric_dbar`` as
    for the decoder (used only when the value must be derived from ``depth_m``)."""
    value = _reading(msg, unit, latitude_deg, atmospheric_dbar)
    text = _fixed(value, decimals)
    if reply is not None:
        if reply.encode("ascii") not in PAROS_READING_REPLIES:
            raise ValueError(f"reply must be one of P3, P4, got {reply!r}")
        text = f"{reply}={text}"
        if msg.temperature_c is not None:
            text += "," + _fixed(msg.temperature_c, temperature_decimals)
    return f"*{host_id:02d}{unit_id:02d}{text}\r\n".encode("ascii")


def encode_valeport_csv(
    msg: Depth,
    *,
    unit: str | None = None,
    with_unit: bool = True,
    delimiter: str = ",",
    latitude_deg: float = 45.0,
    atmospheric_dbar: float = 0.0,
) -> bytes:
    """Depth -> "Valeport CSV" ``xxxx.xxx,y\\r\\n`` (e.g. ``0009.996,M``). ``unit``:
    the output unit (default: the message's ``reported_unit`` token, else ``dbar`` when it
    has a pressure, else ``m``); ``with_unit=False`` omits delimiter and token (#020;0)."""
    reported = msg.reported_unit or ""
    if unit is None:
        if reported in VALEPORT_UNITS:
            unit = VALEPORT_UNITS[reported]
        elif reported in PRESSURE_UNITS_DBAR or reported in DEPTH_UNITS_M:
            unit = reported
        else:
            unit = "dbar" if msg.pressure_dbar is not None else "m"
    value = _reading(msg, unit, latitude_deg, atmospheric_dbar)
    token = reported if VALEPORT_UNITS.get(reported) == unit else VALEPORT_TOKENS.get(unit)
    if token is None:
        raise ValueError(f"a Valeport sensor has no unit token for {unit!r}")
    text = _fixed(value, 3, 8)
    if with_unit:
        text += delimiter + token
    return (text + "\r\n").encode("ascii")


def encode_pvips2(
    msg: Depth,
    *,
    address: int = 1,
    serial: int = 0,
    lowercase_hex: bool = False,
    latitude_deg: float = 45.0,
    atmospheric_dbar: float = 0.0,
) -> bytes:
    """Depth -> ``$PVIPS2,aa,bbbbb,p.ppp,d,d.ddd,y*zz\\r\\n``: pressure (dbar) from
    ``pressure_dbar`` (or the UNESCO inverse of ``depth_m``), the reading from
    ``reported_value`` with its Valeport token ``reported_unit`` (None: empty, as with
    units disabled), else ``depth_m`` with ``M``. ``lowercase_hex`` as in the manual's example."""
    if msg.pressure_dbar is not None:
        p = msg.pressure_dbar
    elif msg.depth_m is not None:
        p = pressure_from_depth(msg.depth_m, latitude_deg) + atmospheric_dbar
    else:
        raise ValueError("Depth message carries no value to encode")
    if msg.reported_value is not None and (
        msg.reported_unit is None or msg.reported_unit in VALEPORT_UNITS
    ):
        reading, token = msg.reported_value, msg.reported_unit or ""
    elif msg.depth_m is not None:
        reading, token = msg.depth_m, "M"
    else:
        reading, token = depth_from_pressure(p - atmospheric_dbar, latitude_deg), "M"
    if token and token not in VALEPORT_UNITS:
        raise ValueError(f"{token!r} is not a Valeport unit token")
    body = f"PVIPS2,{address:02d},{serial:05d},{_fixed(p, 3)},d,{_fixed(reading, 3)},{token}"
    raw = body.encode("ascii")
    ck = b"%02x" if lowercase_hex else b"%02X"
    return b"$" + raw + b"*" + ck % nmea_checksum(raw) + b"\r\n"


#: wire format name -> encoder
ENCODERS: dict[str, Callable[..., bytes]] = {
    "paroscientific": encode_paroscientific,
    "valeport_csv": encode_valeport_csv,
    "pvips2": encode_pvips2,
}


def encode(msg: Message, fmt: str = "paroscientific", **options: Any) -> bytes:
    """A Depth message -> the wire bytes of ``fmt`` (a key of :data:`ENCODERS`), with
    that encoder's keyword options."""
    if not isinstance(msg, Depth):
        raise ValueError(f"{type(msg).__name__} has no depth-sensor encoding")
    try:
        enc = ENCODERS[fmt]
    except KeyError:
        raise ValueError(f"unknown format {fmt!r}; valid: {', '.join(ENCODERS)}") from None
    return enc(msg, **options)


__all__ = [
    "DEPTH_UNITS_M",
    "ENCODERS",
    "PRESSURE_UNITS_DBAR",
    "VALEPORT_UNITS",
    "ParoscientificDecoder",
    "ValeportDecoder",
    "encode",
    "encode_paroscientific",
    "encode_pvips2",
    "encode_valeport_csv",
]
