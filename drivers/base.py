"""The decoder contract, decoder statistics and the framing helpers drivers share.

Every protocol module in ``drivers/`` provides a :class:`Decoder` subclass and an
``encode(msg) -> bytes`` function producing the exact wire bytes of a message.

The contract (same for every protocol):

- ``Decoder(**options).feed(data, t_rx) -> list[message]``: ``t_rx`` is the UNIX time
  (UTC seconds) the chunk arrived. Partial frames are kept across calls, so the output does
  not depend on how the stream is chunked: a frame's ``t_rx`` is that of the chunk holding
  its *first* byte.
- Resynchronise after garbage or a failed checksum by moving one byte past the false sync.
- Bounded: the buffer never holds more than the protocol's largest frame.
- Never raise on any input; count frames, checksum errors, discarded bytes and unknown
  record types in ``self.stats``.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

from drivers.messages import Message


@dataclass
class DecoderStats:
    """Counters a decoder keeps; the daemon reports them every 10 s."""

    bytes_in: int = 0
    frames: int = 0
    messages: int = 0
    checksum_errors: int = 0
    length_errors: int = 0
    parse_errors: int = 0
    invalid_values: int = 0
    discarded_bytes: int = 0
    unknown_records: int = 0
    reasons: dict[str, int] = field(default_factory=dict)

    def count(self, reason: str, n: int = 1) -> None:
        """Count an event under a free-form reason (e.g. ``"pd0.7f79"``)."""
        self.reasons[reason] = self.reasons.get(reason, 0) + n

    def as_dict(self) -> dict[str, Any]:
        """``dataclasses.asdict`` of it (the counters, and ``reasons`` copied), without its
        recursion and deep copy (every sensor, every status report)."""
        out = {name: getattr(self, name) for name in _STATS_FIELDS}
        out["reasons"] = dict(self.reasons)
        return out


#: DecoderStats's fields but ``reasons``, in order (its as_dict; ``reasons`` is the last)
_STATS_FIELDS = tuple(f.name for f in dataclasses.fields(DecoderStats))[:-1]
if dataclasses.fields(DecoderStats)[-1].name != "reasons":
    raise TypeError("DecoderStats.reasons must stay its last field (as_dict)")


class StreamBuffer:
    """A byte buffer that remembers when each byte arrived.

    ``append(data, t_rx)`` adds a chunk; ``t_at(i)`` is the arrival time of the chunk holding
    buffer index ``i``; ``consume(n)`` drops the first ``n`` bytes. Decoders frame on
    ``self.data`` (a bytearray) and consume what they used or skipped.

    Two hints let :meth:`Decoder.feed` skip a decode pass that could not complete anything
    (most chunks of a serial port end mid-frame): ``need``, the length the buffer must
    reach before the frame at its start can be judged (a binary decoder sets it when it
    stops at an incomplete frame), and ``line_max``, set by :func:`iter_lines` when the
    buffer holds no line terminator: nothing happens until one arrives or the buffer grows
    past it. Both are 0 (unknown) until a decoder sets them; ``feed`` clears them.
    """

    __slots__ = ("_offsets", "_start", "_times", "data", "line_max", "need")

    def __init__(self) -> None:
        self.data = bytearray()
        self._start = 0  # absolute stream offset of data[0]
        self._offsets: list[int] = []  # absolute offset of each chunk's first byte
        self._times: list[float] = []
        self.need = 0
        self.line_max = 0

    def __len__(self) -> int:
        return len(self.data)

    def append(self, data: bytes, t_rx: float) -> int:
        """Add a chunk; returns the buffer's length after it."""
        buf = self.data
        size = len(buf)
        if not data:
            return size
        self._offsets.append(self._start + size)
        self._times.append(t_rx)
        buf += data
        return size + len(data)

    def t_at(self, i: int = 0) -> float:
        """Arrival time of the byte at buffer index ``i``."""
        times = self._times
        if len(times) == 1:  # the usual case: the buffer holds one chunk
            return times[0]
        k = bisect.bisect_right(self._offsets, self._start + i) - 1
        return times[max(k, 0)] if times else 0.0

    def consume(self, n: int) -> None:
        if n <= 0:
            return
        data = self.data
        size = len(data)
        if n >= size:  # all of it (the usual: every frame in the buffer was decoded)
            self._start += size
            data.clear()
            self._offsets.clear()
            self._times.clear()
            return
        del data[:n]
        self._start += n
        # drop chunk records that lie entirely before the new start (keep the one we're in)
        k = bisect.bisect_right(self._offsets, self._start) - 1
        if k > 0:
            del self._offsets[:k]
            del self._times[:k]
        if not self.data:
            self._offsets.clear()
            self._times.clear()


