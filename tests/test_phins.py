"""iXblue PHINS Standard protocol: the real cycle field by field, signs, alignment and
clock status, cycle completion, exact re-encoding, properties."""

from __future__ import annotations

import calendar
import importlib.util
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import make_decoder
from drivers.base import nmea_frame
from drivers.messages import ImuSample, Message
from drivers.phins import ORDER, PhinsDecoder, encode, encode_sentence
from tests.chunks import feed_chunks
from tests.upstream import upstream

FIX = Path(__file__).resolve().parents[1] / "fixtures" / "phins"
HYP = settings(max_examples=200, deadline=None)
DAY = calendar.timegm((2024, 6, 1, 0, 0, 0))
T = DAY + 9 * 3600.0


def real_cycle() -> bytes:
    return upstream("vendors/ixblue-phins-standard.log").read_bytes()


def test_real_cycle_every_field() -> None:
    d = PhinsDecoder(latency_s=0.01)
    (s,) = d.feed(real_cycle(), T)
    assert isinstance(s, ImuSample)
    assert s.heading_deg == 116.581  # $HEHDT,116.581,T
    assert s.roll_deg == -1.641  # ATITUD roll -1.641: port up is + for iXblue and navd
    assert s.pitch_deg == 0.490  # ATITUD pitch -0.490, iXblue + bow down: bow up 0.49
    assert (s.heading_sigma_deg, s.roll_sigma_deg, s.pitch_sigma_deg) == (1.997, 0.082, 0.101)
    assert s.aligning  # ALGSTS 00000045: navigation | fine alignment | zero altitude
    assert s.status_word == 0x00004000_00000045
    r = s.reported
    assert r["POSITI"] == (53.10245714, 8.83994382, -0.115)
    assert r["SPEED_"] == (-0.802, -1.243, 0.0)  # east, north, up
    assert r["UTMWGS"] == ("U", 32, 489284.019, 5883680.109, -0.115)
    assert r["HEAVE_"] == (-0.0, -0.0, 0.014)
    assert r["TIME__"] == (((0 * 60 + 33) * 60 + 56) * 1_000_000 + 16693,)
    assert r["STDPOS"] == (20563.20, 18004.65, 50.00)  # unaligned: km-sized sigmas
    assert r["STDSPD"] == (19.747, 13.032, 10.002)
    assert r["ALGSTS"] == (0x45, 0x4000) and r["STATUS"] == (0, 0)
    assert r["HT_STS"] == (0xFFFD5551,)
    # TIME__ (00:33:56.016693) is a free-running clock: STATUS says no UTC input
    assert s.utc_unix == DAY + 33 * 60 + 56.016693
    assert s.t_valid == T - 0.01 and s.t_rx == T
    assert d.stats.frames == 13 and d.stats.messages == 1
    assert d.stats.reasons == {"phins.aligning": 1}


def test_real_utm_is_the_position_by_pyproj() -> None:
    """UTMWGS is POSITI in zone 32 (east, north): checks the field order of both."""
    from pyproj import Transformer

    (s,) = PhinsDecoder().feed(real_cycle(), T)
    lat, lon, _ = s.reported["POSITI"]
    e, n = Transformer.from_crs(4326, 32632, always_xy=True).transform(lon, lat)
    _band, _zone, east, north, _alt = s.reported["UTMWGS"]
    assert abs(e - east) < 2e-3 and abs(n - north) < 2e-3  # POSITI has 1e-8 deg = 1.1 mm


def test_real_cycle_reencodes_exactly() -> None:
    (s,) = PhinsDecoder().feed(real_cycle(), T)
    assert encode(s) == real_cycle()


def test_sign_conventions() -> None:
    """iXblue: roll + port up (= starboard down, navd +), pitch + bow down (navd -)."""
    body = encode_sentence("HEHDT", (10.0, "T")) + encode_sentence("ATITUD", (5.0, 2.0))
    (s,) = PhinsDecoder(cycle_end="ATITUD").feed(body, T)
    assert (s.roll_deg, s.pitch_deg, s.heading_deg) == (5.0, -2.0, 10.0)


