"""Issue 14's filter items: a fix's own uncertainty (and a quality message that follows its
fix), INS attitude (aligning refused, its heading sigma used), the DVL's own attitude as a
fallback, the vehicle's own GNSS as a position source. Messages built by hand, on the
straight run of ``tests/test_fusion.py``."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace

import numpy as np
import pytest

from drivers.messages import (
    Depth,
    DvlEnsemble,
    DvlVelocity,
    GnssFix,
    Heading,
    ImuSample,
    UsblFix,
    UsblNorthEast,
    UsblQuality,
    UsblRelative,
)
from drivers.nmea import NmeaDecoder
from navd import geodesy as g
from navd import magnetic
from navd.config import FusionConfig
from navd.fusion import ekf
from navd.fusion.filter import FusionTracker
from navd.fusion.fixes import gnss_noise, usbl_noise
from navd.solution import Solution
from navd.tracker import TrackerConfig
from tests.test_fusion import T0, horiz_error, run, stream, truth_at


def rms(sols: list[Solution], t0: float = 300.0) -> float:
    e = [horiz_error(s) for s in sols if s.lat_deg is not None and s.t_valid - T0 >= t0]
    return math.sqrt(sum(x * x for x in e) / len(e))


# ----------------------------------------------------------------------------- item 4



def sigma_growth(sols: list[Solution]) -> float:
    """How much the east variance grew from 300 s to the end (the fixes stop at 300 s)."""
    at = {round(s.t_valid - T0, 1): s for s in sols}
    return at[599.8].sigma_east_m**2 - at[300.0].sigma_east_m**2  # type: ignore[operator]

def test_ellipse_covariance_axes_and_orientation() -> None:
    f = FusionConfig()
    own = UsblFix(0, 0, 1, 1, 0, 0, 0xF, None, 0, None, sigma_major_m=4.0, sigma_minor_m=1.0,
                  ellipse_orientation_deg=90.0)
    n = usbl_noise(f, 1000.0, own)
    assert n.source == "fix" and n.sigma_m == 4.0
    assert n.cov == pytest.approx(np.diag([1.0, 16.0]))  # major axis east
    n45 = usbl_noise(f, 1000.0, replace(own, ellipse_orientation_deg=45.0))
    assert n45.cov == pytest.approx(np.array([[8.5, 7.5], [7.5, 8.5]]))
    model = usbl_noise(dataclasses.replace(f, usbl_sigma_source="model"), 1000.0, own)
    assert model.source == "model" and model.sigma_m == pytest.approx(math.hypot(1.0, 5.0))
    linear = usbl_noise(dataclasses.replace(f, usbl_sigma_model="linear"), 1000.0, None)
    assert linear.sigma_m == pytest.approx(6.0)
    assert usbl_noise(dataclasses.replace(f, usbl_sigma_floor_m=0.0, usbl_sigma_slant_frac=0.0),
                      10.0, None).sigma_m == f.usbl_sigma_min_m


def with_reported_sigma(msgs: list[object], sigma: float) -> list[object]:
    return [replace(m, sigma_major_m=sigma, sigma_minor_m=sigma, ellipse_orientation_deg=0.0)
            if isinstance(m, UsblFix) else m for m in msgs]


def varying_noise(msgs: list[object], sigmas: tuple[float, ...]) -> list[object]:
    """Each fix's error (drawn at 1 m) rescaled to the next of ``sigmas``, which it reports."""
    out: list[object] = []
    k = 0
    for m in msgs:
        if isinstance(m, UsblFix):
            sig = sigmas[k % len(sigmas)]
            k += 1
            lat, lon = truth_at(m.t_valid, 1.0, 30.0)
            n, e, _ = g.geodetic_to_ned(math.radians(m.lat_deg), math.radians(m.lon_deg),
                                        -500.0, lat, lon, -500.0)
            la, lo, _ = g.ned_to_geodetic(n * sig, e * sig, 0.0, lat, lon, -500.0)
            m = replace(m, lat_deg=math.degrees(la), lon_deg=math.degrees(lo),
                        sigma_major_m=sig, sigma_minor_m=sig, ellipse_orientation_deg=0.0)
        out.append(m)
    return out