class Decoder(ABC):
    """Streaming decoder base: holds the buffer, the stats and the latency option.

    Subclasses implement :meth:`_decode`, which frames and parses ``self.buf`` and returns
    the messages of every complete frame, consuming what it used or discarded.
    """

    name: ClassVar[str] = ""
    #: the largest frame the protocol allows; the buffer is never allowed to exceed it
    max_frame: ClassVar[int] = 4096

    def __init__(self, latency_s: float = 0.0) -> None:
        if not latency_s >= 0.0:
            raise ValueError(f"latency_s must be >= 0, got {latency_s!r}")
        self.latency_s = float(latency_s)
        self.stats = DecoderStats()
        self.buf = StreamBuffer()

    def feed(self, data: bytes, t_rx: float) -> list[Message]:
        """Add a chunk received at ``t_rx`` (UNIX s) and return every completed message."""
        stats = self.stats
        stats.bytes_in += len(data)
        buf = self.buf
        if type(data) is not bytes:
            data = bytes(data)
        size = buf.append(data, t_rx)
        if size < buf.need or (
            size <= buf.line_max and b"\n" not in data and b"\r" not in data
        ):
            return []  # exactly what a decode pass would conclude: nothing complete yet
        buf.need = buf.line_max = 0
        try:
            out = list(self._decode())  # a list of its own, whatever _decode keeps
        except Exception as exc:  # a bug, never the input's fault: count, resync, go on
            out = self._after_bug(exc)
        # never hold more than one maximal frame
        excess = len(buf.data) - self.max_frame
        if excess > 0:
            self.discard(excess)
        stats.messages += len(out)
        return out

    def _after_bug(self, exc: Exception) -> list[Message]:
        """:meth:`feed` after ``_decode`` raised ``exc``: count it, drop a byte and decode
        again, at most 64 passes in all (each failure drops a byte)."""
        out: list[Message] = []
        for _ in range(63):
            self.stats.count(f"internal:{type(exc).__name__}")
            self.stats.parse_errors += 1
            self.discard(1)
            try:
                out.extend(self._decode())
                return out
            except Exception as again:  # the same: count, resync, go on
                exc = again
        self.stats.count(f"internal:{type(exc).__name__}")
        self.stats.parse_errors += 1
        self.discard(1)
        return out

    def _decode_lines(self, start: Callable[[bytes], int] | None) -> list[Message]:
        """A ``_decode`` for a line protocol: each line :func:`iter_lines` frames (``start``
        as there) goes to :meth:`_handle_line`; a bug on one line is counted and the others go
        on."""
        out: list[Message] = []
        handle = self._handle_line
        for line, t_rx in iter_lines(self.buf, self.max_frame, start):
            try:
                handle(line, t_rx, out)
            except Exception as exc:  # a bug, never the input's fault: count, go on
                self.stats.count(f"internal:{type(exc).__name__}")
                self.stats.parse_errors += 1
        return out

    def _handle_line(self, line: bytes, t_rx: float, out: list[Message]) -> None:
        """One framed line (a line protocol's :meth:`_decode` is :meth:`_decode_lines`):
        append its messages to ``out``, count what it is."""
        raise NotImplementedError

    def discard(self, n: int) -> None:
        """Drop ``n`` bytes from the front of the buffer, counting them as discarded."""
        n = min(n, len(self.buf))
        self.stats.discarded_bytes += n
        self.buf.consume(n)

    def t_valid_rx(self, t_rx: float) -> float:
        """``t_valid`` for a protocol without its own clock: ``t_rx`` minus the latency."""
        return t_rx - self.latency_s

    @abstractmethod
    def _decode(self) -> list[Message]:
        """Frame and parse ``self.buf``; consume what was used; return messages."""


