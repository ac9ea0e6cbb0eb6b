"""Teledyne RDI PD0 driver: real captures (against an independent scan and dolfyn's golden
values), framing robustness, the beam transform, and encoder/decoder round trips."""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
import struct
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import drivers
from drivers.base import nmea_frame
from drivers.messages import (
    DvlEnsemble,
    DvlVelocity,
    DvlWaterProfile,
    GnssFix,
    GnssVelocity,
    Heading,
    Message,
)
from drivers.rdi_pd0 import (
    DEFAULT_MAX_ENSEMBLE_BYTES,
    FRAMES,
    Pd0Decoder,
    beam_to_instrument,
    bottom_track_from_wire,
    checksum,
    encode,
    encode_ensemble,
    frame_sections,
    instrument_to_beam,
    make_bottom_track,
    min_sound_speed_mps,
)
from drivers.rdi_pd0_layout import (
    BOTTOM_TRACK,
    BT_HIGH_RES,
    BT_RANGE,
    BT_REQUIRED,
    FIXED_LEADER,
    NAV_PARAMS,
    VARIABLE_LEADER,
    VL_REQUIRED,
    WINRIVER_GGA,
    WINRIVER_NMEA,
)
from drivers.rdi_pd0_nmea import nmea_text_section
from tests.upstream import upstream

GOLDEN = Path(__file__).resolve().parent.parent / "fixtures" / "pd0"  # dolfyn's reading
CAPTURES = ("RDI_withBT.000", "RDI_test01.000", "RDI_7f79.000")
T0 = 1_700_000_000.0


def _read(name: str) -> bytes:
    return upstream(f"pd0/{name}").read_bytes()


def _golden(name: str) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((GOLDEN / (name + ".dolfyn.json")).read_text())
    return data


def scan(b: bytes) -> list[tuple[int, int, int]]:
    """Independent reference scan (docs/protocols.md, PD0): every position holding
    ``7F 7F``/``7F 79`` whose nbytes and checksum check out -> (offset, nbytes, src)."""
    found = []
    for i in range(len(b) - 5):
        if b[i] != 0x7F or b[i + 1] not in (0x7F, 0x79):
            continue
        n = b[i + 2] | b[i + 3] << 8
        if n < 6 or i + n + 2 > len(b):
            continue
        if sum(b[i : i + n]) & 0xFFFF == b[i + n] | b[i + n + 1] << 8:
            found.append((i, n, b[i + 1]))
    return found


def decode_all(b: bytes, **opts: Any) -> tuple[list[Message], Pd0Decoder]:
    d = Pd0Decoder(**opts)
    return d.feed(b, T0), d


def decode_chunked(b: bytes, sizes: list[int]) -> tuple[list[Message], Pd0Decoder]:
    """``b`` fed in chunks of ``sizes`` bytes, cycling through the list."""
    d = Pd0Decoder()
    out: list[Message] = []
    pos = k = 0
    while pos < len(b):
        n = sizes[k % len(sizes)]
        out += d.feed(b[pos : pos + n], T0)
        pos += n
        k += 1
    return out, d


def of(msgs: list[Message], cls: type) -> list[Any]:
    return [m for m in msgs if isinstance(m, cls)]


# --------------------------------------------------------------------------- real captures


@pytest.mark.parametrize("name", CAPTURES)
def test_capture_decodes_every_checksum_valid_ensemble(name: str) -> None:
    b = _read(name)
    ref = scan(b)
    ens_ref = [(i, n) for i, n, src in ref if src == 0x7F]
    n7f79 = sum(1 for _, _, src in ref if src == 0x79)
    # the scan finds no overlapping records: no spurious 7F7F happens to checksum
    ends = [i + n + 2 for i, n, _ in ref]
    assert all(e <= s for e, (s, _, _) in zip(ends, ref[1:], strict=False))
    msgs, d = decode_all(b)
    ens = of(msgs, DvlEnsemble)
    assert len(ens) == len(ens_ref) == d.stats.frames
    assert [m.ensemble_number for m in ens] == [
        b[i + o + 2] | b[i + o + 3] << 8 for i, _ in ens_ref for o in [_vl_offset(b, i)]
    ]
    assert d.stats.reasons.get("pd0.7f79", 0) == n7f79
    assert d.stats.checksum_errors == 0 and d.stats.length_errors == 0
    assert d.stats.parse_errors == 0 and d.stats.unknown_records == 0
    # the partial last ensemble stays buffered, nothing else
    last = ref[-1][0] + ref[-1][1] + 2
    assert len(d.buf) == len(b) - last
    assert d.stats.discarded_bytes == 0


def _vl_offset(b: bytes, i: int) -> int:
    nt = b[i + 5]
    for o in struct.unpack_from(f"<{nt}H", b, i + 6):
        if b[i + o] == 0x80 and b[i + o + 1] == 0:
            return int(o)
    raise AssertionError("no variable leader")


def test_capture_counts_as_documented() -> None:
    # docs/real-captures.md: 1721 ensembles, 901 valid BT; 22; 60 + 122 7F79
    msgs, _ = decode_all(_read("RDI_withBT.000"))
    bts = of(msgs, DvlVelocity)
    assert len(of(msgs, DvlEnsemble)) == len(bts) == len(of(msgs, DvlWaterProfile)) == 1721
    assert sum(1 for m in bts if m.vel_mps is not None) == 901
    # its reference layer is configured (BL80,160,240 dm) but invalid in every ensemble:
    # no water-track message
    assert all(m.kind == "bottom" for m in bts)
    msgs, _ = decode_all(_read("RDI_test01.000"))
    assert len(of(msgs, DvlEnsemble)) == 22 and not of(msgs, DvlVelocity)
    msgs, d = decode_all(_read("RDI_7f79.000"))
    assert len(of(msgs, DvlEnsemble)) == 60 and d.stats.reasons["pd0.7f79"] == 122


@pytest.mark.parametrize(
    ("path", "alignment", "bias", "from_sensor"),
    [
        ("pd0/winriver02.PD0", 0.0, 0.0, True),  # EZ 0x7D: the ADCP's own compass, EB 0
        ("pd0/RDI_test01.000", 0.0, 17.0, True),  # EB 1700: the declination set in the DVL
        ("pd0/RDI_7f79.000", 0.0, -1.87, True),
        ("vendors/whoi-rdi-pd0-pioneer.bin", 0.0, 0.0, False),  # EZ 0x02: heading not its own
    ],
)
def test_heading_alignment_bias_and_source_from_the_fixed_leader(
    path: str, alignment: float, bias: float, from_sensor: bool
) -> None:
    # read by hand from each capture's first fixed leader (bytes 27-30 and 32 in the
    # manual's numbering: EA, EB in hundredths of a degree, EZ's heading bit 0x10)
    msgs, _ = decode_all(upstream(path).read_bytes())
    ens = of(msgs, DvlEnsemble)
    assert ens and all(
        (e.heading_alignment_deg, e.heading_bias_deg, e.heading_from_sensor)
        == (alignment, bias, from_sensor)
        for e in ens
    )


def test_worked_example_first_ensemble_of_rdi_withbt() -> None:
    b = _read("RDI_withBT.000")
    assert b[:20].hex(" ") == "7f 7f 43 02 00 07 14 00 4f 00 90 00 1a 01 60 01 a6 01 ec 01"
    assert checksum(b[:579]) == 0x5A55 and b[579:581] == b"\x55\x5a"
    msgs, _ = decode_all(b)
    first = of(msgs, DvlVelocity)[0]  # first ensemble: the invalid pattern
    assert first.reported_mps == (None, None, None, None)
    assert first.range_m == (None, None, None, None)
    assert first.vel_mps is None and first.altitude_m is None
    ens0 = of(msgs, DvlEnsemble)[0]
    assert ens0.ensemble_number == 1 and ens0.coordinate_frame == "earth"
    assert ens0.firmware == "51.41" and ens0.beam_angle_deg == 20.0 and ens0.convex is True
    assert ens0.num_cells == 17 and ens0.cell_size_m == 1.0 and ens0.bin1_distance_m == 2.09
    assert ens0.blank_m == 0.88 and ens0.num_beams == 4
    assert ens0.heading_deg == 195.38 and ens0.pitch_deg == 2.92 and ens0.roll_deg == -1.28
    assert ens0.transducer_depth_m == 0.2 and ens0.sound_speed_mps == 1480.0
    assert ens0.temperature_c == 7.29 and ens0.salinity_ppt == 35.0
    assert ens0.pressure_dbar == 0.255
    # Y2K RTC 2017-05-24 11:50:13.40, read as UTC
    assert ens0.t_valid == ens0.rtc_unix == 1495626613.4
    good = next(m for m in of(msgs, DvlVelocity) if m.vel_mps is not None)
    assert good.range_m == (6.86, 10.39, 7.53, 9.05)
    assert good.reported_mps == (0.052, 0.062, 0.091, -0.003)
    assert good.vel_mps == (-0.052, -0.062, -0.091)  # vehicle = -bottom, E N U
    assert good.vel_frame == "earth" and good.error_vel_mps == -0.003
    assert good.altitude_m == pytest.approx((6.86 + 10.39 + 7.53 + 9.05) / 4)


def _close(a: float | None, b: float | None, tol: float) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return abs(a - b) <= tol


