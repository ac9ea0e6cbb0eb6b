"""The navd capture format (``docs/capture-format.md``): what ``navd run`` records and
``navd replay`` reads.

A capture is a directory holding ``manifest.yaml`` and one file per port. A port file is
the 8 bytes ``NAVCAP1\\0`` followed by records, each::

    int64 LE  t_rx_ns   UNIX nanoseconds, UTC, when the chunk was read
    uint32 LE n         number of bytes
    n bytes             exactly as read from the port

A truncated last record (a crash while writing) is ignored on reading, with one warning
line on the ``navd.capture`` logger; everything before it is kept.

The manifest may describe the configuration that shapes navigation (version 1, extended
compatibly): per port ``mounting`` and ``timeout_s`` beside ``driver``/``options``
(whose ``latency_s`` is the port's latency), and a top-level ``navigation`` block with the
``vehicle`` and ``filter`` sections. Readers that do not know these keys ignore them.
"""

from __future__ import annotations

import datetime as dt
import logging
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any, BinaryIO

import yaml

from navd.errors import CaptureError

MAGIC = b"NAVCAP1\0"
RECORD = struct.Struct("<qI")
FORMAT_NAME = "navd-capture"
FORMAT_VERSION = 1
#: no single read from a serial port is anywhere near this; a larger length is corruption
MAX_RECORD = 16 * 1024 * 1024
#: bytes a reader reads at a time: a block's records are held as Python objects (about 3x
#: their bytes) for every port of a merge at once, so a replay's memory stays small
BLOCK = 1 << 16

log = logging.getLogger("navd.capture")


@dataclass(frozen=True)
class Chunk:
    """One read from a port: its receive time (UNIX ns, UTC) and its bytes."""

    t_rx_ns: int
    data: bytes

    @property
    def t_rx(self) -> float:
        return self.t_rx_ns / 1e9


@dataclass
class PortInfo:
    """A port's entry in the manifest. ``mounting`` (``{lever_arm_m: [x, y, z],
    rotation_deg: [r, p, y]}``) and ``timeout_s`` are None when the writer did not know
    them (captures written before they were recorded)."""

    driver: str
    file: str
    options: dict[str, Any] = field(default_factory=dict)
    serial: dict[str, Any] = field(default_factory=dict)
    mounting: dict[str, list[float]] | None = None
    timeout_s: float | None = None

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"driver": self.driver, "file": self.file}
        if self.options:
            d["options"] = dict(self.options)
        if self.serial:
            d["serial"] = dict(self.serial)
        if self.mounting is not None:
            d["mounting"] = {k: list(v) for k, v in self.mounting.items()}
        if self.timeout_s is not None:
            d["timeout_s"] = self.timeout_s
        return d


@dataclass
class Manifest:
    """``manifest.yaml``: format, version, start time, the ports and, when the writer
    knew it, the ``navigation`` block (``{vehicle: {...}, filter: {...}}``)."""

    start_utc: str
    ports: dict[str, PortInfo]
    extra: dict[str, Any] = field(default_factory=dict)
    navigation: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "start_utc": self.start_utc,
            "ports": {name: p.as_dict() for name, p in self.ports.items()},
        }
        if self.navigation is not None:
            d["navigation"] = self.navigation
        d.update(self.extra)
        return d


def utc_iso(t_unix: float) -> str:
    """UNIX seconds -> ISO-8601 UTC with a ``Z`` (microsecond precision)."""
    return (
        dt.datetime.fromtimestamp(t_unix, tz=dt.UTC)
        .isoformat(timespec="microseconds")
        .replace("+00:00", "Z")
    )


