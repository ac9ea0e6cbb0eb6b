"""Format a :class:`~navd.solution.Solution` (and a status report) as one JSON datagram.

Schema in ``docs/json-output.md`` (``"version": 1``). Guarantees:

- Always valid JSON (RFC 8259): stdlib :mod:`json` with ``allow_nan=False``; NaN and
  infinities are mapped to ``null`` *before* encoding; numpy scalars and arrays are cast
  to Python numbers and lists.
- Deterministic: the key order of navd's own fields is fixed by the schema, the keys of
  the caller's ``sensors`` / ``counters`` dicts are sorted, every float field is rounded to
  a documented resolution and printed with Python's shortest round-trip ``repr``, and
  ``-0.0`` prints as ``0.0``. The same solution gives the same bytes on every run, so
  replays are byte-identical.
- One object per datagram, terminated by ``\\n`` (so the same bytes work as JSON Lines on
  TCP and serial outputs).
"""

from __future__ import annotations

import functools
import json
import math
import operator
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import asdict, is_dataclass
from datetime import UTC, date, datetime, timedelta
from typing import Any, ClassVar, TypeVar

from navd.config import OutputConfig
from navd.solution import ShipPose, Solution

_T = TypeVar("_T")

SCHEMA_VERSION = 1
#: the status datagram's version: 2 since a report is sent in parts (docs/json-output.md)
STATUS_VERSION = 2
#: solution modes (navd.solution.Solution.mode)
MODES = ("init", "dead_reckoning", "fused", "coasting", "no_fix")

#: decimals each float field is rounded to (resolution documented in docs/json-output.md)
DEC_LATLON = 9  # 1e-9 deg = 0.11 mm
DEC_M = 4  # 0.1 mm
DEC_DEG = 4  # attitude, 1e-4 deg
DEC_MPS = 4  # 0.1 mm/s
DEC_T = 6  # 1 us

#: the largest status datagram navd sends (bytes of UDP payload): with the 8-byte UDP and
#: 20-byte IPv4 headers it fits a 1,500-byte Ethernet MTU with room for a VLAN tag or a
#: tunnel, so it is never IP-fragmented (a lost fragment loses the whole datagram)
MAX_DATAGRAM_BYTES = 1400
#: the smallest limit accepted: a header plus a few keys of any depth
MIN_DATAGRAM_BYTES = 512
#: keys repeated in every part of a status report (the header), in this order
PART_HEADER = ("type", "version", "source", "t_valid", "t_valid_unix")


def _num(x: Any, decimals: int) -> float | None:
    """A finite float rounded to ``decimals``, or None (for None, NaN, +-inf)."""
    if x is None:
        return None
    v = x if type(x) is float else float(x)
    if v - v != 0.0:  # NaN or an infinity (inf - inf is NaN)
        return None
    return round(v, decimals) + 0.0  # -0.0 -> 0.0


def _time_fields(t_unix: float) -> tuple[str, float]:
    """(ISO-8601 UTC with microseconds and ``Z``, UNIX seconds rounded to 1 us), both
    from the same integer microsecond count so they always agree."""
    us = round(float(t_unix) * 1_000_000)
    secs, frac = divmod(us, 1_000_000)
    day, sod = divmod(secs, 86_400)
    ordinal = _UNIX_EPOCH_ORDINAL + day
    d = date.fromordinal(ordinal) if 0 < ordinal <= _MAX_ORDINAL else None
    if d is None or d.year < 1000:  # strftime's own %Y there, or datetime's OverflowError
        dt = datetime(1970, 1, 1, tzinfo=UTC) + timedelta(microseconds=us)
        return dt.strftime("%Y-%m-%dT%H:%M:%S.%fZ"), us / 1_000_000
    h, rest = divmod(sod, 3600)
    m, s = divmod(rest, 60)
    iso = f"{d.year:04d}-{d.month:02d}-{d.day:02d}T{h:02d}:{m:02d}:{s:02d}.{frac:06d}Z"
    return iso, us / 1_000_000


#: ``date(1970, 1, 1).toordinal()``, and the last day a ``date`` holds
_UNIX_EPOCH_ORDINAL = 719_163
_MAX_ORDINAL = date.max.toordinal()


