"""Sonardyne Ranger 2 $PSONLLD / $PSONALL: the real lines field by field, exact
re-encoding, the grid through pyproj, properties."""

from __future__ import annotations

import calendar
import importlib.util
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import make_decoder
from drivers.base import nmea_frame
from drivers.messages import Message, UsblFix, UsblNoFix, UsblShipHeading
from drivers.sonardyne import SonardyneDecoder, encode, encode_psonall
from tests.chunks import feed_chunks
from tests.upstream import upstream

FIX = Path(__file__).resolve().parents[1] / "fixtures" / "sonardyne"
HYP = settings(max_examples=200, deadline=None)
DAY = calendar.timegm((2024, 6, 1, 0, 0, 0))
T = DAY + 14 * 3600.0  # receive time: the lines' own day


def tod(h: int, m: int, s: int, cs: int = 0, ms: int | None = None) -> float:
    frac = cs / 100 if ms is None else ms / 1000
    return DAY + h * 3600 + m * 60 + s + frac


def real() -> tuple[list[Message], SonardyneDecoder, list[bytes]]:
    data = upstream("vendors/sonardyne-ranger2.log").read_bytes()
    d = SonardyneDecoder(utm_zone=30)
    return d.feed(data, T), d, data.splitlines(keepends=True)


def test_real_psonlld_every_field() -> None:
    msgs, d, _ = real()
    alvin, ship, rov = msgs[:3]
    # $PSONLLD,170004.53,ALVIN 914,A,28.8114807,-87.80925696,1951.156,13.96,13.96,0.00,2.62
    assert alvin == UsblFix(
        T, tod(17, 0, 4, 53), 0, 914, 28.8114807, -87.80925696, 0xF, 1951.156, 1, None,
        sigma_major_m=13.96, sigma_minor_m=13.96, ellipse_orientation_deg=0.0,
        sigma_depth_m=2.62, beacon_name="ALVIN 914", status="A",
    )  # fmt: skip
    # $PSONLLD,133707.59,Ship 1,A,51.3306281,-0.83499295,0.000,0.08,0.08,0.00,0.01: the vessel
    assert ship == UsblFix(
        T, tod(13, 37, 7, 59), 0, 0, 51.3306281, -0.83499295, 0xF, 0.0, 1, None,
        sigma_major_m=0.08, sigma_minor_m=0.08, ellipse_orientation_deg=0.0,
        sigma_depth_m=0.01, beacon_name="Ship 1", status="A",
    )  # fmt: skip
    # $PSONLLD,133707.52,2401,A,51.3315406,-0.83563975,999.916,5.33,5.33,0.00,0.62
    assert rov == UsblFix(
        T, tod(13, 37, 7, 52), 0, 2401, 51.3315406, -0.83563975, 0xF, 999.916, 1, None,
        sigma_major_m=5.33, sigma_minor_m=5.33, ellipse_orientation_deg=0.0,
        sigma_depth_m=0.62, beacon_name="2401", status="A",
    )  # fmt: skip
    assert d.stats.frames == 5 and d.stats.parse_errors == d.stats.unknown_records == 0