@pytest.mark.parametrize("name", CAPTURES)
def test_leaders_agree_with_dolfyn(name: str) -> None:
    g = _golden(name)
    msgs, _ = decode_all(_read(name))
    ens = of(msgs, DvlEnsemble)
    assert len(ens) == g["n_ensembles"]
    assert [m.ensemble_number for m in ens] == g["number"]
    fields = {
        "heading": "heading_deg",
        "pitch": "pitch_deg",
        "roll": "roll_deg",
        "temp": "temperature_c",
        "depth": "transducer_depth_m",
        "c_sound": "sound_speed_mps",
        "salinity": "salinity_ppt",
    }
    for k, m in enumerate(ens):
        assert abs(m.t_valid - g["time_unix"][k]) < 0.006, k
        for gk, attr in fields.items():
            assert _close(getattr(m, attr), g[gk][k], 1e-4), (k, gk)
        # dolfyn reads the pressure unsigned; navd signed (RDI_7f79 has small negatives)
        p = m.pressure_dbar
        assert p is not None
        want = g["pressure"][k]
        tol = 1e-3
        if p < 0:  # float32 near 4.29e6 only resolves 0.25 dbar
            want, tol = want - 2**32 / 1000, 0.5
        assert abs(p - want) < tol, k
    a = g["attrs"]
    assert ens[0].beam_angle_deg == a["beam_angle"]
    assert ens[0].convex == (a["beam_pattern"] == "convex")
    assert ens[0].coordinate_frame == {"inst": "instrument"}.get(a["coord_sys"], a["coord_sys"])
    assert ens[0].num_cells == a["n_cells"] and ens[0].cell_size_m == a["cell_size"]
    assert ens[0].bin1_distance_m == pytest.approx(a["bin1_dist_m"])
    assert ens[0].firmware == f"{a['prog_ver']:.2f}"


def test_bottom_track_agrees_with_dolfyn_every_ensemble() -> None:
    g = _golden("RDI_withBT.000")
    msgs, _ = decode_all(_read("RDI_withBT.000"))
    bts = of(msgs, DvlVelocity)
    assert len(bts) == g["n_ensembles"]
    for k, m in enumerate(bts):
        for beam in range(4):
            v = g["vel_bt"][beam][k]  # dolfyn: m/s as on the wire, -32.768 = invalid
            rep = m.reported_mps[beam]
            assert (rep is None) == (abs(v + 32.768) < 1e-4), (k, beam)
            if rep is not None:
                assert abs(rep - v) < 1e-6, (k, beam)
            r = g["dist_bt"][beam][k]  # dolfyn: m, 0 = no bottom
            assert m.range_m is not None
            assert _close(m.range_m[beam], r or None, 1e-6), (k, beam)
            assert m.correlation is not None and m.eval_amplitude is not None
            assert m.percent_good is not None
            assert m.correlation[beam] == g["corr_bt"][beam][k]
            assert m.eval_amplitude[beam] == g["amp_bt"][beam][k]
            assert m.percent_good[beam] == g["prcnt_gd_bt"][beam][k]
        if m.vel_mps is not None:  # vehicle velocity: navd sign = -dolfyn's vel_bt
            for axis in range(3):
                assert abs(m.vel_mps[axis] + g["vel_bt"][axis][k]) < 1e-6


@pytest.mark.parametrize("name", CAPTURES)
def test_water_profile_agrees_with_dolfyn(name: str) -> None:
    g = _golden(name)
    msgs, _ = decode_all(_read(name))
    prof = of(msgs, DvlWaterProfile)
    ens0 = of(msgs, DvlEnsemble)[0]
    assert len(prof) == g["n_ensembles"]
    for j, k in enumerate(g["vel_index"]):
        p = prof[k]
        assert len(p.velocity_mps) == len(g["vel"][j]) == ens0.num_cells
        assert p.cell_size_m == ens0.cell_size_m and p.coordinate_frame == ens0.coordinate_frame
        for cell, want in zip(p.velocity_mps, g["vel"][j], strict=True):
            for got, w in zip(cell, want, strict=True):
                assert _close(got, w, 1e-6), (k, cell, want)


def test_beam_to_instrument_matches_dolfyn_rotation() -> None:
    g = _golden("RDI_test01.000")
    msgs, _ = decode_all(_read("RDI_test01.000"))
    ens0 = of(msgs, DvlEnsemble)[0]
    assert ens0.coordinate_frame == "beam" and ens0.beam_angle_deg is not None
    prof = of(msgs, DvlWaterProfile)
    checked = 0
    for j, k in enumerate(g["vel_index"]):
        for cell, want in zip(prof[k].velocity_mps, g["vel_inst"][j], strict=True):
            if None in cell:
                continue
            b = [float(v) for v in cell if v is not None]
            got = beam_to_instrument(b, ens0.beam_angle_deg, bool(ens0.convex))
            for x, w in zip(got, want, strict=True):
                assert w is not None and abs(x - w) < 2e-6
            checked += 1
    assert checked > 500


def test_partial_first_ensemble_is_skipped_and_the_rest_decode() -> None:
    b = _read("RDI_withBT.000")[:60_000]
    full, _ = decode_all(b)
    cut, d = decode_all(b[300:])  # starts 300 bytes into ensemble 1
    assert cut == full[3:]
    assert d.stats.discarded_bytes == 581 - 300


# --------------------------------------------------------------------------- framing


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(1, 3000), min_size=1, max_size=200))
def test_chunking_invariance_on_real_capture(sizes: list[int]) -> None:
    b = _read("RDI_7f79.000")
    whole, d1 = decode_all(b)
    out, d = decode_chunked(b, sizes)
    assert out == whole
    assert d.stats.frames == d1.stats.frames
    assert d.stats.reasons == d1.stats.reasons


def test_real_capture_fed_byte_by_byte_gives_the_same_and_tracks_t_rx() -> None:
    b = _read("RDI_withBT.000")[: 581 * 4 + 100]
    whole, _ = decode_all(b)
    d = Pd0Decoder(clock="rx", latency_s=0.25)
    out: list[Message] = []
    for i in range(len(b)):
        out += d.feed(b[i : i + 1], float(i))
    ens = of(out, DvlEnsemble)
    assert [m.ensemble_number for m in ens] == [1, 2, 3, 4]
    # t_rx is the arrival time of the ensemble's first byte; rx clock = t_rx - latency
    assert [m.t_rx for m in ens] == [0.0, 581.0, 1162.0, 1743.0]
    assert all(m.t_valid == m.t_rx - 0.25 for m in out if hasattr(m, "t_valid"))
    strip = [type(m)(**{**_asdict(m), "t_rx": 0.0, "t_valid": 0.0}) for m in out]
    assert strip == [type(m)(**{**_asdict(m), "t_rx": 0.0, "t_valid": 0.0}) for m in whole]


def _asdict(m: Any) -> dict[str, Any]:
    return {f: getattr(m, f) for f in m.__dataclass_fields__}


_GARBAGE = st.lists(
    st.one_of(
        st.binary(max_size=40),
        st.sampled_from([b"\x7f", b"\x7f\x7f", b"\x7f\x79", b"\x7f\x7f\xff\x0f\x00\x01"]),
        st.sampled_from([b"\x7f\x7f\x43\x02\x00\x07\x14\x00", b"\x7f\x7f\x00\x10"]),
    ),
    max_size=6,
).map(b"".join)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_GARBAGE, min_size=8, max_size=8), st.integers(1, 700))
def test_garbage_between_valid_ensembles_all_recovered(garbage: list[bytes], cut: int) -> None:
    b = _read("RDI_withBT.000")
    ens = [b[i * 581 : (i + 1) * 581] for i in range(500, 508)]
    # garbage, a truncated ensemble too, between every pair of real ensembles
    stream = b"".join(g + e for g, e in zip(garbage, ens, strict=True))
    stream = ens[0][: min(cut, 580)] + stream
    # a false sync near the end may make the decoder wait for up to max nbytes + 2 more
    # bytes before it can reject it: give it that much (zeros hold no sync byte)
    stream += bytes(DEFAULT_MAX_ENSEMBLE_BYTES + 2)
    msgs, d = decode_all(stream)
    assert [m.ensemble_number for m in of(msgs, DvlEnsemble)] == list(range(501, 509))
    assert not [r for r in d.stats.reasons if "internal" in r]


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=3000), st.lists(st.integers(1, 500), min_size=1, max_size=10))
def test_random_bytes_never_raise_and_chunking_does_not_matter(
    data: bytes, sizes: list[int]
) -> None:
    whole, d1 = decode_all(data)
    out, d = decode_chunked(data, sizes)
    assert out == whole
    assert d.stats.parse_errors == d1.stats.parse_errors == 0
    assert len(d.buf) <= DEFAULT_MAX_ENSEMBLE_BYTES + 2