def sanitize(obj: Any) -> Any:
    """A JSON-safe, deterministic copy of ``obj``.

    dict -> dict with ``str`` keys, sorted; list/tuple/set -> list (sets sorted by repr);
    float NaN/inf -> None; numpy scalars/arrays -> Python numbers/lists; dataclasses ->
    their fields; bytes -> hex; anything else -> ``str(obj)``.
    """
    t = type(obj)  # the exact types first: the usual ones, without the isinstance chain
    if t is str or obj is None or t is bool or t is int:
        return obj
    if t is float:
        return obj + 0.0 if obj - obj == 0.0 else None  # inf - inf and NaN are NaN
    if t is dict:
        items = [(k if type(k) is str else str(k), sanitize(v)) for k, v in obj.items()]
        items.sort(key=_first)
        return dict(items)
    if isinstance(obj, bool | str):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return obj + 0.0 if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        items = [(str(k), sanitize(v)) for k, v in obj.items()]
        return dict(sorted(items, key=_first))
    if isinstance(obj, list | tuple):
        return [sanitize(v) for v in obj]
    if isinstance(obj, set | frozenset):
        return [sanitize(v) for v in sorted(obj, key=repr)]
    if isinstance(obj, bytes | bytearray):
        return bytes(obj).hex()
    if is_dataclass(obj) and not isinstance(obj, type):
        return sanitize(asdict(obj))
    # numpy (without importing it): scalars have .item(), arrays have .tolist()
    tolist = getattr(obj, "tolist", None)
    if callable(tolist):
        return sanitize(tolist())
    item = getattr(obj, "item", None)
    if callable(item):
        return sanitize(item())
    return str(obj)


_first = operator.itemgetter(0)


def _num_text(x: Any, decimals: int) -> str:
    """``_num(x, decimals)`` as ``json`` prints it: ``null`` or the float's repr."""
    v = _num(x, decimals)
    return "null" if v is None else repr(v)


def _sensors_text(sensors: Mapping[str, Any]) -> str:
    """``_ENCODE(sanitize(sensors))``; the pipeline's summary (``{name: {"state": text,
    "age_s": number or None}}``, :meth:`navd.pipeline.Pipeline.sensor_brief`) written
    directly, any other shape through :func:`sanitize`."""
    if type(sensors) is dict and all(type(k) is str for k in sensors):
        parts = []
        for name in sorted(sensors):
            v = sensors[name]
            if type(name) is not str or type(v) is not dict or len(v) != 2:
                break
            age, state = v.get("age_s", _NO), v.get("state", _NO)
            if age is None:
                age_t = "null"
            elif type(age) is float:
                age_t = repr(age + 0.0) if age - age == 0.0 else "null"
            else:
                break
            if type(state) is not str and state is not None:
                break
            parts.append(f'{_text(name)}:{{"age_s":{age_t},"state":{_text(state)}}}')
        else:
            return "{" + ",".join(parts) + "}"
    return _ENCODE(sanitize(sensors))


_NO = object()


@functools.lru_cache(maxsize=64)
def _text(s: str | None) -> str:
    """``s`` as JSON (a sensor's name and state: a handful of strings, kept)."""
    return _ENCODE(s)


def dumps(obj: Mapping[str, Any]) -> bytes:
    """Compact, strict JSON (no NaN) + ``\\n``, as UTF-8 bytes."""
    return _ENCODE(obj).encode("utf-8") + b"\n"


#: ``json.dumps`` with these options, its encoder made once (not per datagram)
_ENCODE = json.JSONEncoder(allow_nan=False, ensure_ascii=False, separators=(",", ":")).encode


