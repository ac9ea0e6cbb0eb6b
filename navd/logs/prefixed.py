"""Timestamped text logs, as shipboard loggers write them: each line a receive time, a
separator, then the sentence exactly as the port delivered it (docs/replay.md).

Formats (:data:`FORMATS`):

- ``iso``: ISO 8601, ``2024-06-01T12:00:00.123Z $GPGGA,...`` (a space instead of the
  ``T``, a ``+hh:mm`` offset or no zone (UTC) are accepted; separator: spaces, tab, comma
  or semicolon);
- ``unix``: UNIX seconds, ``1717243200.123 $GPGGA,...`` (1980 to 2100);
- ``scs``: NOAA's Scientific Computer System, ``06/01/2024,12:00:00.123,$GPGGA,...``
  (``MM/DD/YYYY,HH:MM:SS.sss,``, UTC).

:func:`detect` names the format of a file from its first lines; :func:`read_prefixed`
turns the lines into ``(t_rx_ns, bytes)`` chunks, one per line, the prefix as the receive
time and the sentence followed by ``CR LF``; :func:`format_prefix` writes a prefix (the
benches and tests export captures with it). Pure functions of bytes.
"""

from __future__ import annotations

import datetime as dt
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

#: prefix formats, in the order :func:`detect` tries them
FORMATS = ("iso", "scs", "unix")
#: lines looked at by :func:`detect`, and the share of them that must carry the prefix
DETECT_LINES = 50
DETECT_SHARE = 0.6

_SEP = rb"(?:[ \t]+|[,;])"
_ISO = re.compile(
    rb"(\d{4})-(\d{2})-(\d{2})[T ](\d{2}):(\d{2}):(\d{2})(?:[.,](\d{1,9}))?"
    rb"(Z|[+-]\d{2}(?::?\d{2})?)?" + _SEP
)
_SCS = re.compile(rb"(\d{2})/(\d{2})/(\d{4}),(\d{2}):(\d{2}):(\d{2})(?:\.(\d{1,9}))?,")
_UNIX = re.compile(rb"(\d{9,10})(?:\.(\d{1,9}))?" + _SEP)
_UNIX_MIN, _UNIX_MAX = 315_532_800, 4_102_444_800  # 1980-01-01 .. 2100-01-01
_EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.UTC)


def _ns(y: bytes, mo: bytes, d: bytes, h: bytes, mi: bytes, s: bytes, frac: bytes | None,
        offset_s: int = 0) -> int | None:
    try:
        t = dt.datetime(int(y), int(mo), int(d), int(h), int(mi), int(s), tzinfo=dt.UTC)
    except ValueError:  # 2024-13-45: not a time
        return None
    secs = (t - _EPOCH) // dt.timedelta(seconds=1) - offset_s
    return secs * 1_000_000_000 + _frac_ns(frac)


def _frac_ns(frac: bytes | None) -> int:
    return int(frac.ljust(9, b"0")) if frac else 0


def _zone_s(zone: bytes | None) -> int:
    if not zone or zone == b"Z":
        return 0
    sign = -1 if zone[:1] == b"-" else 1
    digits = zone[1:].replace(b":", b"")
    return sign * (int(digits[:2]) * 3600 + int(digits[2:4] or b"0") * 60)


def parse_prefix(fmt: str, line: bytes) -> tuple[int, int] | None:
    """``(t_ns, end of the prefix)`` of ``line`` in format ``fmt``, None if it has none."""
    if fmt == "iso":
        m = _ISO.match(line)
        if m is None:
            return None
        y, mo, d, h, mi, s, frac, zone = m.groups()
        t = _ns(y, mo, d, h, mi, s, frac, _zone_s(zone))
    elif fmt == "scs":
        m = _SCS.match(line)
        if m is None:
            return None
        mo, d, y, h, mi, s, frac = m.groups()
        t = _ns(y, mo, d, h, mi, s, frac)
    elif fmt == "unix":
        m = _UNIX.match(line)
        if m is None or not _UNIX_MIN <= int(m.group(1)) <= _UNIX_MAX:
            return None
        t = int(m.group(1)) * 1_000_000_000 + _frac_ns(m.group(2))
    else:
        raise ValueError(f"unknown timestamp format {fmt!r}; valid: {', '.join(FORMATS)}")
    return None if t is None else (t, m.end())


