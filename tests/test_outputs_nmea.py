"""NMEA output: every sentence parses back with pynmea2, checksums, <= 82 chars, empty
(never zero) fields for unknowns, rounding carry in lat/lon and time, midnight."""

from __future__ import annotations

import math
import re
from datetime import UTC, datetime

import pynmea2
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.base import nmea_checksum
from drivers.nmea import deg_to_nmea_lat, deg_to_nmea_lon
from navd.outputs.nmea import MAX_SENTENCE_LEN, NmeaFormatter, fmt_fixed
from navd.solution import Solution


def format_latlon(v: float, is_lat: bool, decimals: int) -> tuple[str, str]:
    """The lat/lon fields exactly as NmeaFormatter writes them into GGA."""
    s = sol(lat_deg=v if is_lat else 0.0, lon_deg=0.0 if is_lat else v, depth_m=None,
            geoid_sep_m=None)  # short line: no decimals degraded
    f = fields(NmeaFormatter(decimals=decimals).gga(s).decode())
    out = (f[2], f[3]) if is_lat else (f[4], f[5])
    if -180 <= v <= 180:
        helper = deg_to_nmea_lat(v, decimals) if is_lat else deg_to_nmea_lon(v, decimals)
        assert out == helper
    return out

ALL = ("GGA", "RMC", "ZDA", "HDT", "VTG", "GST")
T0 = datetime(2024, 5, 17, 10, 30, 15, 250000, tzinfo=UTC).timestamp()


def sol(**kw: object) -> Solution:
    base: dict[str, object] = dict(
        t_valid=T0,
        lat_deg=43.50205667,
        lon_deg=-7.27572,
        depth_m=150.2,
        height_ellipsoid_m=-98.1,
        sigma_north_m=0.4,
        sigma_east_m=0.3,
        sigma_down_m=0.05,
        roll_deg=1.0,
        pitch_deg=-2.0,
        heading_deg=123.456,
        vel_ned_mps=(0.5, 0.5, 0.0),
        geoid_sep_m=52.1,
        mode="fused",
    )
    base.update(kw)
    return Solution(**base)  # type: ignore[arg-type]


def lines(out: bytes) -> list[str]:
    assert out.endswith(b"\r\n")
    return [s for s in out.decode("ascii").split("\r\n") if s]


def check_frame(line: str) -> pynmea2.NMEASentence:
    assert len(line) + 2 <= MAX_SENTENCE_LEN, line
    assert line.startswith("$")
    body, ck = line[1:].rsplit("*", 1)
    assert int(ck, 16) == nmea_checksum(body.encode())
    assert ck == ck.upper()
    return pynmea2.parse(line, check=True)


def fields(line: str) -> list[str]:
    return line[1:].rsplit("*", 1)[0].split(",")


# --------------------------------------------------------------------------- full set


def test_all_sentences_parse_back_with_pynmea2() -> None:
    f = NmeaFormatter(sentences=ALL)
    out = lines(f.format(sol()))
    assert [ln[3:6] for ln in out] == list(ALL)
    msgs = [check_frame(ln) for ln in out]
    gga, rmc, zda, hdt, vtg, gst = msgs
    assert gga.talker == "IN"
    assert gga.latitude == pytest.approx(43.50205667, abs=1e-7)
    assert gga.longitude == pytest.approx(-7.27572, abs=1e-7)
    assert gga.gps_qual == 6  # estimated / dead reckoning
    assert gga.num_sats == ""
    assert float(gga.altitude) == -150.2 and gga.altitude_units == "M"
    assert float(gga.geo_sep) == 52.1
    assert float(gga.horizontal_dil) == 0.5  # hypot(0.4, 0.3) / 1 m
    assert gga.timestamp.strftime("%H:%M:%S.%f") == "10:30:15.250000"
    assert rmc.status == "A" and rmc.mode_indicator == "E"
    assert rmc.datestamp.isoformat() == "2024-05-17"
    assert float(rmc.spd_over_grnd) == pytest.approx(math.hypot(0.5, 0.5) * 3600 / 1852, abs=0.005)
    assert float(rmc.true_course) == 45.0
    assert (zda.day, zda.month, zda.year) == (17, 5, 2024)
    assert zda.timestamp.strftime("%H:%M:%S.%f") == "10:30:15.250000"
    assert float(hdt.heading) == 123.46
    assert float(vtg.true_track) == 45.0
    assert float(vtg.spd_over_grnd_kmph) == pytest.approx(math.hypot(0.5, 0.5) * 3.6, abs=0.005)
    assert gst.rms is None and gst.data[1] == ""  # no pseudoranges
    assert (gst.std_dev_latitude, gst.std_dev_longitude) == (0.4, 0.3)
    assert gst.std_dev_altitude == 0.05
    assert (gst.std_dev_major, gst.std_dev_minor) == (0.4, 0.3)
    assert gst.orientation == 0.0


