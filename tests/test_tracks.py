"""Track writers (navd/tracks.py): formats, determinism, None as empty, USBL fix CSV."""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.messages import UsblFix
from navd.solution import FixRecord, Solution
from navd.tracks import (
    FIX_COLUMNS,
    TRACK_COLUMNS,
    UTM_COLUMNS,
    UtmGrid,
    fmt,
    horizontal_errors,
    iso_utc,
    open_track,
    read_track_csv,
    solution_from_json,
    track_csv,
    write_track,
    write_usbl_fixes,
)


def sol(t: float, lat: float | None, lon: float | None, mode: str = "fused",
        sigma: float | None = 1.5) -> Solution:
    return Solution(t_valid=t, lat_deg=lat, lon_deg=lon, depth_m=100.25,
                    height_ellipsoid_m=-51.75, sigma_north_m=sigma, sigma_east_m=sigma,
                    sigma_down_m=None, heading_deg=359.99996, mode=mode)


TRACK = [
    sol(1717243200.0, None, None, "init", None),
    sol(1717243200.2, 43.05, 6.12),
    sol(1717243200.4, 43.050001, -0.0000000001),
    sol(1717243200.6, None, None, "no_fix", None),
    sol(1717243200.8, 43.050002, 6.120002, "coasting"),
]


def test_csv_columns_rows_and_empty_fields(tmp_path: Path) -> None:
    p = write_track(tmp_path / "t.csv", TRACK)
    lines = p.read_text().splitlines()
    assert lines[0] == ",".join(TRACK_COLUMNS)
    assert len(lines) == 1 + len(TRACK)
    # None -> empty; 359.99996 deg -> 0.0000 (not 360.0000); time_utc: ISO 8601 UTC
    assert lines[1] == "1717243200.000000,,,100.2500,,,,0.0000,init,2024-06-01T12:00:00.000000Z"
    assert lines[2] == ("1717243200.200000,43.050000000,6.120000000,100.2500,1.5000,1.5000,,"
                        "0.0000,fused,2024-06-01T12:00:00.200000Z")
    rows = read_track_csv(p)
    assert rows[2]["lon_deg"] == "0.000000000"  # never "-0.000000000"
    assert [r["mode"] for r in rows] == ["init", "fused", "fused", "no_fix", "coasting"]


def test_geojson_segments_split_at_no_fix(tmp_path: Path) -> None:
    doc = json.loads(write_track(tmp_path / "t.geojson", TRACK).read_text())
    assert doc["type"] == "FeatureCollection"
    segs = [f["geometry"]["coordinates"] for f in doc["features"]]
    assert [len(s) for s in segs] == [2, 1]
    assert segs[0][0] == [6.12, 43.05, -100.25]  # lon, lat, -depth (RFC 7946 order)
    assert doc["features"][1]["properties"]["modes"] == ["coasting"]


def test_kml_is_xml_with_one_placemark_per_segment(tmp_path: Path) -> None:
    root = ET.parse(write_track(tmp_path / "t.kml", TRACK)).getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    marks = root.findall(".//k:Placemark", ns)
    assert len(marks) == 2
    coords = marks[0].find(".//k:coordinates", ns)
    assert coords is not None and coords.text is not None
    assert coords.text.split()[0] == "6.120000000,43.050000000,0"