def test_real_psonall_every_field_against_pyproj() -> None:
    from pyproj import Transformer

    msgs, _, _ = real()
    crp, att, tdr = msgs[3:]
    inv = Transformer.from_crs(32630, 4326, always_xy=True)
    # $PSONALL,Ship 1,CRP,134446.175,650879.00,5688874.16,0.00,180.00,,G,0.00,0.00,,0.109,0.001
    lon, lat = inv.transform(650879.00, 5688874.16)
    assert isinstance(crp, UsblFix) and (crp.lat_deg, crp.lon_deg) == (lat, lon)
    assert (crp.beacon_id, crp.beacon_name, crp.reference_point) == (0, "Ship 1", "CRP")
    assert crp.t_valid == tod(13, 44, 46, ms=175) and crp.depth_m == 0.0
    assert crp.sigma_major_m == crp.sigma_minor_m == 0.109 / math.sqrt(2)
    assert crp.sigma_depth_m == 0.001
    assert att == UsblShipHeading(T, tod(13, 44, 46, ms=175), 180.0, None, roll_deg=0.0,
                                  pitch_deg=0.0, beacon_name="Ship 1")  # fmt: skip
    # $PSONALL,2401,Transducer,134446.178,650778.88,5688917.56,1000.09,,,G,,,,7.521,0.606
    lon, lat = inv.transform(650778.88, 5688917.56)
    assert isinstance(tdr, UsblFix) and (tdr.lat_deg, tdr.lon_deg) == (lat, lon)
    assert (tdr.beacon_id, tdr.reference_point, tdr.depth_m) == (2401, "Transducer", 1000.09)
    assert tdr.sigma_major_m == 7.521 / math.sqrt(2) and tdr.sigma_depth_m == 0.606
    # the same beacon's PSONLLD, 7 minutes earlier, projects within 1.2 m of it
    e, n = Transformer.from_crs(4326, 32630, always_xy=True).transform(-0.83563975, 51.3315406)
    assert math.hypot(e - 650778.88, n - 5688917.56) < 1.5


def test_real_lines_reencode_exactly() -> None:
    msgs, _, lines = real()
    assert [encode(m) for m in msgs[:3]] == lines[:3]
    assert encode_psonall(msgs[3], msgs[4], utm_zone=30) == lines[3]  # type: ignore[arg-type]
    assert encode_psonall(msgs[5], None, utm_zone=30) == lines[4]  # type: ignore[arg-type]


def test_psonall_without_grid_is_counted() -> None:
    data = upstream("vendors/sonardyne-ranger2.log").read_bytes()
    d = SonardyneDecoder()
    msgs = d.feed(data, T)
    assert [type(m).__name__ for m in msgs] == ["UsblFix"] * 3 + ["UsblShipHeading"]
    assert d.stats.reasons["psonall.utm_zone_not_set"] == 2


def test_beacon_names_and_status() -> None:
    d = SonardyneDecoder(beacon_ids={"2401": 1}, ship_name="Vessel")
    (a,) = d.feed(nmea_frame("PSONLLD,120000.00,2401,A,51.3,-0.8,10.0,1.0,1.0,0.0,0.1,,,,"), T)
    (b,) = d.feed(nmea_frame("PSONLLD,120000.00,Vessel,A,51.3,-0.8,0.0,1.0,1.0,0.0,0.1,,,,"), T)
    (c,) = d.feed(nmea_frame("PSONLLD,120000.00,Ship 1,V,,,,,,,,,,,"), T)
    assert (a.beacon_id, b.beacon_id) == (1, 0)
    assert c == UsblNoFix(T, tod(12, 0, 0), 1, beacon_name="Ship 1", status="V")
    assert encode(c) == nmea_frame("PSONLLD,120000.00,Ship 1,V,,,,,,,,,,,")