def fast_new(
    cls: type, groups: Sequence[str | tuple[str, int]] | None = None
) -> Callable[..., Any]:
    """A constructor for a frozen, slotted dataclass that sets the slots through their
    descriptors. The generated ``__init__`` of a frozen dataclass calls
    ``object.__setattr__`` per field, about twice as slow, which matters for messages made
    at 100 Hz or several per frame. Same signature, defaults and default factories as
    ``cls(...)``; falls back to ``cls`` for what it cannot mirror (``__post_init__``, no
    slots, fields outside ``__init__``).

    ``groups``: instead, parameters that each fill the next field (a name) or the next
    ``n`` fields from a tuple (``(name, n)``), every field required: for a decoder that
    holds some fields as tuples already, which a ``new(*a, *b)`` call would unpack at a
    cost close to building the message. TypeError if the groups do not cover the fields
    or the class cannot be mirrored."""
    fields = dataclasses.fields(cls)
    mirrorable = not hasattr(cls, "__post_init__") and "__slots__" in cls.__dict__
    mirrorable = mirrorable and all(f.init for f in fields)
    if groups is not None:
        return _fast_new_grouped(cls, fields, groups, mirrorable)
    if not mirrorable:
        return cls
    missing = object()
    ns: dict[str, Any] = {"_new": object.__new__, "_cls": cls, "_missing": missing}
    params, body = [], []
    for k, f in enumerate(fields):
        ns[f"_s{k}"] = cls.__dict__[f.name].__set__
        if f.default_factory is not dataclasses.MISSING:
            ns[f"_f{k}"] = f.default_factory
            params.append(f"{f.name}=_missing")
            body.append(f"    _s{k}(o, _f{k}() if {f.name} is _missing else {f.name})\n")
            continue
        if f.default is dataclasses.MISSING:
            params.append(f.name)
        else:
            ns[f"_d{k}"] = f.default
            params.append(f"{f.name}=_d{k}")
        body.append(f"    _s{k}(o, {f.name})\n")
    src = f"def new({', '.join(params)}):\n    o = _new(_cls)\n{''.join(body)}    return o\n"
    exec(src, ns)
    new: Callable[..., Any] = ns["new"]
    return new


def _fast_new_grouped(
    cls: type,
    fields: tuple[dataclasses.Field[Any], ...],
    groups: Sequence[str | tuple[str, int]],
    mirrorable: bool,
) -> Callable[..., Any]:
    if not mirrorable:
        raise TypeError(f"fast_new groups need a slotted dataclass: {cls.__name__}")
    params: list[str] = []
    sources: list[str] = []  # the expression each field is set from, in field order
    for g in groups:
        if isinstance(g, str):
            params.append(g)
            sources.append(g)
        else:
            params.append(g[0])
            sources += [f"{g[0]}[{i}]" for i in range(g[1])]
    if len(sources) != len(fields):
        raise TypeError(f"groups fill {len(sources)} of {cls.__name__}'s {len(fields)} fields")
    ns: dict[str, Any] = {"_new": object.__new__, "_cls": cls}
    body = []
    for k, (f, source) in enumerate(zip(fields, sources, strict=True)):
        ns[f"_s{k}"] = cls.__dict__[f.name].__set__
        body.append(f"    _s{k}(o, {source})\n")
    src = f"def new({', '.join(params)}):\n    o = _new(_cls)\n{''.join(body)}    return o\n"
    exec(src, ns)
    new: Callable[..., Any] = ns["new"]
    return new


# --------------------------------------------------------------------------- ASCII lines


def nmea_checksum(body: bytes) -> int:
    """XOR of every byte between ``$``/``!`` and ``*`` (exclusive) [gpsd NMEA.adoc]."""
    # the bytes as one integer folded onto itself: a few big-integer operations in C
    # instead of a Python step per byte
    x = int.from_bytes(body, "little")
    n = len(body)
    while n > 1:
        half = n >> 1
        n -= half  # the low n bytes take the high half's XOR
        x = (x >> (n << 3)) ^ (x & (_LOW_BYTES[n] if n < 512 else (1 << (n << 3)) - 1))
    return x