def test_deterministic_bytes(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for ext in ("csv", "geojson", "kml"):
        a = write_track(tmp_path / "a" / f"t.{ext}", TRACK).read_bytes()
        b = write_track(tmp_path / "b" / f"t.{ext}", list(TRACK)).read_bytes()
        assert hashlib.sha256(a).digest() == hashlib.sha256(b).digest()


def test_unknown_extension_is_value_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown track format"):
        write_track(tmp_path / "t.gpx", TRACK)


def test_usbl_fixes_raw_and_records(tmp_path: Path) -> None:
    fix = UsblFix(t_rx=10.5, t_valid=10.0, frame_number=7, beacon_id=1, lat_deg=43.0,
                  lon_deg=6.0, hydrophone_flags=0xF, depth_m=99.5, depth_validity=1,
                  sensor_depth_m=None)
    text = write_usbl_fixes(tmp_path / "raw.csv", [fix]).read_text().splitlines()
    assert text[0] == ",".join(FIX_COLUMNS)
    row = dict(zip(FIX_COLUMNS, text[1].split(","), strict=True))
    assert row["frame_number"] == "7" and row["hydrophone_flags"] == "F"
    assert row["accepted"] == "" and row["nis"] == ""  # raw fix: no decision known
    rec = FixRecord(t_valid=10.0, t_rx=10.5, beacon_id=1, lat_deg=43.0, lon_deg=6.0,
                    sigma_m=1.2, slant_range_m=math.nan, nis=25.0, accepted=False,
                    reason="gate, nis")
    text = write_usbl_fixes(tmp_path / "rec.csv", [rec]).read_text().splitlines()
    row = dict(zip(FIX_COLUMNS, text[1].split(","), strict=True))
    assert row["accepted"] == "0" and row["nis"] == "25.0000" and row["sigma_m"] == "1.2000"
    assert row["reason"] == "gate; nis"  # commas cannot break the CSV


def test_horizontal_errors_against_truth() -> None:
    import numpy as np

    t = np.array([0.0, 10.0])
    truth = {"t_unix": t, "lat_deg": np.array([43.0, 43.0]), "lon_deg": np.array([6.0, 6.001]),
             "depth_m": np.array([10.0, 10.0])}
    on = [sol(5.0, 43.0, 6.0005)]
    assert horizontal_errors(on, truth)[0] == pytest.approx(0.0, abs=1e-6)  # type: ignore[index]
    off = [sol(5.0, 43.0 + 1e-5, 6.0005)]  # 1e-5 deg north = 1.11 m
    rms, mx, n = horizontal_errors(off, truth)  # type: ignore[misc]
    assert rms == pytest.approx(1.111, abs=0.005) and mx == rms and n == 1
    assert horizontal_errors([sol(50.0, 43.0, 6.0)], truth) is None  # outside the truth


def test_solution_from_json_round_trip() -> None:
    from navd.outputs.json import JsonFormatter

    s = sol(1717243200.25, 43.05, 6.12)
    back = solution_from_json(json.loads(JsonFormatter().solution(s)))
    assert back.t_valid == s.t_valid and back.lat_deg == s.lat_deg and back.mode == "fused"
    assert back.sigma_down_m is None


# --------------------------------------------------------------- issue 20 item 7: for GIS


def test_time_utc_agrees_with_t_unix_to_the_digit() -> None:
    """The ISO column is the t_unix column's own rounding, never one microsecond apart."""
    for t in (1717243200.0, 1717243200.1234565, 1717243200.9999996, 0.0, -0.25, 951782400.5):
        iso = iso_utc(t)
        back = dt.datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp()
        assert f"{back:.6f}" == f"{t:.6f}".replace("-0.000000", "0.000000"), (t, iso)
    assert iso_utc(1717243200.9999996) == "2024-06-01T12:00:01.000000Z"
    assert iso_utc(-0.25) == "1969-12-31T23:59:59.750000Z"
    assert iso_utc(None) == "" and iso_utc(math.nan) == ""


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=-62_135_596_800.0, max_value=253_402_300_799.0),
       st.sampled_from([0, 3, 6]))
def test_iso_utc_is_the_datetime_strftime_of_its_seconds(x: float, decimals: int) -> None:
    """The dates kept per day give the string the datetime arithmetic and strftime gave
    (years 1 to 9999, before 1970 too)."""
    s = fmt(x, decimals)
    whole, _, frac = s.partition(".")
    sec = int(whole)
    if s.startswith("-") and frac.strip("0"):
        sec -= 1
        frac = f"{10**decimals - int(frac):0{decimals}d}"
    stamp = (dt.datetime(1970, 1, 1, tzinfo=dt.UTC) + dt.timedelta(seconds=sec)).strftime(
        "%Y-%m-%dT%H:%M:%S")
    assert iso_utc(x, decimals) == (f"{stamp}.{frac}Z" if frac else f"{stamp}Z")


