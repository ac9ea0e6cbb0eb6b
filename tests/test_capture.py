"""The capture format: write -> read byte-identical, truncated tails, manifest checks."""

from __future__ import annotations

import io
import logging
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navd.capture import (
    MAGIC,
    RECORD,
    CaptureReader,
    CaptureWriter,
    Chunk,
    PortInfo,
    iter_merged,
    iter_merged_chunks,
    iter_merged_records,
    read_chunks,
    read_manifest,
    write_capture,
)
from navd.errors import CaptureError

chunks_st = st.lists(
    st.builds(Chunk, st.integers(min_value=-(2**62), max_value=2**62), st.binary(max_size=300)),
    max_size=30,
)


@settings(max_examples=100, deadline=None)
@given(chunks_st)
def test_round_trip_file_like(chunks: list[Chunk]) -> None:
    buf = io.BytesIO()
    w = CaptureWriter(buf)
    for c in chunks:
        w.write(c.t_rx_ns, c.data)
    w.flush()
    buf.seek(0)
    assert list(CaptureReader(buf)) == chunks


def test_round_trip_path_and_append(tmp_path: Path) -> None:
    p = tmp_path / "dvl.navcap"
    with CaptureWriter(p) as w:
        w.write(1, b"abc")
    with CaptureWriter(p) as w:  # re-open appends, no second magic
        w.write(2, b"\x7f\x7f")
    raw = p.read_bytes()
    assert raw.startswith(MAGIC) and raw.count(MAGIC) == 1
    assert read_chunks(p) == [Chunk(1, b"abc"), Chunk(2, b"\x7f\x7f")]


@pytest.mark.parametrize("cut", range(1, RECORD.size + 5))
def test_truncated_last_record_is_ignored_with_one_log_line(
    tmp_path: Path, cut: int, caplog: pytest.LogCaptureFixture
) -> None:
    p = tmp_path / "x.navcap"
    with CaptureWriter(p) as w:
        w.write(10, b"first")
        w.write(20, b"second")
    p.write_bytes(p.read_bytes()[:-cut])
    with caplog.at_level(logging.WARNING, logger="navd.capture"), CaptureReader(p) as r:
        got = list(r)
        assert r.truncated and r.truncation is not None
    assert got == [Chunk(10, b"first")]
    lines = [rec.getMessage() for rec in caplog.records if rec.name == "navd.capture"]
    assert len(lines) == 1 and lines[0].startswith(f"{p}: truncated last record")
    caplog.clear()
    with CaptureReader(p, quiet=True) as r:  # a reader that expects it says nothing
        assert list(r) == got and r.truncated
    assert not caplog.records


def test_bad_magic(tmp_path: Path) -> None:
    p = tmp_path / "x.bin"
    p.write_bytes(b"not a capture")
    with pytest.raises(CaptureError, match="bad magic"):
        CaptureReader(p)
    for n in (0, 3, 7):  # cut inside the magic: said so, not a bad-magic dump
        p.write_bytes(MAGIC[:n])
        with pytest.raises(CaptureError, match="empty" if n == 0 else "truncated magic"):
            CaptureReader(p)
    with pytest.raises(CaptureError, match="missing"):
        CaptureReader(tmp_path / "nope.navcap")


def test_manifest_carries_the_navigation_config_and_old_ones_still_read(
    tmp_path: Path,
) -> None:
    mounting = {"lever_arm_m": [0.6, 0.1, 0.5], "rotation_deg": [180.0, 0.0, 135.0]}
    nav = {"vehicle": {"name": "rov", "usbl_beacon_id": 1}, "filter": {"kind": "fusion"}}
    ports = {"dvl": (PortInfo("rdi_pd0", "dvl.navcap", mounting=mounting, timeout_s=2.0),
                     [Chunk(5, b"a")])}
    write_capture(tmp_path, ports, navigation=nav, extra={"host": "x"})
    text = (tmp_path / "manifest.yaml").read_text()
    assert "rotation_deg: [180.0, 0.0, 135.0]" in text  # short number lists in flow style
    m = read_manifest(tmp_path)
    assert m.ports["dvl"].mounting == mounting and m.ports["dvl"].timeout_s == 2.0
    assert m.navigation == nav and m.extra == {"host": "x"}
    # a manifest written before these keys: still read, nothing invented
    (tmp_path / "manifest.yaml").write_text(
        "format: navd-capture\nversion: 1\nports: {dvl: {driver: rdi_pd0, file: dvl.navcap}}\n"
    )
    old = read_manifest(tmp_path)
    assert old.navigation is None and old.ports["dvl"].mounting is None
    assert old.ports["dvl"].timeout_s is None
    (tmp_path / "manifest.yaml").write_text(
        "format: navd-capture\nversion: 1\nnavigation: [1]\n"
        "ports: {dvl: {driver: rdi_pd0, file: dvl.navcap}}\n"
    )
    with pytest.raises(CaptureError, match="navigation: expected a mapping"):
        read_manifest(tmp_path)


