"""Water Linked DVL A50 / A125: the serial protocol (``wr?`` lines with a CRC-8) and the
TCP JSON protocol (port 16171): streaming decoders and byte-exact encoders.

Layouts from Water Linked's "DVL protocol" page (waterlinked/waterlinked.github.io
``docs/dvl/dvl-protocol.md``, protocol version **2.3.x**; docs/protocols.md, Water Linked):

- **Serial** (115200 8N1): ``w`` + direction ``r`` + command letter + ``,``-separated
  fields + ``*`` + CRC-8 (polynomial 0x07, init 0, no reflection, no xor-out; check value
  0xF4 of ``123456789``) of every byte before the ``*``, as 2 lower-case hex digits; ends
  with LF, CR LF or CR. Reports (:data:`SERIAL_RECORDS`): ``wrz`` velocity, ``wru``
  transducer, ``wrp`` dead reckoning, the deprecated ``wrx`` velocity and ``wrt``
  transducer distances; replies ``wrv wrw wrc wra wrn wr? wr!`` are counted
  (``wl.reply:<letter>``) and skipped. Every example line on the page has a valid CRC; the
  encoder reproduces each of them byte for byte (``fixtures/waterlinked``).
- **TCP JSON**: one JSON object per line; ``"type": "velocity"`` (the velocity-and-
  transducer report), ``"position_local"`` (dead reckoning), ``"response"`` (counted). A
  port reads it through pyserial's ``socket://dvl-host:16171`` URL: for navd's sources it
  is just another byte stream. The page shows the object indented; the DVL sends one line;
  the encoder writes the compact form (no spaces), numbers in Python's shortest
  round-trip form, which is exactly how the page prints them (``2.4471841442164077e-08``).

Frames and signs. The velocity is the DVL's own motion over the bottom (not negated), in
Water Linked's "vehicle frame": x forward, y right, z down, i.e. the DVL's body frame
(LED forward, transducers down) rotated by the ``mounting_rotation_offset`` configured in
the DVL. That is RDI's *ship* frame with other axes (the DVL has applied its own yaw
alignment), so ``vel_frame = "ship"`` and ``vel_mps = (vy, vx, -vz)`` (starboard, forward,
up); navd's tracker maps it back to (forward, starboard, down) and applies only the
residual mounting rotation. ``reported_mps`` keeps ``(vx, vy, vz, None)`` as on the wire.

Validity and sigma. ``valid`` ``n`` / ``velocity_valid`` false -> ``vel_mps``,
``altitude_m`` and ``sigma_mps`` None. ``sigma_mps`` = ``fom``: Water Linked computes the
figure of merit from the covariance (page: "The figure of merit is calculated from
this"); on the page's JSON example it is the square root of the covariance's largest
eigenvalue (1.6016e-4 m/s both ways, checked in tests/test_waterlinked.py), i.e. the
1-sigma along the worst direction, which bounds every axis's 1-sigma. ``altitude_m`` is
the DVL's own (vertical) altitude; per-transducer distances are along each beam ("not
the vertical distance"), so they are kept in :attr:`WaterLinkedDecoder.transducers`, not
in ``range_m``.

Time of validity, option ``clock``:

- ``"rx"`` (default): ``t_valid = t_rx - latency_s - (tot - tov)``: the report carries
  the DVL's own delay from the centre of the ping (``time_of_validity``) to the report's
  transmission (``time_of_transmission``), both on the DVL's clock, so no clock
  synchronisation is needed. A difference outside 0..10 s falls back to ``t_rx -
  latency_s`` (counted ``wl.tov_tot_invalid``). ``wrx`` has no times: ``t_rx -
  latency_s``.
- ``"sensor"``: ``t_valid = time_of_validity`` (UNIX µs), when the DVL's clock is UTC
  (NTP on its Ethernet port).

Attitude (``wrp`` / ``position_local``) -> :class:`DvlEnsemble` roll, pitch (degrees,
about the DVL's x / y axes) and heading. The A50 has no compass: its yaw is relative to the
orientation at the start of the dead-reckoning run (the page: "with respect to a frame
defined by the axes of the DVL's body frame ... at the start of the dead reckoning run"),
not true north. So ``heading_deg`` is None unless the navigator gives
``heading_offset_deg`` (the true heading of the DVL's x axis when dead reckoning was
reset): ``heading = yaw + heading_offset_deg``. A report with status != 0 gives no
attitude (counted ``wl.attitude_status``). ``t_valid = t_rx - latency_s`` (the page's
``time_stamp`` example, 49056.809, is not a UNIX time; it is kept in ``rtc_unix`` as sent).
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from drivers.base import Decoder, fast_new
from drivers.messages import DvlEnsemble, DvlVelocity, Message

__all__ = [
    "CLOCKS",
    "JSON_POSITION_KEYS",
    "JSON_VELOCITY_KEYS",
    "SERIAL_RECORDS",
    "PositionReport",
    "Transducer",
    "VelocityReport",
    "WaterLinkedDecoder",
    "WaterLinkedJsonDecoder",
    "Wrp",
    "Wrt",
    "Wru",
    "Wrx",
    "Wrz",
    "crc8",
    "encode",
    "encode_json",
    "encode_line",
    "parse_json",
    "parse_line",
    "position_from_message",
    "velocity_from_message",
]

# --------------------------------------------------------------------------- CRC-8


def _crc8_table() -> bytes:
    out = bytearray(256)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ 0x07) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        out[i] = c
    return bytes(out)


_CRC8 = _crc8_table()
#: two bytes at a time: ``_CRC8_16[c << 8 ^ (b0 << 8 | b1)] = T[T[c ^ b0] ^ b1]``
_CRC8_16 = bytes(_CRC8[_CRC8[i >> 8] ^ (i & 0xFF)] for i in range(65536))
_U16BE: dict[int, struct.Struct] = {}


def crc8(data: bytes | bytearray) -> int:
    """CRC-8 (poly 0x07, init 0, no reflection, xor-out 0) of ``data``, two bytes a step."""
    n = len(data) >> 1
    st = _U16BE.get(n)
    if st is None:
        st = _U16BE.setdefault(n, struct.Struct(f">{n}H"))
    c = 0
    t = _CRC8_16
    for w in st.unpack_from(data):
        c = t[c << 8 ^ w]
    if len(data) & 1:
        c = _CRC8[c ^ data[-1]]
    return c


# --------------------------------------------------------------------------- records

#: characters no report field holds; float() and int() would accept them (``1_000``, `` 1``)
_LAX = re.compile(r"[_\s]")


def _num(s: str) -> float:
    """A decimal number field (finite; the line was checked for ``_`` and white space)."""
    v = float(s)
    if v - v != 0.0:  # NaN or infinite
        raise ValueError(f"not a finite number: {s[:20]!r}")
    return v


def _int(s: str) -> int:
    """An integer field of at most 19 digits (64-bit)."""
    if len(s) > 20:
        raise ValueError(f"integer too long: {s[:20]!r}")
    return int(s)


def _yn(s: str) -> bool:
    if s == "y":
        return True
    if s == "n":
        return False
    raise ValueError(f"not y/n: {s[:5]!r}")


def _cov9(s: str) -> tuple[float, ...]:
    parts = s.split(";")
    if len(parts) != 9:
        raise ValueError(f"covariance has {len(parts)} entries, need 9")
    return tuple(_num(p) for p in parts)


def _f(fmt: str) -> Callable[[Any], str]:
    return fmt.format


def _fmt_yn(v: bool) -> str:
    return "y" if v else "n"


def _fmt_g(v: float) -> str:
    """C's ``%g`` (the page's covariance entries: ``1e-07``, ``0``, ``1.4``, ``1e+09``)."""
    return f"{v:g}"


def _fmt_cov(c: Sequence[float]) -> str:
    return ";".join(_fmt_g(v) for v in c)


#: one field of a serial record: (attribute, parser, formatter). The formats are those of
#: the page's example lines; the parsers accept any decimal number.
SerialField = tuple[str, Callable[[str], Any], Callable[[Any], str]]


@dataclass(frozen=True, slots=True)
class Wrz:
    """``wrz``: velocity report (velocities m/s in the vehicle frame, x fwd, y right, z
    down; ``covariance`` 9 entries row-major, (m/s)^2; times UNIX µs on the DVL's clock;
    ``time_ms`` since the last report; ``status`` 0 normal, 1 e.g. high temperature)."""

    vx_mps: float
    vy_mps: float
    vz_mps: float
    valid: bool
    altitude_m: float
    fom_mps: float
    covariance: tuple[float, ...]
    time_of_validity_us: int
    time_of_transmission_us: int
    time_ms: float
    status: int


@dataclass(frozen=True, slots=True)
class Wrx:
    """``wrx`` (deprecated): velocity report without covariance or times."""

    time_ms: float
    vx_mps: float
    vy_mps: float
    vz_mps: float
    fom_mps: float
    altitude_m: float
    valid: bool
    status: int


@dataclass(frozen=True, slots=True)
class Wrp:
    """``wrp``: dead-reckoning report (position m and attitude deg in the frame of the DVL
    at the start of the dead-reckoning run; ``status`` 0 = no errors)."""

    time_stamp: float
    x_m: float
    y_m: float
    z_m: float
    pos_std_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    status: int


@dataclass(frozen=True, slots=True)
class Wru:
    """``wru``: one transducer (``id`` 0..3; velocity along its beam m/s; distance along
    the beam m, -1 when none; RSSI and noise spectral density dBm)."""

    id: int
    velocity_mps: float
    distance_m: float
    rssi_dbm: float
    nsd_dbm: float


@dataclass(frozen=True, slots=True)
class Wrt:
    """``wrt`` (deprecated): the four transducers' distances along their beams (m; -1 none)."""

    dist_m: tuple[float, float, float, float]