def _cycle(t_utc: float, algsts: int = 1, status_msb: int = 0x200, hdg: float = 90.0) -> bytes:
    s = ImuSample(T, t_utc, utc_unix=t_utc, roll_deg=1.0, pitch_deg=2.0, heading_deg=hdg,
                  heading_sigma_deg=0.01, roll_sigma_deg=0.002, pitch_sigma_deg=0.003,
                  reported={"ALGSTS": (algsts, 0), "STATUS": (0, status_msb),
                            "HT_STS": (0x1,)})  # fmt: skip
    return encode(s)


def test_time_of_validity_from_time_when_on_utc() -> None:
    t = T - 0.123456
    (s,) = PhinsDecoder(latency_s=0.5).feed(_cycle(t), T)
    assert s.t_valid == t and not s.aligning  # STATUS: UTC detected
    (s,) = PhinsDecoder(latency_s=0.5).feed(_cycle(t, status_msb=0), T)
    assert s.t_valid == T - 0.5  # no UTC: the receive time
    (s,) = PhinsDecoder(latency_s=0.5, time_source="sensor").feed(_cycle(t, status_msb=0), T)
    assert s.t_valid == t
    (s,) = PhinsDecoder(latency_s=0.5, time_source="rx").feed(_cycle(t), T)
    assert s.t_valid == T - 0.5


def test_alignment_and_invalid_attitude() -> None:
    for bits, aligning in ((0x1, False), (0x2, True), (0x4, True), (0x5, True)):
        (s,) = PhinsDecoder().feed(_cycle(T, algsts=bits), T)
        assert s.aligning is aligning
    (s,) = PhinsDecoder().feed(_cycle(T, status_msb=0x20200), T)  # HRP not valid
    assert s.roll_deg is s.pitch_deg is s.heading_deg is None
    assert s.reported["ATITUD"] == (1.0, -2.0)  # kept as on the wire


def test_cycle_completion_and_latency() -> None:
    """The sample goes out at the cycle's last sentence; a cycle whose last sentence is
    lost goes out at the next HEHDT; cycle_end=ATITUD goes out at the attitude."""
    cycle = _cycle(T)
    d = PhinsDecoder()
    lines = cycle.splitlines(keepends=True)
    assert lines[-1].startswith(b"$PIXSE,HT_STS")
    assert d.feed(b"".join(lines[:-1]), T) == []  # waits for HT_STS ...
    assert len(d.feed(lines[-1], T + 0.001)) == 1  # ... and goes at once
    # HT_STS lost: the next HEHDT closes the cycle
    d = PhinsDecoder()
    assert d.feed(b"".join(lines[:-1]), T) == []
    (s,) = d.feed(lines[0], T + 0.1)
    assert s.t_rx == T and d.stats.reasons["phins.cycle_closed_early"] == 1
    # lowest latency: emitted at ATITUD, the sigmas and status words carried over
    d = PhinsDecoder(cycle_end="ATITUD")
    first = d.feed(cycle, T)
    assert len(first) == 1 and first[0].heading_sigma_deg is None  # STDHRP not yet seen
    (s,) = d.feed(cycle, T + 0.1)
    assert s.heading_sigma_deg == 0.01 and not s.aligning
    assert d.stats.reasons["phins.cycle_without_attitude"] == 1
    # a repeated sentence closes an open cycle (no HEHDT configured)
    d = PhinsDecoder()
    att = encode_sentence("ATITUD", (1.0, 1.0))
    assert d.feed(att, T) == [] and len(d.feed(att, T)) == 1