def test_golden_gga_bytes() -> None:
    """A pinned line: a regression changes these exact bytes. The checksum ``*40`` was
    cross-checked with ``pynmea2.GGA(...).render()``."""
    out = NmeaFormatter().gga(sol())
    assert out == b"$INGGA,103015.25,4330.12340,N,00716.54320,W,6,,0.5,-150.20,M,52.10,M,,*40\r\n"


def test_default_sentences_and_talker() -> None:
    f = NmeaFormatter()
    assert f.sentences == ("GGA", "RMC", "ZDA")
    assert NmeaFormatter(sentences=["rmc"]).sentences == ("GGA", "RMC")
    g = NmeaFormatter(talker="GP").gga(sol())
    assert g.startswith(b"$GPGGA,")


@pytest.mark.parametrize(
    "kw",
    [dict(talker="INX"), dict(talker="I$"), dict(sentences=["GLL"]), dict(decimals=3),
     dict(decimals=10), dict(hdop_scale_m=0), dict(quality={"fused": 9})],
)
def test_bad_options_raise_value_error(kw: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        NmeaFormatter(**kw)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- no fix / empty


@pytest.mark.parametrize("mode", ["init", "no_fix"])
def test_no_fix_modes_give_quality_0_and_empty_position(mode: str) -> None:
    out = lines(NmeaFormatter(sentences=ALL).format(sol(mode=mode)))
    gga = fields(out[0])
    assert gga[1] == "103015.25"
    assert gga[2:6] == ["", "", "", ""]  # never 0000.00000,N,00000.00000,E
    assert gga[6] == "0"
    assert gga[8:12] == ["", "", "", ""]  # no HDOP, no altitude without a fix
    assert gga[11] == ""
    rmc = fields(out[1])
    assert rmc[2] == "V" and rmc[3:7] == ["", "", "", ""] and rmc[12] == "N"
    assert rmc[7:9] == ["", ""]
    assert rmc[9] == "170524"  # the date is still known
    for ln in out:
        check_frame(ln)
    assert check_frame(out[0]).latitude == 0.0  # pynmea2 maps '' to 0.0 (null island!) ...
    assert check_frame(out[0]).lat == ""  # ... but the field on the wire is empty


def test_no_fix_gga_false_sends_no_gga_without_a_position() -> None:
    """``no_fix_gga: false`` (the shipped gpsd targets): no GGA while there is no position,
    in the solutions and in the no-fix sentences of the status period; with a position,
    the GGA as always."""
    fmt = NmeaFormatter(sentences=("GGA", "RMC", "GST"), no_fix_gga=False)
    for out in (fmt.format(sol(mode="no_fix")), *fmt.status(1.7e9, mode=None)):
        kinds = [ln[3:6] for ln in lines(out)]
        assert kinds == ["RMC", "GST"], out
    assert [ln[3:6] for ln in lines(fmt.format(sol()))] == ["GGA", "RMC", "GST"]
    assert next(ln[3:6] for ln in lines(NmeaFormatter().format(sol(mode="init")))) == "GGA"


def test_missing_position_in_a_fix_mode_is_no_fix() -> None:
    for kw in (dict(lat_deg=None), dict(lon_deg=math.nan), dict(lat_deg=math.inf)):
        gga = fields(NmeaFormatter().gga(sol(**kw)).decode().strip())
        assert gga[6] == "0" and gga[2:6] == ["", "", "", ""]


def test_unknown_values_are_empty_fields_never_zero() -> None:
    s = sol(depth_m=None, height_ellipsoid_m=None, geoid_sep_m=None, sigma_north_m=None,
            sigma_east_m=math.nan, sigma_down_m=None, heading_deg=None, vel_ned_mps=None)
    out = lines(NmeaFormatter(sentences=ALL).format(s))
    gga, rmc, _zda, hdt, vtg, gst = (fields(x) for x in out)
    assert gga[6] == "6"
    assert gga[7:15] == ["", "", "", "", "", "", "", ""]
    assert rmc[7:9] == ["", ""]
    assert hdt[1:] == ["", "T"]
    assert vtg[1] == "" and vtg[5] == "" and vtg[7] == ""
    assert gst[2:] == ["", "", "", "", "", "", ""]
    for ln in out:
        check_frame(ln)


def test_altitude_from_ellipsoidal_height_when_depth_unknown() -> None:
    gga = fields(NmeaFormatter().gga(sol(depth_m=None, height_ellipsoid_m=-100.0,
                                         geoid_sep_m=50.0)).decode().strip())
    assert gga[9:13] == ["-150.00", "M", "50.00", "M"]
    gga = fields(NmeaFormatter().gga(sol(depth_m=None, geoid_sep_m=None)).decode().strip())
    assert gga[9:13] == ["", "", "", ""]


def test_surface_altitude_is_not_negative_zero() -> None:
    gga = fields(NmeaFormatter().gga(sol(depth_m=0.001)).decode().strip())
    assert gga[9] == "0.00"
    assert fmt_fixed(-0.0001, 2) == "0.00" and fmt_fixed(-0.01, 2) == "-0.01"


def test_hdop_scale_and_clamp() -> None:
    f = NmeaFormatter(hdop_scale_m=5.0)
    assert fields(f.gga(sol(sigma_north_m=3.0, sigma_east_m=4.0)).decode())[8] == "1.0"
    f1 = NmeaFormatter()
    assert fields(f1.gga(sol(sigma_north_m=0.0, sigma_east_m=0.0)).decode())[8] == "0.1"
    assert fields(f1.gga(sol(sigma_north_m=1e4, sigma_east_m=0.0)).decode())[8] == "99.9"


def test_quality_override() -> None:
    f = NmeaFormatter(quality={"fused": 1, "coasting": 0})
    assert fields(f.gga(sol(mode="fused")).decode())[6] == "1"
    assert fields(f.gga(sol(mode="dead_reckoning")).decode())[6] == "6"
    coast = fields(f.gga(sol(mode="coasting")).decode())
    assert coast[6] == "0" and coast[2] == ""
    assert fields(f.gga(sol(mode="something_new")).decode())[6] == "0"


def test_heading_and_course_wrap_at_360() -> None:
    f = NmeaFormatter(sentences=ALL)
    out = lines(f.format(sol(heading_deg=359.999, vel_ned_mps=(1.0, -1e-9, 0.0))))
    assert fields(out[3])[1] == "0.00"
    assert fields(out[1])[8] == "0.0"  # COG 359.99999 -> 0.0, not 360.0
    assert fields(lines(f.format(sol(heading_deg=-90.0)))[3])[1] == "270.00"


def test_course_empty_when_not_moving() -> None:
    out = lines(NmeaFormatter(sentences=ALL).format(sol(vel_ned_mps=(0.0, 0.0, 0.3))))
    rmc = fields(out[1])
    assert rmc[7] == "0.00" and rmc[8] == ""


# --------------------------------------------------------------------------- rounding carry


@pytest.mark.parametrize(
    ("deg", "is_lat", "decimals", "text", "hemi"),
    [
        (59.9999999 / 60 + 10, True, 5, "1100.00000", "N"),  # 10 deg 59.9999999' -> 11 deg
        (-(12 + 59.999996 / 60), True, 5, "1300.00000", "S"),
        (12 + 59.999994 / 60, True, 5, "1259.99999", "N"),
        (179.99999999, False, 5, "18000.00000", "E"),
        (-0.0000000001, False, 5, "00000.00000", "E"),  # rounds to zero: no "W" for 0
        (-0.0000001, True, 7, "0000.0000060", "S"),
        (89.99999999, True, 4, "9000.0000", "N"),
        (0.5, True, 4, "0030.0000", "N"),
        (-7.27572, False, 5, "00716.54320", "W"),
        (190.0, False, 5, "17000.00000", "W"),  # wrapped to -170
    ],
)
def test_latlon_rounding_cases(deg: float, is_lat: bool, decimals: int, text: str,
                               hemi: str) -> None:
    assert format_latlon(deg, is_lat, decimals) == (text, hemi)


def test_latitude_out_of_range_is_no_fix() -> None:
    gga = fields(NmeaFormatter().gga(sol(lat_deg=90.0001)).decode())
    assert gga[6] == "0" and gga[2:6] == ["", "", "", ""]


def _parse_dm(text: str, hemi: str, is_lat: bool) -> float:
    w = 2 if is_lat else 3
    v = int(text[:w]) + float(text[w:]) / 60.0
    return -v if hemi in "SW" else v


@settings(max_examples=300, deadline=None)
@given(
    lat=st.floats(-90, 90, allow_nan=False),
    lon=st.floats(-180, 180, allow_nan=False),
    decimals=st.integers(4, 9),
)
def test_latlon_never_prints_60_minutes_and_round_trips(lat: float, lon: float,
                                                        decimals: int) -> None:
    for v, is_lat in ((lat, True), (lon, False)):
        text, hemi = format_latlon(v, is_lat, decimals)
        w = 2 if is_lat else 3
        assert re.fullmatch(rf"\d{{{w}}}[0-5]\d\.\d{{{decimals}}}", text), text
        back = _parse_dm(text, hemi, is_lat)
        assert abs(back - v) <= 0.5 * 10**-decimals / 60 + 1e-12


@settings(max_examples=200, deadline=None)
@given(
    minutes_off=st.integers(0, 50),  # distance below a whole degree, in 1e-8 minutes
    deg=st.integers(0, 88),
    sign=st.sampled_from([1, -1]),
)
def test_carry_just_below_whole_degree(minutes_off: int, deg: int, sign: int) -> None:
    v = sign * (deg + (60 - minutes_off * 1e-8) / 60)
    text, _ = format_latlon(v, True, 5)
    # within half a unit of 1e-5' below the next degree: must carry, never "xx60.00000"
    assert text == f"{deg + 1:02d}00.00000"


@settings(max_examples=150, deadline=None)
@given(
    lat=st.floats(-90, 90, allow_nan=False),
    lon=st.floats(-180, 180, allow_nan=False),
    depth=st.one_of(st.none(), st.floats(-10, 11000, allow_nan=False)),
    sig=st.one_of(st.none(), st.floats(0, 1e6, allow_nan=False)),
    geoid=st.one_of(st.none(), st.floats(-110, 90, allow_nan=False)),
    t=st.floats(0, 4102444800, allow_nan=False),
    decimals=st.integers(4, 9),
    mode=st.sampled_from(["init", "dead_reckoning", "fused", "coasting", "no_fix"]),
)
def test_any_solution_gives_valid_short_sentences(lat: float, lon: float, depth: float | None,
                                                  sig: float | None, geoid: float | None,
                                                  t: float, decimals: int, mode: str) -> None:
    f = NmeaFormatter(sentences=ALL, decimals=decimals, talker="IN")
    s = sol(t_valid=t, lat_deg=lat, lon_deg=lon, depth_m=depth, sigma_north_m=sig,
            sigma_east_m=sig, sigma_down_m=sig, geoid_sep_m=geoid, mode=mode)
    for ln in lines(f.format(s)):
        msg = check_frame(ln)
        if ln[3:6] == "GGA" and msg.gps_qual:
            assert msg.latitude == pytest.approx(lat, abs=1e-4 / 60 + 1e-12)


any_float = st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True))