def test_per_fix_sigma_replaces_the_model_when_reported() -> None:
    """Fixes alternately 0.3 m and 6 m good, each saying so: the model's one sigma (3 m)
    lets the bad ones in as much as the good ones."""
    msgs = varying_noise(stream(duration_s=900.0, usbl_sigma=1.0), (0.3, 6.0))
    ft, own = run(msgs)
    _, model = run(msgs, usbl_sigma_source="model")
    assert ft.fstats.fix_sigma_reported == ft.fstats.fixes
    assert {r.sigma_m for r in ft.fix_log} == {0.3, 6.0}
    assert rms(own) < 0.6 * rms(model)
    nis = ft.counters()["nis"]["usbl"]
    assert nis["ci95"][0] <= nis["mean"] <= nis["ci95"][1]


def test_a_quality_after_its_fix_reapplies_it_with_that_covariance() -> None:
    """A fix then its quality (same t_valid and beacon, arriving right after) gives the
    same filter as the fix carrying its ellipse itself: the history re-applies it."""
    base = stream(duration_s=300.0, usbl_sigma=0.5)
    first = next(i for i, m in enumerate(base) if isinstance(m, UsblFix))
    # the first fix starts the filter before its quality can come: it keeps the model
    inline = base[: first + 1] + with_reported_sigma(base[first + 1 :], 0.5)
    ft_a, _ = run(inline, record_for_smoother=True)
    ft_b = FusionTracker(
        TrackerConfig(usbl_beacon_id=1),
        FusionConfig(usbl_sigma_floor_m=3.0, usbl_sigma_slant_frac=0.0, record_for_smoother=True),
    )
    pending: list[UsblQuality] = []
    for m in base:
        for q in pending:
            ft_b.on_message(q)  # right after its fix, as $PTSAQ follows $PTSAG
        pending = []
        ft_b.on_message(m)
        if isinstance(m, UsblFix):
            pending.append(UsblQuality(m.t_rx, m.t_valid, 1, 0.5, 0.5, 0.0, 0.3))
    assert ft_b.fstats.qualities_attached == ft_b.fstats.fixes - 1
    assert ft_b.fstats.qualities_unmatched == 1
    ft_a.finish()
    ft_b.finish()
    sa, sb = ft_a.final_states(), ft_b.final_states()
    assert len(sa) == len(sb)
    worst = max(math.dist(x.p_ecef, y.p_ecef) for x, y in zip(sa, sb, strict=True))
    assert worst < 1e-6
    assert [r.sigma_m for r in ft_a.fix_log] == [r.sigma_m for r in ft_b.fix_log]
    assert not ft_b.on_quality(UsblQuality(T0, T0 - 1000.0, 1, 1.0, 1.0, 0.0, 1.0))  # no fix
    assert not ft_b.on_quality(UsblQuality(T0, T0 + 8.0, 7, 1.0, 1.0, 0.0, 1.0))  # a beacon
    assert ft_a.fstats.qualities_attached == 0


# ----------------------------------------------------------------------------- item 5


def test_ins_still_aligning_is_refused_with_that_reason() -> None:
    msgs = [replace(m, aligning=True) if isinstance(m, ImuSample) and m.t_valid < T0 + 100
            else m for m in stream(duration_s=300.0)]
    ft, sols = run(msgs)
    n_aligning = sum(isinstance(m, ImuSample) and m.aligning for m in msgs)
    assert ft.counters()["filter"]["implausible"] == {"ImuSample.aligning": n_aligning}
    # the first fix starts the filter, which coasts without an attitude until aligned
    early = [s for s in sols if s.lat_deg is not None and s.t_valid < T0 + 100]
    assert early and all(s.heading_deg is None and s.mode != "dead_reckoning" for s in early)
    assert all(s.heading_deg is not None for s in sols if s.t_valid > T0 + 100.5)