def _wrt_parse(fields_: list[str]) -> Wrt:
    if len(fields_) != 4:
        raise ValueError(f"wrt has {len(fields_)} fields, need 4")
    d = [_num(s) for s in fields_]
    return Wrt((d[0], d[1], d[2], d[3]))


_F3, _F2, _F1, _F0 = _f("{:.3f}"), _f("{:.2f}"), _f("{:.1f}"), _f("{:.0f}")

#: command letter -> (record class, field table); formats as on the page's examples
SERIAL_RECORDS: dict[str, tuple[type, tuple[SerialField, ...]]] = {
    "z": (Wrz, (
        ("vx_mps", _num, _F3), ("vy_mps", _num, _F3), ("vz_mps", _num, _F3),
        ("valid", _yn, _fmt_yn), ("altitude_m", _num, _F2), ("fom_mps", _num, _F3),
        ("covariance", _cov9, _fmt_cov), ("time_of_validity_us", _int, str),
        ("time_of_transmission_us", _int, str), ("time_ms", _num, _F2), ("status", _int, str),
    )),
    "x": (Wrx, (
        ("time_ms", _num, _F2), ("vx_mps", _num, _F3), ("vy_mps", _num, _F3),
        ("vz_mps", _num, _F3), ("fom_mps", _num, _F3), ("altitude_m", _num, _F2),
        ("valid", _yn, _fmt_yn), ("status", _int, str),
    )),
    "p": (Wrp, (
        ("time_stamp", _num, _F3), ("x_m", _num, _F2), ("y_m", _num, _F2), ("z_m", _num, _F2),
        ("pos_std_m", _num, _F1), ("roll_deg", _num, _F1), ("pitch_deg", _num, _F1),
        ("yaw_deg", _num, _F1), ("status", _int, str),
    )),
    "u": (Wru, (
        ("id", _int, str), ("velocity_mps", _num, _F3), ("distance_m", _num, _F2),
        ("rssi_dbm", _num, _F0), ("nsd_dbm", _num, _F0),
    )),
}  # fmt: skip
#: command letter -> (constructor, the field converters), from SERIAL_RECORDS
_PARSERS: dict[str, tuple[Callable[..., Any], tuple[Callable[[str], Any], ...]]] = {
    k: (fast_new(cls), tuple(conv for _n, conv, _f in table))
    for k, (cls, table) in SERIAL_RECORDS.items()
}
#: reply letters (responses to commands): counted, no message
REPLIES = frozenset("vwcan?!")
SerialRecord = Wrz | Wrx | Wrp | Wru | Wrt