@settings(max_examples=150, deadline=None)
@given(depth=any_float, sig=any_float, geoid=any_float, h=any_float, heading=any_float,
       vn=any_float, ve=any_float)
def test_absurd_values_never_break_the_sentence(depth: float | None, sig: float | None,
                                                geoid: float | None, h: float | None,
                                                heading: float | None, vn: float | None,
                                                ve: float | None) -> None:
    vel = None if vn is None or ve is None else (vn, ve, 0.0)
    s = sol(depth_m=depth, sigma_north_m=sig, sigma_east_m=sig, sigma_down_m=sig,
            geoid_sep_m=geoid, height_ellipsoid_m=h, heading_deg=heading, vel_ned_mps=vel)
    for ln in lines(NmeaFormatter(sentences=ALL, decimals=9).format(s)):
        check_frame(ln)
        assert "nan" not in ln.lower() and "inf" not in ln.lower()


def test_long_gga_degrades_decimals_to_fit_82() -> None:
    f = NmeaFormatter(decimals=9)
    s = sol(lat_deg=-89.123456789, lon_deg=-179.123456789, depth_m=10999.5,
            geoid_sep_m=-105.5, sigma_north_m=50.0, sigma_east_m=50.0)
    out = f.gga(s)
    assert len(out) <= 82
    lat = fields(out.decode())[2]
    assert 4 <= len(lat.split(".")[1]) < 9
    assert check_frame(out.decode().strip()).latitude == pytest.approx(-89.123456789, abs=1e-7)
    # a short line keeps all 9 decimals
    short = NmeaFormatter(decimals=9).gga(sol(depth_m=None, geoid_sep_m=None))
    assert len(fields(short.decode())[2].split(".")[1]) == 9


