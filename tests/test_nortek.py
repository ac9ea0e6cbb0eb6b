"""Nortek DVL1000 / DVL500 (``drivers.nortek``): the WHOI vectors read by hand, the fail
and bad-sound-speed vectors refused with counted reasons, the sound-speed policy, the
fixtures, byte-exact encoding, round trips and chunking invariance."""

from __future__ import annotations

import calendar
import importlib.util
import math
import struct
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import make_decoder
from drivers.messages import DvlEnsemble, DvlVelocity, Message
from drivers.nortek import (
    BT_SIZE,
    NortekDecoder,
    checksum,
    encode,
    encode_datagram,
    encode_record,
    f32,
    parse_bottom_track,
    status_flags,
)
from tests.chunks import feed_chunks
from tests.upstream import upstream

FIX = Path(__file__).resolve().parents[1] / "fixtures" / "nortek"
HYP = settings(max_examples=150, deadline=None)
T = 1_700_000_000.0


def vector(name: str) -> bytes:
    return upstream(f"vendors/whoi-nortek-dvl1000-{name}.bin").read_bytes()


# --------------------------------------------------------------------------- the WHOI vectors


def test_pass_vector_every_field_read_by_hand() -> None:
    """whoi-nortek-dvl1000-pass.bin, 222 bytes, one datagram, read byte by byte.

    Floats are IEEE float32 little-endian; the expected values are the float32 values
    written out (e.g. 0x44BB8000: exponent 0x89 - 127 = 10, mantissa 1.46484375 -> 1500.0).
    """
    data = vector("pass")
    assert len(data) == 222
    # header, offsets 0..9
    assert data[0] == 0xA5  # @0 a5: sync
    assert data[1] == 10  # @1 0a: header size 10
    assert data[2] == 0x1B  # @2 1b: record ID, bottom track (DF21)
    assert data[3] == 0x10  # @3 10: family
    assert data[4:6] == b"\xd4\x00"  # @4 d4 00: data size 0x00D4 = 212 (10 + 212 = 222)
    assert data[6:8] == b"\x0c\x0d"  # @6 0c 0d: data checksum 0x0D0C
    assert data[8:10] == b"\x2c\xde"  # @8 2c de: header checksum 0xDE2C
    # header checksum by hand: 0xB58C + words 0x0AA5 + 0x101B + 0x00D4 + 0x0D0C = 0xDE2C
    assert (0xB58C + 0x0AA5 + 0x101B + 0x00D4 + 0x0D0C) & 0xFFFF == 0xDE2C
    assert checksum(data[:8]) == 0xDE2C and checksum(data[10:]) == 0x0D0C

    d = NortekDecoder()
    ens, vel = d.feed(data, T)
    r = d.last_record
    assert r is not None
    assert r.version == 1  # @10 01
    assert r.offset_of_data == 36  # @11 24: the velocities start 36 bytes into the record
    assert r.serial_number == 100996  # @12 84 8a 01 00: 0x00018A84
    assert (r.year, r.month, r.day) == (119, 7, 8)  # @16 77 07 08: 1900+119, Jan=0 -> 8 Aug 2019
    assert (r.hour, r.minute, r.second) == (14, 49, 21)  # @19 0e 31 15
    assert r.microsec100 == 10  # @22 0a 00: 10 x 100 µs = 1 ms
    assert r.num_beams == 4  # @24 04 00
    assert r.error == 0  # @26 00 00 00 00
    assert r.status == 0x2000_0000  # @30 00 00 00 20: no valid bit; wakeup state 2 (break)
    assert status_flags(r.status)["wakeup_state"] == 2
    assert status_flags(r.status)["xyz_velocity_valid"] == 0
    assert r.sound_speed_mps == 1500.0  # @34 00 80 bb 44: 0x44BB8000
    assert r.temperature_c == 21.96429443359375  # @38 e0 b6 af 41: 0x41AFB6E0
    assert r.pressure_bar == 0.057500001043081284  # @42 1f 85 6b 3d: 0x3D6B851F
    bad = -32.768001556396484  # 6f 12 03 c2: 0xC203126F, the invalid-velocity value
    assert r.vel_beam_mps == (bad,) * 4  # @46..61
    assert r.dist_beam_m == (0.0,) * 4  # @62..77 00 00 00 00: no bottom
    assert r.fom_beam_mps == (10.0,) * 4  # @78..93 00 00 20 41: 0x41200000 = 10.0
    assert r.dt1_beam_s == (0.021577000617980957,) * 4  # @94..109 40 c2 b0 3c
    assert r.dt2_beam_s == (-0.13492299616336823,) * 4  # @110..125 41 29 0a be
    assert r.vel_est_beam_s == (0.0,) * 4  # @126..141
    assert r.vel_xyz_mps == (bad,) * 4  # @142..157 X, Y, Z1, Z2
    assert r.fom_xyz_mps == (10.0,) * 4  # @158..173
    assert r.dt1_xyz_s == (0.021577000617980957,) * 4  # @174..189
    assert r.dt2_xyz_s == (-0.13492299616336823,) * 4  # @190..205
    assert r.vel_est_xyz_s == (0.0,) * 4  # @206..221

    # the messages: no bottom lock -> no velocity (None, never zeros), no ranges
    rtc = calendar.timegm((2019, 8, 8, 14, 49, 21)) + 0.001
    t_valid = T + (-0.13492299616336823)  # clock="rx": t_rx + DT2(X)
    assert ens == DvlEnsemble(
        t_rx=T, t_valid=t_valid, ensemble_number=None, coordinate_frame="instrument",
        heading_deg=None, pitch_deg=None, roll_deg=None, temperature_c=21.96429443359375,
        transducer_depth_m=None, sound_speed_mps=1500.0, pressure_dbar=0.057500001043081284 * 10,
        rtc_unix=rtc, bit_result=0, num_beams=4,
    )  # fmt: skip
    assert vel == DvlVelocity(
        t_rx=T, t_valid=t_valid, kind="bottom", coordinate_frame="instrument",
        reported_mps=(None, None, None, None), vel_mps=None, vel_frame="instrument",
        range_m=(None, None, None, None), altitude_m=None, sigma_mps=None,
    )  # fmt: skip
    assert d.stats.frames == 1 and d.stats.messages == 2
    assert d.stats.checksum_errors == d.stats.discarded_bytes == d.stats.parse_errors == 0
    assert encode_record(r) == data  # byte-exact