def test_ins_heading_sigma_replaces_the_configured_heading_noise() -> None:
    """An INS reporting 0.01 deg: its covariance grows like 0.01 deg, not the configured
    2 deg, once the fixes stop."""
    msgs = [m for m in stream(duration_s=600.0, heading_bias_deg=0.0)
            if not (isinstance(m, UsblFix) and m.t_valid > T0 + 300)]
    ins = [replace(m, heading_sigma_deg=0.01) if isinstance(m, ImuSample) else m for m in msgs]
    exact = {"heading_sigma_deg": 2.0, "heading_bias_sigma0_deg": 0.0,
             "heading_drift_sigma0_deg_per_h": 0.0, "scale_sigma0": 0.0,
             "dvl_sigma_mps": 0.001}
    _, plain = run(msgs, **exact)
    _, sig = run(ins, **exact)

    assert sigma_growth(sig) < 0.2 * sigma_growth(plain)


# ----------------------------------------------------------------------------- item 8


def dvl_attitude_stream(compass_error_deg: float = 0.0, imu_until: float | None = None,
                        declination_deg: float = 0.0, **kw: object) -> list[object]:
    """The run with no IMU (or one that stops at ``imu_until``), the DVL's own attitude
    (its compass: the true heading + ``compass_error_deg`` - ``declination_deg``) before
    each ping."""
    out: list[object] = []
    heading = 30.0 + compass_error_deg - declination_deg
    for m in stream(**kw):  # type: ignore[arg-type]
        if isinstance(m, ImuSample) and (imu_until is None or m.t_valid >= T0 + imu_until):
            continue
        if isinstance(m, DvlVelocity) and m.kind == "bottom":
            out.append(DvlEnsemble(m.t_rx, m.t_valid, None, "instrument", heading % 360.0,
                                   0.0, 0.0, 4.0, None, 1500.0))
        out.append(m)
    return out


def _wmm_declination(msgs: list[object]) -> float:
    """The World Magnetic Model's declination at the stream's first fix (pygeomag)."""
    fix = next(m for m in msgs if isinstance(m, UsblFix))
    return magnetic.declination(fix.lat_deg, fix.lon_deg, fix.t_valid).deg


def test_dvl_attitude_when_no_attitude_port() -> None:
    # a compass reading true north (the heading corrected in the DVL, said in the config)
    msgs = dvl_attitude_stream(compass_error_deg=1.5, duration_s=900.0)
    ft, sols = run(msgs, dvl_heading_reference="true_north")
    c = ft.counters()
    assert c["attitude"]["source"] == "dvl" and "declination_deg" not in c["attitude"]
    assert c["attitude"]["dvl_steps"] >= c["tracker"]["dvl_used"] > 4000
    assert rms(sols) < 1.5  # the fixes take out the compass's 1.5 deg as a heading bias
    st = ft.state
    assert st is not None and math.degrees(st.heading_bias_rad) == pytest.approx(1.5, abs=0.5)
    _, none = run(dvl_attitude_stream(duration_s=300.0), dvl_attitude=False)
    # without the fallback: no attitude, coasting on the fixes alone
    assert all(s.heading_deg is None for s in none)
    assert all(s.mode in ("fused", "coasting") for s in none if s.lat_deg is not None)