# --------------------------------------------------------------------------- time


def test_midnight_rollover_carries_into_the_date() -> None:
    midnight = datetime(2024, 12, 31, tzinfo=UTC).timestamp() + 86400  # 2025-01-01 00:00
    f = NmeaFormatter(sentences=("GGA", "RMC", "ZDA"))
    out = [fields(x) for x in lines(f.format(sol(t_valid=midnight - 0.004)))]
    assert out[0][1] == "000000.00"
    assert out[1][1] == "000000.00" and out[1][9] == "010125"
    assert out[2][1:5] == ["000000.00", "01", "01", "2025"]
    before = [fields(x) for x in lines(f.format(sol(t_valid=midnight - 0.006)))]
    assert before[0][1] == "235959.99"
    assert before[1][9] == "311224"
    assert before[2][1:5] == ["235959.99", "31", "12", "2024"]


def test_leap_day_and_pre_2000_dates() -> None:
    f = NmeaFormatter(sentences=("ZDA", "RMC"))
    t = datetime(2028, 2, 29, 12, tzinfo=UTC).timestamp()
    out = [fields(x) for x in lines(f.format(sol(t_valid=t)))]
    assert [x[0] for x in out] == ["INGGA", "INZDA", "INRMC"]
    assert out[2][9] == "290228" and out[1][2:5] == ["29", "02", "2028"]
    t = datetime(1999, 12, 31, 23, 59, 59, tzinfo=UTC).timestamp()
    zda = check_frame(lines(f.zda(sol(t_valid=t)))[0])
    assert (zda.day, zda.month, zda.year) == (31, 12, 1999)