def parse_line(body: str) -> SerialRecord | None:
    """A checked line without ``*hh`` (``wrz,...``) -> its record; None for a reply.
    Raises ValueError on a bad field or an unknown command."""
    cmd = body[2:3]
    rest = body[4:] if len(body) > 3 else ""
    if body[3:4] not in ("", ","):
        raise ValueError(f"bad record {body[:6]!r}")
    if cmd in REPLIES:
        return None
    if _LAX.search(rest):
        raise ValueError("a field holds '_' or white space")
    parts = rest.split(",") if rest else []
    if cmd == "t":
        return _wrt_parse(parts)
    entry = SERIAL_RECORDS.get(cmd)
    if entry is None:
        raise KeyError(cmd)
    cls, convs = _PARSERS[cmd]
    if len(parts) != len(convs):
        raise ValueError(f"wr{cmd} has {len(parts)} fields, need {len(convs)}")
    rec: SerialRecord = cls(*[conv(p) for conv, p in zip(convs, parts)])  # noqa: B905
    return rec


def encode_line(rec: SerialRecord, eol: bytes = b"\r\n") -> bytes:
    """A serial record -> ``wr<cmd>,...*hh`` + ``eol``, in the page's number formats."""
    if isinstance(rec, Wrt):
        body = "wrt," + ",".join(_F2(v) for v in rec.dist_m)
    else:
        cmd = next(k for k, (cls, _t) in SERIAL_RECORDS.items() if isinstance(rec, cls))
        table = SERIAL_RECORDS[cmd][1]
        body = f"wr{cmd}," + ",".join(fm(getattr(rec, n)) for n, _c, fm in table)
    raw = body.encode("ascii")
    if b"nan" in raw or b"inf" in raw:
        raise ValueError(f"not encodable: {body!r}")
    return raw + b"*%02x" % crc8(raw) + eol


# --------------------------------------------------------------------------- JSON records


@dataclass(frozen=True, slots=True)
class Transducer:
    """One transducer of a JSON velocity report."""

    id: int
    velocity_mps: float
    distance_m: float
    rssi_dbm: float
    nsd_dbm: float
    beam_valid: bool


@dataclass(frozen=True, slots=True)
class VelocityReport:
    """A JSON ``"type": "velocity"`` report (``covariance`` 3x3 rows, (m/s)^2)."""

    time_ms: float
    vx_mps: float
    vy_mps: float
    vz_mps: float
    fom_mps: float
    covariance: tuple[tuple[float, float, float], ...]
    altitude_m: float
    transducers: tuple[Transducer, ...]
    velocity_valid: bool
    status: int
    format: str
    type: str
    time_of_validity_us: int
    time_of_transmission_us: int


@dataclass(frozen=True, slots=True)
class PositionReport:
    """A JSON ``"type": "position_local"`` (dead-reckoning) report."""

    ts: float
    x_m: float
    y_m: float
    z_m: float
    std_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    type: str
    status: int
    format: str