class JsonFormatter:
    """Solution / status -> JSON datagram bytes (schema ``version`` 1).

    Parameters (keyword)
    --------------------
    source:
        Optional name of this navd instance (e.g. the vehicle), added as ``"source"`` to
        every datagram when given; default None (field omitted).
    """

    #: the solution datagram carries each sensor's state and age
    wants_sensors: ClassVar[bool] = True
    #: the status report goes only to targets with ``status: true``
    status_opt_in: ClassVar[bool] = True

    def __init__(self, source: str | None = None,
                 max_datagram_bytes: int = MAX_DATAGRAM_BYTES) -> None:
        self.source = source
        #: the largest status datagram (bytes): a report is split into parts below it
        self.max_datagram_bytes = max_datagram_bytes
        self._head_of: tuple[str | None, str] | None = None

    @classmethod
    def from_config(cls, target: OutputConfig, source: str | None = None) -> JsonFormatter:
        return cls(source=source)

    def _header(self, kind: str, t_unix: float) -> dict[str, Any]:
        iso, unix = _time_fields(t_unix)
        head: dict[str, Any] = {"type": kind, "version": SCHEMA_VERSION}
        if self.source is not None:
            head["source"] = self.source
        head["t_valid"] = iso
        head["t_valid_unix"] = unix
        return head

    def solution_dict(
        self, sol: Solution, sensors: Mapping[str, Any] | None = None
    ) -> dict[str, Any]:
        """The solution datagram as a dict (fixed key order)."""
        d = self._header("solution", sol.t_valid)
        vel = sol.vel_ned_mps if sol.vel_ned_mps is not None else (None, None, None)
        d.update(
            mode=sol.mode,
            lat_deg=_num(sol.lat_deg, DEC_LATLON),
            lon_deg=_num(sol.lon_deg, DEC_LATLON),
            depth_m=_num(sol.depth_m, DEC_M),
            height_ellipsoid_m=_num(sol.height_ellipsoid_m, DEC_M),
            geoid_sep_m=_num(sol.geoid_sep_m, DEC_M),
            sigma_north_m=_num(sol.sigma_north_m, DEC_M),
            sigma_east_m=_num(sol.sigma_east_m, DEC_M),
            sigma_down_m=_num(sol.sigma_down_m, DEC_M),
            roll_deg=_num(sol.roll_deg, DEC_DEG),
            pitch_deg=_num(sol.pitch_deg, DEC_DEG),
            heading_deg=_num(sol.heading_deg, DEC_DEG),
            vel_north_mps=_num(vel[0], DEC_MPS),
            vel_east_mps=_num(vel[1], DEC_MPS),
            vel_down_mps=_num(vel[2], DEC_MPS),
            sensors=sanitize(sensors or {}),
        )
        return d

    def solution(self, sol: Solution, sensors: Mapping[str, Any] | None = None,
                 ship: ShipPose | None = None) -> bytes:
        """One solution datagram. ``sensors``: per-sensor health summary from the daemon,
        e.g. ``{"dvl": {"state": "ok", "age_s": 0.2}}`` (any JSON-able values).

        The bytes of ``dumps(solution_dict(sol, sensors))``, written directly: the fixed
        keys as text, each number as ``json`` prints it (``float.__repr__``), the sensors
        through the encoder (``tests/test_outputs_json.py`` pins the two equal)."""
        iso, unix = _time_fields(sol.t_valid)
        vel = sol.vel_ned_mps if sol.vel_ned_mps is not None else (None, None, None)
        num = _num_text
        text = "".join((
            self._head, iso, '","t_valid_unix":', repr(unix), ',"mode":',
            _ENCODE(sol.mode), ',"lat_deg":', num(sol.lat_deg, DEC_LATLON),
            ',"lon_deg":', num(sol.lon_deg, DEC_LATLON), ',"depth_m":', num(sol.depth_m, DEC_M),
            ',"height_ellipsoid_m":', num(sol.height_ellipsoid_m, DEC_M),
            ',"geoid_sep_m":', num(sol.geoid_sep_m, DEC_M),
            ',"sigma_north_m":', num(sol.sigma_north_m, DEC_M),
            ',"sigma_east_m":', num(sol.sigma_east_m, DEC_M),
            ',"sigma_down_m":', num(sol.sigma_down_m, DEC_M),
            ',"roll_deg":', num(sol.roll_deg, DEC_DEG),
            ',"pitch_deg":', num(sol.pitch_deg, DEC_DEG),
            ',"heading_deg":', num(sol.heading_deg, DEC_DEG),
            ',"vel_north_mps":', num(vel[0], DEC_MPS), ',"vel_east_mps":', num(vel[1], DEC_MPS),
            ',"vel_down_mps":', num(vel[2], DEC_MPS),
            ',"sensors":', _sensors_text(sensors or {}), "}\n",
        ))  # fmt: skip
        return text.encode("utf-8")

    @property
    def _head(self) -> str:
        """The solution datagram's text up to its time (the same for every solution of
        one ``source``: kept)."""
        kept = self._head_of
        if kept is None or kept[0] != self.source:
            head = _ENCODE(self._header("solution", 0.0))
            kept = self._head_of = (self.source, head[: head.index('"t_valid":"') + 11])
        return kept[1]

    def status_dict(
        self,
        t_unix: float,
        mode: str | None = None,
        sensors: Mapping[str, Any] | None = None,
        counters: Mapping[str, Any] | None = None,
        **sections: Any,
    ) -> dict[str, Any]:
        """The whole status report as one dict (fixed key order): the header, ``sensors``,
        ``counters``, then any further ``sections`` (e.g. ``last_fix``) in the order given.
        :meth:`status` sends it split into datagrams of at most :attr:`max_datagram_bytes`."""
        d = self._header("status", t_unix)
        d["version"] = STATUS_VERSION
        d.update(mode=mode, sensors=sanitize(sensors or {}), counters=sanitize(counters or {}))
        for key, value in sections.items():
            d[key] = sanitize(value)
        return d

    def status(
        self,
        t_unix: float,
        mode: str | None = None,
        sensors: Mapping[str, Any] | None = None,
        counters: Mapping[str, Any] | None = None,
        **sections: Any,
    ) -> list[bytes]:
        """One status report (the daemon sends it every ``status_interval_s``) as the
        datagrams that carry it, each at most :attr:`max_datagram_bytes`: time of the
        report, the tracker mode, per-sensor health, counters and the ``sections``
        (:func:`split_report`; :func:`merge_parts` puts them back together)."""
        return split_report(self.status_dict(t_unix, mode, sensors, counters, **sections),
                            self.max_datagram_bytes)