#: ``_LOW_BYTES[n]``: a mask of the low ``n`` bytes (for :func:`nmea_checksum`)
_LOW_BYTES = [(1 << (8 * n)) - 1 for n in range(512)]


def nmea_frame(body: str) -> bytes:
    """``body`` (without ``$`` and ``*hh``) -> ``$body*HH\\r\\n`` bytes."""
    raw = body.encode("ascii")
    return b"$" + raw + b"*%02X\r\n" % nmea_checksum(raw)


def iter_lines(
    buf: StreamBuffer, max_len: int, start: Callable[[bytes], int] | None = None
) -> list[tuple[bytes, float]]:
    """Every complete CR- or LF-terminated line in ``buf`` as ``(line, t_rx)``, without
    its terminator, consumed with it (a CR LF at once); empty lines are skipped. A run
    longer than ``max_len`` without a terminator is returned too (so the caller counts it
    as bad) and consumed up to the last frame start inside it: the buffer stays bounded.
    ``start(line)``, if given, is the index of the frame's first byte in the line (e.g.
    :func:`nmea_start`): ``t_rx`` is then that byte's arrival, not that of leading garbage.

    A list, framed and consumed at once (one ``splitlines`` in C for the usual buffer of
    well-formed lines): a caller that can fail on one line guards each line itself, so
    the others survive."""
    data = buf.data
    last = data.rfind(b"\n")
    cr = data.rfind(b"\r", last + 1)
    if cr > last:
        last = cr
    if last < 0:
        if len(data) > max_len:
            return _lines_one_by_one(buf, max_len, start)
        buf.line_max = max_len  # no terminator held: nothing to do until one comes
        return []
    block = bytes(data[: last + 1])
    lines = block.splitlines()  # bytes: only CR, LF and CR LF end a line
    if len(data) - last - 1 > max_len or max(map(len, lines)) > max_len:
        return _lines_one_by_one(buf, max_len, start)
    times = buf._times
    if len(times) == 1:  # the usual case: one chunk, one time
        t = times[0]
        out = [(line, t) for line in lines if line]
    else:  # each line's time: the chunk holding its first (frame) byte
        out = []
        newest = buf._offsets[-1] - buf._start  # lines from here on are the last chunk's
        off = 0
        t_at = buf.t_at
        for k, line in enumerate(lines):
            if off >= newest:
                t = times[-1]
                out += [(rest, t) for rest in lines[k:] if rest]
                break
            n = len(line)
            if n:
                out.append((line, t_at(off + (max(start(line), 0) if start else 0))))
            off += n
            off += 2 if block[off] == 13 and off + 1 <= last and block[off + 1] == 10 else 1
    buf.consume(last + 1)
    buf.line_max = max_len  # what is left holds no terminator
    return out


def _lines_one_by_one(
    buf: StreamBuffer, max_len: int, start: Callable[[bytes], int] | None
) -> list[tuple[bytes, float]]:
    """:func:`iter_lines` for a buffer holding an overlong run: line by line."""
    data = buf.data
    out: list[tuple[bytes, float]] = []
    while data:
        # find the first terminator
        cr = data.find(b"\r")
        lf = data.find(b"\n")
        end = lf if cr < 0 or 0 <= lf < cr else cr
        if end > max_len or (end < 0 and len(data) > max_len):
            # an overlong run: same cut whether or not the terminator has arrived yet. Cut
            # at the last frame start inside it (so a telegram right after a long run of
            # garbage survives), else after max_len bytes
            cut = max_len
            if start is not None:
                k = start(bytes(data[1 : max_len + 1]))
                if k >= 0:
                    cut = k + 1
            t = buf.t_at(0)
            line = bytes(data[:cut])
            buf.consume(cut)
            out.append((line, t))
            continue
        if end < 0:
            break
        line = bytes(data[:end])
        t = buf.t_at(max(start(line), 0) if start is not None and line else 0)
        buf.consume(end + 2 if lf == end + 1 else end + 1)  # CR LF at once
        if line:
            out.append((line, t))
    buf.line_max = max_len  # no terminator held: nothing to do until one comes
    return out