#: JSON key -> attribute, in the page's key order (the encoder writes this order)
JSON_VELOCITY_KEYS: tuple[tuple[str, str], ...] = (
    ("time", "time_ms"), ("vx", "vx_mps"), ("vy", "vy_mps"), ("vz", "vz_mps"),
    ("fom", "fom_mps"), ("covariance", "covariance"), ("altitude", "altitude_m"),
    ("transducers", "transducers"), ("velocity_valid", "velocity_valid"),
    ("status", "status"), ("format", "format"), ("type", "type"),
    ("time_of_validity", "time_of_validity_us"),
    ("time_of_transmission", "time_of_transmission_us"),
)  # fmt: skip
JSON_TRANSDUCER_KEYS: tuple[tuple[str, str], ...] = (
    ("id", "id"), ("velocity", "velocity_mps"), ("distance", "distance_m"),
    ("rssi", "rssi_dbm"), ("nsd", "nsd_dbm"), ("beam_valid", "beam_valid"),
)  # fmt: skip
JSON_POSITION_KEYS: tuple[tuple[str, str], ...] = (
    ("ts", "ts"), ("x", "x_m"), ("y", "y_m"), ("z", "z_m"), ("std", "std_m"),
    ("roll", "roll_deg"), ("pitch", "pitch_deg"), ("yaw", "yaw_deg"), ("type", "type"),
    ("status", "status"), ("format", "format"),
)  # fmt: skip


def _jnum(v: Any) -> float:
    t = type(v)
    if t is float:
        if v - v == 0.0:  # not NaN, not infinite
            return v
    elif t is int and -(2**63) <= v < 2**63:
        return float(v)
    raise ValueError(f"not a finite number: {str(v)[:20]!r}")


def _jint(v: Any) -> int:
    if type(v) is not int or not -(2**63) <= v < 2**63:
        raise ValueError(f"not a 64-bit integer: {str(v)[:20]!r}")
    return v


def _jbool(v: Any) -> bool:
    if type(v) is not bool:
        raise ValueError(f"not a boolean: {str(v)[:20]!r}")
    return v


def _jstr(v: Any) -> str:
    if type(v) is not str:
        raise ValueError(f"not a string: {str(v)[:20]!r}")
    return v


def _jcov9(v: Any) -> tuple[float, ...]:
    """A JSON 3x3 covariance (3 rows of 3 numbers) -> its 9 entries, row-major."""
    if type(v) is not list or len(v) != 3:
        raise ValueError("covariance is not 3 rows")
    r0, r1, r2 = v
    if type(r0) is not list or type(r1) is not list or type(r2) is not list or not (
            len(r0) == len(r1) == len(r2) == 3):  # fmt: skip
        raise ValueError("covariance row is not 3 numbers")
    return (_jnum(r0[0]), _jnum(r0[1]), _jnum(r0[2]), _jnum(r1[0]), _jnum(r1[1]),
            _jnum(r1[2]), _jnum(r2[0]), _jnum(r2[1]), _jnum(r2[2]))  # fmt: skip


def _jcov(v: Any) -> tuple[tuple[float, float, float], ...]:
    c = _jcov9(v)
    return ((c[0], c[1], c[2]), (c[3], c[4], c[5]), (c[6], c[7], c[8]))


_TRANSDUCER_CONV: tuple[Callable[[Any], Any], ...] = (_jint, _jnum, _jnum, _jnum, _jnum, _jbool)


def _jtransducers(v: Any) -> tuple[Transducer, ...]:
    if type(v) is not list or len(v) > 16:
        raise ValueError("transducers is not a list")
    out = []
    for d in v:
        if type(d) is not dict:
            raise ValueError("a transducer is not an object")
        out.append(Transducer(*(conv(d[k]) for (k, _a), conv in
                                zip(JSON_TRANSDUCER_KEYS, _TRANSDUCER_CONV, strict=True))))
    return tuple(out)


_VELOCITY_CONV: tuple[Callable[[Any], Any], ...] = (
    _jnum, _jnum, _jnum, _jnum, _jnum, _jcov, _jnum, _jtransducers, _jbool, _jint, _jstr, _jstr,
    _jint, _jint,
)  # fmt: skip
_POSITION_CONV: tuple[Callable[[Any], Any], ...] = (
    _jnum, _jnum, _jnum, _jnum, _jnum, _jnum, _jnum, _jnum, _jstr, _jint, _jstr,
)  # fmt: skip
_new_vreport = fast_new(VelocityReport)
_new_preport = fast_new(PositionReport)


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not JSON")


#: one decoder, made once (``json.loads(..., parse_constant=...)`` builds one per call)
_JSON = json.JSONDecoder(parse_constant=_reject_constant)


def _json_doc(line: bytes | str) -> Any:
    """One JSON value filling ``line`` (surrounding white space allowed)."""
    text = line.decode("utf-8") if isinstance(line, bytes) else line
    return _JSON.decode(text)