def test_a_magnetic_dvl_compass_gets_the_wmm_declination() -> None:
    """The DVL's own compass reads magnetic north (a PD0 ensemble with EB 0 from its own
    sensor, the default ``auto``): the World Magnetic Model's declination at the first fix
    is added, so the heading-bias state is left the compass's own 1.5 deg."""
    plain = stream(duration_s=900.0)
    decl = _wmm_declination(plain)
    assert abs(decl) > 5.0  # the test means something only where the declination is large
    msgs = dvl_attitude_stream(compass_error_deg=1.5, declination_deg=decl, duration_s=900.0)
    ft, sols = run(msgs)
    att = ft.counters()["attitude"]
    assert att["declination_deg"] == pytest.approx(decl, abs=0.01)  # at the first position
    assert att["declination_model"].startswith("WMM-")
    st = ft.state
    assert st is not None and math.degrees(st.heading_bias_rad) == pytest.approx(1.5, abs=0.5)
    assert rms(sols) < 1.5
    # the same compass with the declination left out by the config: the bias absorbs it
    ft0, _ = run(msgs, magnetic_declination_deg=0.0)
    assert ft0.state is not None
    assert math.degrees(ft0.state.heading_bias_rad) == pytest.approx(1.5 - decl, abs=1.0)


def test_dvl_attitude_takes_over_when_the_imu_goes_stale() -> None:
    ft, sols = run(dvl_attitude_stream(imu_until=400.0, duration_s=800.0))
    before = [s for s in sols if s.t_valid - T0 < 400]
    after = [s for s in sols if s.t_valid - T0 > 401]
    assert ft.counters()["attitude"]["source"] == "dvl"
    assert abs(ft.fstats.dvl_attitude_steps - 5 * 400) <= 5  # 5 Hz from 400 s
    assert all(s.lat_deg is not None for s in after)
    assert before and before[-1].heading_deg is not None
    # the compass's larger heading sigma (2 deg against 0.2) shows in the covariance
    _, imu = run(stream(duration_s=800.0))
    assert after[-1].sigma_east_m > imu[-1].sigma_east_m  # type: ignore[operator]


# ----------------------------------------------------------------------------- item 9


def test_nmea_decoder_antenna_option() -> None:
    line = b"$GPGGA,120000.00,4500.0000,N,03000.0000,W,1,08,0.9,1.0,M,45.0,M,,*76\r\n"
    line = line[:-4] + b"%02X\r\n" % _nmea_checksum(line[1:-5])
    (ship,) = NmeaDecoder().feed(line, T0)
    (veh,) = NmeaDecoder(antenna="vehicle").feed(line, T0)
    assert isinstance(ship, GnssFix) and ship.antenna == "ship"
    assert isinstance(veh, GnssFix) and veh.antenna == "vehicle"
    assert replace(veh, antenna="ship") == ship
    with pytest.raises(ValueError, match="antenna"):
        NmeaDecoder(antenna="boat")


def _nmea_checksum(body: bytes) -> int:
    c = 0
    for b in body:
        c ^= b
    return c


def surface_stream(dive_after_s: float | None = None, outlier_at_s: float | None = None,
                   **kw: object) -> list[object]:
    """The run at the surface (depth 0.2 m) with the vehicle's own GNSS (1 Hz, HDOP 1.0,
    sigma 1.5 m) instead of the USBL; with ``dive_after_s`` the gauge then reads 5 m."""
    rng = np.random.default_rng(7)
    out: list[object] = []
    for m in stream(**kw):  # type: ignore[arg-type]
        if isinstance(m, UsblFix):
            continue
        if isinstance(m, Depth):
            deep = dive_after_s is not None and m.t_valid - T0 > dive_after_s
            m = replace(m, depth_m=5.0 if deep else 0.2)
        if isinstance(m, GnssFix):  # the ship's GGA, once a second: the vehicle's beside it
            lat, lon = truth_at(m.t_valid, 1.0, 30.0)
            e = rng.normal(0, 1.5, 2)
            if outlier_at_s is not None and abs(m.t_valid - T0 - outlier_at_s) < 0.5:
                e = e + 80.0
            lat, lon, _ = g.ned_to_geodetic(e[0], e[1], 0.0, lat, lon, 0.0)
            out.append(GnssFix(m.t_rx + 0.1, m.t_valid, math.degrees(lat), math.degrees(lon), 1,
                               hdop=1.0, geoid_sep_m=0.0, alt_msl_m=0.0, antenna="vehicle"))
            continue
        out.append(m)
    return out