def split_nmea(line: bytes, require_checksum: bool = True) -> tuple[str | None, str]:
    """Check one line of NMEA framing: ``$``/``!`` + body + ``*hh``.

    Returns ``(body, "ok")`` for a valid sentence (checksum matched case-insensitively, or
    absent and ``require_checksum`` is False; ``"nock"`` then), else ``(None, reason)``
    with reason ``"checksum"``, ``"no_checksum"`` or ``"malformed"``. Bytes are decoded
    only after the checksum passed.
    """
    if len(line) < 2 or line[0] not in b"$!":
        return None, "malformed"
    star = line.rfind(b"*")
    if star > 0 and star == len(line) - 3 and line[star + 1] != 32:  # usual '*hh' end, in short
        try:
            want = int(line[star + 1 :], 16)
        except ValueError:
            return None, "malformed"
        body = line[1:star]
        if nmea_checksum(body) != want:
            return None, "checksum"
        try:
            text = body.decode("ascii")
        except UnicodeDecodeError:
            return None, "malformed"
        return (text, "ok") if text.isprintable() else (None, "malformed")
    if star >= 0 and not line[star + 1 :].strip(b" "):
        # a bare '*' with no hex digits (fed by the rock phins_ixsea test) = no checksum
        line, star = line[:star], -1
    if star < 0:
        if require_checksum:
            return None, "no_checksum"
        body, status = line[1:], "nock"
    else:
        body = line[1:star]
        ck = line[star + 1 : star + 3]
        if len(ck) != 2 or line[star + 3 :].strip(b" "):
            return None, "malformed"
        try:
            want = int(ck, 16)
        except ValueError:
            return None, "malformed"
        if nmea_checksum(body) != want:
            return None, "checksum"
        status = "ok"
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError:
        return None, "malformed"
    if not text.isprintable():
        return None, "malformed"
    return text, status


class NmeaLineDecoder(Decoder):
    """Shared framing for NMEA-style ASCII sentences (``$...*hh<CR><LF>``).

    Subclasses implement :meth:`_sentence`, called with the checked body (no ``$``, no
    ``*hh``) split on commas, and return the messages (possibly none). Garbage before a
    ``$`` is discarded and counted; bad checksums are counted in ``checksum_errors``.
    """

    max_frame: ClassVar[int] = 512  # NMEA says 82; high-precision and proprietary run longer

    def __init__(self, latency_s: float = 0.0, require_checksum: bool = True) -> None:
        super().__init__(latency_s=latency_s)
        self.require_checksum = bool(require_checksum)

    def _decode(self) -> list[Message]:
        out: list[Message] = []
        stats = self.stats
        sentence = self._sentence
        for line, t_rx in iter_lines(self.buf, self.max_frame, nmea_start):
            try:
                start = line.rfind(b"$")  # nmea_start, inline
                bang = line.rfind(b"!")
                if bang > start:
                    start = bang
                if start < 0:
                    stats.discarded_bytes += len(line)
                    stats.count("no_sentence_start")
                    continue
                if start > 0:
                    stats.discarded_bytes += start
                    stats.count("garbage_before_start")
                    line = line[start:]
                text, status = split_nmea(line, self.require_checksum)
                if text is None:
                    if status == "checksum":
                        stats.checksum_errors += 1
                    else:
                        stats.parse_errors += 1
                    stats.count(status)
                    stats.discarded_bytes += len(line)
                    continue
                stats.frames += 1
                try:
                    msgs = sentence(text.split(","), t_rx)
                except (ValueError, IndexError, OverflowError, ArithmeticError) as exc:
                    stats.parse_errors += 1
                    stats.count(f"parse:{text[:6]}:{type(exc).__name__}")
                    continue
            except Exception as exc:  # a bug, never the input's: count it, keep the others
                stats.count(f"internal:{type(exc).__name__}")
                stats.parse_errors += 1
                continue
            if msgs:
                out += msgs
        return out

    @abstractmethod
    def _sentence(self, fields: list[str], t_rx: float) -> list[Message]:
        """Parse one checked sentence; ``fields[0]`` is the address (e.g. ``GPGGA``)."""