def parse_json(line: bytes | str) -> VelocityReport | PositionReport | str:
    """One JSON line -> its report, or the ``type`` string of another object (e.g.
    ``"response"``). Raises ValueError (bad JSON, a missing key: KeyError) on bad input;
    NaN / Infinity literals are refused."""
    doc = _json_doc(line)
    if type(doc) is not dict:
        raise ValueError("not a JSON object")
    kind = doc.get("type")
    if kind == "velocity":
        return _new_vreport(*(conv(doc[k]) for (k, _a), conv in
                              zip(JSON_VELOCITY_KEYS, _VELOCITY_CONV, strict=True)))
    if kind == "position_local":
        return _new_preport(*(conv(doc[k]) for (k, _a), conv in
                              zip(JSON_POSITION_KEYS, _POSITION_CONV, strict=True)))
    return str(kind)[:40]


def encode_json(rec: VelocityReport | PositionReport, eol: bytes = b"\n") -> bytes:
    """A report -> one compact JSON line, keys in the page's order."""
    if isinstance(rec, VelocityReport):
        doc: dict[str, Any] = {}
        for k, a in JSON_VELOCITY_KEYS:
            v = getattr(rec, a)
            if a == "transducers":
                v = [{tk: getattr(t, ta) for tk, ta in JSON_TRANSDUCER_KEYS} for t in v]
            elif a == "covariance":
                v = [list(r) for r in v]
            doc[k] = v
    else:
        doc = {k: getattr(rec, a) for k, a in JSON_POSITION_KEYS}
    try:
        text = json.dumps(doc, separators=(",", ":"), allow_nan=False)
    except ValueError as exc:
        raise ValueError(f"not encodable: {exc}") from None
    return text.encode("ascii") + eol


# --------------------------------------------------------------------------- sigma

#: the resolution of the serial reports' FOM (3 decimals, as on the page): a printed FOM
#: below it says only "less than half of it"
SERIAL_FOM_RESOLUTION_MPS = 0.001


#: the largest velocity variance believed ((m/s)^2, i.e. a 1-sigma of 1000 m/s)
MAX_VARIANCE_M2PS2 = 1e6


def sigma_from_covariance(c: Sequence[float]) -> float | None:
    """The square root of the largest eigenvalue of a symmetric positive semi-definite 3x3
    covariance (9 entries, row-major): the velocity's 1-sigma along its worst direction,
    which bounds every axis's 1-sigma. None when ``c`` is not such a matrix (asymmetric,
    negative variances, not finite, entries beyond :data:`MAX_VARIANCE_M2PS2`)."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = c
    big = max(map(abs, c))
    if not big <= MAX_VARIANCE_M2PS2:  # NaN, inf, or absurd (the algebra would overflow)
        return None
    tol = 1e-9 * big
    if abs(a01 - a10) > tol or abs(a02 - a20) > tol or abs(a12 - a21) > tol:
        return None
    if min(a00, a11, a22) < 0.0:
        return None
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    if p1 == 0.0:
        lam = max(a00, a11, a22)
    else:  # closed form for a symmetric 3x3 (trigonometric solution of the cubic)
        q = (a00 + a11 + a22) / 3.0
        d0, d1, d2 = a00 - q, a11 - q, a22 - q
        p = math.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * p1) / 6.0)
        b00, b11, b22 = (a00 - q) / p, (a11 - q) / p, (a22 - q) / p
        b01, b02, b12 = a01 / p, a02 / p, a12 / p
        det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (
            b01 * b12 - b11 * b02)
        r = min(1.0, max(-1.0, det / 2.0))
        lam = q + 2.0 * p * math.cos(math.acos(r) / 3.0)
    if not lam >= 0.0 or not math.isfinite(lam):
        return None
    return math.sqrt(lam)


# --------------------------------------------------------------------------- messages

CLOCKS = ("rx", "sensor")
#: the largest believable delay (s) from the centre of the ping to the report's transmission
MAX_TRANSMIT_DELAY_S = 10.0
_new_velocity = fast_new(DvlVelocity)
_new_ensemble = fast_new(DvlEnsemble)


class _WaterLinked(Decoder):
    """Options and report -> message conversion shared by the serial and JSON decoders."""

    def __init__(
        self,
        clock: str = "rx",
        heading_offset_deg: float | None = None,
        latency_s: float = 0.0,
    ) -> None:
        super().__init__(latency_s=latency_s)
        if clock not in CLOCKS:
            raise ValueError(f"clock must be one of {', '.join(CLOCKS)}, got {clock!r}")
        if heading_offset_deg is not None and not math.isfinite(heading_offset_deg):
            raise ValueError(f"heading_offset_deg must be finite, got {heading_offset_deg!r}")
        self.clock = clock
        self.heading_offset_deg = None if heading_offset_deg is None else float(
            heading_offset_deg)
        self._init_state()

    def _init_state(self) -> None:
        """The decoder's own state (transducer reports), set up by each decoder."""

    def _t_valid(self, t_rx: float, tov_us: int | None, tot_us: int | None) -> float:
        if tov_us is None or tot_us is None:
            return t_rx - self.latency_s
        if self.clock == "sensor":
            return tov_us / 1e6
        delay = (tot_us - tov_us) / 1e6
        if 0.0 <= delay <= MAX_TRANSMIT_DELAY_S:
            return t_rx - self.latency_s - delay
        self.stats.count("wl.tov_tot_invalid")
        return t_rx - self.latency_s

    def _velocity(
        self, t_rx: float, t_valid: float, vx: float, vy: float, vz: float, valid: bool,
        altitude: float, sigma: float | None, status: int,
    ) -> DvlVelocity:
        if status != 0:
            self.stats.count("wl.status")
        vel = (vy, vx, -vz) if valid else None
        alt = altitude if valid and altitude >= 0.0 else None
        if not valid:
            sigma = None
        return _new_velocity(
            t_rx, t_valid, "bottom", "vehicle", (vx, vy, vz, None), vel, "ship", None, None,
            alt, None, None, None, None, sigma,
        )  # fmt: skip

    def _attitude(
        self, t_rx: float, stamp: float, roll: float, pitch: float, yaw: float, status: int
    ) -> DvlEnsemble:
        hd: float | None = None
        r: float | None = None
        p: float | None = None
        if status != 0:
            self.stats.count("wl.attitude_status")
        else:
            r, p = roll, pitch
            if self.heading_offset_deg is not None:
                hd = (yaw + self.heading_offset_deg) % 360.0
            else:
                self.stats.count("wl.yaw_unreferenced")
        return _new_ensemble(
            t_rx, t_rx - self.latency_s, None, None, hd, p, r, None, None, None, None, None,
            stamp,
        )  # fmt: skip