def test_geojson_points_carry_their_times(tmp_path: Path) -> None:
    doc = json.loads(write_track(tmp_path / "t.geojson", TRACK).read_text())
    f0, f1 = doc["features"]
    assert f0["properties"]["coordTimes"] == ["2024-06-01T12:00:00.200000Z",
                                              "2024-06-01T12:00:00.400000Z"]
    assert len(f0["properties"]["coordTimes"]) == len(f0["geometry"]["coordinates"])
    assert f1["properties"]["t_start_utc"] == "2024-06-01T12:00:00.800000Z"


def test_kml_segments_have_an_iso_timespan(tmp_path: Path) -> None:
    root = ET.parse(write_track(tmp_path / "t.kml", TRACK)).getroot()
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    spans = root.findall(".//k:Placemark/k:TimeSpan", ns)
    assert [(s.findtext("k:begin", namespaces=ns), s.findtext("k:end", namespaces=ns))
            for s in spans] == [("2024-06-01T12:00:00.200000Z", "2024-06-01T12:00:00.400000Z"),
                                ("2024-06-01T12:00:00.800000Z", "2024-06-01T12:00:00.800000Z")]
    desc = root.findtext(".//k:Placemark/k:description", namespaces=ns)
    assert desc is not None and desc.startswith("2024-06-01T12:00:00.200Z .. ")


def test_utm_columns_through_pyproj(tmp_path: Path) -> None:
    from pyproj import Transformer

    rows = read_track_csv(write_track(tmp_path / "t.csv", TRACK, UtmGrid.parse("auto")))
    assert list(rows[0])[-3:] == list(UTM_COLUMNS)
    assert rows[0]["utm_zone"] == rows[0]["easting_m"] == ""  # no position yet
    e, n = Transformer.from_crs(4326, 32632, always_xy=True).transform(6.12, 43.05)
    assert rows[1]["utm_zone"] == "32N"  # 6.12 E: zone 32
    assert float(rows[1]["easting_m"]) == pytest.approx(e, abs=1e-4)
    assert float(rows[1]["northing_m"]) == pytest.approx(n, abs=1e-4)
    # a zone given: every point in it (a GIS layer has one CRS), also across the boundary
    rows = read_track_csv(write_track(tmp_path / "z.csv", TRACK, UtmGrid.parse("31n")))
    e31, _ = Transformer.from_crs(4326, 32631, always_xy=True).transform(6.12, 43.05)
    assert rows[1]["utm_zone"] == "31N" and float(rows[1]["easting_m"]) == pytest.approx(e31)
    for bad in ("61", "0", "31X", "north"):
        with pytest.raises(ValueError, match="--utm"):
            UtmGrid.parse(bad)


def test_streamed_track_is_the_whole_list_written_at_once(tmp_path: Path) -> None:
    """open_track fed one solution at a time (what a replay does) gives the bytes of
    write_track on the list, for every format; the segment spools are freed."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for ext in ("csv", "geojson", "kml"):
        with open_track(tmp_path / "a" / f"t.{ext}") as w:
            for s in TRACK * 3:
                w.add(s)
        whole = write_track(tmp_path / "b" / f"t.{ext}", TRACK * 3).read_bytes()
        assert (tmp_path / "a" / f"t.{ext}").read_bytes() == whole, ext
    assert track_csv(TRACK * 3).encode() == (tmp_path / "b" / "t.csv").read_bytes()


def test_a_missing_directory_is_never_created(tmp_path: Path) -> None:
    """issue 20 item 10: ``--track /nonexistent/x.csv`` used to make /nonexistent/."""
    for ext in ("csv", "geojson", "kml"):
        with pytest.raises(ValueError, match="no such directory"):
            write_track(tmp_path / "nope" / f"t.{ext}", TRACK)
    with pytest.raises(ValueError, match="no such directory"):
        write_usbl_fixes(tmp_path / "nope" / "f.csv", [])
    assert not (tmp_path / "nope").exists()