# --------------------------------------------------------------------------- status parts

_ELLIPSIS = "\u2026"


def _nest(path: tuple[str, ...], value: Any) -> Any:
    for key in reversed(path):
        value = {key: value}
    return value


def _enc(obj: Any) -> bytes:
    """``obj`` as compact JSON bytes, exactly as :func:`dumps` writes it (no newline)."""
    return _ENCODE(obj).encode("utf-8")  # json.dumps's options, its encoder made once


@functools.lru_cache(maxsize=4096)
def _key(key: str) -> bytes:
    """An object key, encoded (the same few dozen keys in every report)."""
    return _enc(key)


def _member_len(path: tuple[str, ...], value: bytes, shared: int = 0) -> int:
    """Bytes of ``"a":{"b":value}``: the piece as a member of an object of its own; with
    ``shared`` leading keys already open (the piece before had the same ones), only the
    rest: ``"b":value}`` inside the open ``"a":{``, whose closing brace is counted."""
    rest = path[shared:]
    return sum(len(_key(k)) + 1 for k in rest) + 2 * (len(rest) - 1) + len(value)


def _shared(a: tuple[str, ...], b: tuple[str, ...]) -> int:
    n = 0
    for x, y in zip(a, b, strict=False):
        if x != y:
            break
        n += 1
    return n