_HEX2 = re.compile(rb"[0-9a-fA-F]{2}\Z")


def _serial_fom(fom: float) -> float | None:
    """A serial FOM as a sigma: at least half its print resolution (a ``0.000`` means "below
    0.0005 m/s", not "exact"); None if negative."""
    return max(fom, SERIAL_FOM_RESOLUTION_MPS / 2) if fom >= 0.0 else None


def _wl_start(line: bytes) -> int:
    """Index of the last ``wr`` in ``line`` (-1 if none): a report's first bytes."""
    return line.rfind(b"wr")


class WaterLinkedDecoder(_WaterLinked):
    """Water Linked serial ``wr?`` lines -> DvlVelocity (``wrz``, ``wrx``) and DvlEnsemble
    (``wrp``); ``wru`` / ``wrt`` are kept in :attr:`transducers` / :attr:`last_wrt`.

    Options: ``clock`` (``"rx"`` default: ``t_rx - latency_s - (tot - tov)``;
    ``"sensor"``: ``time_of_validity``), ``heading_offset_deg`` (true heading of the DVL's
    yaw 0; None: no heading from ``wrp``), ``latency_s``. An upper-case checksum is
    accepted. Reasons: ``wl.no_start``, ``wl.no_checksum``, ``wl.checksum``,
    ``wl.malformed``, ``wl.unknown:<cmd>``, ``wl.parse:<cmd>``, ``wl.reply:<letter>``,
    ``wl.status``, ``wl.tov_tot_invalid``, ``wl.attitude_status``, ``wl.yaw_unreferenced``.
    """

    name: ClassVar[str] = "waterlinked"
    max_frame: ClassVar[int] = 512

    def _init_state(self) -> None:
        #: the last ``wru`` of each transducer, by id; the last ``wrt`` distances
        self.transducers: dict[int, Wru] = {}
        self.last_wrt: Wrt | None = None

    def _decode(self) -> list[Message]:
        return self._decode_lines(_wl_start)

    def _handle_line(self, line: bytes, t_rx: float, out: list[Message]) -> None:
        stats = self.stats
        start = line.rfind(b"wr")
        if start < 0:
            stats.parse_errors += 1
            stats.count("wl.no_start")
            stats.discarded_bytes += len(line)
            return
        if start:
            stats.count("garbage_before_start")
            stats.discarded_bytes += start
            line = line[start:]
        star = len(line) - 3
        if star < 2 or line[star] != 0x2A:  # '*'
            stats.parse_errors += 1
            stats.count("wl.no_checksum" if b"*" not in line else "wl.malformed")
            stats.discarded_bytes += len(line)
            return
        raw, ck = line[:star], line[star + 1 :]
        if not _HEX2.match(ck):
            stats.parse_errors += 1
            stats.count("wl.malformed")
            stats.discarded_bytes += len(line)
            return
        if crc8(raw) != int(ck, 16):
            stats.checksum_errors += 1
            stats.count("wl.checksum")
            stats.discarded_bytes += len(line)
            return
        try:
            body = raw.decode("ascii")
        except UnicodeDecodeError:  # a line whose CRC matched by chance
            stats.parse_errors += 1
            stats.count("wl.malformed")
            return
        stats.frames += 1
        cmd = body[2:3]
        try:
            rec = parse_line(body)
        except KeyError:
            stats.unknown_records += 1
            stats.count(f"wl.unknown:{cmd!r}"[:24])
            return
        except (ValueError, IndexError, OverflowError) as exc:
            stats.parse_errors += 1
            stats.count(f"wl.parse:{cmd}:{type(exc).__name__}")
            return
        if rec is None:
            stats.count(f"wl.reply:{cmd}")
            return
        msg = self._record(rec, t_rx)
        if msg is not None:
            out.append(msg)

    def _record(self, rec: SerialRecord, t_rx: float) -> Message | None:
        if isinstance(rec, Wrz):
            tv = self._t_valid(t_rx, rec.time_of_validity_us, rec.time_of_transmission_us)
            sigma = sigma_from_covariance(rec.covariance)
            if sigma is None:
                self.stats.count("wl.covariance_invalid")
                sigma = _serial_fom(rec.fom_mps)
            return self._velocity(t_rx, tv, rec.vx_mps, rec.vy_mps, rec.vz_mps, rec.valid,
                                  rec.altitude_m, sigma, rec.status)  # fmt: skip
        if isinstance(rec, Wrx):
            return self._velocity(t_rx, t_rx - self.latency_s, rec.vx_mps, rec.vy_mps,
                                  rec.vz_mps, rec.valid, rec.altitude_m, _serial_fom(rec.fom_mps),
                                  rec.status)  # fmt: skip
        if isinstance(rec, Wrp):
            return self._attitude(t_rx, rec.time_stamp, rec.roll_deg, rec.pitch_deg,
                                  rec.yaw_deg, rec.status)  # fmt: skip
        if isinstance(rec, Wru):
            self.transducers[rec.id] = rec
            self.stats.count("wl.wru")
            return None
        self.last_wrt = rec
        self.stats.count("wl.wrt")
        return None