def test_vehicle_gnss_is_a_position_source_at_the_surface() -> None:
    ft, sols = run(surface_stream(duration_s=600.0), gnss_uere_m=1.5)
    assert ft.fstats.fixes == 0 and ft.fstats.gnss_fixes > 590
    ft.finish()
    assert ft.fstats.gnss_accepted == ft.fstats.gnss_fixes
    assert rms(sols, 120.0) < 0.7  # 1 Hz fixes of 1.5 m
    nis = ft.counters()["nis"]["gnss"]
    assert 1.5 < nis["mean"] < 2.5  # the DVL's configured noise is twice its true noise


@pytest.mark.parametrize(("quality", "sigma_m"), [(1, 1.2), (2, 1.2), (4, 0.016), (5, 0.4)])
def test_a_gnss_fix_without_gst_weighed_by_its_quality(quality: int, sigma_m: float) -> None:
    """HDOP x a UERE per GGA quality: gpsd's differential 1.5 m for GPS and DGPS, an RTK
    fixed solution's centimetres, a float one's decimetres (before: RTK weighed as 1.2 m,
    a 5 Hz RTK float boat's NIS 0.17, its NEES 0.15: bench/sensor_sets.py)."""
    fix = GnssFix(T0, T0, 10.0, 20.0, quality, 12, 0.8, antenna="vehicle")
    noise = gnss_noise(FusionConfig(), fix, None)
    assert noise is not None and noise.sigma_m == pytest.approx(sigma_m)
    assert noise.cov[0, 0] == noise.cov[1, 1] == pytest.approx(sigma_m**2)


def test_vehicle_gnss_gated_and_ignored_below_its_depth() -> None:
    ft, sols = run(surface_stream(duration_s=600.0, dive_after_s=300.0, outlier_at_s=200.0))
    ft.finish()
    assert ft.fstats.gnss_rejected == 1  # the 113 m outlier
    assert ft.fstats.gnss_submerged >= 295
    late = [s for s in sols if s.t_valid - T0 > 310]
    assert late and all(s.mode != "fused" or s.t_valid - T0 < 361 for s in late)


def test_vehicle_gnss_off() -> None:
    ft, sols = run(surface_stream(duration_s=120.0), vehicle_gnss=False)
    assert ft.fstats.gnss_fixes == 0 and all(s.lat_deg is None for s in sols)


def test_ekf_mixture_weighs_an_outlier_by_its_chance() -> None:
    s = ekf.make_state(1.0, 0.7, 0.2, -100.0, 3.0, 0.1, 0.01, 0.01)
    lk = ekf.Likelihood("mixture", outlier_prob=0.05, outlier_sigma_m=50.0)
    R = np.eye(2) * 9.0
    near = ekf.kalman_update(s, np.array([1.0, 0.0]), ekf.H_HORIZ, R, None, likelihood=lk)
    far = ekf.kalman_update(s, np.array([25.0, 0.0]), ekf.H_HORIZ, R, None, likelihood=lk)
    plain = ekf.kalman_update(s, np.array([25.0, 0.0]), ekf.H_HORIZ, R, None)
    assert near.outlier_prob < 0.05 < 0.9 < far.outlier_prob
    moved = g.geodetic_to_ned(far.state.lat_rad, far.state.lon_rad, 0, s.lat_rad, s.lon_rad, 0)
    full = g.geodetic_to_ned(plain.state.lat_rad, plain.state.lon_rad, 0, s.lat_rad, s.lon_rad, 0)
    assert abs(moved[0]) < 0.1 * abs(full[0])
    assert far.state.P[0, 0] > plain.state.P[0, 0]


def test_vehicle_gnss_antenna_mounting_from_the_config(tmp_path: object) -> None:
    from pathlib import Path

    from navd.config import load_config
    from navd.pipeline import tracker_config

    p = Path(str(tmp_path)) / "navd.yaml"
    p.write_text(
        "ports:\n"
        "  gps: {url: /dev/ttyS0, driver: nmea}\n"
        "  auv_gnss: {url: /dev/ttyS1, driver: nmea, options: {antenna: vehicle},\n"
        "             mounting: {lever_arm_m: [0.2, 0.0, -0.6]}}\n"
    )
    t = tracker_config(load_config(p))
    assert t.vehicle_gnss.lever_arm_m == (0.2, 0.0, -0.6)