@pytest.mark.parametrize(
    "opts", [{"cycle_end": "GPGGA"}, {"time_source": "gps"}, {"latency_s": -1.0}]
)
def test_bad_options_are_value_errors(opts: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        make_decoder("phins", **opts)


@pytest.mark.parametrize(
    "body",
    [
        "HEHDT,116.581,M",  # not true heading
        "PIXSE,ATITUD,-1.641",  # short
        "PIXSE,ATITUD,nan,1.0",  # not finite
        "PIXSE,ALGSTS,0045,00004000",  # not 8 hex digits
        "PIXSE,UTMWGS,U,99,489284.019,5883680.109,-0.115",  # zone
        "PIXSE,TIME__,253356.016693",  # time
    ],
)
def test_bad_fields_are_parse_errors(body: str) -> None:
    d = PhinsDecoder()
    assert d.feed(nmea_frame(body), T) == []
    assert d.stats.parse_errors == 1


def test_unknown_sentences_counted() -> None:
    d = PhinsDecoder()
    d.feed(nmea_frame("PIXSE,GPSIN_,1,2,3") + nmea_frame("GPGGA,1,2"), T)
    assert d.stats.unknown_records == 2 and "unknown:PIXSE,GPSIN_" in d.stats.reasons


def test_fixture_cycles() -> None:
    d = PhinsDecoder()
    msgs = d.feed((FIX / "phins-aligned-cycles.txt").read_bytes(), DAY + 9 * 3600.0 + 5)
    assert len(msgs) == 20 and [m.aligning for m in msgs] == [True] * 2 + [False] * 18
    assert all(m.t_valid == DAY + 9 * 3600 + 0.1 * k for k, m in enumerate(msgs))
    assert msgs[4].heading_deg == 0.0  # 355 + 5 * 1.25, wrapped


# --------------------------------------------------------------------------- properties

thou = st.integers(-179_999, 180_000).map(lambda k: k / 1000)
pitch = st.integers(-90_000, 90_000).map(lambda k: k / 1000)
hdg = st.integers(0, 359_999).map(lambda k: k / 1000)
sig = st.integers(0, 99_999).map(lambda k: k / 1000)
words = st.integers(0, 0xFFFFFFFF)


@st.composite
def samples(draw: st.DrawFn) -> ImuSample:
    t_us = draw(st.integers(-39_600_000_000, 39_600_000_000))
    t = (round(T * 1e6) + t_us) / 1e6
    alg = (draw(words), draw(words))
    status = (draw(words), draw(words) | 0x200)  # on UTC, so t_valid is TIME__
    extra = draw(st.fixed_dictionaries({}, optional={
        "POSITI": st.tuples(st.just(43.1), st.just(5.9), thou),
        "SPEED_": st.tuples(thou, thou, thou),
        "HEAVE_": st.tuples(thou, thou, thou),
        "STDPOS": st.tuples(st.just(1.25), st.just(2.5), st.just(0.5)),
        "STDSPD": st.tuples(sig, sig, sig),
    }))  # fmt: skip
    hrp_ok = not status[1] & 0x20000
    r, p, h = draw(thou), draw(pitch), draw(hdg)
    sh, sr, sp = draw(sig), draw(sig), draw(sig)
    rep: dict[str, Any] = {"HEHDT": (h, "T"), "ATITUD": (r, -p), **extra,
                           "TIME__": (round(t * 1e6) % 86_400_000_000,),
                           "STDHRP": (sh, sr, sp), "ALGSTS": alg, "STATUS": status,
                           "HT_STS": (draw(words),)}  # fmt: skip
    return ImuSample(
        T, t, utc_unix=t, roll_deg=r if hrp_ok else None, pitch_deg=p if hrp_ok else None,
        heading_deg=h if hrp_ok else None, status_word=alg[1] << 32 | alg[0],
        reported_frame="iXblue", reported={k: rep[k] for k in ORDER if k in rep},
        heading_sigma_deg=sh, roll_sigma_deg=sr, pitch_sigma_deg=sp,
        aligning=bool(alg[0] & 6),
    )  # fmt: skip


@HYP
@given(samples())
def test_round_trip(s: ImuSample) -> None:
    d = PhinsDecoder()
    (got,) = d.feed(encode(s), T)
    assert got == s
    assert encode(got) == encode(s)


def _feed_chunks(data: bytes, cuts: list[int]) -> tuple[list[Message], dict[str, Any]]:
    out, stats = feed_chunks(PhinsDecoder, data, cuts, T)
    return [replace(m, t_rx=0.0) for m in out], stats


@HYP
@given(st.lists(st.integers(0, 10**6), max_size=30))
def test_chunking_invariance(cuts: list[int]) -> None:
    data = b"\x01\x02$PIX" + (FIX / "phins-aligned-cycles.txt").read_bytes()
    assert _feed_chunks(data, cuts) == _feed_chunks(data, [])


@HYP
@given(st.binary(max_size=2000), st.lists(st.integers(0, 4000), max_size=10))
def test_random_bytes_never_raise(data: bytes, cuts: list[int]) -> None:
    _, stats = _feed_chunks(data, cuts)
    assert not any(k.startswith("internal") for k in stats["reasons"])


def test_fixtures_are_what_the_script_makes() -> None:
    spec = importlib.util.spec_from_file_location("ph_make_fixtures", FIX / "make_fixtures.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.cycles() == (FIX / "phins-aligned-cycles.txt").read_bytes()