def _json_start(line: bytes) -> int:
    """Index of the first ``{"`` in ``line`` (-1 if none): an object's first bytes."""
    return line.find(b'{"')


class WaterLinkedJsonDecoder(_WaterLinked):
    """Water Linked TCP JSON lines (port 16171, a ``socket://`` port) -> DvlVelocity
    (``"velocity"``) and DvlEnsemble (``"position_local"``); transducers in
    :attr:`transducers`.

    A line holding garbage (e.g. the cut end of a report) before an object is decoded from
    the first ``{"`` at which the rest of the line parses. Options as
    :class:`WaterLinkedDecoder`. Reasons: ``wl.no_start``, ``wl.json:<error>``,
    ``wl.type:<type>`` (responses and other objects), ``wl.status``, ``wl.tov_tot_invalid``,
    ``wl.attitude_status``, ``wl.yaw_unreferenced``.
    """

    name: ClassVar[str] = "waterlinked_json"
    max_frame: ClassVar[int] = 4096

    def _init_state(self) -> None:
        self._transducers_raw: list[Any] = []

    def _decode(self) -> list[Message]:
        return self._decode_lines(_json_start)

    def _handle_line(self, line: bytes, t_rx: float, out: list[Message]) -> None:
        stats = self.stats
        start = line.find(b'{"')
        if start < 0:
            stats.parse_errors += 1
            stats.count("wl.no_start")
            stats.discarded_bytes += len(line)
            return
        # the object is the first ``{"`` from which the rest of the line parses: a cut
        # report (a reconnect, power-up) glued to a whole one does not hide it
        rec: Message | object | None = None
        error = ""
        while start >= 0:
            try:
                rec = self._object(line[start:], t_rx)
                break
            except (ValueError, KeyError, TypeError, IndexError, OverflowError,
                    RecursionError) as exc:
                error = error or type(exc).__name__
                start = line.find(b'{"', start + 2)
        if rec is None:
            stats.parse_errors += 1
            stats.count(f"wl.json:{error}")
            stats.discarded_bytes += len(line)
            return
        if start:
            stats.count("garbage_before_start")
            stats.discarded_bytes += start
        stats.frames += 1
        if isinstance(rec, (DvlVelocity, DvlEnsemble)):
            out.append(rec)

    def _object(self, line: bytes, t_rx: float) -> Message | object:
        """One JSON line -> its message, or :data:`_RESPONSE` (counted) for another type.
        The velocity report's fields are read straight from the document (the decoder's
        hot path); :func:`parse_json` builds the full record."""
        doc = _json_doc(line)
        if type(doc) is not dict:
            raise ValueError("not a JSON object")
        kind = doc.get("type")
        if kind == "velocity":
            tr = doc["transducers"]
            if type(tr) is not list:
                raise ValueError("transducers is not a list")
            cov = _jcov9(doc["covariance"])
            fom = _jnum(doc["fom"])
            vel = (_jnum(doc["vx"]), _jnum(doc["vy"]), _jnum(doc["vz"]))
            valid, alt = _jbool(doc["velocity_valid"]), _jnum(doc["altitude"])
            status = _jint(doc["status"])
            tv = self._t_valid(t_rx, _jint(doc["time_of_validity"]),
                               _jint(doc["time_of_transmission"]))  # fmt: skip
            self._transducers_raw = tr
            sigma = sigma_from_covariance(cov)
            if sigma is None:
                self.stats.count("wl.covariance_invalid")
                sigma = fom if fom > 0.0 else None
            return self._velocity(t_rx, tv, *vel, valid, alt, sigma, status)
        if kind == "position_local":
            p = [_jnum(doc[k]) for k in ("ts", "roll", "pitch", "yaw")]
            return self._attitude(t_rx, p[0], p[1], p[2], p[3], _jint(doc["status"]))
        self.stats.count(f"wl.type:{str(kind)[:24]}")
        return _RESPONSE

    @property
    def transducers(self) -> dict[int, Transducer]:
        """The transducers of the last velocity report, by id (those that parse)."""
        out: dict[int, Transducer] = {}
        for d in self._transducers_raw:
            with contextlib.suppress(ValueError, KeyError, TypeError):
                t = _jtransducers([d])[0]
                out[t.id] = t
        return out