@settings(max_examples=100, deadline=None)
@given(st.binary(min_size=1, max_size=400))
def test_random_bytes_inside_a_valid_frame_never_raise(payload: bytes) -> None:
    # checksum-valid records with arbitrary sections: the parser must still not fail
    nt = max(1, min(6, len(payload) // 8))
    cuts = sorted({0, *(payload[i] * len(payload) // 256 for i in range(nt))})
    secs = [payload[a:b] for a, b in zip(cuts, [*cuts[1:], len(payload)], strict=True)]
    secs = [s if len(s) >= 2 else s + b"\x00\x00" for s in secs]
    for ids in (b"\x00\x00", b"\x80\x00", b"\x00\x06", b"\x00\x01"):
        rec = frame_sections([ids + s for s in secs])
        d = Pd0Decoder()
        d.feed(rec, T0)
        assert d.stats.frames == 1
        assert not [r for r in d.stats.reasons if "internal" in r]


@pytest.mark.parametrize("bad", [0xFFFF, 0x0FF0, 0x0100, 0x0003])
def test_corrupted_nbytes_loses_only_that_ensemble(bad: int) -> None:
    b = bytearray(_read("RDI_withBT.000")[: 581 * 30])
    k = 10
    struct.pack_into("<H", b, 581 * k + 2, bad)
    msgs, d = decode_all(bytes(b) + bytes(DEFAULT_MAX_ENSEMBLE_BYTES + 2))
    nums = [m.ensemble_number for m in of(msgs, DvlEnsemble)]
    assert nums == [n for n in range(1, 31) if n != k + 1]  # oce#1437: no huge skip
    assert d.stats.checksum_errors + d.stats.length_errors >= 1


def test_nbytes_above_the_configured_maximum_is_rejected_without_waiting() -> None:
    big = _ens(num_cells=200, profile=True, extra=[b"\x00\x02" + bytes(6500)])
    assert len(big) > DEFAULT_MAX_ENSEMBLE_BYTES == 8192
    msgs, d = decode_all(big + _ens())
    assert len(of(msgs, DvlEnsemble)) == 1 and d.stats.length_errors >= 1
    msgs, d = decode_all(big + _ens(), max_ensemble_bytes=16384)
    assert len(of(msgs, DvlEnsemble)) == 2
    msgs, d = decode_all(big[:4000] + _ens(), max_ensemble_bytes=4096)  # a smaller bound
    assert len(of(msgs, DvlEnsemble)) == 1 and d.stats.length_errors >= 1
    with pytest.raises(ValueError, match=r"max_ensemble_bytes must be in 8\.\.65535, got"):
        Pd0Decoder(max_ensemble_bytes=70000)
    with pytest.raises(ValueError, match=r"clock must be 'sensor' or 'rx', got 'gps'"):
        Pd0Decoder(clock="gps")


def test_7f79_record_is_skipped_and_counted() -> None:
    rec = frame_sections([b"\x03\x02" + bytes(60)], sync=0x79)
    msgs, d = decode_all(rec + _ens() + rec)
    assert len(of(msgs, DvlEnsemble)) == 1
    assert d.stats.reasons["pd0.7f79"] == 2 and d.stats.frames == 1


def test_unknown_section_is_skipped_via_the_offset_table() -> None:
    plain = _ens(bt=True)
    odd = _ens(bt=True, extra=[b"\x34\x12" + b"\x7f\x7f\x7f\x79" * 5])
    a, _ = decode_all(plain)
    b, d = decode_all(odd)
    assert a == b and d.stats.unknown_records == 1
    assert d.stats.reasons["pd0.unknown_id:0x1234"] == 1


def test_section_order_and_short_sections_follow_the_offset_table() -> None:
    e = _ensemble()
    bt = make_bottom_track(T0, e.t_valid, (1.0, 2.0, 0.5), "earth", 12.34)
    full = encode_ensemble(e, bt)
    secs = _sections(full)
    fl, vl, btsec = secs[0], secs[1], secs[2][:85]
    # reversed order, 60-byte VL (no Y2K RTC: the 2-digit one is used), 81-byte BT (no MSB)
    rec = frame_sections([btsec[:81], vl[:60], fl])
    msgs, d = decode_all(rec)
    got_e, got_bt = of(msgs, DvlEnsemble)[0], of(msgs, DvlVelocity)[0]
    assert got_e.t_valid == e.t_valid and got_e.heading_deg == e.heading_deg
    assert got_bt.vel_mps == bt.vel_mps and got_bt.range_m == bt.range_m
    # a 58-byte FL (old firmware): beam angle from the system configuration bits
    rec = frame_sections([fl[:58], vl])
    msgs, _ = decode_all(rec)
    assert of(msgs, DvlEnsemble)[0].beam_angle_deg == 20.0
    # a bottom track too short for its core fields is counted, not fatal
    rec = frame_sections([fl, vl, btsec[:30]])
    msgs, d = decode_all(rec)
    assert len(msgs) == 1 and d.stats.reasons["pd0.bt_short"] == 1


def _sections(rec: bytes) -> list[bytes]:
    nb = rec[2] | rec[3] << 8
    offs = struct.unpack_from(f"<{rec[5]}H", rec, 6)
    return [rec[o:e] for o, e in zip(offs, [*offs[1:], nb], strict=True)]


def test_bt_range_msb_and_invalid_rtc_fallback() -> None:
    e = _ensemble()
    bt = make_bottom_track(
        T0, e.t_valid, (0.1, 0.0, 0.0), "earth", (700.0, 655.36, 1.0, None), ensemble_number=70_000
    )
    msgs, _ = decode_all(encode_ensemble(e, bt))
    got = of(msgs, DvlVelocity)[0]
    assert got.range_m == (700.0, 655.36, 1.0, None) and got == bt
    # month 13 in both RTCs: t_valid falls back to the rx clock, and is counted
    rec = bytearray(encode_ensemble(e, bt))
    secs = _sections(bytes(rec))
    vl_at = bytes(rec).index(secs[1])
    rec[vl_at + 5] = 13
    rec[vl_at + 59] = 13
    rec[-2:] = struct.pack("<H", checksum(rec[:-2]))
    d = Pd0Decoder(latency_s=0.5)
    msgs = d.feed(bytes(rec), T0)
    assert all(m.t_valid == T0 - 0.5 for m in msgs if hasattr(m, "t_valid"))
    assert of(msgs, DvlEnsemble)[0].rtc_unix is None
    assert d.stats.reasons["pd0.rtc_invalid"] == 1


# --------------------------------------------------------------------------- bottom track math


@pytest.mark.parametrize("angle,convex", [(20.0, True), (30.0, False), (15.0, True)])
def test_beam_transform_inverse_and_geometry(angle: float, convex: bool) -> None:
    v = (0.3, -0.2, 0.05, 0.01)
    b = instrument_to_beam(v, angle, convex)
    assert beam_to_instrument(b, angle, convex) == pytest.approx(v, abs=1e-12)
    # physics: bottom moving +X (convex, beam 1 leaning to -X) -> beam 1 sees it coming
    th = math.radians(angle)
    c = 1 if convex else -1
    vx = 1.0
    beams = (c * vx * math.sin(th), -c * vx * math.sin(th), 0.0, 0.0)
    assert beam_to_instrument(beams, angle, convex) == pytest.approx((vx, 0, 0, 0), abs=1e-12)


def test_beam_frame_bt_three_beam_solution() -> None:
    raw = [round(x) for x in instrument_to_beam((-500.0, 250.0, 30.0, 0.0), 20.0, True)]
    four = bottom_track_from_wire(T0, T0, 0, raw, [1000] * 4, 20.0, True, True, 1)
    assert four.vel_frame == "instrument" and four.coordinate_frame == "beam"
    assert four.vel_mps == pytest.approx((0.5, -0.25, -0.03), abs=2e-3)
    for k in range(4):
        bad = list(raw)
        bad[k] = -32768
        three = bottom_track_from_wire(T0, T0, 0, bad, [1000] * 4, 20.0, True, True, 1)
        assert three.vel_mps == pytest.approx(four.vel_mps, abs=3e-3)
        assert three.error_vel_mps is None
        no3 = bottom_track_from_wire(T0, T0, 0, bad, [1000] * 4, 20.0, True, False, 1)
        assert no3.vel_mps is None
    two_bad = [-32768, -32768, raw[2], raw[3]]
    assert (
        bottom_track_from_wire(T0, T0, 0, two_bad, [1000] * 4, 20.0, True, True, 1).vel_mps is None
    )


def test_earth_frame_invalid_slots_and_no_bottom() -> None:
    ok = bottom_track_from_wire(T0, T0, 3, [10, 20, 30, -32768], [500] * 4, 20.0, True, True, 1)
    assert ok.vel_mps == (-0.01, -0.02, -0.03) and ok.error_vel_mps is None
    bad = bottom_track_from_wire(T0, T0, 3, [10, -32768, 30, 4], [500] * 4, 20.0, True, True, 1)
    assert bad.vel_mps is None and bad.reported_mps == (0.01, None, 0.03, 0.004)
    nob = bottom_track_from_wire(T0, T0, 3, [10, 20, 30, 4], [0] * 4, 20.0, True, True, 1)
    assert nob.vel_mps is None and nob.altitude_m is None and nob.range_m == (None,) * 4


# --------------------------------------------------------------------------- round trips


def _ensemble(**kw: Any) -> DvlEnsemble:
    base: dict[str, Any] = {
        "t_rx": T0,
        "t_valid": 1_600_000_000.25,
        "ensemble_number": 70_000,
        "coordinate_frame": "earth",
        "heading_deg": 123.45,
        "pitch_deg": -1.5,
        "roll_deg": 2.25,
        "temperature_c": 4.2,
        "transducer_depth_m": 250.3,
        "sound_speed_mps": 1490.0,
        "salinity_ppt": 35.0,
        "pressure_dbar": 252.123,
        "rtc_unix": 1_600_000_000.25,
        "bit_result": 0,
        "firmware": "51.41",
        "beam_angle_deg": 20.0,
        "convex": True,
        "cell_size_m": 1.0,
        "num_cells": 0,
        "bin1_distance_m": 2.09,
        "blank_m": 0.88,
        "num_beams": 4,
        "heading_alignment_deg": 0.0,
        "heading_bias_deg": 0.0,
        "heading_from_sensor": True,
    }
    base.update(kw)
    return DvlEnsemble(**base)


def _ens(num_cells: int = 0, profile: bool = False, bt: bool = False, extra: Any = ()) -> bytes:
    e = _ensemble(num_cells=num_cells)
    p = None
    if profile:
        p = DvlWaterProfile(
            T0, e.t_valid, 70_000, "earth", 1.0, 2.09, ((0.1, 0.2, 0.3, 0.0),) * num_cells
        )
    b = make_bottom_track(T0, e.t_valid, (1.0, 0.0, 0.0)) if bt else None
    return encode_ensemble(e, b, p, extra_sections=extra)


_I16 = st.integers(-32768, 32767)
_U16 = st.integers(0, 65535)


@st.composite
def ensembles(draw: st.DrawFn) -> tuple[DvlEnsemble, DvlVelocity | None, DvlWaterProfile | None]:
    secs = draw(st.integers(631_152_000, 4_102_444_799))  # 1990 .. 2099
    t = secs + draw(st.integers(0, 99)) / 100
    frame = draw(st.sampled_from(FRAMES))
    angle = float(draw(st.integers(1, 89)))
    convex = draw(st.booleans())
    ncells = draw(st.integers(0, 30))
    num = draw(st.integers(0, 2**24 - 1))
    e = DvlEnsemble(
        t_rx=T0,
        t_valid=t,
        ensemble_number=num,
        coordinate_frame=frame,
        heading_deg=draw(_U16) / 100,
        pitch_deg=draw(_I16) / 100,
        roll_deg=draw(_I16) / 100,
        temperature_c=draw(_I16) / 100,
        transducer_depth_m=draw(_U16) / 10,
        sound_speed_mps=float(draw(st.integers(1400, 1600))),  # EC's range
        salinity_ppt=float(draw(_U16)),
        pressure_dbar=draw(st.integers(-(2**31), 2**31 - 1)) / 1000,
        rtc_unix=t,
        bit_result=draw(_U16),
        firmware=f"{draw(st.integers(0, 255))}.{draw(st.integers(0, 99)):02d}",
        beam_angle_deg=angle,
        convex=convex,
        cell_size_m=draw(_U16) / 100,
        num_cells=ncells,
        bin1_distance_m=draw(_U16) / 100,
        blank_m=draw(_U16) / 100,
        num_beams=4,
        heading_alignment_deg=draw(_I16) / 100,
        heading_bias_deg=draw(_I16) / 100,
        heading_from_sensor=draw(st.booleans()),
    )
    bt = None
    if draw(st.booleans()):
        u8x4 = st.tuples(*[st.integers(0, 255)] * 4)
        bt = bottom_track_from_wire(
            T0,
            t,
            FRAMES.index(frame),
            draw(st.lists(_I16, min_size=4, max_size=4)),
            draw(st.lists(st.integers(0, 2**24 - 1) | st.just(0), min_size=4, max_size=4)),
            angle,
            convex,
            True,
            num,
            draw(u8x4),
            draw(u8x4),
            draw(u8x4),
        )
    prof = None
    if draw(st.booleans()):
        v = st.one_of(st.none(), st.integers(-32767, 32767).map(lambda x: x / 1000))
        cells = tuple(draw(st.tuples(v, v, v, v)) for _ in range(ncells))
        prof = DvlWaterProfile(
            T0, t, num, frame, e.cell_size_m or 0.0, e.bin1_distance_m or 0.0, cells
        )
    return e, bt, prof


@settings(max_examples=200, deadline=None)
@given(ensembles())
def test_round_trip_ensemble(
    case: tuple[DvlEnsemble, DvlVelocity | None, DvlWaterProfile | None],
) -> None:
    e, bt, prof = case
    wire = encode_ensemble(e, bt, prof)
    msgs, d = decode_all(wire)
    assert msgs == [m for m in (e, bt, prof) if m is not None]
    assert d.stats.frames == 1 and not d.buf


_VEL = st.floats(-8.0, 8.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    st.one_of(st.none(), st.tuples(_VEL, _VEL, _VEL)),
    st.sampled_from(FRAMES),
    st.one_of(st.none(), st.floats(0.5, 1000.0)),
    st.integers(1_000_000_000, 2_000_000_000),
)
def test_round_trip_bottom_track_alone(
    vel: tuple[float, float, float] | None, frame: str, rng: float | None, secs: int
) -> None:
    bt = make_bottom_track(T0, float(secs), vel, frame, rng, ensemble_number=42)
    msgs, _ = decode_all(encode(bt))
    assert of(msgs, DvlVelocity) == [bt]
    if vel is not None and rng is not None:
        assert bt.vel_mps is not None
        tol = 0.0006 if frame != "beam" else 0.004
        assert bt.vel_mps == pytest.approx(vel, abs=tol)  # navd sign: the vehicle's motion
        assert bt.altitude_m == pytest.approx(rng, abs=0.006)
    else:
        assert bt.vel_mps is None


def test_round_trip_each_message_type_via_encode() -> None:
    e = _ensemble()
    msgs, _ = decode_all(encode(e))
    assert msgs == [e]
    p = DvlWaterProfile(T0, e.t_valid, 5, "beam", 0.5, 1.2, ((0.001, None, -0.5, 2.0),) * 3)
    msgs, _ = decode_all(encode(p))
    assert of(msgs, DvlWaterProfile) == [p]
    with pytest.raises(ValueError, match=r"PD0 field out of range: ushort format requires"):
        encode(_ensemble(heading_deg=700.0))
    with pytest.raises(ValueError, match=r"PD0 carries bottom or water velocity, not"):
        encode(dataclasses.replace(make_bottom_track(T0, T0, (1.0, 0, 0)), kind="surface"))


@settings(max_examples=200, deadline=None)
@given(
    st.one_of(st.none(), st.tuples(_VEL, _VEL, _VEL)),
    st.one_of(st.none(), st.tuples(_VEL, _VEL, _VEL)),
    st.sampled_from(FRAMES),
    st.one_of(st.none(), st.floats(0.5, 1000.0)),
)
def test_round_trip_water_track_in_the_reference_layer(
    water: tuple[float, float, float] | None,
    bottom: tuple[float, float, float] | None,
    frame: str,
    rng: float | None,
) -> None:
    """The reference layer's water-mass velocity comes out as a ``kind="water"`` message
    before the bottom track of the same ensemble, whatever the bottom track says."""
    wt = make_bottom_track(T0, T0 + 1, water, frame, kind="water", ensemble_number=9)
    bt = make_bottom_track(T0, T0 + 1, bottom, frame, rng, ensemble_number=9)
    e = dataclasses.replace(_ensemble(), coordinate_frame=frame, ensemble_number=9,
                            t_valid=T0 + 1, rtc_unix=T0 + 1)
    msgs, d = decode_all(encode_ensemble(e, bt, water=wt))
    vels = of(msgs, DvlVelocity)
    if water is None:  # every slot invalid: nothing to say
        assert vels == [bt]
    else:
        assert vels == [wt, bt]
        assert wt.range_m == (None, None, None, None) and wt.altitude_m is None
        assert wt.vel_mps == pytest.approx(water, abs=0.0006 if frame != "beam" else 0.004)
    assert d.stats.frames == 1
    msgs, _ = decode_all(encode(wt))  # alone: an invalid bottom track carries it
    assert [m.kind for m in of(msgs, DvlVelocity)] == (
        ["water", "bottom"] if water is not None else ["bottom"])


def test_registry_builds_the_decoder() -> None:
    d = drivers.make_decoder("rdi_pd0", clock="rx", latency_s=0.1)
    assert isinstance(d, Pd0Decoder) and d.clock == "rx"


def test_bad_offset_table_is_rejected_early_and_counted() -> None:
    good = _ens(bt=True)
    # a false header with a plausible nbytes but an impossible offset table: rejected as
    # soon as the table is in, so the ensemble right behind it decodes without waiting
    fake = b"\x7f\x7f\x00\x0f\x00\x02\xff\x0f\x0a\x00"
    msgs, d = decode_all(fake + good)
    assert len(of(msgs, DvlEnsemble)) == 1
    assert d.stats.reasons["pd0.bad_offsets"] == 1 and d.stats.discarded_bytes == len(fake)
    # a checksum-valid record whose offset points past nbytes is not an ensemble
    rec = bytearray(frame_sections([b"\x00\x00" + bytes(57)]))
    struct.pack_into("<H", rec, 6, len(rec))
    rec[-2:] = struct.pack("<H", checksum(rec[:-2]))
    msgs, d = decode_all(bytes(rec) + good)
    assert len(of(msgs, DvlEnsemble)) == 1 and d.stats.frames == 1
    assert d.stats.reasons["pd0.bad_offsets"] == 1


# --------------------------------------------------------------------------- layout tables


def test_layout_tables_have_the_documented_sizes() -> None:
    # WorkHorse "PD0 Output Format": FL 59, VL 65, BT 85 bytes; the decoder needs the VL
    # through temperature (28 bytes) and the BT through percent good (44 bytes)
    assert (FIXED_LEADER.size, VARIABLE_LEADER.size, BOTTOM_TRACK.size) == (59, 65, 85)
    assert VARIABLE_LEADER.end("temperature_c") == VL_REQUIRED == 28
    assert BOTTOM_TRACK.end("percent_good") == BT_REQUIRED == 44
    assert FIXED_LEADER.end("beam_angle_deg") == 59 and FIXED_LEADER.end("bin1_distance_m") == 34
    assert BOTTOM_TRACK.end("range_msb") == 81 and VARIABLE_LEADER.end("pressure_dbar") == 52


def test_layouts_read_a_real_ensemble_at_the_manual_offsets() -> None:
    b = _read("RDI_withBT.000")
    # first ensemble: offsets 20 (FL), 79 (VL), 492 (BT, 87 bytes)
    fl = FIXED_LEADER.decode(b, 20, 59)
    # FL bytes 2,3 = 33 29 -> 51.41; 12..13 = 64 00 -> 100 cm; 25 = 1F (EX earth, all bits)
    assert (fl["firmware_version"], fl["firmware_revision"]) == (51, 41)
    assert fl["cell_size_m"] == 1.0 and fl["coordinate_transform"] == 0x1F
    vl = VARIABLE_LEADER.decode(b, 79, 65)
    # VL 18..19 = 52 4C -> 19538 cdeg = 195.38 deg; 14..15 = C8 05 -> 1480 m/s
    assert vl["heading_deg"] == 195.38 and vl["sound_speed_mps"] == 1480.0
    assert b[79 + 18 : 79 + 20] == b"\x52\x4c" and b[79 + 14 : 79 + 16] == b"\xc8\x05"
    # the first ensemble with a valid bottom track: ranges 686, 1039, 753, 905 cm
    msgs, _ = decode_all(b)
    k = next(i for i, m in enumerate(of(msgs, DvlVelocity)) if m.vel_mps is not None)
    start = k * 581 + 492
    r = BOTTOM_TRACK.unpack(b, start, 87)
    assert r[BOTTOM_TRACK.span("range_lsb_cm")] == (686, 1039, 753, 905)
    assert r[BOTTOM_TRACK.span("velocity_mmps")] == (52, 62, 91, -3)


def _raw_value(draw: st.DrawFn, code: str) -> int:
    lo, hi = {"B": (0, 255), "H": (0, 65535), "h": (-32768, 32767)}.get(
        code, (-(2**31), 2**31 - 1) if code == "i" else (0, 2**32 - 1)
    )
    return draw(st.integers(lo, hi))


_LAYOUTS = {
    "fl": FIXED_LEADER,
    "vl": VARIABLE_LEADER,
    "bt": BOTTOM_TRACK,
    "5803": BT_HIGH_RES,
    "5804": BT_RANGE,
    "2013": NAV_PARAMS,
}


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(_LAYOUTS)), st.data())
def test_layout_encode_decode_round_trip(which: str, data: st.DataObject) -> None:
    lay = _LAYOUTS[which]
    values: dict[str, Any] = {}
    for f in lay.fields:
        items = [_raw_value(data.draw, f.code) for _ in range(f.n)]
        if f.invalid is not None and data.draw(st.booleans()):
            items[0] = f.invalid  # the "no data" sentinel decodes as None
        conv = [
            None if x == f.invalid else x if f.divisor is None else x / f.divisor for x in items
        ]
        values[f.name] = conv[0] if f.n == 1 else tuple(conv)
    wire = lay.encode(values)
    assert len(wire) == lay.size
    assert lay.decode(wire, 0, len(wire)) == values
    # a shorter section reads as zero-padded: the fields past its end are 0
    cut = data.draw(st.integers(0, lay.size))
    short = lay.unpack(wire, 0, cut)
    assert short == lay.unpack(wire[:cut] + bytes(lay.size - cut), 0, lay.size)


# --------------------------------------------------------------------------- Pioneer / Tasman


def _vendor(name: str) -> bytes:
    return upstream(f"vendors/{name}").read_bytes()


def test_pioneer_high_resolution_sections_win_over_the_bottom_track() -> None:
    b = _vendor("whoi-rdi-pd0-pioneer.bin")
    # header: 7F 7F CA 01 00 06 -> nbytes 458, 6 data types at 18, 76, 153, 262, 332, 373:
    # 0x0000, 0x0080, 0x0600, 0x5803, 0x5804, 0x2013; no reserved bytes before the checksum
    # (0x2013 runs to nbytes: 85 bytes, its documented size)
    assert b[:6].hex(" ") == "7f 7f ca 01 00 06"
    assert struct.unpack_from("<6H", b, 6) == (18, 76, 153, 262, 332, 373)
    msgs, d = decode_all(b)
    assert d.stats.frames == 1 and d.stats.unknown_records == 0
    assert d.stats.reasons == {"pd0.sound_speed_inconsistent": 1}  # see the WHOI tests
    assert d.stats.parse_errors == 0
    (bt,) = of(msgs, DvlVelocity)
    # 0x0600 (offset 153) velocities, +24: E9 FF F2 FF 12 00 08 00 = -23, -14, 18, 8 mm/s
    assert b[153 + 24 : 153 + 32].hex(" ") == "e9 ff f2 ff 12 00 08 00"
    # 0x5803 (offset 262) BT velocities, +2, i32 in 0.01 mm/s: F7 08 00 00 = 2295,
    # 90 05 00 00 = 1424, F8 F8 FF FF = -1800, E4 FC FF FF = -796; the opposite sign to
    # 0x0600 slot by slot: reported (0x0600's sign) = -0.02295, -0.01424, 0.018, 0.00796
    assert b[262 + 2 : 262 + 18].hex(" ") == (
        "f7 08 00 00 90 05 00 00 f8 f8 ff ff e4 fc ff ff"
    )
    assert bt.reported_mps == (-0.02295, -0.01424, 0.018, 0.00796)
    assert bt.vel_mps == (0.02295, 0.01424, -0.018)  # vehicle = -bottom, instrument XYZ
    assert bt.error_vel_mps == 0.00796 and bt.vel_frame == "instrument"
    # 0x5804 (offset 332) beam ranges, +17, u32 in 0.1 mm: FB 11 02 00 = 135675,
    # F1 31 02 00 = 143857, 83 7C 02 00 = 162947, 0E DA 01 00 = 121358
    assert struct.unpack_from("<4I", b, 332 + 17) == (135675, 143857, 162947, 121358)
    assert bt.range_m == (13.5675, 14.3857, 16.2947, 12.1358)
    # 0x0600's own ranges, +16: 4D 05 9F 05 5D 06 BE 04 = 1357, 1439, 1629, 1214 cm
    assert struct.unpack_from("<4H", b, 153 + 16) == (1357, 1439, 1629, 1214)
    assert bt.altitude_m == pytest.approx((13.5675 + 14.3857 + 16.2947 + 12.1358) / 4)
    # quality from 0x0600, +32..43: correlation FF x4, eval amplitude 33 26 2D 39, %good
    assert bt.correlation == (255,) * 4 and bt.eval_amplitude == (51, 38, 45, 57)
    assert bt.percent_good == (0, 0, 0, 100)


def test_pioneer_layouts_read_what_whoi_reads() -> None:
    b = _vendor("whoi-rdi-pd0-pioneer.bin")
    hr = BT_HIGH_RES.decode(b, 262, 70)
    # +18 BT DMG: 3D 7D FD FF = -164547 (0.01 mm) -> -1.64547 m; +34 WM velocity
    # 00 00 00 80 = -2**31, invalid; +66 speed of sound 00 2F 68 59 = 1,500,000,000
    assert hr["bt_dmg_m"] == (-1.64547, 0.80551, -3.7834, -0.24365)
    assert hr["wm_velocity_mps"] == (None,) * 4 and hr["sound_speed_mps"] == 1500.0
    rng = BT_RANGE.decode(b, 332, 41)
    # +2 slant 73 20 02 00 = 139379 (0.1 mm); +6 axis delta 18 02 00 00 = 536; +14 %good 64
    assert rng["slant_range_m"] == 13.9379 == rng["vertical_range_m"]
    assert rng["axis_delta_range_m"] == 0.0536 and rng["percent_good_4beam"] == 100
    assert rng["max_bt_filter"] == (51, 38, 45, 57)
    assert rng["max_bt_amplitude"] == (156, 134, 154, 155)
    nav = NAV_PARAMS.decode(b, 373, 85)
    # +2 time to bottom E8 01 00 00 = 488 (x 8 carrier cycles; 488 * 8 / 307200 Hz =
    # 0.0127083 s as WHOI's test); +18 BT std dev 08 00 = 8 mm/s; +43 range to the water
    # mass 80 0C = 3200 carrier cycles; +53 BT time of validity A0 0A 01 00 = 68256 us
    assert nav["time_to_bottom_8cycles"] == (488, 512, 568, 446)
    assert nav["bt_std_dev_mps"] == (0.008,) * 4 and nav["range_to_water_mass_cycles"] == 3200
    assert nav["bt_time_of_validity_s"] == (0.068256, 0.067631, 0.066172, 0.069349)


def _pioneer(frame: str, vel: tuple[float, float, float] | None, rng: Any) -> DvlVelocity:
    return make_bottom_track(T0, T0 + 1, vel, frame, rng, ensemble_number=3, high_res=True)


@settings(max_examples=200, deadline=None)
@given(
    st.one_of(st.none(), st.tuples(_VEL, _VEL, _VEL)),
    st.sampled_from(FRAMES),
    st.one_of(st.none(), st.floats(0.5, 1000.0), st.tuples(*[st.floats(0.0, 400.0)] * 4)),
)
def test_round_trip_high_resolution_bottom_track(
    vel: tuple[float, float, float] | None, frame: str, rng: Any
) -> None:
    bt = _pioneer(frame, vel, rng)
    e = dataclasses.replace(_ensemble(), coordinate_frame=frame, ensemble_number=3,
                            t_valid=T0 + 1, rtc_unix=T0 + 1)  # fmt: skip
    msgs, d = decode_all(encode_ensemble(e, bt, high_res=True))
    assert msgs == [e, bt] and d.stats.frames == 1
    assert list(d.stats.reasons) == ([] if bt.vel_mps is not None else ["pd0.no_bottom_lock"])
    assert d.stats.invalid_values == 0  # no bottom lock is the DVL's state, not an error
    msgs, _ = decode_all(encode(bt))  # encode() sees the resolution and writes 0x5803/4
    assert of(msgs, DvlVelocity) == [bt]
    if vel is not None and bt.vel_mps is not None:
        assert bt.vel_mps == pytest.approx(vel, abs=1e-5 if frame != "beam" else 1e-4)


def test_high_resolution_sections_are_preferred_and_checked() -> None:
    e = _ensemble()
    hi = _pioneer("earth", (0.123456, -0.5, 0.01), (12.3456, 12.3457, 12.3458, 12.3459))
    std = make_bottom_track(T0, T0 + 1, (9.0, 9.0, 9.0), "earth", 99.0, ensemble_number=3)
    hr_sec, br_sec = _sections(encode_ensemble(e, hi, high_res=True))[3:5]
    assert hr_sec[:2] == b"\x03\x58" and br_sec[:2] == b"\x04\x58"
    # a 0x0600 that says something else: 0x5803 / 0x5804 win
    msgs, d = decode_all(encode_ensemble(e, std, extra_sections=[hr_sec, br_sec]))
    (got,) = of(msgs, DvlVelocity)
    assert got.reported_mps == hi.reported_mps and got.range_m == hi.range_m
    # too short to hold their fields (the last section gets the 2 reserved bytes too):
    # 0x0600 is used and the sections are counted
    msgs, d = decode_all(encode_ensemble(e, std, extra_sections=[hr_sec[:17], br_sec[:30]]))
    (got,) = of(msgs, DvlVelocity)
    assert got.reported_mps == std.reported_mps and got.range_m == std.range_m
    assert d.stats.reasons == {"pd0.bt_high_res_short": 1, "pd0.bt_range_short": 1}
    # without a bottom-track section they are not used
    msgs, d = decode_all(encode_ensemble(e, extra_sections=[hr_sec, br_sec]))
    assert not of(msgs, DvlVelocity) and d.stats.reasons == {"pd0.bt_high_res_without_bt": 1}


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(1, 700), min_size=1, max_size=50))
def test_chunking_invariance_on_pioneer_ensembles(sizes: list[int]) -> None:
    stream = _vendor("whoi-rdi-pd0-pioneer.bin")
    for k in range(4):
        bt = _pioneer(FRAMES[k], (0.01 * k, -0.2, 0.003), 20.0 + k / 3)
        stream += encode(bt)
    whole, d1 = decode_all(stream)
    out, d = decode_chunked(stream, sizes)
    assert out == whole and d.stats.frames == d1.stats.frames == 5


# --------------------------------------------------------------------------- WinRiver NMEA


def _winriver() -> bytes:
    return _read("winriver02.PD0")


def _ensembles_and_fixes(msgs: list[Message]) -> list[tuple[DvlEnsemble, list[GnssFix]]]:
    groups: list[tuple[DvlEnsemble, list[GnssFix]]] = []
    for m in msgs:
        if isinstance(m, DvlEnsemble):
            groups.append((m, []))
        elif isinstance(m, GnssFix):
            groups[-1][1].append(m)
    return groups


def test_winriver_file_embedded_gga_decoded_with_their_utc() -> None:
    msgs, d = decode_all(_winriver())
    # 75 ensembles; the largest (68 data types, 60 of them NMEA blocks) is 7,293 bytes
    assert d.stats.frames == 75 and d.stats.length_errors == 0 and d.stats.checksum_errors == 0
    fixes = of(msgs, GnssFix)
    # ensembles 1-50 hold 611 binary GGA blocks (0x2022, sentence 104, 10 Hz) and one
    # text GGA each (0x2101) that repeats one of them; ensembles 51-75 hold 60 stale
    # 0x2022 blocks each (a GGA header over leftover bytes) and an empty text GGA
    assert len(fixes) == 611
    assert d.stats.reasons == {
        "pd0.nmea.repeat": 50,
        "pd0.nmea.invalid:0x2022:104": 1500,
        "pd0.nmea.no_sentence": 25,
    }
    assert d.stats.invalid_values == 1500 and d.stats.parse_errors == 0
    assert d.stats.unknown_records == 0
    times = [f.t_valid for f in fixes]
    assert times == sorted(times) and len(set(times)) == 611
    # first block of ensemble 1 (file offset 2013 + 14): "$GPGGA" NUL, "202358.70" NUL,
    # lat 97 E5 C2 B3 8A 75 46 40 = 44.918295355 deg, 'N', lon 5A 64 15 18 3D BF 50 40 =
    # 66.9881038865 deg, 'W', quality 02, 8 satellites, HDOP 00 00 80 3F = 1.0, altitude
    # 91 ED A0 40 = 5.029 (float32), geoid DB F9 E0 C1 = -28.122, DGPS age 66 66 66 40 =
    # 3.6 s, station 87 00 = 135. Dated on the RTC's day (2017-04-06, the RTC reads
    # 16:23:34.96): 2017-04-06T20:23:58.70Z
    b = _winriver()
    blk = b.index(b"\x22\x20\x68\x00")
    assert b[blk + 14 : blk + 31] == b"$GPGGA\x00202358.70\x00"
    assert fixes[0] == GnssFix(
        t_rx=T0, t_valid=1491510238.7, lat_deg=44.91829535499999, lon_deg=-66.9881038865,
        quality=2, num_sats=8, hdop=1.0, alt_msl_m=5.029, geoid_sep_m=-28.122,
        dgps_age_s=3.6, dgps_station="0135", talker="GP", sentence="GGA", antenna="vehicle",
    )  # fmt: skip
    assert fixes[-1].t_valid == 1491510305.7  # 20:25:05.70Z, the 611th
    assert fixes[-1].quality == 1 and fixes[-1].dgps_station == "0000"  # as WinRiver wrote
    # each ensemble's text GGA (0x2101) repeats a binary one of the same time, rounded
    # (WinRiver rewrote it: altitude 5.1 for the block's 5.029...): the binary one is kept
    assert all(f.alt_msl_m != 5.1 for f in fixes[:27])


def test_winriver_rtc_is_local_time_4h_0min_26s_behind_the_gga_utc() -> None:
    """What winriver02.PD0 shows: its ADCP clock ran on local time (EDT, UTC-4, the boat
    at 44.92 N 66.99 W) and 26.3 s slow. Measured per ensemble with the GGA block nearest
    the ensemble (the one with the smallest delta time): GGA UTC + delta - RTC."""
    b = _winriver()
    offsets = []
    for i, _, src in scan(b):
        if src != 0x7F:
            continue
        offs = struct.unpack_from(f"<{b[i + 5]}H", b, i + 6)
        rtc, best = None, None
        for o in offs:
            sid = b[i + o] | b[i + o + 1] << 8
            if sid == 0x0080:
                v = VARIABLE_LEADER.decode(b, i + o, 65)
                rtc = v["rtc_y2k_hour"] * 3600 + v["rtc_y2k_minute"] * 60
                rtc += v["rtc_y2k_second"] + v["rtc_y2k_hundredths"] / 100
            elif sid == 0x2022 and b[i + o + 14 : i + o + 21] == b"$GPGGA\x00":
                delta = WINRIVER_NMEA.decode(b, i + o, 14)["delta_time_s"]
                tod = WINRIVER_GGA.decode(b, i + o + 14, 57)["utc_time_of_day"][:9].decode()
                utc = int(tod[:2]) * 3600 + int(tod[2:4]) * 60 + float(tod[4:])
                if best is None or abs(delta) < abs(best[0]):
                    best = (delta, utc)
        if best is not None and rtc is not None:
            offsets.append(best[1] + best[0] - rtc)
    assert len(offsets) == 50  # the 50 ensembles with GGAs
    assert min(offsets) > 14426.26 and max(offsets) < 14426.33  # 4 h 0 min 26.3 s
    assert statistics.median(offsets) == pytest.approx(14426.3, abs=0.01)
    # with that offset the ensembles are on UTC; without it a GGA is still dated right,
    # because its time of day is taken on the day nearest the RTC (off by 4 h < 12 h)
    plain, _ = decode_all(b)
    fixed, _ = decode_all(b, rtc_offset_s=14426.3)
    assert of(fixed, GnssFix) == of(plain, GnssFix)
    pairs = zip(_ensembles_and_fixes(plain), _ensembles_and_fixes(fixed), strict=True)
    for (e0, _), (e1, fx) in pairs:
        assert e1.rtc_unix == e0.rtc_unix and e1.t_valid == e0.t_valid + 14426.3
        if fx:
            assert abs(fx[-1].t_valid - e1.t_valid) < 1.5  # the last GGA before the ping


def _gga(t: float, **kw: Any) -> GnssFix:
    base: dict[str, Any] = dict(
        t_rx=T0, t_valid=t, lat_deg=-12.5, lon_deg=130.25, quality=2, num_sats=9, hdop=0.9,
        alt_msl_m=12.34, geoid_sep_m=-3.5, dgps_age_s=1.5, dgps_station="0042", talker="GN",
        antenna="vehicle",  # the boat's own GNSS (drivers/rdi_pd0_nmea.py)
    )  # fmt: skip
    base.update(kw)
    return GnssFix(**base)


def test_gga_date_taken_nearest_the_rtc_and_rtc_offset_s() -> None:
    # an RTC on local time in UTC+13 (NZ summer): 2024-01-02 10:00 local = 2024-01-01 21:00Z
    day = 1704067200.0  # 2024-01-01T00:00Z
    rtc = day + 86400 + 10 * 3600
    fix = _gga(day + 23 * 3600 + 30.25)  # 2024-01-01T23:00:30.25Z, before the ping
    e = dataclasses.replace(_ensemble(), t_valid=rtc, rtc_unix=rtc)
    wire = encode_ensemble(e, gnss=[fix])
    # the RTC reads 11 h after the fix's true time: the nearest day is right without help
    assert of(decode_all(wire)[0], GnssFix) == [fix]
    # at 13 h the nearest day is the wrong one: rtc_offset_s puts it right
    e13 = dataclasses.replace(e, t_valid=rtc + 7200, rtc_unix=rtc + 7200)
    wire = encode_ensemble(e13, gnss=[fix])
    (wrong,) = of(decode_all(wire)[0], GnssFix)
    assert wrong.t_valid == fix.t_valid + 86400
    msgs, _ = decode_all(wire, rtc_offset_s=-13 * 3600)
    assert of(msgs, GnssFix) == [fix]
    assert of(msgs, DvlEnsemble)[0].t_valid == rtc + 7200 - 13 * 3600
    for bad in (math.nan, math.inf, "3600", True, None):
        with pytest.raises(ValueError, match=r"rtc_offset_s must be a finite number \(s\), got "):
            Pd0Decoder(rtc_offset_s=bad)  # type: ignore[arg-type]


_DAY_US = 86_400_000_000


@st.composite
def embedded_gnss(draw: st.DrawFn) -> tuple[DvlEnsemble, list[Message]]:
    rtc_cs = draw(st.integers(94_670_784_000, 409_024_080_000))  # 2000..2099, in 0.01 s
    rtc = rtc_cs / 100
    e = dataclasses.replace(_ensemble(), t_valid=rtc, rtc_unix=rtc)
    out: list[Message] = []
    for _ in range(draw(st.integers(0, 6))):
        kind = draw(st.sampled_from(["GGA", "VTG", "HDT"]))
        talker = draw(st.sampled_from(["GP", "GN", "IN"]))
        if kind == "GGA":  # within 12 h of the RTC, on the 0.01 s grid of hhmmss.ss
            t_us = rtc_cs * 10_000 + draw(st.integers(-43_199_99, 43_199_99)) * 10_000
            day, tod = divmod(t_us, _DAY_US)
            f32 = st.integers(-100_000, 100_000).map(lambda x: x / 100)
            q = draw(st.integers(0, 8))
            pos = q != 0
            out.append(GnssFix(
                t_rx=T0, t_valid=(day * _DAY_US + tod) / 1e6,
                lat_deg=draw(st.floats(-90, 90)) if pos else None,
                lon_deg=draw(st.floats(-180, 180)) if pos else None,
                quality=q, num_sats=draw(st.integers(0, 40)), hdop=draw(f32 | st.none()),
                alt_msl_m=draw(f32 | st.none()) if pos else None,
                geoid_sep_m=draw(f32 | st.none()), dgps_age_s=draw(f32 | st.none()),
                dgps_station=f"{draw(st.integers(0, 1023)):04d}", talker=talker,
                antenna="vehicle",
            ))  # fmt: skip
        elif kind == "HDT":
            hdg = draw(st.one_of(st.none(), st.floats(0, 360, exclude_max=True)))
            out.append(Heading(t_rx=T0, t_valid=rtc, heading_deg=hdg, talker=talker))
        else:
            valid = draw(st.booleans())
            sog = draw(st.integers(0, 30_000).map(lambda x: x / 1000)) if valid else None
            cog = draw(st.integers(0, 35999).map(lambda x: x / 100)) if valid else None
            out.append(GnssVelocity(t_rx=T0, t_valid=rtc, sog_mps=sog, cog_deg=cog,
                                    valid=valid, talker=talker, sentence="VTG"))  # fmt: skip
    return e, out


@settings(max_examples=200, deadline=None)
@given(embedded_gnss())
def test_round_trip_winriver_gnss_blocks(case: tuple[DvlEnsemble, list[Message]]) -> None:
    e, gnss = case
    msgs, d = decode_all(encode_ensemble(e, gnss=gnss))
    assert msgs[0] == e
    got = msgs[1:]
    # a repeat of type and time within the ensemble is dropped, as WinRiver's copies are
    keys: set[tuple[str, float]] = set()
    want: list[Message] = []
    for m in gnss:
        if (m.sentence, m.t_valid) not in keys:  # type: ignore[union-attr]
            keys.add((m.sentence, m.t_valid))  # type: ignore[union-attr]
            want.append(m)
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        if isinstance(w, GnssVelocity):  # knots through float32: close, not exact
            assert isinstance(g, GnssVelocity) and g.valid == w.valid and g.talker == w.talker
            assert _close(g.sog_mps, w.sog_mps, 1e-5) and _close(g.cog_deg, w.cog_deg, 1e-4)
        else:
            assert g == w
    assert d.stats.invalid_values == 0


def test_text_nmea_blocks_use_drivers_nmea() -> None:
    from drivers import nmea

    e = _ensemble()
    fix = _gga(e.t_valid - 0.25)
    vtg = GnssVelocity(T0, e.t_valid, 2.5, 45.0, True, "GP", "VTG")
    hdt = Heading(T0, e.t_valid, 271.5, "HE", "HDT")
    zda_text = nmea_frame("GPZDA,201530.00,13,09,2020,00,00")
    extra = [
        nmea_text_section(nmea.encode(fix), 0x2101),
        nmea_text_section(nmea.encode(vtg), 0x2102),
        nmea_text_section(nmea.encode(hdt), 0x2104),
        nmea_text_section(nmea_frame("GPGSA,A,3,04,05,,,,,,,,,,,2.5,1.3,2.1"), 0x2103),
        nmea_text_section(b",,,,,,0,0,0.0,,,,,0.0,0000\r\n", 0x2101),  # WinRiver's empty GGA
        nmea_text_section(nmea.encode(fix).replace(b"*", b"0*"), 0x2101),  # bad checksum
        nmea_text_section(zda_text, 0x2100),
    ]
    msgs, d = decode_all(encode_ensemble(e, extra_sections=extra))
    got = msgs[1:]
    assert got[0] == fix
    assert isinstance(got[1], GnssVelocity) and got[1].sog_mps == pytest.approx(2.5, abs=1e-3)
    assert got[1].t_valid == e.t_valid  # no time of its own: the ensemble's
    assert got[2] == hdt
    assert isinstance(got[3], nmea.TimeOfDay) and got[3].utc_unix == 1600028130.0
    assert len(got) == 4
    assert d.stats.reasons == {
        "pd0.nmea.unsupported:GSA": 1,
        "pd0.nmea.no_sentence": 1,
        "pd0.nmea.invalid:0x2101:checksum": 1,
    }
    assert d.stats.invalid_values == 1 and d.stats.unknown_records == 0


@settings(max_examples=100, deadline=None)
@given(st.binary(min_size=0, max_size=80), st.sampled_from([104, 105, 106, 107, 204, 3]))
def test_random_winriver_blocks_never_raise(payload: bytes, kind: int) -> None:
    e = _ensemble()
    block = WINRIVER_NMEA.encode({"sentence_id": kind, "size": len(payload),
                                  "delta_time_s": 0.5}) + payload  # fmt: skip
    text = nmea_text_section(payload, 0x2101)
    msgs, d = decode_all(encode_ensemble(e, extra_sections=[block, text, block[:9]]))
    assert msgs[0] == e and d.stats.frames == 1
    assert not [r for r in d.stats.reasons if "internal" in r]


@settings(max_examples=15, deadline=None)
@given(st.lists(st.integers(1, 5000), min_size=1, max_size=40))
def test_chunking_invariance_on_the_winriver_file(sizes: list[int]) -> None:
    b = _winriver()[:120_000]
    whole, d1 = decode_all(b)
    out, d = decode_chunked(b, sizes)
    assert out == whole and d.stats.reasons == d1.stats.reasons


# --------------------------------------------------------------------------- WHOI vectors
# GSO-soslab/whoi_ds ds_sensors/src/test/rdidvl_test_data.h, written out as .bin files.
# WorkHorse Navigator ensembles of 217 bytes: header 12 (7F 7F D7 00 00 03 | 0C 00 47 00
# 80 00: nbytes 215, 3 data types at 12, 71, 128), fixed leader 59, variable leader 57
# (a Navigator's: no Y2K RTC), bottom track 87 (85 + the 2 reserved bytes), checksum.

#: per ensemble of whoi-rdi-pd0-pass.bin, read by hand (VL +2 ensemble u16, +9 second,
#: +18 heading u16 0.01 deg, +20 pitch i16, +22 roll i16, +26 temperature i16 0.01 degC;
#: BT +18 range beam 2 u16 cm, +24..+29 velocities i16 mm/s, +33 correlation beam 2,
#: +36/+37/+39 eval amplitude beams 1, 2, 4), matching WHOI's test_rdidvl_parsing.cpp
WHOI_PASS = [
    # ens, s, heading, pitch, roll, temp, range 2 (m), (v1, v2, v3) m/s, corr 2, amp 1 2 4
    (60493, 0, 349.3, 1.53, 0.46, 2.17, 223.01, (0.539, -0.465, 0.338), 254, (54, 31, 74)),
    (60494, 1, 349.4, 1.41, 0.55, 2.14, 217.66, (0.542, -0.478, 0.343), 254, (59, 32, 72)),
    (60495, 2, 349.56, 1.16, 0.58, 2.16, 220.33, (0.532, -0.484, 0.340), 255, (56, 35, 73)),
    (60496, 3, 349.66, 1.05, 0.51, 2.19, 217.66, (0.537, -0.483, 0.339), 254, (57, 36, 74)),
]


def test_whoi_pass_every_ensemble_field_by_field() -> None:
    b = _vendor("whoi-rdi-pd0-pass.bin")
    assert len(b) == 4 * 217 + 1  # and a lone 7F: the start of a fifth, kept waiting
    assert b[:12].hex(" ") == "7f 7f d7 00 00 03 0c 00 47 00 80 00"
    msgs, d = decode_all(b)
    assert d.stats.frames == 4 and not d.stats.reasons and d.stats.discarded_bytes == 0
    assert d.stats.checksum_errors == d.stats.length_errors == d.stats.parse_errors == 0
    assert len(d.buf) == 1
    ens, bts = of(msgs, DvlEnsemble), of(msgs, DvlVelocity)
    assert len(ens) == len(bts) == 4 and not of(msgs, DvlWaterProfile)
    for k, (e, bt, want) in enumerate(zip(ens, bts, WHOI_PASS, strict=True)):
        num, sec, hdg, pitch, roll, temp, rng2, vel, corr2, amp = want
        vl, btsec = 217 * k + 71, 217 * k + 128
        assert b[vl + 2 : vl + 4] == struct.pack("<H", num) and b[vl + 9] == sec
        assert e.ensemble_number == num
        # 2-digit RTC, VL +4..+10: 11 02 0B 0C 00 ss 18 = 17-02-11 12:00:ss.24
        assert b[vl + 4 : vl + 11] == bytes([0x11, 0x02, 0x0B, 0x0C, 0x00, sec, 0x18])
        assert e.t_valid == e.rtc_unix == 1486814400.24 + sec
        assert (e.heading_deg, e.pitch_deg, e.roll_deg, e.temperature_c) == (
            hdg, pitch, roll, temp)  # fmt: skip
        # VL +14 DC 05 = 1500 m/s (EC), +16 00 00 depth, +24 23 00 = 35 ppt, +48 pressure 0
        assert (e.sound_speed_mps, e.transducer_depth_m, e.salinity_ppt) == (1500.0, 0.0, 35.0)
        assert e.pressure_dbar == 0.0 and e.bit_result == 0
        # FL +2 09 17 = fw 9.23; +4 4A 42: LSB 0x4A = 300 kHz, convex (bit 3); MSB 0x42 bits
        # 1:0 = 2 -> 30 deg (byte 58 is 0); +8 4 beams, +9 0D = 13 cells, +12 90 01 = 400 cm
        # cells, +14 2C 01 = 300 cm blank, +25 EX 0B = instrument frame, 3-beam, bin mapping,
        # +32 D2 02 = 722 cm to bin 1
        assert (e.firmware, e.beam_angle_deg, e.convex, e.num_beams) == ("9.23", 30.0, True, 4)
        assert (e.num_cells, e.cell_size_m, e.blank_m, e.bin1_distance_m) == (13, 4.0, 3.0, 7.22)
        assert e.coordinate_frame == bt.coordinate_frame == "instrument"
        # BT +16 74 47 = 18292 cm, +18 beam 2, +20 00 00 = no bottom, +22 AB 40 = 16555 cm
        assert bt.range_m == (182.92, rng2, None, 165.55)
        assert bt.altitude_m == pytest.approx((182.92 + rng2 + 165.55) / 3)
        # +30 00 80: the error velocity invalid; instrument frame, so X Y Z stand
        assert bt.reported_mps == (*vel, None) and bt.error_vel_mps is None
        assert bt.vel_mps == (-vel[0], -vel[1], -vel[2])
        assert bt.correlation == (254, corr2, 0, 255)
        assert bt.eval_amplitude == (amp[0], amp[1], 0, amp[2])
        assert bt.percent_good == (100, 0, 0, 0)
        # BT +44..+49 A0 00 40 01 E0 01: reference layer 160/320/480 dm, its velocities
        # all 00 80 (invalid): no water-track message
        assert b[btsec + 44 : btsec + 58].hex(" ") == (
            "a0 00 40 01 e0 01 00 80 00 80 00 80 00 80"
        )


def test_whoi_badsoundspeed_sound_speed_flagged_and_the_broken_header_refused() -> None:
    b = _vendor("whoi-rdi-pd0-badsoundspeed.bin")
    assert len(b) == 5 * 217
    msgs, d = decode_all(b)
    ens = of(msgs, DvlEnsemble)
    # the 4th record (offset 651) starts 7F 7F D7 00 03 00: its spare byte and N are
    # swapped (00 03 in the others), which a byte-sum checksum cannot see (it still
    # checks out); with N = 0 it holds no data type, so it is refused, and counted (WHOI's
    # own test expects it to fail: "This is the only one that fails. Why?")
    assert b[651 : 651 + 6].hex(" ") == "7f 7f d7 00 03 00"
    assert checksum(b[651 : 651 + 215]) == struct.unpack_from("<H", b, 651 + 215)[0]
    assert [e.ensemble_number for e in ens] == [8832, 8833, 8834, 8836]
    assert d.stats.frames == 4 and d.stats.length_errors == 1
    assert d.stats.discarded_bytes == 217 and d.stats.checksum_errors == 0
    assert d.stats.reasons == {
        "pd0.no_data_types": 1,
        "pd0.sound_speed_inconsistent": 4,
        "pd0.no_bottom_lock": 4,
    }
    assert d.stats.invalid_values == 0  # no bottom lock is the DVL's state, no error
    # ensemble 8832, VL at 71: +2 80 22 = 8832; RTC +4 12 05 16 14 2D 2C 5B = 18-05-22
    # 20:45:44.91; +14 DC 05 = 1500 m/s; +18 BF 24 = 94.07 deg; +20 51 FE = -4.31; +22 E4 FD
    # = -5.40; +24 23 00 = 35 ppt; +26 A1 0A = 2721 -> 27.21 degC
    e = ens[0]
    assert b[71 + 14 : 71 + 28].hex(" ") == "dc 05 00 00 bf 24 51 fe e4 fd 23 00 a1 0a"
    assert e.t_valid == 1527021944.91 and e.heading_deg == 94.07
    assert (e.pitch_deg, e.roll_deg, e.temperature_c, e.salinity_ppt) == (-4.31, -5.4, 27.21, 35)
    # The sound speed: 1500 m/s, the manual EC value (FL +30, sensor source 1D: bits 7:6 =
    # 00, "use EC"), while the unit reads 27.21 degC in 35 ppt water, where sound is at
    # least 1539.4 m/s (at the surface; faster with depth): 39 m/s (2.6 %) too slow, so
    # every velocity it reports is scaled by that. Flagged and kept: a consumer can rescale.
    assert b[12 + 30] == 0x1D
    assert min_sound_speed_mps(27.21, 35.0) == pytest.approx(1539.39, abs=0.01)
    assert all(m.sound_speed_mps == 1500.0 for m in ens)
    assert [(m.heading_deg, m.temperature_c) for m in ens[1:]] == [
        (95.13, 27.27), (96.58, 27.25), (100.35, 27.22)]  # fmt: skip
    # no bottom in any of them: ranges 0, velocities 00 80
    for bt in of(msgs, DvlVelocity):
        assert bt.vel_mps is None and bt.range_m == (None,) * 4
        assert bt.reported_mps == (None,) * 4 and bt.percent_good == (0, 0, 100, 0)
    # pass.bin is consistent: 1500 m/s at 2.17 degC is found below ~2,500 m (the surface
    # value there is 1458.7 m/s), so it is not flagged
    assert min_sound_speed_mps(2.17, 35.0) < 1500.0


@pytest.mark.parametrize("raw,want", [(0, None), (1320, None), (1601, None), (1530, 1530.0)])
def test_a_sound_speed_outside_ec_range_is_none_and_counted(raw: int, want: float | None) -> None:
    b = bytearray(_vendor("whoi-rdi-pd0-pass.bin")[:217])
    struct.pack_into("<H", b, 71 + 14, raw)
    struct.pack_into("<H", b, 215, checksum(b[:215]))
    msgs, d = decode_all(bytes(b))
    assert of(msgs, DvlEnsemble)[0].sound_speed_mps == want
    invalid = want is None
    assert d.stats.reasons.get("pd0.sound_speed_invalid", 0) == invalid
    assert d.stats.invalid_values == invalid and d.stats.frames == 1


def test_whoi_fail_every_corruption_refused_and_counted() -> None:
    b = _vendor("whoi-rdi-pd0-fail.bin")
    msgs, d = decode_all(b)
    assert msgs == [] and d.stats.frames == 0 and d.stats.parse_errors == 0
    # against pass.bin: (1) byte 107 (VL +36, an ADC channel) 77 -> 7F 7F: ensemble 1 one
    # byte longer, its checksum fails, and the false 7F 7F it adds claims nbytes FF FF;
    # (2) a byte 30 inserted at 223 (header +5): N = 0x30, an offset table of garbage;
    # (3) a byte 15 inserted at 470 (FL +34): checksum; (4) a byte 00 deleted at 662
    # (header +11, the offset table): checksum; (5) the last record's offset table reads
    # 0C 00 47 00 00 00, its third data type "at offset 0" (the header), with a checksum
    # that checks out: not increasing, refused
    assert b[107:109] == b"\x7f\x7f" and b[109:111] == b"\xff\xff"
    assert b[218 + 5] == 0x30
    assert b[870 + 6 : 870 + 12].hex(" ") == "0c 00 47 00 00 00"
    assert checksum(b[870 : 870 + 215]) == struct.unpack_from("<H", b, 870 + 215)[0]
    assert d.stats.checksum_errors == 3 and d.stats.length_errors == 3
    assert d.stats.reasons == {"pd0.bad_nbytes": 1, "pd0.bad_offsets": 2}
    assert d.stats.discarded_bytes == len(b) - 1 and len(d.buf) == 1  # a trailing 7F
    # WHOI feeds its parser from these offsets: nothing there is an ensemble either
    for start in (1, 3, 107, 218, 436, 654, 870):
        msgs, d = decode_all(b[start:])
        assert msgs == [] and not [r for r in d.stats.reasons if "internal" in r]


def test_whoi_pioneer_leaders_by_hand() -> None:
    b = _vendor("whoi-rdi-pd0-pioneer.bin")
    msgs, _ = decode_all(b)
    (e,) = of(msgs, DvlEnsemble)
    # FL at 18, 58 bytes (no beam-angle byte): +2 39 0F = fw 57.15; +4 4A 42 (convex, 30
    # deg); +9 0D = 13 cells; +12 90 01 = 4.00 m; +14 2C 01 = 3.00 m blank; +25 EX 0B =
    # instrument; +32 E4 02 = 740 cm to bin 1
    assert b[18 + 2 : 18 + 6].hex(" ") == "39 0f 4a 42"
    assert (e.firmware, e.beam_angle_deg, e.convex, e.coordinate_frame) == (
        "57.15", 30.0, True, "instrument")  # fmt: skip
    assert (e.num_cells, e.cell_size_m, e.blank_m, e.bin1_distance_m) == (13, 4.0, 3.0, 7.4)
    # VL at 76, 77 bytes: +2 5B 09 = 2395; +4 13 04 09 13 00 15 35 = 19-04-09 19:00:21.53
    # (its Y2K RTC, +57..+64, is all zeros: the 2-digit one is used); +14 DC 05 = 1500 m/s;
    # +18..+23 zeros (no attitude); +24 23 00 = 35 ppt; +26 DD 08 = 22.69 degC
    assert b[76 + 57 : 76 + 65] == bytes(8)
    assert e.ensemble_number == 2395 and e.t_valid == e.rtc_unix == 1554836421.53
    assert (e.heading_deg, e.pitch_deg, e.roll_deg) == (0.0, 0.0, 0.0)
    assert (e.sound_speed_mps, e.salinity_ppt, e.temperature_c) == (1500.0, 35.0, 22.69)
    # 1500 m/s at 22.69 degC and 35 ppt is below the surface minimum (1528.6 m/s): flagged,
    # like the badsoundspeed vectors (FL +30 sensor source 02: EC manual)
    assert min_sound_speed_mps(22.69, 35.0) == pytest.approx(1528.59, abs=0.01)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=3000), st.integers(0, 3000), st.integers(0, 3000))
def test_checksum_byte_sum_is_sum(data: bytes, a: int, b: int) -> None:
    """The checksum's byte sum (Adler-32 and mod 255 recombined) is ``sum()`` of the span,
    at any length and offset, and at the extremes: all 0xFF up to the longest span it
    recombines and past it (where it sums byte by byte)."""
    from drivers.rdi_pd0 import _byte_sum

    lo, hi = sorted((a % (len(data) + 1), b % (len(data) + 1)))
    assert _byte_sum(bytearray(data), lo, hi - lo) == sum(data[lo:hi])
    assert checksum(data) == sum(data) & 0xFFFF


def test_checksum_byte_sum_at_its_limits() -> None:
    from drivers.rdi_pd0 import _byte_sum

    for n in (0, 1, 256, 257, 4096, 65519, 65520, 65521, 65535):
        for fill in (b"\xff", b"\x00", b"\x80"):
            data = fill * n
            assert _byte_sum(data, 0, n) == sum(data), (n, fill)