def read_manifest(directory: str | os.PathLike[str]) -> Manifest:
    """Read and check ``manifest.yaml`` of a capture directory."""
    path = Path(directory) / "manifest.yaml"
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise CaptureError(f"{path}: cannot read manifest: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
        raise CaptureError(f"{path}: not a navd capture manifest (format: {FORMAT_NAME})")
    if doc.get("version") != FORMAT_VERSION:
        raise CaptureError(f"{path}: unsupported version {doc.get('version')!r}")
    ports_doc = doc.get("ports")
    if not isinstance(ports_doc, dict) or not ports_doc:
        raise CaptureError(f"{path}: 'ports' must be a non-empty mapping")
    ports: dict[str, PortInfo] = {}
    for name, p in ports_doc.items():
        if not isinstance(p, dict) or "driver" not in p or "file" not in p:
            raise CaptureError(f"{path}: ports.{name}: needs 'driver' and 'file'")
        mounting = p.get("mounting")
        if mounting is not None and not isinstance(mounting, dict):
            raise CaptureError(f"{path}: ports.{name}.mounting: expected a mapping")
        timeout = p.get("timeout_s")
        if timeout is not None and (isinstance(timeout, bool)
                                    or not isinstance(timeout, (int, float))):
            raise CaptureError(f"{path}: ports.{name}.timeout_s: expected a number")
        ports[str(name)] = PortInfo(
            driver=str(p["driver"]),
            file=str(p["file"]),
            options=dict(p.get("options") or {}),
            serial=dict(p.get("serial") or {}),
            mounting=dict(mounting) if mounting is not None else None,
            timeout_s=float(timeout) if timeout is not None else None,
        )
    nav = doc.get("navigation")
    if nav is not None and not isinstance(nav, dict):
        raise CaptureError(f"{path}: navigation: expected a mapping")
    known = ("format", "version", "start_utc", "ports", "navigation")
    extra = {k: v for k, v in doc.items() if k not in known}
    return Manifest(start_utc=str(doc.get("start_utc", "")), ports=ports, extra=extra,
                    navigation=nav)


class _ManifestDumper(yaml.SafeDumper):
    """Safe YAML with short lists of numbers in flow style (``[0.6, 0.1, 0.5]``)."""


def _represent_list(dumper: yaml.SafeDumper, data: Any) -> yaml.Node:
    flow = len(data) <= 8 and all(isinstance(v, (int, float)) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_ManifestDumper.add_representer(list, _represent_list)
_ManifestDumper.add_representer(tuple, _represent_list)


def dump_yaml(doc: Any) -> str:
    """``doc`` as the manifest writes YAML (key order kept, number lists in flow style)."""
    return yaml.dump(doc, Dumper=_ManifestDumper, sort_keys=False)


def write_manifest(directory: str | os.PathLike[str], manifest: Manifest) -> None:
    """Write ``manifest.yaml`` atomically (temp file + rename)."""
    path = Path(directory) / "manifest.yaml"
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(dump_yaml(manifest.as_dict()), encoding="utf-8")
    os.replace(tmp, path)


class CaptureWriter:
    """Append chunks to one port file. ``write`` buffers; ``flush`` pushes to the kernel.

    Opened in append mode: an existing file keeps its contents (the magic is written only
    to an empty file). Use as a context manager or call :meth:`close`.
    """

    def __init__(self, target: str | os.PathLike[str] | BinaryIO) -> None:
        if isinstance(target, (str, os.PathLike)):
            self._f: IO[bytes] = open(target, "ab")  # noqa: SIM115 - closed in close()
            self._owns = True
        else:
            self._f = target
            self._owns = False
        if self._f.tell() == 0:
            self._f.write(MAGIC)
        self.bytes_written = 0

    def write(self, t_rx_ns: int, data: bytes) -> None:
        self._f.write(RECORD.pack(t_rx_ns, len(data)))
        self._f.write(data)
        self.bytes_written += RECORD.size + len(data)

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.flush()
        if self._owns:
            self._f.close()

    def __enter__(self) -> CaptureWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class CaptureReader:
    """Iterate the chunks of one port file. A truncated last record is ignored with one
    warning line on the ``navd.capture`` logger (``self.truncated`` is then True, and
    ``self.truncation`` says what was cut); ``quiet`` leaves the line out. A missing file or
    one too short or wrong for the magic raises :class:`~navd.errors.CaptureError`."""

    def __init__(self, source: str | os.PathLike[str] | BinaryIO, quiet: bool = False) -> None:
        if isinstance(source, (str, os.PathLike)):
            self.name = str(source)
            try:
                self._f: IO[bytes] = open(source, "rb")  # noqa: SIM115 - closed in close()
            except FileNotFoundError:
                raise CaptureError(f"{self.name}: missing (the manifest lists it)") from None
            except OSError as exc:
                raise CaptureError(f"{self.name}: cannot open: {exc.strerror or exc}") from None
            self._owns = True
        else:
            self._f = source
            self._owns = False
            self.name = getattr(source, "name", "<stream>")
        self.truncated = False
        self.truncation: str | None = None
        self.quiet = quiet
        magic = self._f.read(len(MAGIC))
        if magic != MAGIC:
            if self._owns:
                self._f.close()
            if MAGIC.startswith(magic):
                what = "empty" if not magic else f"truncated magic ({len(magic)} of 8 bytes)"
                raise CaptureError(f"{self.name}: not a navd capture file ({what})")
            raise CaptureError(f"{self.name}: not a navd capture file (bad magic {magic!r})")

    def __iter__(self) -> Iterator[Chunk]:
        for t_ns, data in self.records():
            yield Chunk(t_ns, data)

    def records(self, block: int = BLOCK) -> Iterator[tuple[int, bytes]]:
        """``(t_rx_ns, data)`` of every record, read in blocks of ``block`` bytes (no
        per-record read call, no Chunk object)."""
        for ts, datas in self.blocks(block):
            yield from zip(ts, datas, strict=True)

    def blocks(self, block: int = BLOCK) -> Iterator[tuple[list[int], list[bytes]]]:
        """The records as they are read, ``block`` bytes at a time: per block read, the
        stamps (``t_rx_ns``) and the data of the records it completes, in file order
        (replay's fast path: one generator step per block, not per record). Every list
        holds at least one record; a truncated last record ends it as :meth:`records`
        says."""
        f = self._f
        unpack_from = RECORD.unpack_from
        hsize = RECORD.size
        buf = b""
        pos = 0
        eof = False
        while True:
            ts: list[int] = []
            datas: list[bytes] = []
            if len(buf) - pos < hsize and not eof:
                more = f.read(block)
                eof = not more
                buf = buf[pos:] + more
                pos = 0
            n_buf = len(buf)
            # every record wholly in the buffer
            while n_buf - pos >= hsize:
                t_ns, n = unpack_from(buf, pos)
                end = pos + hsize + n
                if end > n_buf or n > MAX_RECORD:
                    break
                ts.append(t_ns)
                datas.append(buf[pos + hsize : end])
                pos = end
            if ts:
                yield ts, datas
                continue
            # the record at pos is not whole in the buffer (or its length is corrupt)
            if n_buf - pos < hsize:
                if eof:
                    if n_buf > pos:
                        self._truncated("record header")
                    return
                continue  # read more
            t_ns, n = unpack_from(buf, pos)
            if n > MAX_RECORD:
                self._truncated(f"record length {n} (corrupt)")
                return
            end = pos + hsize + n
            while end > len(buf) and not eof:
                more = f.read(max(block, end - len(buf)))
                eof = not more
                buf = buf[pos:] + more
                end -= pos
                pos = 0
            if end > len(buf):
                self._truncated(f"record of {n} bytes, {len(buf) - pos - hsize} present")
                return

    def _truncated(self, what: str) -> None:
        self.truncated = True
        self.truncation = f"truncated last {what} ignored"
        if not self.quiet:
            log.warning("%s: %s", self.name, self.truncation)

    def close(self) -> None:
        if self._owns:
            self._f.close()

    def __enter__(self) -> CaptureReader:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def read_chunks(path: str | os.PathLike[str]) -> list[Chunk]:
    """All chunks of one port file."""
    with CaptureReader(path) as r:
        return list(r)


def write_capture(
    directory: str | os.PathLike[str],
    ports: dict[str, tuple[PortInfo, list[Chunk]]],
    start_utc: str | None = None,
    extra: dict[str, Any] | None = None,
    navigation: dict[str, Any] | None = None,
) -> Manifest:
    """Write a whole capture directory at once (the simulator and tests use this)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    if start_utc is None:
        first = [c.t_rx for _, chunks in ports.values() for c in chunks[:1]]
        start_utc = utc_iso(min(first)) if first else utc_iso(0.0)
    infos: dict[str, PortInfo] = {}
    for name, (info, chunks) in ports.items():
        path = d / info.file
        if path.exists():
            path.unlink()
        with CaptureWriter(path) as w:
            for c in chunks:
                w.write(c.t_rx_ns, c.data)
        infos[name] = info
    manifest = Manifest(start_utc=start_utc, ports=infos, extra=dict(extra or {}),
                        navigation=navigation)
    write_manifest(d, manifest)
    return manifest


def iter_merged(directory: str | os.PathLike[str]) -> Iterator[tuple[str, Chunk]]:
    """Every chunk of every port of a capture, merged in time order ``(port, chunk)``.

    Ties are broken by the manifest's port order, then by file order, so the merge is
    deterministic.
    """
    for name, t_ns, data in iter_merged_records(directory):
        yield name, Chunk(t_ns, data)


def iter_merged_records(directory: str | os.PathLike[str],
                        quiet: bool = False) -> Iterator[tuple[str, int, bytes]]:
    """:func:`iter_merged` as ``(port, t_rx_ns, data)`` tuples; ``quiet``: no warning
    line for a truncated last record (the caller says it)."""
    return _merged(directory, quiet, False)


def iter_merged_chunks(directory: str | os.PathLike[str],
                       quiet: bool = False) -> Iterator[tuple[str, bytes, float]]:
    """:func:`iter_merged` as ``(port, data, t_rx)`` with ``t_rx = t_rx_ns / 1e9`` (UNIX
    s): what the pipeline is fed (replay's fast path)."""
    return _merged(directory, quiet, True)


def _merged(directory: str | os.PathLike[str], quiet: bool,
            seconds: bool) -> Iterator[tuple[str, Any, Any]]:
    """The k-way merge of every port's records by stamp, ties in manifest order, then in
    file order: exactly ``heapq.merge`` of the ports' record streams (the same heap of
    ``(stamp, port index)`` heads, so the same order for any input, sorted or not), in one
    generator over each port's blocks (:meth:`CaptureReader.blocks`) instead of a
    generator chain per record."""
    import heapq

    manifest = read_manifest(directory)
    readers: list[tuple[str, CaptureReader]] = []
    try:
        for name, info in manifest.ports.items():
            readers.append((name, CaptureReader(Path(directory) / info.file, quiet=quiet)))
        names = [name for name, _ in readers]
        its = [r.blocks() for _, r in readers]
        # per port: its current block's stamps, data, (seconds) and the next index
        cur: list[list[Any]] = []
        heap: list[tuple[int, int]] = []
        for idx, it in enumerate(its):
            blk = next(it, None)
            if blk is None:
                cur.append([])
                continue
            ts, datas = blk
            cur.append([ts, datas, [t / 1e9 for t in ts] if seconds else None, 0])
            heap.append((ts[0], idx))
        heapq.heapify(heap)
        heapreplace, heappop = heapq.heapreplace, heapq.heappop
        while heap:
            t_ns, idx = heap[0]
            c = cur[idx]
            ts, datas, secs, k = c
            if seconds:
                yield names[idx], datas[k], secs[k]
            else:
                yield names[idx], t_ns, datas[k]
            k += 1
            if k == len(ts):
                blk = next(its[idx], None)
                if blk is None:
                    heappop(heap)
                    continue
                ts, datas = blk
                c[0], c[1] = ts, datas
                if seconds:
                    c[2] = [t / 1e9 for t in ts]
                k = 0
            c[3] = k
            heapreplace(heap, (ts[k], idx))
    finally:
        for _, r in readers:
            r.close()


def recording_bytes(directory: str | os.PathLike[str]) -> dict[str, bytes]:
    """Every byte of every port of a recording (the daemon's capture directory holding
    rotated segments, each a capture directory), segments in name order (their names
    start with the UTC time). A truncated tail record is ignored, silently."""
    out: dict[str, bytearray] = {}
    for seg in sorted(p for p in Path(directory).iterdir() if p.is_dir()):
        manifest = read_manifest(seg)
        for name, info in manifest.ports.items():
            with CaptureReader(seg / info.file, quiet=True) as r:
                out.setdefault(name, bytearray()).extend(b"".join(c.data for c in r))
    return {k: bytes(v) for k, v in out.items()}