def _pieces(
    value: Any, path: tuple[str, ...], room: int
) -> Iterator[tuple[tuple[str, ...], bytes]]:
    """``(path, encoded subtree)`` in document order: the largest subtrees that fit in
    ``room`` bytes as a member; an object that does not fit is opened key by key. A leaf
    that cannot fit on its own (a very long string or list) is cut down until it does."""
    if isinstance(value, dict) and not path:
        for key, sub in value.items():
            yield from _pieces(sub, (key,), room)
        return
    data = _enc(value)
    if _member_len(path, data) <= room:
        yield path, data
        return
    if isinstance(value, dict):
        for key, sub in value.items():
            yield from _pieces(sub, (*path, key), room)
        return
    if not isinstance(value, str | list):  # a number, bool or null: nothing to cut
        yield path, data
        return
    cut: Any = value
    while True:
        if isinstance(value, str):
            cut = cut[: len(cut) * 3 // 4]
            data = _enc(cut + _ELLIPSIS)
        else:
            cut = cut[: len(cut) * 3 // 4]
            data = _enc(cut)
        if _member_len(path, data) <= room or not cut:
            yield path, data
            return


def _members(pieces: list[tuple[tuple[str, ...], bytes]], depth: int = 0) -> bytes:
    """The members of an object made of ``pieces`` (paths in document order): pieces
    that share a key at ``depth`` go into one nested object under it."""
    out: list[bytes] = []
    i = 0
    while i < len(pieces):
        key = pieces[i][0][depth]
        j = i
        while j < len(pieces) and pieces[j][0][depth] == key:
            j += 1
        group = pieces[i:j]
        if len(group) == 1 and len(group[0][0]) == depth + 1:
            out.append(_key(key) + b":" + group[0][1])
        else:
            out.append(_key(key) + b":{" + _members(group, depth + 1) + b"}")
        i = j
    return b",".join(out)


def split_report(report: Mapping[str, Any], limit: int = MAX_DATAGRAM_BYTES) -> list[bytes]:
    """A status report as datagrams of at most ``limit`` bytes (docs/json-output.md,
    "Status reports in parts"). Every datagram repeats the header (:data:`PART_HEADER`),
    numbers itself (``part`` of ``parts``) and carries ``mode``; the rest of the report
    is cut into the largest subtrees that fit, whatever its keys are, packed in document
    order. Deterministic: the same report gives the same bytes, the bytes :func:`dumps`
    gives for each part. :func:`merge_parts` of the datagrams gives the report back.

    Each subtree is encoded once (twice when it had to be opened) and the parts are
    assembled from those bytes, each part filled to its exact size."""
    head = {k: report[k] for k in PART_HEADER if k in report}
    head.update(part=0, parts=1)
    head["mode"] = report.get("mode")
    body = {k: v for k, v in report.items() if k not in head}
    # the header with numbers no narrower than a real part's, without "}\n"
    base = len(dumps({**head, "part": 99, "parts": 99})) - 2
    room = limit - base - 3  # a comma before the body, the closing brace and newline
    if limit < MIN_DATAGRAM_BYTES or room < 64:
        raise ValueError(f"status datagrams of {limit} bytes are too small (header {base})")
    groups: list[list[tuple[tuple[str, ...], bytes]]] = [[]]
    used = 0
    prev: tuple[str, ...] = ()
    for path, data in _pieces(body, (), room):
        # exact: the comma, then the keys not already open from the piece before
        n = 1 + _member_len(path, data, _shared(path, prev)) if groups[-1] else 0
        if groups[-1] and used + n > room:
            groups.append([])
        if not groups[-1]:
            n = _member_len(path, data)
            used = 0
        groups[-1].append((path, data))
        used += n
        prev = path
    out = []
    for i, group in enumerate(groups):
        head_bytes = dumps({**head, "part": i, "parts": len(groups)})[:-2]
        out.append(head_bytes + (b"," + _members(group) if group else b"") + b"}\n")
    return out


def _merge(into: dict[str, Any], new: Mapping[str, Any]) -> None:
    for key, value in new.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            _merge(into[key], value)
        else:
            into[key] = value


def merge_parts(parts: Iterable[Mapping[str, Any] | bytes]) -> dict[str, Any]:
    """The status report the parts came from (decoded dicts or datagram bytes, any
    order): the deep merge of their bodies under the header, without ``part``/``parts``."""
    docs = [json.loads(p) if isinstance(p, bytes | bytearray) else p for p in parts]
    docs.sort(key=lambda d: int(d.get("part", 0)))
    out: dict[str, Any] = {}
    for doc in docs:
        _merge(out, {k: v for k, v in doc.items() if k not in ("part", "parts")})
    return out


class StatusAssembler:
    """Status reports put back together from their parts as the datagrams arrive (in any
    order). A report whose parts have not all come (one was lost) is dropped once
    :attr:`max_open` newer reports are being assembled; a datagram without ``parts``
    (schema version 1) is a whole report."""

    def __init__(self, max_open: int = 8) -> None:
        self.max_open = max_open
        self._open: dict[tuple[Any, Any], dict[int, Mapping[str, Any]]] = {}
        #: reports dropped incomplete
        self.incomplete = 0

    def add(self, doc: Mapping[str, Any]) -> dict[str, Any] | None:
        """One decoded datagram; the whole report when this was its last missing part."""
        if doc.get("type") != "status":
            return None
        parts = doc.get("parts", 1)
        part = doc.get("part", 0)
        if not isinstance(parts, int) or not isinstance(part, int) or not 0 <= part < parts:
            return None
        key = (doc.get("source"), doc.get("t_valid_unix"))
        got = self._open.setdefault(key, {})
        got[part] = doc
        if len(got) < parts:
            while len(self._open) > self.max_open:
                self._open.pop(next(iter(self._open)))
                self.incomplete += 1
            return None
        del self._open[key]
        return merge_parts(got.values())


def status_reports(docs: Iterable[tuple[_T, Mapping[str, Any]]]) -> list[tuple[_T, dict[str, Any]]]:
    """``(arrival of its last part, report)`` for every complete status report among
    ``(arrival, decoded datagram)`` pairs (other datagrams are skipped)."""
    asm = StatusAssembler()
    out: list[tuple[_T, dict[str, Any]]] = []
    for t, doc in docs:
        report = asm.add(doc)
        if report is not None:
            out.append((t, report))
    return out
