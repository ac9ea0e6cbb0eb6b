"""The shared framing helpers and the registry."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import drivers
from drivers.base import (
    Field,
    StreamBuffer,
    fast_new,
    finite_float,
    iter_lines,
    nmea_checksum,
    nmea_frame,
    nmea_start,
    parse_fields,
    sigma_float,
    split_nmea,
)
from drivers.messages import DvlEnsemble, DvlWaterProfile


def test_registry_unknown_name_lists_valid_ones() -> None:
    with pytest.raises(drivers.UnknownDriverError, match=r"unknown driver 'rdi_pd9';") as exc:
        drivers.decoder_class("rdi_pd9")
    for name in drivers.REGISTRY:
        assert name in str(exc.value)


def test_checksum_worked_example() -> None:
    # gpsd NMEA Revealed worked checksum: $HEHDT,4.0,T*2B (saab-r4.log)
    assert nmea_checksum(b"HEHDT,4.0,T") == 0x2B
    assert nmea_frame("HEHDT,4.0,T") == b"$HEHDT,4.0,T*2B\r\n"


def test_split_nmea_cases() -> None:
    assert split_nmea(b"$HEHDT,4.0,T*2B") == ("HEHDT,4.0,T", "ok")
    assert split_nmea(b"$HEHDT,4.0,T*2b") == ("HEHDT,4.0,T", "ok")  # lower-case hex
    assert split_nmea(b"$HEHDT,4.0,T*2C") == (None, "checksum")
    assert split_nmea(b"$HEHDT,4.0,T") == (None, "no_checksum")
    assert split_nmea(b"$HEHDT,4.0,T", require_checksum=False) == ("HEHDT,4.0,T", "nock")
    assert split_nmea(b"$HE\xffDT*00")[0] is None


def test_checksum_is_the_xor_of_every_byte() -> None:
    """The folded checksum against the byte-by-byte XOR, every length to past the tables."""
    for n in range(1100):
        body = bytes((i * 151 + n * 7) % 256 for i in range(n))
        want = 0
        for b in body:
            want ^= b
        assert nmea_checksum(body) == want, n


def _reference_split(line: bytes, require_checksum: bool) -> tuple[str | None, str]:
    """split_nmea as first written (no short path for the usual ``*hh`` end)."""
    if len(line) < 2 or line[0] not in b"$!":
        return None, "malformed"
    star = line.rfind(b"*")
    if star >= 0 and not line[star + 1 :].strip(b" "):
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
        x = 0
        for b in body:
            x ^= b
        if x != want:
            return None, "checksum"
        status = "ok"
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError:
        return None, "malformed"
    if not text.isprintable():
        return None, "malformed"
    return text, status


@settings(max_examples=500, deadline=None)
@given(
    st.sampled_from([b"$", b"!", b"x", b""]),
    st.lists(st.sampled_from([b"GPHDT", b",", b"4.0", b"T", b"\xff", b"\x07", b"*", b" "]),
             max_size=8).map(b"".join),
    st.sampled_from([b"", b"*", b"* ", b"*  ", b"*\t\t", b"*+1", b"* 1", b"*1 ", b"*zz",
                     b"*2", b"*2CX", b"*2C ", b"*__"]),
    st.booleans(),
    st.booleans(),
)  # fmt: skip
def test_split_nmea_matches_the_reference(
    head: bytes, body: bytes, tail: bytes, fix_checksum: bool, require: bool
) -> None:
    if fix_checksum and tail.startswith(b"*") and len(tail) == 3:
        tail = b"*%02X" % _reference_xor(body)
    line = head + body + tail
    assert split_nmea(line, require) == _reference_split(line, require)


def _reference_xor(body: bytes) -> int:
    x = 0
    for b in body:
        x ^= b
    return x


def test_stream_buffer_times() -> None:
    b = StreamBuffer()
    b.append(b"abc", 1.0)
    b.append(b"def", 2.0)
    assert [b.t_at(i) for i in range(6)] == [1.0] * 3 + [2.0] * 3
    b.consume(4)
    assert bytes(b.data) == b"ef" and b.t_at(0) == 2.0
    b.consume(10)
    assert len(b) == 0
    b.append(b"g", 3.0)
    assert b.t_at(0) == 3.0


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.sampled_from([b"$", b"\r", b"\n", b"a", b"*", b"xyz" * 20]), max_size=200).map(
        b"".join
    )
    | st.binary(max_size=2000),
    st.lists(st.integers(1, 300), max_size=30),
    st.booleans(),
)
def test_iter_lines_chunking_invariant(data: bytes, cuts: list[int], with_start: bool) -> None:
    start = nmea_start if with_start else None

    def run(pieces: list[bytes]) -> list[bytes]:
        b = StreamBuffer()
        out = []
        for p in pieces:
            b.append(p, 0.0)
            out += [line for line, _ in iter_lines(b, 100, start)]
        return out

    pieces, i = [], 0
    for c in cuts:
        pieces.append(data[i : i + c])
        i += c
    pieces.append(data[i:])
    assert run(pieces) == run([data])


def _reference_lines(buf: StreamBuffer, max_len: int, start: Any) -> list[tuple[bytes, float]]:
    """The line framer as it was written first, one line at a time (find the first CR or
    LF, cut overlong runs at the last frame start): the reference the fast framer must
    match line for line, time for time and in what it leaves in the buffer."""
    data = buf.data
    out = []
    while data:
        cr, lf = data.find(b"\r"), data.find(b"\n")
        end = lf if cr < 0 or 0 <= lf < cr else cr
        if end > max_len or (end < 0 and len(data) > max_len):
            cut = max_len
            if start is not None:
                k = start(bytes(data[1 : max_len + 1]))
                if k >= 0:
                    cut = k + 1
            out.append((bytes(data[:cut]), buf.t_at(0)))
            buf.consume(cut)
            continue
        if end < 0:
            break
        line = bytes(data[:end])
        t = buf.t_at(max(start(line), 0) if start is not None and line else 0)
        buf.consume(end + 2 if lf == end + 1 else end + 1)
        if line:
            out.append((line, t))
    return out


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.sampled_from([b"$", b"!", b"\r", b"\n", b"\r\n", b"a", b"*", b"xyz" * 20]),
        max_size=200,
    ).map(b"".join)
    | st.binary(max_size=2000),
    st.lists(st.integers(0, 300), max_size=30),
    st.booleans(),
    st.integers(1, 6),
)
def test_iter_lines_matches_the_line_by_line_reference(
    data: bytes, cuts: list[int], with_start: bool, per_pass: int
) -> None:
    """Chunks appended ``per_pass`` at a time (several chunks, several times in the buffer,
    as a batched feed holds them), framed after each pass: the same lines, the same times
    and the same bytes left as the reference framer."""
    start = nmea_start if with_start else None
    pieces, i = [], 0
    for c in cuts:
        pieces.append(data[i : i + c])
        i += c
    pieces.append(data[i:])
    fast, ref = StreamBuffer(), StreamBuffer()
    got, want = [], []
    for k, p in enumerate(pieces):
        fast.append(p, float(k))
        ref.append(p, float(k))
        if (k + 1) % per_pass == 0 or k == len(pieces) - 1:
            got += iter_lines(fast, 100, start)
            want += _reference_lines(ref, 100, start)
            assert bytes(fast.data) == bytes(ref.data)
            assert [fast.t_at(j) for j in range(len(fast))] == [
                ref.t_at(j) for j in range(len(ref))
            ]
    assert got == want


def test_telegram_after_long_garbage_survives() -> None:
    b = StreamBuffer()
    b.append(b"x" * 420 + b"$" + b"y" * 95 + b"$GPHDT,1.0,T*00\r\n", 1.0)
    lines = [line for line, _ in iter_lines(b, 100, nmea_start)]
    assert lines[-1].endswith(b"$GPHDT,1.0,T*00")


@pytest.mark.parametrize("driver", ["nmea", "xsens_mtdata2", "rdi_pd0"])
def test_feed_skips_decode_passes_that_cannot_complete(driver: str) -> None:
    """Fed byte by byte, a decoder runs its decode pass only when a frame could complete
    (the buffer's ``need`` / ``line_max`` hints), and still yields every message exactly."""
    from tests.upstream import upstream

    rel, size = {
        "nmea": ("nmea/saab-r4.log", 2000),
        "xsens_mtdata2": ("xbus/testdata_1/output.bin", 2000),
        "rdi_pd0": ("pd0/RDI_test01.000", 4000),
    }[driver]
    data = upstream(rel).read_bytes()[:size]
    whole = drivers.make_decoder(driver)
    want = whole.feed(data, 1.0)
    assert want
    dec = drivers.make_decoder(driver)
    passes = 0
    inner = dec._decode

    def counting():  # type: ignore[no-untyped-def]
        nonlocal passes
        passes += 1
        return inner()

    dec._decode = counting  # type: ignore[method-assign]
    got = [m for i in range(len(data)) for m in dec.feed(data[i : i + 1], 1.0)]
    assert got == want
    assert dec.stats.as_dict() == whole.stats.as_dict() | {"bytes_in": len(data)}
    assert passes < len(data) // 4, (passes, len(data))


def test_fast_new_builds_what_the_dataclass_builds_and_takes_groups() -> None:
    names = [f.name for f in dataclasses.fields(DvlEnsemble)]
    values = [float(k) for k in range(len(names))]
    new = fast_new(DvlEnsemble)
    assert new(*values) == DvlEnsemble(*values)
    assert new(1.0, 2.0, 3, "earth", 4.0, 5.0, 6.0, 7.0, 8.0, 9.0) == DvlEnsemble(
        1.0, 2.0, 3, "earth", 4.0, 5.0, 6.0, 7.0, 8.0, 9.0)  # fmt: skip
    grouped = fast_new(DvlEnsemble, groups=["t_rx", ("middle", len(names) - 2), "last"])
    got = grouped(values[0], tuple(values[1:-1]), values[-1])
    assert got == DvlEnsemble(*values) and type(got) is DvlEnsemble
    with pytest.raises(TypeError, match=r"groups fill 4 of DvlWaterProfile's 7 fields"):
        fast_new(DvlWaterProfile, groups=["t_rx", ("rest", 3)])  # 7 fields, 4 filled
    with pytest.raises(TypeError, match=r"fast_new groups need a"):  # no slots: nothing to mirror
        fast_new(dataclasses.make_dataclass("Plain", ["a"]), groups=["a"])


def _reference_parse_fields(
    table: list[Field], fields: list[str], required: int | None
) -> dict[str, Any]:
    """parse_fields as first written (a loop over the table)."""
    n = len(fields)
    need = len(table) if required is None else required
    if n < need:
        raise ValueError(f"{n} fields, need {need}")
    out: dict[str, Any] = {}
    for (name, conv, nullable), raw in zip(table, fields, strict=False):
        raw = raw.strip()
        value = None if not raw else conv(raw)
        if value is None and not nullable:
            raise ValueError(f"{name} missing")
        out[name] = value
    for name, _conv, nullable in table[n:]:
        if not nullable:
            raise ValueError(f"{name} missing")
        out[name] = None
    return out


def _maybe_none(s: str) -> str | None:
    return None if s == "x" else s


_CONVERTERS = [finite_float, sigma_float, int, str, _maybe_none]


@settings(max_examples=400, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 4), st.booleans()), min_size=1, max_size=6),
    st.lists(
        st.sampled_from(["", " ", "1.5", " -2 ", "nan", "inf", "1e999", "x", "7", "abc"]),
        max_size=8,
    ),
    st.integers(-1, 6),
)
def test_parse_fields_matches_the_reference(
    spec: list[tuple[int, bool]], fields: list[str], required: int
) -> None:
    """The compiled field parser against the loop it replaced: the same values, or the same
    error with the same message, for any table, fields and ``required``."""
    table: list[Field] = [(f"f{k}", _CONVERTERS[c], null) for k, (c, null) in enumerate(spec)]
    req = None if required < 0 else min(required, len(table))

    def outcome(fn: Any) -> Any:
        try:
            return fn(table, fields, req)
        except ValueError as exc:
            return ("ValueError", str(exc))

    assert outcome(parse_fields) == outcome(_reference_parse_fields)


def test_stats_as_dict_is_asdict() -> None:
    """DecoderStats / OutputStats.as_dict: dataclasses.asdict's dict, reasons a copy."""
    import dataclasses

    from drivers.base import DecoderStats
    from navd.outputs.transports import OutputStats

    s = DecoderStats(bytes_in=7, frames=2, parse_errors=1)
    s.count("x.y", 3)
    d = s.as_dict()
    assert d == dataclasses.asdict(s) and list(d) == list(dataclasses.asdict(s))
    d["reasons"]["x.y"] = 0
    assert s.reasons == {"x.y": 3}
    o = OutputStats(sent=4, last_error="OSError: x")
    assert o.as_dict() == dataclasses.asdict(o) and list(o.as_dict()) == list(
        dataclasses.asdict(o))