def test_pass_vector_sensor_clock() -> None:
    (ens, vel) = NortekDecoder(clock="sensor").feed(vector("pass"), T)
    rtc = calendar.timegm((2019, 8, 8, 14, 49, 21)) + 0.001
    assert ens.t_valid == vel.t_valid == ens.rtc_unix == rtc


def test_fail_vector_is_refused_with_counted_reasons() -> None:
    """whoi-nortek-dvl1000-fail.bin: the pass datagram with its last two data bytes changed
    (@220 dc 05 where the pass vector has 00 00) and 131 trailing bytes holding no 0xA5."""
    data, good = vector("fail"), vector("pass")
    assert len(data) == 353
    assert [i for i in range(222) if data[i] != good[i]] == [220, 221]
    assert data[220:222] == b"\xdc\x05" and 0xA5 not in data[1:]
    assert checksum(data[10:222]) == 0x12E8 != 0x0D0C  # computed vs carried
    d = NortekDecoder()
    assert d.feed(data, T) == []
    s = d.stats
    assert s.checksum_errors == 1 and s.frames == 0 and s.messages == 0
    assert s.reasons == {"nortek.data_checksum": 1, "nortek.no_sync": 352}
    assert s.discarded_bytes == 353 and len(d.buf) == 0


@pytest.mark.parametrize("offset", [1, 3, 107, 218])
def test_fail_vector_windows_whoi_tests(offset: int) -> None:
    """WHOI's failingParses: 217-byte windows of the fail vector from offsets 1, 3, 107,
    218 (a start inside the header, inside the payload, past the datagram)."""
    data = vector("fail")
    d = NortekDecoder()
    window = data[offset : offset + 217]
    assert d.feed(window, T) == []
    assert d.stats.reasons == {"nortek.no_sync": len(window)}