#: what :meth:`WaterLinkedJsonDecoder._object` returns for a counted non-report
_RESPONSE = object()


# --------------------------------------------------------------------------- encoders


def velocity_from_message(
    msg: DvlVelocity,
) -> tuple[float, float, float, bool, float, float, int, int]:
    """``(vx, vy, vz, valid, altitude, fom, tov_us, tot_us)`` for a report of ``msg``
    (``kind="bottom"``, ``vel_frame="ship"``): the vehicle-frame velocity, -1 for an
    altitude it does not have, the FOM = ``sigma_mps`` (0 when None), the time of
    validity ``t_valid`` and of transmission ``t_rx`` in UNIX µs."""
    if msg.kind != "bottom" or msg.vel_frame != "ship":
        raise ValueError("a Water Linked report holds ship-frame (vehicle-frame) bottom track")
    if msg.vel_mps is not None:
        stbd, fwd, up = msg.vel_mps
        vx, vy, vz = fwd, stbd, -up
        valid = True
    else:
        rep = msg.reported_mps
        vx, vy, vz = (0.0 if v is None else v for v in rep[:3])
        valid = False
    alt = msg.altitude_m if msg.altitude_m is not None else -1.0
    fom = msg.sigma_mps if msg.sigma_mps is not None else 0.0
    return vx, vy, vz, valid, alt, fom, round(msg.t_valid * 1e6), round(msg.t_rx * 1e6)


def position_from_message(msg: DvlEnsemble, heading_offset_deg: float = 0.0) -> Wrp:
    """A ``wrp`` for ``msg``'s attitude (yaw = heading - ``heading_offset_deg``; zeros for
    the position; status 1 when it has no roll/pitch)."""
    ok = msg.roll_deg is not None and msg.pitch_deg is not None
    yaw = 0.0 if msg.heading_deg is None else (msg.heading_deg - heading_offset_deg) % 360.0
    stamp = msg.rtc_unix if msg.rtc_unix is not None else msg.t_valid
    return Wrp(stamp, 0.0, 0.0, 0.0, 0.0, msg.roll_deg or 0.0, msg.pitch_deg or 0.0, yaw,
               0 if ok else 1)  # fmt: skip


def encode(
    msg: Message, fmt: str = "wrz", *, time_ms: float = 0.0, status: int = 0,
    heading_offset_deg: float = 0.0, eol: bytes | None = None,
) -> bytes:
    """A message -> Water Linked bytes. ``fmt``: ``"wrz"`` (a bottom-track DvlVelocity,
    covariance diag(fom^2)), ``"wrx"``, ``"json"`` (a JSON velocity report, or a
    ``position_local`` report for a DvlEnsemble) or ``"wrp"`` (a DvlEnsemble's
    attitude)."""
    if isinstance(msg, DvlEnsemble):
        if fmt == "wrp":
            return encode_line(position_from_message(msg, heading_offset_deg), eol or b"\r\n")
        if fmt == "json":
            w = position_from_message(msg, heading_offset_deg)
            rep = PositionReport(w.time_stamp, 0.0, 0.0, 0.0, 0.0, w.roll_deg, w.pitch_deg,
                                 w.yaw_deg, "position_local", w.status, "json_v3")  # fmt: skip
            return encode_json(rep, eol or b"\n")
        raise ValueError(f"a DvlEnsemble encodes as wrp or json, not {fmt!r}")
    if not isinstance(msg, DvlVelocity):
        raise ValueError(f"{type(msg).__name__} has no Water Linked encoding")
    vx, vy, vz, valid, alt, fom, tov, tot = velocity_from_message(msg)
    if fmt == "wrz":
        cov = (fom * fom, 0.0, 0.0, 0.0, fom * fom, 0.0, 0.0, 0.0, fom * fom)
        return encode_line(Wrz(vx, vy, vz, valid, alt, fom, cov, tov, tot, time_ms, status),
                           eol or b"\r\n")  # fmt: skip
    if fmt == "wrx":
        return encode_line(Wrx(time_ms, vx, vy, vz, fom, alt, valid, status), eol or b"\r\n")
    if fmt == "json":
        f2 = fom * fom
        cov3 = ((f2, 0.0, 0.0), (0.0, f2, 0.0), (0.0, 0.0, f2))
        rep2 = VelocityReport(time_ms, vx, vy, vz, fom, cov3, alt, (), valid, status,
                              "json_v3", "velocity", tov, tot)  # fmt: skip
        return encode_json(rep2, eol or b"\n")
    raise ValueError(f"unknown format {fmt!r}; valid: wrz, wrx, json, wrp")