# ----------------------------------------------------------------------------- USBLs


def relative_streams(ship_heading: float = 30.0) -> tuple[list[object], list[object],
                                                          list[object]]:
    """The run's absolute fixes, and the same as the ship sees them: ship axes from its
    reference point (Kongsberg C,H: relative_to the vessel's reference point) and north /
    east of it (Kongsberg C,N); the ship's GGA and HDT beside them."""
    absolute = [replace(m, sigma_major_m=3.0, sigma_minor_m=1.0, ellipse_orientation_deg=90.0)
                if isinstance(m, UsblFix) else m for m in stream(duration_s=300.0)]
    axes: list[object] = []
    ne: list[object] = []
    for m in absolute:
        if isinstance(m, GnssFix):
            axes.append(Heading(m.t_rx, m.t_valid, ship_heading))
            ne.append(Heading(m.t_rx, m.t_valid, ship_heading))
        if isinstance(m, UsblFix):
            n, e, _ = g.geodetic_to_ned(
                math.radians(m.lat_deg), math.radians(m.lon_deg), -500.0,
                math.radians(45.0), math.radians(-30.0), -500.0,
            )
            c, s = math.cos(math.radians(ship_heading)), math.sin(math.radians(ship_heading))
            axes.append(UsblRelative(m.t_rx, m.t_valid, m.frame_number, 1, c * n + s * e,
                                     -s * n + c * e, 0xF, 500.0, 1, None,
                                     relative_to="vessel_reference_point",
                                     sigma_major_m=3.0, sigma_minor_m=1.0,
                                     ellipse_orientation_deg=60.0))
            ne.append(UsblNorthEast(m.t_rx, m.t_valid, 1, n, e, 500.0,
                                    sigma_major_m=3.0, sigma_minor_m=1.0,
                                    ellipse_orientation_deg=90.0))
            continue
        axes.append(m)
        ne.append(m)
    return absolute, axes, ne


def test_kongsberg_ship_axes_and_north_east_fixes_are_absolute_ones() -> None:
    absolute, axes, ne = relative_streams()
    ft_a, a = run(absolute)
    ft_x, x = run(axes)
    ft_n, n = run(ne)
    assert ft_x.fstats.fixes == ft_n.fstats.fixes >= ft_a.fstats.fixes - 1
    late = [s for s in a if s.t_valid - T0 > 100]
    px = {s.t_valid: s for s in x}
    pn = {s.t_valid: s for s in n}
    # the same points with the same ellipses (3 x 1 m, major axis east: the bow's 60 deg
    # + the heading's 30)
    assert max(abs(horiz_error(s) - horiz_error(px[s.t_valid])) for s in late) < 0.05
    assert max(abs(horiz_error(pn[t]) - horiz_error(px[t])) for t in pn if t - T0 > 100) < 1e-6
    assert {r.sigma_m for r in ft_x.fix_log} == {3.0}


def test_dvl_sigma_replaces_the_configured_velocity_noise() -> None:
    msgs = [m for m in stream(duration_s=600.0, heading_bias_deg=0.0)
            if not (isinstance(m, UsblFix) and m.t_valid > T0 + 300)]
    own = [replace(m, sigma_mps=0.001) if isinstance(m, DvlVelocity) else m for m in msgs]
    exact = {"heading_sigma_deg": 0.0, "heading_bias_sigma0_deg": 0.0, "scale_sigma0": 0.0,
             "heading_drift_sigma0_deg_per_h": 0.0, "dvl_sigma_mps": 0.05}
    _, plain = run(msgs, **exact)
    _, sig = run(own, **exact)

    assert sigma_growth(sig) < 0.1 * sigma_growth(plain)
