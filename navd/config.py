"""navd configuration: YAML -> frozen dataclasses, validated on load.

``load_config(path)`` reads a file (see the commented example ``config/navd.yaml``) and
returns a :class:`Config`. Every problem raises :class:`navd.errors.ConfigError` with ONE
message naming the file, the line and the key path, e.g.::

    navd.yaml:14: ports.dvl.serial.parity: expected one of N, E, O, M, S (a string), got
    the boolean False: YAML 1.1 reads an unquoted no/off/yes/on as a boolean; write "N"

The validator works on the YAML *node* tree (``yaml.compose``), not on the constructed
Python objects, so it knows each value's line and how YAML resolved it. That is what
lets it catch the YAML 1.1 traps PyYAML falls into: ``no`` -> False, ``010`` -> 8
(octal), ``12:30`` -> 750 (base 60), ``1e3`` -> the *string* '1e3'. It is driven by the
dataclass field types (int, float, str, bool, Literal, Optional, tuples, dicts, nested
dataclasses, and unions of dataclasses told apart by a Literal ``transport`` field) plus
per-field checks in ``field(metadata={"check": ...})``.

``navd check-config FILE`` prints "ok" and exits 0, or prints the message and exits 2.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import difflib
import inspect
import math
import re
import sys
import types
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

import drivers
from navd.errors import ConfigError

Vec3 = tuple[float, float, float]
Check = Callable[[Any], str | None]

TAG_NULL = "tag:yaml.org,2002:null"
TAG_BOOL = "tag:yaml.org,2002:bool"
TAG_INT = "tag:yaml.org,2002:int"
TAG_FLOAT = "tag:yaml.org,2002:float"
TAG_STR = "tag:yaml.org,2002:str"

#: NMEA sentences the outputs can emit (= navd.outputs.nmea.SENTENCE_TYPES; a test pins it)
NMEA_SENTENCES = ("GGA", "RMC", "ZDA", "HDT", "VTG", "GST")
#: the sentences that show navd's position as a *target* (navd.outputs.survey, a test pins
#: it): a Kongsberg HiPAP transponder, an iXblue Posidonia beacon and its quality, a radar
#: target (TTM relative to the ship, TLL), an AIS position report (!AIVDM)
TARGET_SENTENCES = ("PSIMSSB", "PTSAG", "PTSAQ", "TTM", "TLL", "VDM")


# --------------------------------------------------------------------------- checks


def _positive(v: Any) -> str | None:
    return None if v > 0 else f"must be > 0, got {v!r}"


def _non_negative(v: Any) -> str | None:
    return None if v >= 0 else f"must be >= 0, got {v!r}"


def _between(lo: float, hi: float) -> Check:
    def check(v: Any) -> str | None:
        return None if lo <= v <= hi else f"must be between {lo:g} and {hi:g}, got {v!r}"

    return check


#: the line rates serial hardware offers (pyserial's ``Serial.BAUDRATES`` and the few
#: other common ones): a rate off this list is a typo far more often than a UART's
#: custom divisor
STANDARD_BAUDS = (50, 75, 110, 134, 150, 200, 300, 600, 1200, 1800, 2400, 4800, 9600, 14400,
                  19200, 28800, 38400, 57600, 76800, 115200, 230400, 250000, 460800, 500000,
                  576000, 921600, 1000000, 1152000, 1500000, 2000000, 2500000, 3000000,
                  3500000, 4000000)


def _baud(v: Any) -> str | None:
    if v in STANDARD_BAUDS:
        return None
    import difflib

    close = difflib.get_close_matches(str(v), [str(b) for b in STANDARD_BAUDS], n=1)
    hint = f" (did you mean {close[0]}?)" if close else ""
    return f"{v!r} is not a standard line rate{hint}"


def _one_of(*allowed: Any) -> Check:
    def check(v: Any) -> str | None:
        if v in allowed:
            return None
        return f"must be one of {', '.join(str(a) for a in allowed)}, got {v!r}"

    return check


def _non_empty(v: Any) -> str | None:
    return None if len(v) > 0 else "must not be empty"


def _ip_port(v: Any) -> str | None:
    return None if 0 <= v <= 65535 else f"must be a port number 0..65535, got {v!r}"


def _log_level(v: Any) -> str | None:
    ok = ("debug", "info", "warning", "error", "critical")
    return None if v.lower() in ok else f"must be one of {', '.join(ok)}, got {v!r}"


def _sentences(v: Any) -> str | None:
    valid = NMEA_SENTENCES + TARGET_SENTENCES
    bad = [s for s in v if s not in valid]
    if bad:
        return f"unknown sentence {bad[0]!r}; valid sentences: {', '.join(valid)}"
    return None if v else "must list at least one sentence"


def _talker(v: Any) -> str | None:
    ok = len(v) == 2 and v.isascii() and v.isalnum()
    return None if ok else f"must be 2 ASCII letters/digits (e.g. IN, GP), got {v!r}"


#: the solution modes a GGA quality can be given for (navd.outputs.nmea)
NMEA_QUALITY_MODES = ("dead_reckoning", "fused", "coasting")


def _per_mode(what: str, modes: tuple[str, ...] = NMEA_QUALITY_MODES) -> Check:
    """A check of a mode -> code (0..8) mapping: the GGA quality, the GPS_INPUT fix type."""

    def check(v: Any) -> str | None:
        for mode, q in v.items():
            if mode not in modes:
                return f"unknown mode {mode!r}; valid modes: {', '.join(modes)}"
            if not 0 <= q <= 8:
                return f"{what} must be 0..8, got {q!r} for {mode}"
        return None

    return check


_quality = _per_mode("GGA quality")


def _driver(v: Any) -> str | None:
    if v in drivers.REGISTRY:
        return None
    return f"unknown driver {v!r}; valid drivers: {', '.join(sorted(drivers.REGISTRY))}"


def _check(fn: Check, default: Any = dataclasses.MISSING, doc: str = "") -> Any:
    if default is dataclasses.MISSING:
        return field(metadata={"check": fn, "doc": doc})
    if isinstance(default, (list, dict, set)):
        raise TypeError("mutable default")
    return field(default=default, metadata={"check": fn, "doc": doc})


# --------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class SerialSettings:
    """Line settings handed to ``serial.serial_for_url`` (ignored by socket:// URLs)."""

    baud: int = _check(_baud, 9600)
    parity: Literal["N", "E", "O", "M", "S"] = "N"
    stopbits: float = _check(_one_of(1, 1.5, 2), 1)
    bytesize: int = _check(_one_of(5, 6, 7, 8), 8)
    rtscts: bool = False
    xonxoff: bool = False
    exclusive: bool = True

    def pyserial_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``serial.serial_for_url``."""
        stopbits: float = int(self.stopbits) if float(self.stopbits).is_integer() else 1.5
        return {
            "baudrate": self.baud,
            "parity": self.parity,
            "stopbits": stopbits,
            "bytesize": self.bytesize,
            "rtscts": self.rtscts,
            "xonxoff": self.xonxoff,
        }

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True, slots=True)
class Mounting:
    """Where a sensor sits on the vehicle (a port's ``mounting:``; the trackers use it).

    ``lever_arm_m``: the sensor's position relative to the vehicle reference point, body
    axes (x forward, y starboard, z down), metres. ``rotation_deg``: roll, pitch, yaw (Z-Y-X,
    degrees) of the sensor's axes relative to the body axes, i.e. the sensor -> body
    rotation ``v_body = R(roll, pitch, yaw) · v_sensor``. For a down-looking RDI DVL with
    beam 3 forward reporting in the *instrument* frame (X starboard, Y forward, Z up) that
    is ``(180, 0, 90)``; for *ship*-frame output the fixed permutation is applied first, so
    the rotation is only the residual misalignment (usually zero).
    """

    lever_arm_m: Vec3 = (0.0, 0.0, 0.0)
    rotation_deg: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class PortConfig:
    """One sensor port."""

    url: str = _check(_non_empty)
    driver: str = _check(_driver)
    options: dict[str, Any] = field(default_factory=dict)
    serial: SerialSettings = field(default_factory=SerialSettings)
    latency_s: float = _check(_between(0.0, 10.0), 0.0)
    timeout_s: float = _check(_positive, 2.0)
    mounting: Mounting = field(default_factory=Mounting)
    enabled: bool = True
    #: read on the daemon's shared tick (``daemon.poll_interval_s``) instead of on arrival:
    #: fewer wake-ups, stamps up to one interval late (docs/daemon.md, Polled ports)
    poll: bool = False
    name: str = ""  # filled in from the mapping key

    def decoder_options(self) -> dict[str, Any]:
        """Options for ``drivers.make_decoder``: the port's latency goes to the decoder,
        which sets ``t_valid = t_rx - latency_s`` for protocols without their own clock."""
        return {**self.options, "latency_s": self.latency_s}


@dataclass(frozen=True)
class VehicleConfig:
    name: str = "rov"
    #: the Posidonia beacon id of this vehicle in $PTSAG (0 is the ship / GAPS antenna)
    usbl_beacon_id: int | None = _check(_between(1, 9999), None)
    #: geoid separation (m, ellipsoid above geoid) used when no GGA provides one
    geoid_sep_m: float = _check(_between(-120.0, 100.0), 0.0)
    #: ``underwater`` (ROV, AUV, glider: its depth is measured or integrated) or
    #: ``surface`` (boat, ASV, a river ADCP: its reference point is at the surface, so its
    #: depth is the surface's, within ``filter.wave_sigma_m``)
    kind: Literal["underwater", "surface"] = "underwater"


#: NMEA's reserved characters, never in a text field [NMEA 0183 5.1.3]
_NMEA_RESERVED = set("$*,!\\^~\r\n")


def _nmea_text(limit: int) -> Check:
    def check(v: Any) -> str | None:
        bad = sorted(set(v) & _NMEA_RESERVED)
        if bad or not v.isascii() or not v.isprintable():
            return f"must be printable ASCII without NMEA's reserved $*,!\\^~, got {v!r}"
        return None if len(v) <= limit else f"at most {limit} characters, got {len(v)}"

    return check


def _psimssb_axes(v: Any) -> str | None:
    from drivers.kongsberg import COORDINATES  # the sentence's table [M SSB]

    return _one_of(*COORDINATES)(v)


def _mmsi(v: Any) -> str | None:
    return None if 0 < v <= 999_999_999 else f"must be a 9-digit MMSI, got {v!r}"


@dataclass(frozen=True)
class TargetConfig:
    """How an NMEA target's target sentences (:data:`TARGET_SENTENCES`) name the vehicle
    (docs/nmea-output.md, "navd's position as a target")."""

    #: TTM / TLL: the target's name (empty: the vehicle's name) and number 0..99
    label: str = _check(_nmea_text(20), "")
    number: int = _check(_between(0, 99), 1)
    #: TTM / TLL talker: RA, a radar's (what ARPA displays read)
    talker: str = _check(_talker, "RA")
    #: $PTSAG / $PTSAQ beacon id (1..128 are transponders; 0 is the ship)
    beacon_id: int = _check(_between(1, 128), 1)
    #: $PSIMSSB transponder code (Kongsberg's B01, M17, ...)
    tp_code: str = _check(_nmea_text(8), "B01")
    #: $PSIMSSB coordinates: U,N / U,E (UTM, absolute), C,N / C,E (north, east of the
    #: ship's reference point), C,H (starboard, forward), P,H (range, bearing from the bow)
    coordinates: str = _check(_psimssb_axes, "U,N")
    #: $PSIMSSB U,N / U,E: the UTM zone the survey package works in (None: each position's
    #: own zone) and hemisphere (None: the position's)
    utm_zone: int | None = _check(_between(1, 60), None)
    utm_hemisphere: Literal["N", "S"] | None = None
    #: VDM: the AIS MMSI (98MIDxxxx: a craft associated with a parent ship, ITU-R M.585)
    mmsi: int | None = _check(_mmsi, None)
    #: VDM: the AIS message, 18 (class B position report) or 1 (class A)
    ais_message: int = _check(_one_of(1, 18), 18)


@dataclass(frozen=True)
class UdpOutputConfig:
    """NMEA or JSON datagrams to ``host:port`` (unicast, broadcast or multicast)."""

    transport: Literal["udp"]
    format: Literal["nmea", "json"]
    host: str = _check(_non_empty)
    port: int = _check(_between(1, 65535))
    name: str = ""
    broadcast: bool = False
    multicast_ttl: int = _check(_between(0, 255), 1)
    sentences: tuple[str, ...] = _check(_sentences, ("GGA", "RMC", "ZDA"))
    talker: str = _check(_talker, "IN")
    max_rate_hz: float | None = _check(_positive, None)
    #: NMEA: HDOP = horizontal DRMS (m) / hdop_scale_m, with hdop_decimals decimals
    hdop_scale_m: float = _check(_positive, 1.0)
    hdop_decimals: int = _check(_between(1, 3), 1)
    #: NMEA: decimals of minutes in lat/lon
    decimals: int = _check(_between(4, 9), 5)
    #: NMEA: GGA quality per mode over the default 6 (docs/nmea-output.md)
    quality: dict[str, int] = field(default_factory=dict, metadata={"check": _quality})
    #: NMEA: GGA (quality 0) also while there is no position; false for gpsd
    no_fix_gga: bool = True
    #: NMEA target sentences: how they name the vehicle
    target: TargetConfig = field(default_factory=TargetConfig)
    status: bool = True  # json only: also send the 1 Hz status datagram


@dataclass(frozen=True)
class TcpServerOutputConfig:
    """A TCP server: every connected client gets the NMEA (or JSON lines) stream."""

    transport: Literal["tcp_server"]
    format: Literal["nmea", "json"]
    port: int = _check(_ip_port)
    bind: str = "0.0.0.0"
    name: str = ""
    sentences: tuple[str, ...] = _check(_sentences, ("GGA", "RMC", "ZDA"))
    talker: str = _check(_talker, "IN")
    max_rate_hz: float | None = _check(_positive, None)
    #: NMEA: HDOP = horizontal DRMS (m) / hdop_scale_m, with hdop_decimals decimals
    hdop_scale_m: float = _check(_positive, 1.0)
    hdop_decimals: int = _check(_between(1, 3), 1)
    #: NMEA: decimals of minutes in lat/lon
    decimals: int = _check(_between(4, 9), 5)
    #: NMEA: GGA quality per mode over the default 6 (docs/nmea-output.md)
    quality: dict[str, int] = field(default_factory=dict, metadata={"check": _quality})
    #: NMEA: GGA (quality 0) also while there is no position; false for gpsd
    no_fix_gga: bool = True
    #: NMEA target sentences: how they name the vehicle
    target: TargetConfig = field(default_factory=TargetConfig)
    status: bool = False


@dataclass(frozen=True)
class SerialOutputConfig:
    """A serial port (pyserial URL) written with NMEA (or JSON lines)."""

    transport: Literal["serial"]
    format: Literal["nmea", "json"]
    url: str = _check(_non_empty)
    baud: int = _check(_between(50, 12_000_000), 4800)
    name: str = ""
    sentences: tuple[str, ...] = _check(_sentences, ("GGA", "RMC", "ZDA"))
    talker: str = _check(_talker, "IN")
    max_rate_hz: float | None = _check(_positive, None)
    #: NMEA: HDOP = horizontal DRMS (m) / hdop_scale_m, with hdop_decimals decimals
    hdop_scale_m: float = _check(_positive, 1.0)
    hdop_decimals: int = _check(_between(1, 3), 1)
    #: NMEA: decimals of minutes in lat/lon
    decimals: int = _check(_between(4, 9), 5)
    #: NMEA: GGA quality per mode over the default 6 (docs/nmea-output.md)
    quality: dict[str, int] = field(default_factory=dict, metadata={"check": _quality})
    #: NMEA: GGA (quality 0) also while there is no position; false for gpsd
    no_fix_gga: bool = True
    #: NMEA target sentences: how they name the vehicle
    target: TargetConfig = field(default_factory=TargetConfig)
    status: bool = False


#: the solution modes a GPS_INPUT fix type can be given for (navd.outputs.mavlink)
MAVLINK_FIX_MODES = ("dead_reckoning", "fused", "coasting")
#: what the mavlink output sends the position as (docs/ardusub.md)
MAVLINK_POSITION_MESSAGES = ("gps_input", "vision_position", "odometry")


def _mavlink_url(v: Any) -> str | None:
    if v.startswith(("udp://", "tcp://")):
        host, sep, port = v.split("://", 1)[1].rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            return f"expected {v.split('://')[0]}://HOST:PORT, got {v!r}"
        return None
    return None if v else "must not be empty"


_fix_types = _per_mode("GPS_INPUT fix_type (GPS_FIX_TYPE)", MAVLINK_FIX_MODES)


@dataclass(frozen=True)
class MavlinkOutputConfig:
    """MAVLink to the autopilot (navd.outputs.mavlink; docs/ardusub.md): ``url``
    ``udp://HOST:PORT`` (a router's UDP endpoint, mavlink-router / BlueOS), ``tcp://HOST:PORT``
    (a router's TCP server) or a serial port (a pyserial URL or device path)."""

    transport: Literal["mavlink"]
    url: str = _check(_mavlink_url)
    format: Literal["mavlink"] = "mavlink"
    name: str = ""
    #: GPS_INPUT (or the vision message) per second, on navd's clock: ArduPilot wants >= 4 Hz
    rate_hz: float = _check(_between(4.0, 50.0), 5.0)
    #: ``gps_input`` (GPS_TYPE = 14), ``vision_position`` (GLOBAL_VISION_POSITION_ESTIMATE)
    #: or ``odometry`` (ODOMETRY): the external-navigation path, VISO_TYPE
    position: str = _check(_one_of(*MAVLINK_POSITION_MESSAGES), "gps_input")
    #: GPS_INPUT ``gps_id``: the autopilot's GPS instance (0 = GPS1)
    gps_id: int = _check(_between(0, 9), 0)
    #: navd's own ids: the vehicle's system, an onboard component (MAV_COMP_ID_ONBOARD_COMPUTER4)
    system_id: int = _check(_between(1, 255), 1)
    component_id: int = _check(_between(1, 255), 194)
    #: GPS_INPUT satellites_visible while there is a fix (ArduSub takes a fix with > 6)
    satellites: int = _check(_between(0, 255), 10)
    #: GPS_INPUT speed_accuracy (m/s) where the solution carries no velocity sigma (the
    #: dead-reckoning tracker; the fusion filter gives its own)
    speed_accuracy_mps: float = _check(_positive, 0.05)
    #: GPS_INPUT hdop / vdop = the horizontal DRMS / the vertical sigma (m) over this
    hdop_scale_m: float = _check(_positive, 1.0)
    #: send the heading as GPS_INPUT yaw (EK3_SRC1_YAW = 2 uses it)
    send_yaw: bool = True
    #: a solution older than this (s) is no fix (fix type 0)
    max_age_s: float = _check(_positive, 2.0)
    #: GPS_INPUT fix type per mode (others: 0); docs/ardusub.md
    fix_type: dict[str, int] = field(default_factory=dict, metadata={"check": _fix_types})
    baud: int = _check(_between(50, 12_000_000), 115200)
    mavlink1: bool = False


OutputConfig = UdpOutputConfig | TcpServerOutputConfig | SerialOutputConfig | MavlinkOutputConfig


@dataclass(frozen=True)
class OutputsConfig:
    #: the default max rate of solutions sent to each target (Hz); per target overridable
    max_rate_hz: float = _check(_positive, 10.0)
    #: status datagram period (s) for JSON targets with ``status: true``
    status_interval_s: float = _check(_positive, 1.0)
    targets: tuple[OutputConfig, ...] = ()


@dataclass(frozen=True)
class CaptureConfig:
    enabled: bool = True
    directory: str = _check(_non_empty, "/var/lib/navd/captures")
    #: the capture is flushed to the kernel at least this often (s); <= 0.1
    flush_interval_s: float = _check(_between(0.001, 0.1), 0.1)
    #: fsync period (s) against power loss; 0 = never (kill -9 loses nothing flushed)
    fsync_interval_s: float = _check(_non_negative, 1.0)
    #: start a new capture directory after this many MiB ...
    rotate_size_mb: float = _check(_positive, 512.0)
    #: ... or after this many seconds, whichever comes first
    rotate_interval_s: float = _check(_positive, 3600.0)


# --------------------------------------------------------------------------- filter


@dataclass(frozen=True, slots=True)
class FusionConfig:
    """The fusion filter's tuning: the ``filter:`` section but for ``kind`` and
    ``max_dvl_gap_s`` (:class:`FilterConfig`). :class:`navd.fusion.filter.FusionTracker`
    takes it; declared here so the configuration needs neither numpy nor the filter."""

    usbl_sigma_floor_m: float = 1.0
    """USBL fix sigma, constant part ``a`` (m, per horizontal axis)."""
    usbl_sigma_slant_frac: float = 0.005
    """USBL fix sigma, part proportional to the slant range ``b`` (0.005 = 0.5 %)."""
    usbl_sigma_model: Literal["hypot", "linear"] = "hypot"
    """How ``a`` and ``b R`` combine: ``hypot(a, b R)`` (independent errors) or ``a + b R``."""
    usbl_sigma_source: Literal["fix", "model"] = "fix"
    """``fix``: a fix that reports its own uncertainty (error ellipse: $PTSAQ, $PSIMSSB,
    $PSONLLD) is weighed with it, the model as the fallback; ``model``: always the model."""
    usbl_sigma_min_m: float = 0.01
    """No fix is weighed as better than this (m): the telegram's resolution, and what keeps
    a noise configured as 0 (a perfect simulation) well defined."""
    usbl_gate_chi2: float = 13.82
    """Gate on a fix's NIS (2 dof): 13.82 = 99.9 %."""
    usbl_likelihood: Literal["mixture", "huber", "gaussian"] = "mixture"
    """How a fix inside the gate is weighed: ``mixture`` (good with probability 1 - p, else
    an outlier: the 1-4 sigma outliers the gate cannot tell from noise pull by their chance
    of being good), ``huber`` (weight k/d beyond ``usbl_huber_k`` sigma), ``gaussian``."""
    usbl_outlier_prob: float = 0.03
    """Mixture: the prior probability of an outlier."""
    usbl_outlier_sigma_m: float = 50.0
    """Mixture: the spread of an outlier per axis (m)."""
    usbl_huber_k: float = 2.5
    """Huber: fixes beyond this many sigma are down-weighted (weight k/d); 0 = off."""
    init_confirm: bool = True
    """Start on a fix only once a later one agrees with it (given the DVL's motion between
    them): a first fix that is an outlier does not start the filter 20-100 m off."""
    reacquire_after: int = 5
    """Consecutive rejected fixes, mutually consistent, after which the filter re-acquires."""
    reacquire_window_s: float = 120.0
    """Rejected fixes older than this no longer count towards a re-acquisition."""
    depth_sigma_m: float = 0.05
    """Depth gauge sigma (m)."""
    depth_gate_chi2: float = 25.0
    """Gate on a depth NIS (1 dof)."""
    dvl_sigma_mps: float = 0.01
    """DVL velocity white noise per axis (m/s)."""
    dvl_vertical_sigma_mps: float = 0.02
    """The DVL's vertical velocity's further white noise (m/s): its misalignment times the
    speed, heave. What lets a vehicle with no depth gauge follow the surface its GNSS
    fixes prove."""
    dvl_vertical_scale: bool = False
    """Let the depth gauge teach the DVL scale through the vertical velocity (the scale of
    a sound speed error is the same on every axis). Only for a DVL aligned to better than
    ~0.1 deg: a residual misalignment of 0.5 deg pitch puts 0.9 % of the forward speed into
    the vertical, which the scale then absorbs (survey-1000m with that misalignment: filter
    0.52 m RMS off, 0.75 m on; aligned 0.52 / 0.49: ``bench/vertical_scale.py``); set
    ``dvl_vertical_sigma_mps: 0`` with it for a perfectly aligned (simulated) DVL."""
    heading_sigma_deg: float = 0.2
    """AHRS heading white noise (deg); an INS's own heading sigma replaces it."""
    dvl_scale0: float = 1.0
    """Initial DVL scale factor (true / measured speed), e.g. from a previous dive."""
    scale_sigma0: float = 0.01
    """Initial uncertainty of the DVL scale factor (0: calibrated, not estimated)."""
    scale_rw_per_sqrt_s: float = 1e-6
    calibration_baseline_m: float = 20.0
    """The fixes correct the DVL scale and the heading bias only once they span this far
    (m) from the first one: over a shorter baseline the fixes' own noise (or their
    telegram's last digit) is taken for the DVL's error; before, those states are only
    *considered* (their sigma kept, Schmidt). 20 m: the perfect 70 N transit's three
    fixes 12 m apart no longer move them (9.1e-6 of the distance, 1.3e-5 without), and the
    demo's filter gains (0.261 m RMS, 0.274 without; 0.318 at 50 m)."""
    heading_bias0_deg: float = 0.0
    """Initial heading bias (AHRS heading - true heading, deg), e.g. from a calibration."""
    heading_bias_sigma0_deg: float = 3.0
    """Initial uncertainty of the heading bias (deg; 0: aligned, not estimated)."""
    heading_bias_rw_deg_per_sqrt_s: float = 1e-3
    heading_drift_sigma0_deg_per_h: float = 0.5
    """Initial uncertainty of the heading bias's linear drift (deg/h; an AHRS drifts)."""
    heading_drift_rw_deg_per_h_per_sqrt_s: float = 0.0
    """Random walk of that drift rate."""
    coast_accel_mps2: float = 0.02
    """Coasting (no valid DVL): random-walk acceleration of the constant-velocity model."""
    coast_vel_sigma0_mps: float = 0.5
    """Velocity uncertainty when coasting starts without any DVL sample yet."""
    coast_vz_mps: float = 0.05
    """While coasting, the vertical follows the depth gauge's rate, with this white noise."""
    water_track: bool = True
    """Coast on the DVL's water-track velocity plus the current when the bottom track is
    invalid and the DVL gives one (else at constant velocity)."""
    water_sigma_mps: float = 0.01
    """Water-track white noise per axis (m/s)."""
    current_sigma0_mps: float = 0.15
    """Prior of the current (m/s per axis), a state from the start: measured as bottom
    minus water track on every ping with both, corrected by the fixes while coasting."""
    current_rw_mps_per_sqrt_s: float = 0.002
    """Random walk of the current (m/s/sqrt(s))."""
    current_bleed_s: float = 60.0
    """A current measured at the bottom corrects the position integrated on the water track
    before it (the state moves at once: the gates, the smoother and every later step use
    it), but the solutions show that correction bled in with this time constant (s): no
    step at the first bottom-track ping (0: shown at once)."""
    current_gate_chi2: float = 13.82
    """Gate on a ping's bottom-minus-water-track NIS (2 dof)."""
    depth_rate_window_s: float = 2.0
    """Depth samples used for the depth rate that drives the vertical while coasting."""
    depth_reacquire_after: int = 20
    """Consecutive rejected depth samples after which the height is reset on the gauge."""
    dvl_start_gap_s: float = 5.0
    """The DVL's first sample after the fix the filter started on, up to this long after
    it, is dead-reckoned back to that fix on its own velocity (the paper's start; an ADCP
    pinging every 1.3 s: winriver02's first ensemble 2.6 s after its first GGA, 6.9 m at
    2.7 m/s); later than this the wait is coasted instead, the velocity unknown (a DVL
    that starts recording a minute into a glider's dive)."""
    dvl_absent_s: float = 1.0
    """With no DVL sample for this long, the filter coasts on the IMU's time (5 Hz)."""
    dvl_attitude: bool = True
    """No attitude port, or it is stale: use the DVL's own heading, pitch and roll (PD0
    variable leader), with ``dvl_attitude_heading_sigma_deg`` (status: attitude "dvl")."""
    dvl_attitude_heading_sigma_deg: float = 2.0
    """White noise of the DVL's own (magnetic) compass (deg)."""
    dvl_attitude_heading_offset_deg: float = 0.0
    """Added to the DVL's heading: its alignment on the vehicle (deg); the magnetic
    declination is applied besides, by ``dvl_heading_reference``."""
    dvl_attitude_heading_bias_sigma0_deg: float = 8.0
    """Initial uncertainty of the heading bias when the attitude is the DVL's own compass
    (deg): a compass on a vehicle is off by its deviation and mounting, often several deg."""
    dvl_heading_reference: Literal["auto", "magnetic", "true_north"] = "auto"
    """North of the DVL's own heading: ``magnetic`` (its compass: the declination is added),
    ``true_north``, or ``auto``: magnetic unless the DVL says it corrected it itself (a PD0 with a
    non-zero heading bias, EB, or a heading not from its own sensor, EZ)."""
    imu_heading_reference: Literal["true_north", "magnetic"] = "true_north"
    """North of the attitude port's heading: ``true_north`` (a gyro, an INS, an AHRS set up with
    the declination) or ``magnetic`` (an AHRS on its magnetometers: the declination is
    added)."""
    magnetic_declination_deg: float | None = None
    """The declination added to a magnetic heading (deg, east positive); None: the World
    Magnetic Model's (``pygeomag``) at the first fix's position and date."""
    absolute_fixes: Literal["fuse", "start_only"] = "fuse"
    """``fuse``: every absolute fix (USBL, vehicle GNSS) corrects the track; ``start_only``:
    they only start it (and re-acquire it after a run of consistent rejections): dead
    reckoning, each later fix logged with its residual (to judge a DVL against GNSS)."""
    noise_adapt: bool = True
    """Estimate each sensor's measurement noise online from its innovations (a scale on the
    configured variance, bounded by ``noise_scale_min`` / ``noise_scale_max``, logged in
    ``counters()["noise"]``), so the filter fits sensors nobody tuned it for."""
    noise_scale_min: float = 1.0
    """Smallest scale of a sensor's configured sigma the online estimate may reach. 1: it
    only ever finds a sensor noisier than configured (the case that refuses good data and
    makes the filter overconfident); below 1 it may also find one quieter, which
    covariance matching mistakes when the process noise is pessimistic (the innovation's
    excess is then the prediction's, not the sensor's)."""
    noise_scale_max: float = 10.0
    """Largest scale of a sensor's configured sigma the online estimate may reach."""
    vehicle_gnss: bool = True
    """Fuse the vehicle's own GNSS (an ``antenna: vehicle`` NMEA port) as absolute fixes."""
    gnss_uere_m: float = 1.5
    """Without a GST: a vehicle GNSS fix's sigma per axis = HDOP x this (m). 1.5: gpsd's
    differential figure (``H_UERE_WITH_DGPS``: 3.75 m at 95 % horizontally, the radius
    of 2.45 sigma per axis)."""
    gnss_uere_rtk_fixed_m: float = 0.02
    """The same for an RTK fixed solution (GGA quality 4): centimetres (a u-blox F9P's
    datasheet: 0.01 m + 1 ppm CEP), not the differential metre and a half."""
    gnss_uere_rtk_float_m: float = 0.5
    """The same for an RTK float solution (GGA quality 5): decimetres while the ambiguities
    are unresolved."""
    gnss_max_depth_m: float = 0.5
    """A vehicle GNSS fix is ignored while a depth gauge says the vehicle is deeper than
    this (m). Never gated on a depth no gauge measured: a valid fix is itself evidence that
    the antenna is above water (a depth observation, ``wave_sigma_m``)."""
    wave_sigma_m: float = 0.3
    """How far the surface is from still water (m, 1 sigma): the depth a vehicle GNSS fix
    (antenna at the surface) or a surface vehicle observes."""
    gnss_gate_chi2: float = 13.82
    """Gate on a vehicle GNSS fix's NIS (2 dof)."""
    history_s: float = 30.0
    """How far back a late measurement may still be applied (>= the USBL delay)."""
    max_fix_lead_s: float = 1.0
    """A fix stamped more than this after its arrival (its UTC ahead of navd's clock) is
    refused, as is one older than ``history_s``: the clocks disagree."""
    time_of_validity: bool = True
    """False: fixes are applied at their arrival time (for comparison only)."""
    fused_timeout_s: float = 60.0
    """Mode stays ``fused`` this long after the last accepted fix (on the bottom track)."""
    fused_coasting_s: float = 5.0
    """Without bottom track (coasting, or no DVL at all) the mode is ``fused`` only this
    long after the last accepted fix: while the fixes themselves hold the position."""
    record_for_smoother: bool = False
    """Keep every final step for :meth:`FusionTracker.smoothed` (replays; memory grows)."""
    usbl_transducer_lever_m: Vec3 = (0.0, 0.0, 0.0)
    """Ship frame (fwd, stbd, down) position of the USBL array relative to the GNSS
    antenna: for relative ($PTSAX) fixes and the slant range."""
    max_fix_records: int = 2000
    """Bounded log of fix decisions kept when not recording for the smoother."""
    max_time_skew_s: float = 600.0
    """A message whose own time is further than this from its arrival is refused."""
    dvl_max_speed_mps: float = 10.0
    """A DVL velocity above this is refused (no ROV or AUV goes that fast)."""
    depth_min_m: float = -10.0
    depth_max_m: float = 11_500.0
    usbl_max_range_m: float = 15_000.0
    """A vehicle fix further than this from the ship (horizontally) is refused."""

    @staticmethod
    def field_problem(name: str, value: object) -> str | None:
        """What is wrong with ``value`` for field ``name`` (the config validator asks)."""
        if isinstance(value, tuple):
            ok = all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)
            return None if ok else "must be finite numbers"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None
        if not math.isfinite(value):
            return f"must be a finite number, got {value!r}"
        if name in ("heading_bias0_deg", "depth_min_m", "dvl_attitude_heading_offset_deg",
                    "magnetic_declination_deg"):
            return None if -180.0 <= value <= 180.0 else f"must be within ±180, got {value!r}"
        if name == "usbl_outlier_prob" and not value < 1.0:
            return f"must be a probability below 1, got {value!r}"
        if name == "noise_scale_min" and not 0.0 < value <= 1.0:
            return f"must be in (0, 1], got {value!r}"
        if name == "noise_scale_max" and not value >= 1.0:
            return f"must be >= 1, got {value!r}"
        if name in _MAY_BE_ZERO:
            return None if value >= 0 else f"must be >= 0, got {value!r}"
        return None if value > 0 else f"must be > 0, got {value!r}"


_MAY_BE_ZERO = frozenset(
    {
        "usbl_sigma_floor_m",
        "usbl_sigma_slant_frac",
        "usbl_huber_k",
        "usbl_outlier_prob",
        "depth_sigma_m",
        "dvl_sigma_mps",
        "water_sigma_mps",
        "scale_sigma0",
        "heading_bias_sigma0_deg",
        "heading_drift_sigma0_deg_per_h",
        "heading_drift_rw_deg_per_h_per_sqrt_s",
        "current_sigma0_mps",
        "dvl_attitude_heading_sigma_deg",
        "scale_rw_per_sqrt_s",
        "heading_bias_rw_deg_per_sqrt_s",
        "coast_accel_mps2",
        "heading_sigma_deg",
        "current_rw_mps_per_sqrt_s",
        "current_bleed_s",
        "wave_sigma_m",
        "dvl_attitude_heading_bias_sigma0_deg",
        "dvl_vertical_sigma_mps",
        "calibration_baseline_m",
    }
)


@dataclass(frozen=True)
class FilterConfig(FusionConfig):
    """The ``filter:`` section: which tracker, and the fusion filter's tuning (every field
    of :class:`FusionConfig`, documented there and in config/navd.yaml)."""

    kind: Literal["dead_reckoning", "fusion"] = "fusion"
    max_dvl_gap_s: float = _check(_positive, 2.0)

    def fusion_config(self) -> FusionConfig:
        """The tuning alone, as the filter takes it."""
        names = [f.name for f in dataclasses.fields(FusionConfig)]
        return FusionConfig(**{n: getattr(self, n) for n in names})


@dataclass(frozen=True)
class LoggingConfig:
    level: str = _check(_log_level, "info")
    #: JSON lines (true), console renderer (false), or null = JSON unless stdout is a TTY
    json: bool | None = None
    stats_interval_s: float = _check(_positive, 10.0)


@dataclass(frozen=True)
class DaemonConfig:
    #: the one queue from every decoder to the tracker; overflow is counted, never blocks
    queue_size: int = _check(_between(16, 1_000_000), 4096)
    #: the tick of the ports with ``poll: true`` (s)
    poll_interval_s: float = _check(_between(0.005, 1.0), 0.1)


@dataclass(frozen=True)
class Config:
    ports: dict[str, PortConfig] = field(metadata={"check": _non_empty})
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    outputs: OutputsConfig = field(default_factory=OutputsConfig)
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    daemon: DaemonConfig = field(default_factory=DaemonConfig)
    source: str = ""  # the file it came from


# --------------------------------------------------------------------------- validator


class _Validator:
    """Builds typed values from YAML nodes, raising ConfigError at the first problem."""

    def __init__(self, filename: str) -> None:
        self.filename = filename
        self._constructor = yaml.constructor.SafeConstructor()
        #: value node id -> the key node that introduced it (a missing key is reported at
        #: the line of its parent's key, e.g. ``dvl:``, not at the parent's first child)
        self._owner: dict[int, Node] = {}

    def fail(self, node: Node | None, path: str, problem: str) -> typing.NoReturn:
        line = node.start_mark.line + 1 if node is not None else None
        raise ConfigError(self.filename, path, problem, line)

    # -- scalars -------------------------------------------------------------------------

    def _describe(self, node: Node) -> str:
        if isinstance(node, MappingNode):
            return "a mapping"
        if isinstance(node, SequenceNode):
            return "a list"
        assert isinstance(node, ScalarNode)
        value = self._constructor.construct_object(node)
        kind = {
            TAG_NULL: "null",
            TAG_BOOL: "the boolean",
            TAG_INT: "the integer",
            TAG_FLOAT: "the number",
            TAG_STR: "the string",
        }.get(node.tag, node.tag)
        return kind if node.tag == TAG_NULL else f"{kind} {value!r}"

    def _trap(self, node: ScalarNode) -> str:
        """An explanation when YAML 1.1 resolved a plain scalar surprisingly."""
        if node.style is not None:  # quoted: no resolution surprise
            return ""
        raw = node.value
        if node.tag == TAG_BOOL and raw.lower() in ("yes", "no", "on", "off", "y", "n"):
            return f": YAML 1.1 reads an unquoted {raw} as a boolean; quote it"
        if node.tag in (TAG_INT, TAG_FLOAT) and ":" in raw:
            return f": YAML 1.1 reads {raw} as a base-60 (sexagesimal) number; quote it"
        if node.tag == TAG_INT and re.fullmatch(r"[-+]?0[0-7_]+", raw):
            return f": YAML 1.1 reads {raw} as an octal number; drop the leading 0 or quote it"
        return ""

    def scalar(self, node: Node, path: str, tp: Any) -> Any:
        if not isinstance(node, ScalarNode):
            self.fail(node, path, f"expected {self._type_name(tp)}, got {self._describe(node)}")
        raw = node.value
        plain = node.style is None
        if tp is bool:
            if node.tag != TAG_BOOL:
                self.fail(node, path, f"expected true or false, got {self._describe(node)}")
            return self._constructor.construct_object(node)
        if tp is int:
            if node.tag != TAG_INT:
                self.fail(node, path, f"expected an integer, got {self._describe(node)}")
            trap = self._trap(node)
            if trap:
                self.fail(node, path, f"ambiguous integer {raw!r}{trap}")
            return self._constructor.construct_object(node)
        if tp is float:
            if node.tag == TAG_STR and plain and _looks_like_float(raw):
                self.fail(
                    node,
                    path,
                    f"expected a number, got the string {raw!r}: YAML 1.1 needs a dot "
                    f"in the mantissa of an exponent number; write e.g. "
                    f"{_suggest_float(raw)}",
                )
            if node.tag not in (TAG_INT, TAG_FLOAT):
                self.fail(node, path, f"expected a number, got {self._describe(node)}")
            trap = self._trap(node)
            if trap:
                self.fail(node, path, f"ambiguous number {raw!r}{trap}")
            value = float(self._constructor.construct_object(node))
            if not math.isfinite(value):
                self.fail(node, path, f"must be a finite number, got {raw!r}")
            return value
        if tp is str:
            if node.tag != TAG_STR:
                self.fail(
                    node, path, f"expected a string, got {self._describe(node)}{self._trap(node)}"
                )
            return raw
        if typing.get_origin(tp) is Literal:
            allowed = typing.get_args(tp)
            names = ", ".join(str(a) for a in allowed)
            if node.tag != TAG_STR:
                self.fail(
                    node,
                    path,
                    f"expected one of {names} (a string), got {self._describe(node)}"
                    f"{self._trap(node)}",
                )
            if raw not in allowed:
                close = difflib.get_close_matches(raw, [str(a) for a in allowed], n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                self.fail(node, path, f"expected one of {names}, got {raw!r}{hint}")
            return raw
        raise TypeError(f"unsupported config type {tp!r}")  # a schema bug, not user input

    @staticmethod
    def _type_name(tp: Any) -> str:
        if tp is int:
            return "an integer"
        if tp is float:
            return "a number"
        if tp is str:
            return "a string"
        if tp is bool:
            return "true or false"
        if typing.get_origin(tp) is Literal:
            return "one of " + ", ".join(str(a) for a in typing.get_args(tp))
        if dataclasses.is_dataclass(tp) or typing.get_origin(tp) is dict:
            return "a mapping"
        if typing.get_origin(tp) is tuple:
            return "a list"
        return str(tp)

    # -- structure -----------------------------------------------------------------------

    def value(self, node: Node, path: str, tp: Any) -> Any:
        origin = typing.get_origin(tp)
        args = typing.get_args(tp)
        if tp is Any:
            return self._constructor.construct_object(node, deep=True)
        if origin in (typing.Union, types.UnionType):
            non_none = [a for a in args if a is not type(None)]
            if len(non_none) < len(args) and isinstance(node, ScalarNode) and node.tag == TAG_NULL:
                return None
            if len(non_none) == 1:
                return self.value(node, path, non_none[0])
            if all(dataclasses.is_dataclass(a) for a in non_none):
                return self.tagged_union(node, path, non_none)
            raise TypeError(f"unsupported union {tp!r}")
        if dataclasses.is_dataclass(tp):
            return self.dataclass(node, path, typing.cast(type, tp))
        if origin is dict:
            return self.mapping(node, path, args[1])
        if origin is tuple:
            return self.sequence(node, path, args)
        return self.scalar(node, path, tp)

    def _pairs(self, node: Node, path: str) -> list[tuple[str, ScalarNode, Node]]:
        if not isinstance(node, MappingNode):
            self.fail(node, path, f"expected a mapping, got {self._describe(node)}")
        n_merged = 0
        if any(k.tag == "tag:yaml.org,2002:merge" for k, _v in node.value):
            n_own = sum(1 for k, _v in node.value if k.tag != "tag:yaml.org,2002:merge")
            self._constructor.flatten_mapping(node)  # merged pairs first, then our own
            n_merged = len(node.value) - n_own
        out: dict[str, tuple[str, ScalarNode, Node]] = {}
        seen: dict[str, int] = {}
        for i, (key_node, value_node) in enumerate(node.value):
            kpath = f"{path}.{key_node.value}" if path else str(key_node.value)
            if not isinstance(key_node, ScalarNode) or key_node.tag != TAG_STR:
                self.fail(
                    key_node,
                    kpath,
                    f"keys must be strings, got {self._describe(key_node)}"
                    + (self._trap(key_node) if isinstance(key_node, ScalarNode) else ""),
                )
            key = key_node.value
            if i >= n_merged:  # an explicit key may override a merged one, not repeat itself
                if key in seen:
                    self.fail(key_node, kpath, f"duplicate key (first given on line {seen[key]})")
                seen[key] = key_node.start_mark.line + 1
            self._owner[id(value_node)] = key_node
            out[key] = (key, key_node, value_node)
        return list(out.values())

    def mapping(self, node: Node, path: str, value_tp: Any) -> dict[str, Any]:
        return {k: self.value(v, f"{path}.{k}", value_tp) for k, _kn, v in self._pairs(node, path)}

    def sequence(self, node: Node, path: str, args: tuple[Any, ...]) -> tuple[Any, ...]:
        if not isinstance(node, SequenceNode):
            self.fail(node, path, f"expected a list, got {self._describe(node)}")
        items = node.value
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(self.value(n, f"{path}[{i}]", args[0]) for i, n in enumerate(items))
        if len(items) != len(args):
            self.fail(node, path, f"expected a list of {len(args)} values, got {len(items)}")
        return tuple(
            self.value(n, f"{path}[{i}]", t)
            for i, (n, t) in enumerate(zip(items, args, strict=True))
        )

    def tagged_union(self, node: Node, path: str, classes: list[Any]) -> Any:
        """A union of dataclasses told apart by a Literal field (``transport``)."""
        disc = "transport"
        pairs = {k: v for k, _kn, v in self._pairs(node, path)}
        choices = {typing.get_args(typing.get_type_hints(c)[disc])[0]: c for c in classes}
        names = ", ".join(choices)
        if disc not in pairs:
            self.fail(
                self._owner.get(id(node), node),
                f"{path}.{disc}",
                f"missing required key (one of {names})",
            )
        dnode = pairs[disc]
        kind = self.scalar(dnode, f"{path}.{disc}", Literal[tuple(choices)])
        return self.dataclass(node, path, choices[kind])

    def dataclass(self, node: Node, path: str, cls: type) -> Any:
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in ("name", "source")}
        if "name" in hints and cls is not PortConfig:
            fields["name"] = next(f for f in dataclasses.fields(cls) if f.name == "name")
        pairs = self._pairs(node, path)
        kwargs: dict[str, Any] = {}
        for key, key_node, value_node in pairs:
            kpath = f"{path}.{key}" if path else key
            if key not in fields:
                close = difflib.get_close_matches(key, list(fields), n=1)
                hint = f"did you mean {close[0]!r}? " if close else ""
                self.fail(key_node, kpath, f"unknown key; {hint}valid keys: {', '.join(fields)}")
            value = self.value(value_node, kpath, hints[key])
            check = fields[key].metadata.get("check")
            problem = None
            if check is not None and value is not None:
                problem = check(value)
            elif value is not None and hasattr(cls, "field_problem"):
                problem = cls.field_problem(key, value)  # one rule for many fields
            if problem:
                self.fail(value_node, kpath, problem)
            kwargs[key] = value
        for name, f in fields.items():
            if (
                name not in kwargs
                and f.default is dataclasses.MISSING
                and f.default_factory is dataclasses.MISSING
            ):
                self.fail(
                    self._owner.get(id(node), node),
                    f"{path}.{name}" if path else name,
                    "missing required key",
                )
        return cls(**kwargs)

    # -- cross-field checks ----------------------------------------------------------------

    def port(self, name: str, port: PortConfig, node: Node, path: str) -> PortConfig:
        """Check the driver options against the decoder's constructor; name the port."""
        pairs = {k: (kn, v) for k, kn, v in self._pairs(node, path)}
        opts_node = pairs.get("options", (None, None))[1]
        opt_pairs = (
            {k: (kn, v) for k, kn, v in self._pairs(opts_node, f"{path}.options")}
            if opts_node
            else {}
        )
        try:
            cls, params, var_kw, hints = driver_parameters(port.driver)
        except ImportError as exc:
            self.fail(
                pairs["driver"][1],
                f"{path}.driver",
                f"driver {port.driver!r} cannot be loaded: {exc}",
            )
        options = dict(port.options)
        for key, (kn, vn) in opt_pairs.items():
            kpath = f"{path}.options.{key}"
            if key == "latency_s":
                self.fail(kn, kpath, f"set the latency as {path}.latency_s, not as a driver option")
            if key not in params and not var_kw:
                valid = ", ".join(p for p in params if p != "latency_s") or "(none)"
                self.fail(
                    kn, kpath, f"unknown option for driver {port.driver!r}; valid options: {valid}"
                )
            tp = hints.get(key)
            if tp is not None:
                with contextlib.suppress(TypeError):  # a type not modelled: pass through
                    options[key] = self.value(vn, kpath, tp)
        try:
            cls(**{**options, "latency_s": port.latency_s})
        except (TypeError, ValueError) as exc:
            self.fail(
                opts_node or node,
                f"{path}.options",
                f"driver {port.driver!r} rejects the options: {exc}",
            )
        return dataclasses.replace(port, name=name, options=options)


def driver_parameters(
    driver: str,
) -> tuple[type, dict[str, inspect.Parameter], bool, dict[str, Any]]:
    """The decoder class of ``driver``, its keyword parameters (the driver's options),
    whether it takes ``**kwargs``, and their type hints (empty when not evaluable)."""
    cls = drivers.decoder_class(driver)
    sig = inspect.signature(cls.__init__)
    params = {p: v for p, v in sig.parameters.items() if p != "self"}
    var_kw = any(v.kind is inspect.Parameter.VAR_KEYWORD for v in params.values())
    try:
        hints = typing.get_type_hints(cls.__init__)
    except Exception:  # an annotation we cannot evaluate: check names only
        hints = {}
    return cls, params, var_kw, hints


def check_driver_options(driver: str, options: dict[str, Any]) -> None:
    """Raise ValueError with one clear message when ``options`` (``latency_s`` included)
    are not what ``driver``'s decoder takes: an unknown name (listing the valid ones) or a
    value it rejects. The command-line twin of the config's option check."""
    cls, params, var_kw, _hints = driver_parameters(driver)
    for key in options:
        if key not in params and not var_kw:
            valid = ", ".join(params) or "(none)"
            raise ValueError(
                f"unknown option {key!r} for driver {driver!r}; valid options: {valid}"
            )
    try:
        cls(**options)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"driver {driver!r} rejects the options: {exc}") from None


def parse_option_values(pairs: Iterable[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings -> options, each value read as a YAML scalar as a config file
    would (``latency_s=0.2``, ``clock=rx``); ValueError for a pair without ``=``."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"option {pair!r} is not of the form KEY=VALUE")
        try:
            out[key.strip()] = yaml.safe_load(value) if value.strip() else ""
        except yaml.YAMLError:
            out[key.strip()] = value
    return out


_FLOAT_RE = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def _looks_like_float(raw: str) -> bool:
    return bool(_FLOAT_RE.fullmatch(raw))


def _suggest_float(raw: str) -> str:
    mantissa, _, exp = raw.lower().partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    return f"{mantissa}e{exp}"


def parse_config(text: str, filename: str = "<config>") -> Config:
    """Validate YAML text into a :class:`Config` (raises ConfigError)."""
    v = _Validator(filename)
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        raise ConfigError(filename, "", f"not valid YAML: {exc.problem or exc}", line) from None
    except yaml.YAMLError as exc:
        raise ConfigError(filename, "", f"not valid YAML: {exc}") from None
    if root is None:
        raise ConfigError(filename, "", "the file is empty", None)
    cfg: Config = v.dataclass(root, "", Config)
    # per-port checks that need the driver, with the nodes for line numbers
    top = {k: val for k, _kn, val in v._pairs(root, "")}
    ports_node = top["ports"]
    port_nodes = {k: val for k, _kn, val in v._pairs(ports_node, "ports")}
    ports = {
        name: v.port(name, p, port_nodes[name], f"ports.{name}") for name, p in cfg.ports.items()
    }
    # output targets: default names, unique names
    targets: list[OutputConfig] = []
    seen: dict[str, int] = {}
    out_node = top.get("outputs")
    tnodes: list[Node] = []
    if out_node is not None:
        onodes = {k: val for k, _kn, val in v._pairs(out_node, "outputs")}
        if "targets" in onodes and isinstance(onodes["targets"], SequenceNode):
            tnodes = list(onodes["targets"].value)
    for i, t in enumerate(cfg.outputs.targets):
        name = t.name or f"{t.format}-{t.transport}-{i}"
        if name in seen:
            v.fail(
                tnodes[i] if i < len(tnodes) else None,
                f"outputs.targets[{i}].name",
                f"duplicate output name {name!r} (also outputs.targets[{seen[name]}])",
            )
        seen[name] = i
        targets.append(dataclasses.replace(t, name=name))
    _check_shared_resources(v, ports, port_nodes, targets, tnodes)
    _check_target_sentences(v, targets, tnodes)
    return dataclasses.replace(
        cfg,
        ports=ports,
        outputs=dataclasses.replace(cfg.outputs, targets=tuple(targets)),
        source=filename,
    )


_ANY_ADDRESS = ("", "0.0.0.0", "::", "*")


def _device(url: str) -> str:
    """What a port or serial output opens, normalised: a local path through its symlinks
    (``/dev/serial/by-id/...`` -> ``/dev/ttyUSB0``), any other URL as written."""
    if "://" in url:
        return url.rstrip("/")
    try:
        return str(Path(url).resolve())
    except (OSError, RuntimeError):
        return url


def _check_shared_resources(
    v: _Validator,
    ports: dict[str, PortConfig],
    port_nodes: dict[str, Node],
    targets: list[OutputConfig],
    tnodes: list[Node],
) -> None:
    """Two things that cannot share one resource: two enabled ports (or a port and a serial
    output) on one device, two TCP servers on one port (overlapping bind addresses), two
    UDP outputs to one destination (their streams would mix)."""

    def key_node(node: Node | None, key: str) -> Node | None:
        if node is None:
            return None
        for k, _kn, vn in v._pairs(node, ""):
            if k == key:
                return vn
        return node

    devices: dict[str, str] = {}
    for name, p in ports.items():
        if not p.enabled:
            continue
        dev = _device(p.url)
        if dev in devices:
            where = f" ({dev})" if dev != p.url else ""
            v.fail(key_node(port_nodes.get(name), "url"), f"ports.{name}.url",
                   f"{p.url}{where} is also the device of {devices[dev]}: one device cannot "
                   "be read by two ports")
        devices[dev] = f"ports.{name}"
    listening: list[tuple[str, int, int]] = []
    sending: dict[tuple[str, int], int] = {}
    for i, t in enumerate(targets):
        node = tnodes[i] if i < len(tnodes) else None
        path = f"outputs.targets[{i}]"
        if isinstance(t, SerialOutputConfig | MavlinkOutputConfig) and (
            isinstance(t, SerialOutputConfig) or "://" not in t.url
        ):
            dev = _device(t.url)
            if dev in devices:
                v.fail(key_node(node, "url"), f"{path}.url",
                       f"{t.url} is also the device of {devices[dev]}: one device cannot be "
                       "used twice")
            devices[dev] = path
        elif isinstance(t, TcpServerOutputConfig):
            for bind, port, j in listening:
                overlap = bind == t.bind or bind in _ANY_ADDRESS or t.bind in _ANY_ADDRESS
                if port == t.port and port != 0 and overlap:
                    v.fail(key_node(node, "port"), f"{path}.port",
                           f"TCP port {t.port} is also the port of outputs.targets[{j}] "
                           f"({targets[j].name}): two servers cannot listen on one port")
            listening.append((t.bind, t.port, i))
        elif isinstance(t, UdpOutputConfig):
            dest = (t.host, t.port)
            if dest in sending:
                j = sending[dest]
                v.fail(key_node(node, "port"), f"{path}.port",
                       f"{t.host}:{t.port} is also the destination of outputs.targets[{j}] "
                       f"({targets[j].name}): two streams into one port mix; give each its "
                       "own port")
            sending[dest] = i


def _check_target_sentences(v: _Validator, targets: list[OutputConfig], tnodes: list[Node]) -> None:
    """An NMEA target sending the AIS report (VDM) needs its MMSI, and pyais (the ``ais``
    extra): said before the work starts, with how to get it."""
    from navd.bundled import missing_module

    for i, t in enumerate(targets):
        if isinstance(t, MavlinkOutputConfig) or t.format != "nmea" or "VDM" not in t.sentences:
            continue
        node = tnodes[i] if i < len(tnodes) else None
        pairs = {k: val for k, _kn, val in v._pairs(node, "")} if node is not None else {}
        path = f"outputs.targets[{i}]"
        if t.target.mmsi is None:
            v.fail(pairs.get("target", node), f"{path}.target.mmsi",
                   "the AIS report (sentences: VDM) needs the vehicle's MMSI")
        missing = missing_module("pyais", "VDM (the AIS report)")
        if missing:
            v.fail(pairs.get("sentences", node), f"{path}.sentences", missing)


def load_config(path: str | Path) -> Config:
    """Read and validate a configuration file (raises ConfigError)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(str(p), "", f"cannot read: {exc}") from None
    return parse_config(text, str(p))


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``navd check-config FILE``."""
    parser.add_argument("file", help="configuration file to validate")


def main(args: argparse.Namespace) -> int:
    try:
        load_config(args.file)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    print("ok")
    return 0