class DispatchLineDecoder(NmeaLineDecoder):
    """An :class:`NmeaLineDecoder` whose sentences go, by address (``fields[0]``), to the
    handlers in ``self.handlers`` (each returns the sentence's messages); other
    addresses are counted in ``unknown_records`` as ``unknown:<address>``.

    ``time_source`` (``"sensor"`` or ``"rx"``) is the option of the protocols whose time
    field has no date: :meth:`sentence_time`.
    """

    def __init__(
        self, latency_s: float = 0.0, require_checksum: bool = True, time_source: str = "sensor"
    ) -> None:
        super().__init__(latency_s=latency_s, require_checksum=require_checksum)
        if time_source not in ("sensor", "rx"):
            raise ValueError(f"time_source must be 'sensor' or 'rx', got {time_source!r}")
        self.time_source = time_source
        self.handlers: dict[str, Callable[[list[str], float], list[Message]]] = {}

    def _sentence(self, fields: list[str], t_rx: float) -> list[Message]:
        handler = self.handlers.get(fields[0])
        if handler is None:
            self.stats.unknown_records += 1
            self.stats.count(f"unknown:{fields[0][:8]}")
            return []
        return handler(fields[1:], t_rx)

    def sentence_time(self, time_us: int | None, t_rx: float) -> float:
        """A time-of-day field on the receive time's day (the nearest), or ``t_rx -
        latency_s`` when it is empty or ``time_source`` is ``"rx"``."""
        t_ref = self.t_valid_rx(t_rx)
        if time_us is None or self.time_source == "rx":
            return t_ref
        return utc_near(time_us, t_ref)


def nmea_start(line: bytes) -> int:
    """Index of the last ``$`` or ``!`` in ``line`` (-1 if none): garbage before a sentence
    start, e.g. the tail of a cut sentence, is skipped up to it."""
    return max(line.rfind(b"$"), line.rfind(b"!"))


# --------------------------------------------------------------------------- time of day

_TOD = re.compile(r"(\d{2})(\d{2})(\d{2})(?:\.(\d*))?\Z")
_US_PER_DAY = 86_400_000_000


def parse_time_of_day_us(s: str) -> int | None:
    """``hhmmss[.s...]`` -> microseconds since midnight (None if empty); ValueError if
    malformed. Fractions beyond 1 µs are truncated; a leap second (ss = 60) is accepted."""
    s = s.strip()
    if not s:
        return None
    m = _TOD.match(s)
    if not m:
        raise ValueError(f"bad time of day {s!r}")
    hh, mm, ss = int(m[1]), int(m[2]), int(m[3])
    if hh > 23 or mm > 59 or ss > 60:
        raise ValueError(f"bad time of day {s!r}")
    frac = m[4] or ""
    us = int(frac[:6].ljust(6, "0")) if frac else 0
    return ((hh * 60 + mm) * 60 + ss) * 1_000_000 + us


def format_time_of_day(t_unix: float, decimals: int = 2) -> str:
    """UNIX time (s) -> UTC ``hhmmss.ss`` (``decimals`` decimals of seconds, rounded once,
    so 23:59:59.999 becomes 000000.00 of the next day)."""
    scale = 10**decimals
    ticks = round(t_unix * scale) % (86_400 * scale)
    secs, frac = divmod(ticks, scale)
    hh, rem = divmod(secs, 3600)
    mm, ss = divmod(rem, 60)
    text = f"{hh:02d}{mm:02d}{ss:02d}"
    return text + (f".{frac:0{decimals}d}" if decimals else "")


def utc_near(tod_us: int, t_ref: float) -> float:
    """UNIX seconds of the UTC time of day ``tod_us`` (microseconds since midnight) on the
    day, of the three around ``t_ref``, that puts it nearest to ``t_ref``: a telegram that
    carries no date takes it from the receive time, midnight rollover either way. Exact in
    integer microseconds."""
    day = math.floor(t_ref / 86_400.0)
    s = tod_us / 1e6
    before = abs((day - 1) * 86_400.0 + s - t_ref)
    same = abs(day * 86_400.0 + s - t_ref)
    after = abs((day + 1) * 86_400.0 + s - t_ref)
    # the nearest; on a tie the earlier day
    best = day - 1 if before <= same and before <= after else day if same <= after else day + 1
    return (best * _US_PER_DAY + tod_us) / 1e6