@pytest.mark.parametrize("mode", [None, "init", "no_fix"])
def test_status_is_the_no_fix_sentences_while_there_is_no_solution(mode: str | None) -> None:
    """What a display gets once per status period when navd computes nothing: GGA quality
    0 with every position field empty, RMC V / N, ZDA: the time goes on, no position."""
    f = NmeaFormatter(sentences=("GGA", "RMC", "ZDA", "GST"))
    t = datetime(2023, 11, 14, 22, 13, 20, 120000, tzinfo=UTC).timestamp()
    (out,) = f.status(t, mode)
    lines = out.decode().split("\r\n")
    assert lines[0].startswith("$INGGA,221320.12,,,,,0,,,,,,,,*")
    assert lines[1].startswith("$INRMC,221320.12,V,,,,,,,141123,,,N*")
    assert lines[2].startswith("$INZDA,221320.12,14,11,2023,00,00*")
    assert lines[3].startswith("$INGST,221320.12,,,,,,,*")


@pytest.mark.parametrize("mode", ["fused", "coasting", "dead_reckoning"])
def test_status_is_nothing_with_a_solution(mode: str) -> None:
    assert NmeaFormatter().status(1.7e9, mode) == []


@settings(max_examples=500, deadline=None)
@given(st.floats(-62_135_596_800.0, 253_402_300_799.0) | st.floats(-1e6, 4e9))
def test_utc_parts_match_datetime(t: float) -> None:
    """The time of day and date from the date's ordinal are datetime's (as first written:
    datetime + timedelta, strftime), centisecond rounding across midnight included."""
    from datetime import timedelta

    from navd.outputs.nmea import _utc_parts

    cs = round(t * 100.0)
    day, cs_of_day = divmod(cs, 8_640_000)
    try:
        dt = datetime(1970, 1, 1, tzinfo=UTC) + timedelta(days=day, microseconds=cs_of_day * 10_000)
    except OverflowError:
        with pytest.raises(OverflowError):
            _utc_parts(t)
        return
    hms, d = _utc_parts(t)
    assert hms == dt.strftime("%H%M%S.") + f"{cs_of_day % 100:02d}"
    assert (d.year, d.month, d.day) == (dt.year, dt.month, dt.day)
    assert f"{d.day:02d}{d.month:02d}{d.year % 100:02d}" == dt.strftime("%d%m%y")