def _lines(data: bytes) -> Iterator[bytes]:
    for raw in data.split(b"\n"):
        line = raw.rstrip(b"\r")
        if line.strip():
            yield line


def detect(data: bytes) -> str | None:
    """The prefix format most of the first :data:`DETECT_LINES` non-empty lines carry
    (at least :data:`DETECT_SHARE` of them), or None: a plain log (or binary)."""
    sample: list[bytes] = []
    for line in _lines(data[: 64 * 1024]):
        sample.append(line)
        if len(sample) >= DETECT_LINES:
            break
    if not sample:
        return None
    best, best_n = None, 0
    for fmt in FORMATS:
        n = sum(1 for line in sample if parse_prefix(fmt, line) is not None)
        if n > best_n:
            best, best_n = fmt, n
    return best if best_n >= DETECT_SHARE * len(sample) else None


@dataclass
class PrefixedLog:
    """The chunks of a timestamped log and what did not fit: ``unprefixed`` lines (kept,
    stamped with the previous line's time), ``backwards`` stamps (earlier than the line
    before: kept in file order, stamped with the previous time)."""

    chunks: list[tuple[int, bytes]]
    lines: int = 0
    unprefixed: int = 0
    backwards: int = 0


def read_prefixed(data: bytes, fmt: str, terminator: bytes = b"\r\n") -> PrefixedLog:
    """Every non-empty line of ``data`` as one chunk: ``(prefix time, sentence +
    terminator)``. Stamps never go backwards (a logger's clock stepped back: the line keeps
    its place, at the previous stamp); lines before the first prefix take the first one."""
    out = PrefixedLog(chunks=[])
    pending: list[bytes] = []  # lines before the first stamped one
    last: int | None = None
    for line in _lines(data):
        out.lines += 1
        got = parse_prefix(fmt, line)
        if got is None:
            out.unprefixed += 1
            if last is None:
                pending.append(line + terminator)
            else:
                out.chunks.append((last, line + terminator))
            continue
        t, end = got
        if last is not None and t < last:
            out.backwards += 1
            t = last
        if pending:
            out.chunks.extend((t, p) for p in pending)
            pending.clear()
        out.chunks.append((t, line[end:] + terminator))
        last = t
    if pending:  # no line carried a prefix
        out.chunks.extend((0, p) for p in pending)
    return out


def format_prefix(fmt: str, t_ns: int, decimals: int = 3) -> bytes:
    """The prefix (with its separator) for receive time ``t_ns`` in format ``fmt``."""
    if not 0 <= decimals <= 9:
        raise ValueError(f"decimals must be 0..9, got {decimals}")
    q = 10 ** (9 - decimals)
    t_ns = (t_ns // q) * q  # a logger truncates
    secs, frac = divmod(t_ns, 1_000_000_000)
    f = f".{frac // q:0{decimals}d}" if decimals else ""
    if fmt == "unix":
        return f"{secs}{f} ".encode()
    t = _EPOCH + dt.timedelta(seconds=secs)
    if fmt == "iso":
        return (t.strftime("%Y-%m-%dT%H:%M:%S") + f + "Z ").encode()
    if fmt == "scs":
        return (t.strftime("%m/%d/%Y,%H:%M:%S") + f + ",").encode()
    raise ValueError(f"unknown timestamp format {fmt!r}; valid: {', '.join(FORMATS)}")


def write_prefixed(chunks: Iterable[tuple[int, bytes]], fmt: str, decimals: int = 3) -> bytes:
    """A timestamped log of a port's chunks: one line per sentence, prefixed with the
    receive time of the chunk holding its first byte (what a logger stamping each line on
    arrival writes). The inverse of :func:`read_prefixed` up to the prefix's resolution."""
    out = bytearray()
    partial = bytearray()
    t_first: int | None = None
    for t_ns, data in chunks:
        for piece in data.splitlines(keepends=True):
            if not partial:
                t_first = t_ns
            partial += piece
            if piece.endswith((b"\n", b"\r")):
                line = bytes(partial).rstrip(b"\r\n")
                partial.clear()
                if line and t_first is not None:
                    out += format_prefix(fmt, t_first, decimals) + line + b"\n"
    if partial.strip() and t_first is not None:
        out += format_prefix(fmt, t_first, decimals) + bytes(partial).rstrip(b"\r\n") + b"\n"
    return bytes(out)