# --------------------------------------------------------------------------- field tables

Converter = Callable[[str], Any]
#: one field of an ASCII telegram: (name_with_unit, converter, nullable)
Field = tuple[str, Converter, bool]


def finite_float(s: str) -> float:
    """A number field; NaN, infinities and overflowing literals (``1e999``) are errors."""
    v = float(s)
    if not math.isfinite(v):
        raise ValueError(f"not a finite number: {s[:20]!r}")
    return v


def sigma_float(s: str) -> float:
    """A standard deviation field: a finite number >= 0 (NaN fails the comparison)."""
    v = float(s)
    if not 0.0 <= v < math.inf:
        raise ValueError(f"not a sigma: {s[:20]!r}")
    return v


def parse_fields(
    table: Sequence[Field], fields: Sequence[str], required: int | None = None
) -> dict[str, Any]:
    """Apply a field table (the protocol layout as data) to ``fields`` (stripped).

    The first ``required`` entries (default: all) must be present; later ones are optional
    (None when absent); extra trailing fields are ignored. An empty field is None. Raises
    ValueError on a bad value, a missing field, or None where the table says not nullable.

    Each (table, required) is compiled once into straight-line code (:func:`_field_parser`):
    the same checks in the same order, without a loop, a tuple unpacking or a call per
    number field.
    """
    key = (id(table), required)
    parse = _PARSERS.get(key)
    if parse is None or _PARSERS_OF[key] is not table:
        if len(_PARSERS) >= 256:  # tables are protocol constants: a few dozen at most
            _PARSERS.clear()
            _PARSERS_OF.clear()
        parse = _PARSERS[key] = _field_parser(tuple(table), required)
        _PARSERS_OF[key] = table  # keeps the table alive: its id stays its own
    return parse(fields)


_PARSERS: dict[tuple[int, int | None], Callable[[Sequence[str]], dict[str, Any]]] = {}
_PARSERS_OF: dict[tuple[int, int | None], Sequence[Field]] = {}


def _field_parser(
    table: tuple[Field, ...], required: int | None
) -> Callable[[Sequence[str]], dict[str, Any]]:
    """The function :func:`parse_fields` applies for ``table``: generated source, one
    block per field (number fields inline: ``inf - inf`` is NaN, so one subtraction tells
    a finite float)."""
    need = len(table) if required is None else required
    ns: dict[str, Any] = {}
    lines = [
        "def parse(fields):",
        "    n = len(fields)",
        f"    if n < {need}:",
        f"        raise ValueError(f'{{n}} fields, need {need}')",
        "    out = {}",
    ]
    for k, (name, conv, nullable) in enumerate(table):
        ns[f"_c{k}"] = conv
        missing = f"raise ValueError({name + ' missing'!r})"
        if conv is finite_float:
            value = [
                "        v = float(raw)",
                "        if v - v != 0.0:",
                "            raise ValueError(f'not a finite number: {raw[:20]!r}')",
            ]
        else:
            value = [f"        v = _c{k}(raw)"]
            if not nullable:
                value += ["        if v is None:", f"            {missing}"]
        block = [
            f"    raw = fields[{k}].strip()",
            "    if raw:",
            *value,
            "    else:",
            f"        {missing}" if not nullable else "        v = None",
            f"    out[{name!r}] = v",
        ]
        if k >= need:  # optional: absent when the sentence stops before it
            absent = f"        {missing}" if not nullable else f"        out[{name!r}] = None"
            block = [f"    if n > {k}:", *("    " + b for b in block), "    else:", absent]
        lines += block
    lines.append("    return out")
    exec("\n".join(lines) + "\n", ns)
    parse: Callable[[Sequence[str]], dict[str, Any]] = ns["parse"]
    return parse