@pytest.mark.parametrize(
    "opts",
    [{"utm_zone": 99}, {"utm_hemisphere": "E"}, {"time_source": "x"}, {"beacon_ids": {1: 2}},
     {"ship_name": 3}],
)  # fmt: skip
def test_bad_options_are_value_errors(opts: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        make_decoder("sonardyne", **opts)


@pytest.mark.parametrize(
    "body",
    [
        "PSONLLD,120000.00,X,A,95.0,-0.8,1.0,1.0,1.0,0.0,0.1,,,,",  # latitude
        "PSONLLD,120000.00,X,A,51.0,-190.8,1.0,1.0,1.0,0.0,0.1,,,,",  # longitude
        "PSONLLD,120000.00,X,A,51.0,,1.0,1.0,1.0,0.0,0.1,,,,",  # half a position
        "PSONLLD,120000.00,X,A,51.0,1.0,1.0,-1.0,1.0,0.0,0.1,,,,",  # negative sigma
        "PSONLLD,126000.00,X,A,51.0,1.0,1.0,1.0,1.0,0.0,0.1,,,,",  # time
        "PSONLLD,120000.00,X,AA,51.0,1.0,1.0,1.0,1.0,0.0,0.1,,,,",  # status
        "PSONALL,X,CRP,134446.175,-5.0,5688874.16,0.00,,,G,,,,0.1,0.1",  # off the grid
        "PSONALL,X,CRP,134446.175,650879.00,,0.00,,,G,,,,0.1,0.1",  # half a position
        "PSONALL,X,CRP,134446.175,,,0.00,400.0,,G,,,,0.1,0.1",  # heading
    ],
)
def test_bad_fields_are_parse_errors(body: str) -> None:
    d = SonardyneDecoder(utm_zone=30)
    assert d.feed(nmea_frame(body), T) == []
    assert d.stats.parse_errors == 1


# --------------------------------------------------------------------------- properties

cm = st.integers(0, 999_999).map(lambda k: k / 100)


@st.composite
def fixes(draw: st.DrawFn) -> UsblFix:
    name = draw(st.sampled_from(["ROV 7", "2401", "ALVIN 914", "Ship 1"]))
    bid = {"ROV 7": 7, "2401": 2401, "ALVIN 914": 914, "Ship 1": 0}[name]
    depth = draw(st.integers(-99_999, 9_999_999)) / 1000
    return UsblFix(
        T, T + draw(st.integers(-3_960_000, 3_960_000)) / 100, 0, bid,
        draw(st.integers(-900_000_000, 900_000_000)) / 10**7,
        draw(st.integers(-18_000_000_000, 18_000_000_000)) / 10**8, 0xF, depth, 1, None,
        sigma_major_m=draw(cm), sigma_minor_m=draw(cm), ellipse_orientation_deg=draw(cm),
        sigma_depth_m=draw(cm), beacon_name=name, status="A",
    )  # fmt: skip


@HYP
@given(fixes())
def test_round_trip(m: UsblFix) -> None:
    d = SonardyneDecoder()
    assert d.feed(encode(m), T) == [m]


def _feed_chunks(data: bytes, cuts: list[int]) -> tuple[list[Message], dict[str, Any]]:
    return feed_chunks(lambda: SonardyneDecoder(utm_zone=31), data, cuts, T, step_s=0.0)


@HYP
@given(st.lists(st.integers(0, 10**6), max_size=30))
def test_chunking_invariance(cuts: list[int]) -> None:
    data = b"\xff$PS" + (FIX / "sonardyne-track.txt").read_bytes()
    assert _feed_chunks(data, cuts) == _feed_chunks(data, [])


@HYP
@given(st.binary(max_size=2000), st.lists(st.integers(0, 4000), max_size=10))
def test_random_bytes_never_raise(data: bytes, cuts: list[int]) -> None:
    _, stats = _feed_chunks(data, cuts)
    assert not any(k.startswith("internal") for k in stats["reasons"])


def test_fixture_track() -> None:
    d = SonardyneDecoder(utm_zone=31)
    msgs = d.feed((FIX / "sonardyne-track.txt").read_bytes(), DAY + 9 * 3600.0)
    fixes_ = [m for m in msgs if isinstance(m, UsblFix)]
    assert len(fixes_) == 32 and sum(isinstance(m, UsblShipHeading) for m in msgs) == 8
    rov = [f for f in fixes_ if f.beacon_id == 2401 and f.reference_point is None]
    assert [f.ellipse_orientation_deg for f in rov] == [30.0 + k for k in range(8)]
    assert d.stats.parse_errors == 0


def test_fixtures_are_what_the_script_makes() -> None:
    spec = importlib.util.spec_from_file_location("sd_make_fixtures", FIX / "make_fixtures.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.track() == (FIX / "sonardyne-track.txt").read_bytes()