def test_capture_directory_and_merge(tmp_path: Path) -> None:
    ports = {
        "dvl": (
            PortInfo("rdi_pd0", "dvl.navcap", serial={"baud": 115200}),
            [Chunk(5, b"a"), Chunk(30, b"b")],
        ),
        "gps": (
            PortInfo("nmea", "gps.navcap", options={"latency_s": 0.1}),
            [Chunk(5, b"c"), Chunk(10, b"d")],
        ),
    }
    write_capture(tmp_path, ports, start_utc="2026-12-13T00:00:00Z")
    m = read_manifest(tmp_path)
    assert m.ports["gps"].options == {"latency_s": 0.1}
    assert m.ports["dvl"].serial == {"baud": 115200}
    merged = [(n, c.data) for n, c in iter_merged(tmp_path)]
    assert merged == [("dvl", b"a"), ("gps", b"c"), ("gps", b"d"), ("dvl", b"b")]


@settings(max_examples=60, deadline=None)
@given(chunks_st, st.integers(min_value=1, max_value=400), st.integers(min_value=0, max_value=40))
def test_blocks_hold_every_record_whatever_the_block_size(
    chunks: list[Chunk], block: int, cut: int
) -> None:
    """CaptureReader.blocks (replay's fast path) gives the records of records() in order,
    in non-empty lists, for any read size, also with a truncated tail."""
    buf = io.BytesIO()
    w = CaptureWriter(buf)
    for c in chunks:
        w.write(c.t_rx_ns, c.data)
    w.flush()
    raw = buf.getvalue()
    raw = raw[: max(len(MAGIC), len(raw) - cut)]
    want, cut_short = [], False  # the format read record by record, as the doc says
    pos = len(MAGIC)
    while pos < len(raw):
        t, n = RECORD.unpack_from(raw, pos) if len(raw) - pos >= RECORD.size else (0, -1)
        if n < 0 or pos + RECORD.size + n > len(raw):
            cut_short = True
            break
        want.append((t, raw[pos + RECORD.size : pos + RECORD.size + n]))
        pos += RECORD.size + n
    r = CaptureReader(io.BytesIO(raw), quiet=True)
    blocks = list(r.blocks(block))
    assert all(ts and len(ts) == len(ds) for ts, ds in blocks)
    assert [(t, d) for ts, ds in blocks for t, d in zip(ts, ds, strict=True)] == want
    assert r.truncated == cut_short
    assert list(CaptureReader(io.BytesIO(raw), quiet=True).records(block)) == want


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.tuples(st.integers(min_value=0, max_value=20), st.binary(max_size=3)),
                         max_size=40), min_size=1, max_size=5))
def test_merge_is_heapq_merge_for_any_stamps(tmp_path_factory: pytest.TempPathFactory,
                                             ports: list[list[tuple[int, bytes]]]) -> None:
    """The merge of the ports' records is exactly heapq.merge's (ties in manifest order,
    then file order), also for stamps out of order in a file (a hand-made capture)."""
    import heapq
    from operator import itemgetter

    d = tmp_path_factory.mktemp("merge")
    write_capture(d, {f"p{i}": (PortInfo("nmea", f"p{i}.navcap"),
                                [Chunk(t, data) for t, data in recs])
                      for i, recs in enumerate(ports)}, start_utc="2026-12-13T00:00:00Z")
    tagged = [[(f"p{i}", t, data) for t, data in recs] for i, recs in enumerate(ports)]
    want = list(heapq.merge(*tagged, key=itemgetter(1)))
    assert list(iter_merged_records(d)) == want
    assert list(iter_merged_chunks(d)) == [(p, data, t / 1e9) for p, t, data in want]


def test_manifest_errors(tmp_path: Path) -> None:
    (tmp_path / "manifest.yaml").write_text("format: something-else\n")
    with pytest.raises(CaptureError, match="not a navd capture"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.yaml").write_text(
        "format: navd-capture\nversion: 1\nports: {a: {file: x}}\n"
    )
    with pytest.raises(CaptureError, match="needs 'driver'"):
        read_manifest(tmp_path)