def test_badsoundspeed_vector_is_a_checksum_error() -> None:
    """whoi-nortek-dvl1000-badsoundspeed.bin: byte 35 is 0x70 where the pass vector has
    0x80, so the sound speed @34 is 0x44BB7000 = 1499.5 m/s; the data checksum was not
    recomputed (0xFD0C computed, 0x0D0C carried): refused. WHOI's test expects its parser
    to accept it (its checksum routine never compares)."""
    data, good = vector("badsoundspeed"), vector("pass")
    assert [i for i in range(222) if data[i] != good[i]] == [35]
    assert struct.unpack_from("<f", data, 34)[0] == 1499.5
    assert checksum(data[10:]) == 0xFD0C != struct.unpack_from("<H", data, 6)[0] == 0x0D0C
    d = NortekDecoder()
    assert d.feed(data, T) == []
    assert d.stats.checksum_errors == 1
    assert d.stats.reasons == {"nortek.data_checksum": 1, "nortek.no_sync": 221}
    # with a valid checksum, 1499.5 m/s is a plausible sound speed: decoded as such
    fixed = encode_datagram(0x1B, data[10:])
    ens, vel = NortekDecoder().feed(fixed, T)
    assert isinstance(ens, DvlEnsemble) and ens.sound_speed_mps == 1499.5
    assert isinstance(vel, DvlVelocity) and vel.vel_mps is None  # no bottom lock anyway


# --------------------------------------------------------------------------- fixtures


def _records(data: bytes) -> list[bytes]:
    """The checksum-valid datagrams of ``data``, an independent framer."""
    out, i = [], 0
    while i + 10 <= len(data):
        if data[i] == 0xA5 and data[i + 1] == 10 and checksum(data[i : i + 8]) == (
            data[i + 8] | data[i + 9] << 8
        ):
            n = data[i + 4] | data[i + 5] << 8
            end = i + 10 + n
            if end <= len(data) and checksum(data[i + 10 : end]) == data[i + 6] | data[i + 7] << 8:
                out.append(data[i:end])
                i = end
                continue
        i += 1
    return out


def test_bottomtrack_fixture() -> None:
    data = (FIX / "nortek-dvl1000-bottomtrack.bin").read_bytes()
    d = NortekDecoder()
    msgs = d.feed(data, T)
    assert d.stats.frames == 40 and len(msgs) == 80
    assert d.stats.discarded_bytes == d.stats.checksum_errors == 0 and d.stats.reasons == {}
    vels = [m for m in msgs if isinstance(m, DvlVelocity)]
    for k, v in enumerate(vels):
        assert v.t_valid == T + f32(-0.12)  # DT2 = -0.12 s: echo 0.12 s before the output
        if k in range(15, 20):
            assert v.vel_mps is None and v.altitude_m is None and v.sigma_mps is None
            assert v.reported_mps == (None,) * 4 and v.range_m == (None,) * 4
            continue
        assert v.vel_mps is not None and v.range_m is not None and v.altitude_m is not None
        x, y, z1, z2 = v.reported_mps
        assert v.vel_mps[:2] == (x, y) and 0.6 < v.vel_mps[0] < 0.9  # forward, not negated
        if k in (25, 26):  # 3-beam solution: beam 4 lost, Z from Z1 alone
            assert z2 is None and v.vel_mps[2] == z1 and v.range_m[3] is None
            assert v.altitude_m == sum(v.range_m[:3]) / 3  # type: ignore[arg-type]
            assert v.sigma_mps == f32(0.0045)
        else:
            assert z1 is not None and z2 is not None and v.vel_mps[2] == (z1 + z2) / 2
            assert v.altitude_m == sum(v.range_m) / 4  # type: ignore[arg-type]
            assert v.sigma_mps == f32(0.0031 + 0.0001 * (k % 5))
    # every record re-encodes from its BottomTrack byte for byte
    for rec in _records(data):
        assert encode_record(parse_bottom_track(rec[10:])) == rec


def test_startup_garbage_fixture() -> None:
    data = (FIX / "nortek-dvl1000-startup-garbage.bin").read_bytes()
    clean = (FIX / "nortek-dvl1000-bottomtrack.bin").read_bytes()
    d = NortekDecoder()
    msgs = d.feed(data, T)
    assert len(msgs) == 20 and d.stats.frames == 12
    s = d.stats
    assert s.reasons["nortek.id_0xa0"] == 1 and s.reasons["nortek.id_0x1d"] == 1
    assert s.unknown_records == 2 and s.reasons["nortek.data_checksum"] == 1
    assert s.reasons["nortek.header_size"] + s.reasons["nortek.header_checksum"] == 3
    assert not any("internal" in k for k in s.reasons)
    # the 10 records inside are those of the clean stream's generator for the same seeds
    assert [type(m) for m in msgs] == [DvlEnsemble, DvlVelocity] * 10
    assert len(_records(clean)) == 40


def test_fixtures_are_what_the_script_makes() -> None:
    spec = importlib.util.spec_from_file_location("nortek_make_fixtures", FIX / "make_fixtures.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.bottomtrack() == (FIX / "nortek-dvl1000-bottomtrack.bin").read_bytes()
    assert mod.startup_garbage() == (FIX / "nortek-dvl1000-startup-garbage.bin").read_bytes()


# --------------------------------------------------------------------------- sound speed


def _with_sound_speed(c: float) -> bytes:
    rec = _records((FIX / "nortek-dvl1000-bottomtrack.bin").read_bytes())[0]
    payload = bytearray(rec[10:])
    struct.pack_into("<f", payload, 24, c)
    return encode_datagram(0x1B, bytes(payload))


@pytest.mark.parametrize("c", [0.0, 1200.0, 1299.0, 1701.0, 3000.0, math.nan, math.inf, -1500.0])
def test_invalid_sound_speed_refuses_the_velocity(c: float) -> None:
    """A sound speed outside 1300..1700 m/s (or not finite): the velocity, the ranges,
    the altitude and the sigma scale with it, so they are refused; the ensemble keeps
    the wire value (None when not finite)."""
    d = NortekDecoder()
    ens, vel = d.feed(_with_sound_speed(c), T)
    assert isinstance(vel, DvlVelocity) and isinstance(ens, DvlEnsemble)
    assert vel.vel_mps is None and vel.range_m is None and vel.altitude_m is None
    assert vel.sigma_mps is None
    assert vel.reported_mps[0] is not None  # the wire values stay
    assert ens.sound_speed_mps == (f32(c) if math.isfinite(c) else None)
    assert d.stats.invalid_values == 1 and d.stats.reasons == {"nortek.sound_speed_invalid": 1}


@pytest.mark.parametrize("c", [1300.0, 1402.5, 1600.0, 1700.0])
def test_plausible_sound_speed_keeps_the_velocity(c: float) -> None:
    (_ens, vel) = NortekDecoder().feed(_with_sound_speed(c), T)
    assert isinstance(vel, DvlVelocity) and vel.vel_mps is not None


def test_sound_speed_bounds_are_options() -> None:
    (_e, vel) = NortekDecoder(min_sound_speed_mps=1450.0).feed(_with_sound_speed(1420.0), T)
    assert isinstance(vel, DvlVelocity) and vel.vel_mps is None


# --------------------------------------------------------------------------- framing


def test_header_size_checksum_and_data_size_resync() -> None:
    rec = _records((FIX / "nortek-dvl1000-bottomtrack.bin").read_bytes())[0]
    want = NortekDecoder().feed(rec, T)
    for bad in (
        b"\xa5\x0c" + rec[2:10],  # header size 12
        rec[:8] + b"\x00\x00",  # header checksum
        rec[:222 - 1] + bytes([rec[-1] ^ 1]),  # data checksum
    ):
        d = NortekDecoder()
        assert d.feed(bad + rec, T) == want
        assert d.stats.length_errors + d.stats.checksum_errors == 1
    # a data size beyond max_data_bytes (with a valid header checksum) is a false sync
    head = struct.pack("<BBBBHH", 0xA5, 10, 0x1B, 0x10, 4000, 0)
    head += struct.pack("<H", checksum(head))
    d = NortekDecoder()
    assert d.feed(head + rec, T) == want and d.stats.reasons["nortek.data_size"] == 1
    # a short bottom-track record: counted, skipped
    d = NortekDecoder()
    assert d.feed(encode_datagram(0x1B, bytes(100)) + rec, T) == want
    assert d.stats.reasons["nortek.bt_short"] == 1


def test_waits_for_a_whole_datagram() -> None:
    rec = _records((FIX / "nortek-dvl1000-bottomtrack.bin").read_bytes())[3]
    d = NortekDecoder()
    assert d.feed(rec[:5], T) == [] and d.feed(rec[5:100], T + 1) == []
    out = d.feed(rec[100:], T + 2)
    assert len(out) == 2 and all(m.t_rx == T for m in out)


def test_dt2_out_of_range_falls_back_to_rx() -> None:
    rec = _records((FIX / "nortek-dvl1000-bottomtrack.bin").read_bytes())[0]
    payload = bytearray(rec[10:])
    struct.pack_into("<f", payload, 24 + 12 + 4 * 4 * 6 + 4 * 4 * 3, 0.5)  # DT2 X > 0
    d = NortekDecoder(latency_s=0.01)
    _ens, vel = d.feed(encode_datagram(0x1B, bytes(payload)), T)
    assert vel.t_valid == T - 0.01 and d.stats.reasons == {"nortek.dt2_invalid": 1}


def test_options_and_registry() -> None:
    with pytest.raises(ValueError, match=r"clock must be one of rx, sensor, got 'gps'"):
        NortekDecoder(clock="gps")
    with pytest.raises(ValueError, match=r"need 0 < min_sound_speed_mps <"):
        NortekDecoder(min_sound_speed_mps=1600.0, max_sound_speed_mps=1500.0)
    with pytest.raises(ValueError, match=r"max_data_bytes must be 212\.\.65535, got 100"):
        NortekDecoder(max_data_bytes=100)
    with pytest.raises(ValueError, match=r"latency_s must be >= 0, got \-1\.0"):
        NortekDecoder(latency_s=-1.0)
    assert isinstance(make_decoder("nortek", clock="sensor"), NortekDecoder)


def test_encoder_refusals() -> None:
    v = DvlVelocity(T, T, "bottom", "ship", (0.1, 0.2, 0.0, None), (0.1, 0.2, 0.0), "ship")
    with pytest.raises(ValueError, match=r"a Nortek bottom\-track record holds"):
        encode(v)  # only instrument-frame bottom track
    with pytest.raises(ValueError, match=r"t_valid \- t_rx = 1\.0 s is not a DT2 in \(\-10\.0,"):
        encode(replace(v, vel_frame="instrument", t_valid=T + 1.0))  # t_valid after t_rx
    with pytest.raises(ValueError, match=r"DvlEnsemble has no Nortek DVL encoding"):
        encode(DvlEnsemble(T, T, None, None, None, None, None, None, None, None))


# --------------------------------------------------------------------------- properties

LAT = 0.002
f32s = st.floats(-20.0, 20.0, allow_nan=False, width=32)
rng_f = st.floats(0.25, 200.0, width=32)
opt_rng = st.one_of(st.none(), rng_f)


@st.composite
def samples(draw: st.DrawFn) -> tuple[DvlEnsemble, DvlVelocity]:
    """A record's messages as the decoder returns them (clock="sensor": t_valid = the
    record time, on the 100-µs grid)."""
    counts = draw(st.integers(0, (2**32 - 1) * 10_000))
    t = counts // 10_000 + (counts % 10_000) / 10_000
    t_rx = t + draw(st.floats(0.0, 5.0))
    c = draw(st.floats(1300.0, 1700.0, width=32))
    ens = DvlEnsemble(
        t_rx, t, None, "instrument", None, None, None, draw(st.floats(-5.0, 40.0, width=32)), None,
        c, None, draw(st.floats(0.0, 700.0, width=32)) * 10, t, draw(st.integers(0, 2**32 - 1)),
        num_beams=4,
    )  # fmt: skip
    rng4 = tuple(draw(opt_rng) for _ in range(4))
    good = [v for v in rng4 if v is not None]
    alt = sum(good) / len(good) if good else None
    kind = draw(st.sampled_from(["full", "z1", "z2", "invalid"]))
    x, y, z1, z2 = (draw(f32s) for _ in range(4))
    sigma = draw(st.one_of(st.none(), st.floats(0.0, 9.5, width=32)))
    if kind == "invalid":
        r4 = [draw(st.one_of(st.none(), f32s)) for _ in range(4)]
        if r4[0] is not None and r4[1] is not None and (r4[2], r4[3]) != (None, None):
            r4[draw(st.integers(0, 1))] = None  # else the record would be valid
        rep: tuple[float | None, ...] = tuple(r4)
        vel = None
        sigma = None
    elif kind == "full":
        rep, vel = (x, y, z1, z2), (x, y, (z1 + z2) / 2)
    elif kind == "z1":
        rep, vel = (x, y, z1, None), (x, y, z1)
    else:
        rep, vel = (x, y, None, z2), (x, y, z2)
    v = DvlVelocity(
        t_rx, t, "bottom", "instrument", rep, vel, "instrument",  # type: ignore[arg-type]
        range_m=rng4, altitude_m=alt, sigma_mps=sigma,  # type: ignore[arg-type]
    )  # fmt: skip
    return ens, v


@HYP
@given(samples())
def test_round_trip_messages(sample: tuple[DvlEnsemble, DvlVelocity]) -> None:
    ens, vel = sample
    if vel.t_valid - vel.t_rx < -10.0:
        return
    d = NortekDecoder(clock="sensor")
    assert d.feed(encode(vel, ens), ens.t_rx) == [ens, vel]
    assert d.stats.reasons == {}


@HYP
@given(samples(), st.floats(0.0, 0.05))
def test_round_trip_rx_clock(sample: tuple[DvlEnsemble, DvlVelocity], lat: float) -> None:
    """clock="rx": t_valid = t_rx + DT2 - latency_s, DT2 = the encoder's t_valid - t_rx
    rounded to float32."""
    ens, vel = sample
    vel = replace(vel, t_rx=vel.t_valid + 0.25)
    (_e2, v2) = NortekDecoder(latency_s=lat).feed(encode(vel, ens), vel.t_rx)
    assert isinstance(v2, DvlVelocity)
    assert v2.t_valid == pytest.approx(vel.t_valid - lat, abs=1e-6)
    assert replace(v2, t_valid=vel.t_valid) == vel


@HYP
@given(samples(), samples())
def test_record_round_trip_is_byte_exact(a: Any, b: Any) -> None:
    for ens, vel in (a, b):
        if vel.t_valid - vel.t_rx < -10.0:
            continue
        data = encode(vel, ens)
        d = NortekDecoder()
        d.feed(data, 0.0)
        assert d.last_record is not None and encode_record(d.last_record) == data
        assert len(data) == 10 + BT_SIZE


def _feed_chunks(data: bytes, cuts: list[int], **opts: Any) -> tuple[list[Message], dict]:
    return feed_chunks(lambda: NortekDecoder(**opts), data, cuts, T)


@HYP
@given(st.lists(st.integers(0, 10**6), max_size=30), st.sampled_from(["rx", "sensor"]))
def test_chunking_invariance(cuts: list[int], clock: str) -> None:
    data = (FIX / "nortek-dvl1000-startup-garbage.bin").read_bytes()
    whole, whole_stats = _feed_chunks(data, [], clock=clock)
    got, stats = _feed_chunks(data, cuts, clock=clock)
    # t_rx is the arrival of a datagram's first byte: compare everything else exactly
    def strip(ms: list[Message]) -> list[Message]:
        return [replace(m, t_rx=0.0, t_valid=0.0) for m in ms]

    assert strip(got) == strip(whole)
    assert stats == whole_stats
    if clock == "sensor":  # the record's own time does not depend on the chunking
        assert [m.t_valid for m in got] == [m.t_valid for m in whole]


@HYP
@given(st.binary(max_size=3000), st.lists(st.integers(0, 4000), max_size=10))
def test_random_bytes_never_raise(data: bytes, cuts: list[int]) -> None:
    _out, stats = _feed_chunks(data, cuts)
    assert not any("internal" in k for k in stats["reasons"])


@HYP
@given(st.lists(st.tuples(st.binary(max_size=60), samples()), min_size=1, max_size=6))
def test_garbage_between_datagrams(items: list[tuple[bytes, Any]]) -> None:
    frames = [encode(v, e) for _g, (e, v) in items if v.t_valid - v.t_rx >= -10.0]
    garbage = [g.replace(b"\xa5", b"") for g, _s in items]
    want = NortekDecoder().feed(b"".join(frames), T)
    got = NortekDecoder().feed(b"".join(g + f for g, f in zip(garbage, frames, strict=True)), T)
    assert got == want


# ------------------------------------------------------------- an independent reference
# The bottom-track bits and the sign, checked on bytes laid out from facts that are not
# navd's (the encoder shares the decoder's tables, so a round trip cannot catch a wrong
# bit or offset): the DVL1000 status word's bit numbers and the DF21 fields' byte offsets
# within the 222-byte datagram as an independent open DF21 parser documents them (its
# ``DVLStatus_t`` with "BIT (n)" comments: beam k velocity valid bit k-1, distance 4..7,
# FOM 8..11, X/Y/Z1/Z2 velocity 12..15, their FOM 16..19; its ``DVLDataFormat21_t`` with
# the offsets: status @30, sound speed @34, distances @62, velX/velY/velZ1/velZ2 @142..
# 154, fomX..fomZ2 @158..170, DT2 X @190), the same bits as WHOI ds_sensors'
# ``nortekdvl1000_structs.h`` and the sonia-auv ROS driver, which gates ``velX`` on
# ``xVelValid`` and publishes it unchanged; and the sign from Nortek's DVL operations
# manual (2017) section 6.2: "a positive velocity in the X-direction goes in the
# direction of the X-axis arrow" (the instrument's own motion, not the bottom's).

REF_OFFSETS = {"status": 30, "sound_speed": 34, "dist_beam": 62, "vel_xyz": 142,
               "fom_xyz": 158, "dt2_x": 190}  # fmt: skip
REF_BITS = {"beam_dist": 4, "x_vel": 12, "y_vel": 13, "z1_vel": 14, "z2_vel": 15,
            "x_fom": 16, "y_fom": 17, "z1_fom": 18, "z2_fom": 19}  # fmt: skip


def _reference_datagram(status: int, vel: tuple[float, float, float, float],
                        fom: tuple[float, float, float, float],
                        dist: tuple[float, float, float, float]) -> bytes:
    """A DF21 datagram laid out at the reference's offsets (not navd's field table)."""
    buf = bytearray(222)
    struct.pack_into("<BBBBH", buf, 0, 0xA5, 10, 0x1B, 0x10, 212)
    buf[10], buf[11] = 1, 36  # version, offset of data
    buf[16:22] = bytes((124, 5, 1, 12, 0, 0))  # 2024-06-01 12:00:00 (struct tm)
    struct.pack_into("<H", buf, 24, 4)  # beams
    struct.pack_into("<I", buf, REF_OFFSETS["status"], status)
    struct.pack_into("<fff", buf, REF_OFFSETS["sound_speed"], 1500.0, 10.0, 12.5)
    struct.pack_into("<4f", buf, REF_OFFSETS["dist_beam"], *dist)
    struct.pack_into("<4f", buf, REF_OFFSETS["vel_xyz"], *vel)
    struct.pack_into("<4f", buf, REF_OFFSETS["fom_xyz"], *fom)
    struct.pack_into("<f", buf, REF_OFFSETS["dt2_x"], -0.1)
    struct.pack_into("<H", buf, 6, checksum(buf[10:]))
    struct.pack_into("<H", buf, 8, checksum(buf[:8]))
    return bytes(buf)


def _bits(*names: str) -> int:
    return sum(1 << REF_BITS[n] for n in names)


ALL_VALID = (_bits("x_vel", "y_vel", "z1_vel", "z2_vel", "x_fom", "y_fom", "z1_fom", "z2_fom")
             | 0xF << REF_BITS["beam_dist"])  # fmt: skip
VEL = (0.5, -0.25, 0.01, 0.03)  # forward along the X arrow, to port, a little up
FOM = (0.002, 0.003, 0.004, 0.006)
DIST = (10.0, 10.5, 9.5, 10.25)


def _decode_reference(status: int) -> DvlVelocity:
    (_ens, vel) = NortekDecoder().feed(_reference_datagram(status, VEL, FOM, DIST), T)
    assert isinstance(vel, DvlVelocity)
    return vel


def test_reference_all_valid_is_the_instruments_own_motion_unnegated() -> None:
    v = _decode_reference(ALL_VALID)
    assert v.kind == "bottom" and v.vel_frame == "instrument"
    assert v.vel_mps == pytest.approx((0.5, -0.25, 0.02), abs=1e-7)  # X, Y, mean(Z1, Z2)
    assert v.vel_mps[0] > 0  # type: ignore[index]  # the manual: positive along the arrow
    assert v.range_m == pytest.approx(DIST, abs=1e-6)
    assert v.sigma_mps == pytest.approx(0.006, abs=1e-7)  # the largest FOM used


@pytest.mark.parametrize(("cleared", "want"), [
    ("x_vel", None), ("y_vel", None),  # X and Y both needed
    ("z1_vel", (0.5, -0.25, 0.03)), ("z2_vel", (0.5, -0.25, 0.01)),  # one Z is enough
])  # fmt: skip
def test_reference_velocity_valid_bits(cleared: str, want: tuple[float, ...] | None) -> None:
    v = _decode_reference(ALL_VALID & ~_bits(cleared))
    if want is None:
        assert v.vel_mps is None
    else:
        assert v.vel_mps == pytest.approx(want, abs=1e-7)


def test_reference_distance_and_fom_bits() -> None:
    v = _decode_reference(ALL_VALID & ~(1 << (REF_BITS["beam_dist"] + 1)))  # beam 2
    assert v.range_m is not None and v.range_m[1] is None
    assert v.altitude_m == pytest.approx((10.0 + 9.5 + 10.25) / 3, abs=1e-6)
    assert _decode_reference(ALL_VALID & ~_bits("x_fom")).sigma_mps is None
    assert _decode_reference(ALL_VALID & ~_bits("z1_vel", "z1_fom")).sigma_mps == (
        pytest.approx(0.006, abs=1e-7))  # Z2's FOM, Z1 unused


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=1200) | st.integers(min_value=0, max_value=600).map(
    lambda n: b"\xff" * n))
def test_checksum_is_the_word_sum_at_any_length(data: bytes) -> None:
    """0xB58C + the little-endian u16 words (an odd last byte as its high byte), mod
    65536, whatever the length (the Adler-32 path up to 512 bytes, words beyond), for
    bytes, bytearray and memoryview alike."""
    import struct

    n = len(data) // 2
    want = 0xB58C + sum(struct.unpack_from(f"<{n}H", data))
    if len(data) & 1:
        want += data[-1] << 8
    for form in (data, bytearray(data), memoryview(data)):
        assert checksum(form) == want & 0xFFFF
