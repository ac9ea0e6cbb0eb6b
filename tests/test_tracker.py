"""navd.tracker: the paper's ECEF dead reckoning and the flat-earth comparison tracker."""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

import pytest

from drivers.messages import Depth, DvlVelocity, GnssFix, ImuSample, UsblFix
from navd import geodesy as g
from navd.config import Mounting
from navd.solution import Solution
from navd.tracker import DeadReckoningTracker, FlatEarthTracker, TrackerConfig

LAT0, LON0 = 35.0, 20.0
GEOID = 30.0
DEPTH = 530.0  # -> h = -500 m
DVL_INSTR = Mounting(rotation_deg=(180.0, 0.0, 90.0))  # X stbd, Y fwd, Z up


def imu(t: float, heading: float, roll: float = 0.0, pitch: float = 0.0,
        rate: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> ImuSample:
    return ImuSample(t, t, roll_deg=roll, pitch_deg=pitch, heading_deg=heading % 360.0,
                     rate_body_radps=rate)


def dvl(t: float, v: tuple[float, float, float] | None, frame: str = "instrument",
        kind: str = "bottom") -> DvlVelocity:
    rep = (*v, 0.0) if v is not None else (None, None, None, None)
    return DvlVelocity(t, t, kind, frame, rep, v, frame)


def fix(t: float, lat: float = LAT0, lon: float = LON0, beacon: int = 1,
        flags: int = 0xF) -> UsblFix:
    return UsblFix(t, t, 1, beacon, lat, lon, flags, None, 0, None)


def scenario(seconds: float, heading: float, speed: float, frame: str = "instrument",
             invalid: Iterable[float] = (), t_fix: float = 0.0) -> Iterator[object]:
    """Constant heading and speed, level; IMU 100 Hz, DVL 5 Hz (+3 ms), depth 10 Hz."""
    bad = set(round(t, 3) for t in invalid)
    yield GnssFix(-2.0, -2.0, 35.0, 20.0, 2, geoid_sep_m=GEOID)
    for k in range(-50, int(seconds * 100) + 1):
        t = k / 100
        yield imu(t, heading)
        if k % 10 == 5:
            yield Depth(t, t, DEPTH)
        if abs(t - t_fix) < 1e-9:
            yield fix(t)
        if k % 20 == 0 and k >= 0:
            td = round(t + 0.003, 6)
            hd = math.radians(heading)
            if round(td, 3) in bad:
                v = None
            elif frame == "instrument" or frame == "ship":
                v = (0.0, speed, 0.0)
            else:
                v = (speed * math.sin(hd), speed * math.cos(hd), 0.0)
            yield dvl(td, v, frame)


def feed(tr: DeadReckoningTracker | FlatEarthTracker, msgs: Iterable[object]) -> list[Solution]:
    out: list[Solution] = []
    for m in msgs:
        out += tr.on_message(m)
    return out


def ned_of(sol: Solution) -> tuple[float, float, float]:
    assert sol.lat_deg is not None and sol.lon_deg is not None
    assert sol.height_ellipsoid_m is not None
    return g.geodetic_to_ned(
        math.radians(sol.lat_deg), math.radians(sol.lon_deg), sol.height_ellipsoid_m,
        math.radians(LAT0), math.radians(LON0), GEOID - DEPTH,
    )


def test_init_then_dead_reckoning_due_east_matches_parallel() -> None:
    cfg = TrackerConfig(dvl=DVL_INSTR)
    sols = feed(DeadReckoningTracker(cfg), scenario(200.0, 90.0, 5.0))
    assert sols[0].mode == "dead_reckoning"
    last = sols[-1]
    # constant NED velocity due east = the parallel: closed form
    h = GEOID - DEPTH
    s = 5.0 * last.t_valid
    lon = LON0 + math.degrees(s / ((g.prime_vertical_radius(math.radians(LAT0)) + h)
                                   * math.cos(math.radians(LAT0))))
    assert last.lat_deg == pytest.approx(LAT0, abs=1e-12)
    assert last.lon_deg == pytest.approx(lon, abs=1e-12)  # ~1e-7 m
    assert last.height_ellipsoid_m == pytest.approx(-500.0, abs=1e-6)
    assert last.depth_m == pytest.approx(DEPTH, abs=1e-6)
    assert last.geoid_sep_m == GEOID
    assert last.heading_deg == pytest.approx(90.0)
    assert last.vel_ned_mps == pytest.approx((0.0, 5.0, 0.0), abs=1e-12)


def test_mode_init_until_usbl_and_height_from_configured_geoid() -> None:
    cfg = TrackerConfig(dvl=DVL_INSTR, geoid_sep_m=12.5, usbl_beacon_id=3)
    tr = DeadReckoningTracker(cfg)
    msgs = [imu(k / 100, 0.0) for k in range(0, 50)]
    feed(tr, msgs)
    assert tr.on_message(dvl(0.3, (0.0, 1.0, 0.0)))[0].mode == "init"
    tr.on_message(Depth(0.35, 0.35, 100.0))
    assert tr.on_message(fix(0.36, beacon=1)) == []  # someone else's beacon
    assert tr.on_message(fix(0.37, beacon=3, flags=0x3)) == []  # 2 hydrophones only
    assert not tr.initialised and tr.stats.usbl_rejected == 1
    tr.on_message(fix(0.38, beacon=3))
    assert tr.initialised
    lat, lon, h = tr.position()
    assert h == pytest.approx(12.5 - 100.0)
    assert math.degrees(lat) == pytest.approx(LAT0) and math.degrees(lon) == pytest.approx(LON0)
    sol = tr.on_message(dvl(0.4, (0.0, 1.0, 0.0)))[0]
    assert sol.mode == "dead_reckoning" and sol.depth_m == pytest.approx(100.0)
    assert ned_sol_north(sol) == pytest.approx(0.02, abs=1e-9)  # 1 m/s north for 20 ms


def ned_sol_north(sol: Solution) -> float:
    assert sol.lat_deg is not None and sol.lon_deg is not None
    assert sol.height_ellipsoid_m is not None
    n, _e, _d = g.geodetic_to_ned(
        math.radians(sol.lat_deg), math.radians(sol.lon_deg), sol.height_ellipsoid_m,
        math.radians(LAT0), math.radians(LON0), sol.height_ellipsoid_m,
    )
    return n


@pytest.mark.parametrize("frame", ["instrument", "ship", "earth"])
def test_dvl_frames_agree(frame: str) -> None:
    mount = DVL_INSTR if frame == "instrument" else Mounting()
    sols = feed(DeadReckoningTracker(TrackerConfig(dvl=mount)), scenario(60.0, 30.0, 2.0, frame))
    n, e, d = ned_of(sols[-1])
    s = 2.0 * sols[-1].t_valid
    assert n == pytest.approx(s * math.cos(math.radians(30.0)), abs=2e-3)
    assert e == pytest.approx(s * math.sin(math.radians(30.0)), abs=2e-3)
    r = math.sqrt(g.meridian_radius(math.radians(LAT0)) * g.prime_vertical_radius(
        math.radians(LAT0)))
    assert d == pytest.approx(s * s / (2 * r), abs=1e-4)  # the surface drops below the plane


def test_mounting_yaw_misalignment_is_applied() -> None:
    # DVL (ship frame) turned 10° to starboard: it reports the motion 10° to port of its
    # own forward axis; the mounting rotation maps it back onto body forward
    cfg = TrackerConfig(dvl=Mounting(rotation_deg=(0.0, 0.0, 10.0)))
    tr = DeadReckoningTracker(cfg)
    a = math.radians(-10.0)
    msgs = [m for m in scenario(20.0, 0.0, 1.0, "ship")]
    msgs = [dvl(m.t_valid, (math.sin(a), math.cos(a), 0.0), "ship")
            if isinstance(m, DvlVelocity) else m for m in msgs]
    sol = feed(tr, msgs)[-1]
    assert sol.vel_ned_mps == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)


def test_lever_arm_rotation_term_removed() -> None:
    # vehicle spins in place at 0.1 rad/s; the DVL 2 m forward sees 0.2 m/s to starboard
    w = 0.1
    cfg = TrackerConfig(dvl=Mounting(lever_arm_m=(2.0, 0.0, 0.0)))
    tr = DeadReckoningTracker(cfg)
    msgs: list[object] = [Depth(-0.2, -0.2, 10.0)]
    for k in range(-50, 3001):
        t = k / 100
        msgs.append(imu(t, math.degrees(w * t), rate=(0.0, 0.0, w)))
        if k == 0:
            msgs.append(fix(0.0))
        if k % 20 == 0 and k >= 0:
            msgs.append(dvl(t + 0.003, (0.2, 0.0, 0.0), "ship"))  # stbd, fwd, up
    sols = feed(tr, msgs)
    n, e, _d = ned_of(sols[-1])
    assert math.hypot(n, e) < 1e-9
    assert sols[-1].vel_ned_mps == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    # without the lever-arm term it would have gone round a circle of ~2 m radius
    naive = feed(DeadReckoningTracker(TrackerConfig()), msgs)
    n2, e2, _ = ned_of(naive[len(naive) // 3])
    assert math.hypot(n2, e2) > 1.0


def test_attitude_interpolated_across_north() -> None:
    tr = DeadReckoningTracker(TrackerConfig(dvl=DVL_INSTR))
    tr.on_message(Depth(0.0, 0.0, 10.0))
    tr.on_message(imu(0.0, 359.0))
    tr.on_message(fix(0.0))
    tr.on_message(imu(0.01, 1.0))
    sol = tr.on_message(dvl(0.005, (0.0, 1.0, 0.0)))[0]
    assert sol.heading_deg is not None and min(sol.heading_deg, 360 - sol.heading_deg) < 1e-9
    assert sol.vel_ned_mps == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)
    # interpolated to t_valid, not the latest sample
    assert tr.on_message(imu(0.02, 3.0)) == []
    sols = tr.on_message(dvl(0.0125, (0.0, 1.0, 0.0)))
    assert sols[0].heading_deg == pytest.approx(1.5, abs=1e-12)


def test_invalid_bottom_track_is_held_then_stops() -> None:
    cfg = TrackerConfig(dvl=DVL_INSTR, dvl_hold_s=0.9)
    bad = [round(20.0 + 0.2 * k + 0.003, 3) for k in range(0, 25)]  # 20.0 .. 24.8 s
    sols = feed(DeadReckoningTracker(cfg), scenario(40.0, 0.0, 1.0, invalid=bad))
    by_t = {round(s.t_valid, 3): s for s in sols}
    assert by_t[20.603].mode == "coasting" and by_t[20.603].lat_deg is not None
    assert by_t[20.803].mode == "no_fix" and by_t[20.803].lat_deg is None
    assert by_t[25.003].mode == "dead_reckoning"
    # last valid 19.803 s, held to 20.603 s, then 4.4 s lost until 25.003 s
    assert ned_of(sols[-1])[0] == pytest.approx(40.003 - 4.4, abs=1e-3)


def test_no_attitude_no_integration() -> None:
    tr = DeadReckoningTracker(TrackerConfig())
    tr.on_message(Depth(0.0, 0.0, 10.0))
    tr.on_message(fix(0.0))
    sol = tr.on_message(dvl(0.1, (1.0, 0.0, 0.0)))
    assert sol[0].mode == "no_fix" and tr.stats.dvl_no_attitude == 1
    assert tr.on_message(dvl(0.1, (1.0, 0.0, 0.0), kind="water")) == []


def test_depth_sets_vertical_with_lever_arm() -> None:
    # depth sensor 1 m aft, vehicle pitched 30° nose up: the sensor is 0.5 m deeper
    cfg = TrackerConfig(dvl=DVL_INSTR, depth=Mounting(lever_arm_m=(-1.0, 0.0, 0.0)))
    tr = DeadReckoningTracker(cfg)
    for k in range(0, 30):
        tr.on_message(imu(k / 100, 0.0, pitch=30.0))
    tr.on_message(Depth(0.2, 0.2, 100.5))
    tr.on_message(fix(0.2))
    assert tr.position()[2] == pytest.approx(-100.0)
    tr.on_message(Depth(0.25, 0.25, 90.5))
    assert tr.position()[2] == pytest.approx(-90.0)


def test_usbl_fix_in_the_past_reintegrates_buffered_dvl() -> None:
    # the fix (t_valid 10 s) arrives after the DVL samples up to 14 s
    msgs = [m for m in scenario(14.0, 0.0, 1.0, t_fix=-99.0)]
    tr = DeadReckoningTracker(TrackerConfig(dvl=DVL_INSTR))
    sols = feed(tr, msgs)
    assert {s.mode for s in sols} == {"init"}
    out = tr.on_message(UsblFix(14.1, 10.0, 1, 1, LAT0, LON0, 0xF, None, 0, None))
    assert len(out) == 1 and out[0].t_valid == pytest.approx(14.003)
    assert ned_of(out[0])[0] == pytest.approx(4.003, abs=1e-6)


def test_flat_earth_agrees_short_and_diverges_long() -> None:
    cfg = TrackerConfig(dvl=DVL_INSTR)
    msgs = list(scenario(100.0, 45.0, 10.0))
    e = feed(DeadReckoningTracker(cfg), msgs)[-1]
    f = feed(FlatEarthTracker(cfg), msgs)[-1]
    assert e.lat_deg is not None and f.lat_deg is not None and e.lon_deg and f.lon_deg
    d = g.geodetic_to_ned(math.radians(f.lat_deg), math.radians(f.lon_deg),
                          f.height_ellipsoid_m or 0.0, math.radians(e.lat_deg),
                          math.radians(e.lon_deg), e.height_ellipsoid_m or 0.0)
    # 1 km: meridian convergence ~4 cm, tangent plane 8 cm above the ellipsoid
    assert 0.01 < math.hypot(d[0], d[1]) < 0.1
    assert d[2] == pytest.approx(-0.0785, abs=0.002)


def test_deterministic() -> None:
    cfg = TrackerConfig(dvl=DVL_INSTR)
    a = feed(DeadReckoningTracker(cfg), scenario(30.0, 123.0, 3.0))
    b = feed(DeadReckoningTracker(cfg), scenario(30.0, 123.0, 3.0))
    assert a == b and len(a) == 151


def test_lever_arm_rate_from_the_attitudes_of_an_ins_that_sends_none() -> None:
    # the same spin, attitude at 20 Hz without rates (a PHINS on the Standard protocol):
    # the rate between consecutive attitudes takes the lever-arm term out; a zero rate
    # (the tracker before) leaves the ~2 m circle
    w = 0.1
    cfg = TrackerConfig(dvl=Mounting(lever_arm_m=(2.0, 0.0, 0.0)))
    msgs: list[object] = [Depth(-0.2, -0.2, 10.0)]
    for k in range(-10, 601):
        t = k / 20
        msgs.append(ImuSample(t, t, roll_deg=0.0, pitch_deg=0.0,
                              heading_deg=math.degrees(w * t) % 360.0))
        if k == 0:
            msgs.append(fix(0.0))
        if k % 4 == 0 and k >= 0:
            msgs.append(dvl(t + 0.003, (0.2, 0.0, 0.0), "ship"))
    tr = DeadReckoningTracker(cfg)
    sols = feed(tr, msgs)
    att = tr.attitude_at(10.0)
    assert att is not None and att[1] == pytest.approx((0.0, 0.0, w), abs=1e-12)
    worst = max(math.hypot(*ned_of(s)[:2]) for s in sols)
    assert worst < 1e-3  # the derived rate lags half a sample: 2 m x 0.1 rad/s x 25 ms x w


def test_attitude_extrapolated_with_rate_past_newest_sample() -> None:
    tr = DeadReckoningTracker(TrackerConfig(dvl=DVL_INSTR, attitude_hold_s=0.1))
    tr.on_message(Depth(0.0, 0.0, 10.0))
    tr.on_message(imu(0.0, 0.0, rate=(0.0, 0.0, 0.1)))
    tr.on_message(fix(0.0))
    sol = tr.on_message(dvl(0.05, (0.0, 1.0, 0.0)))[0]
    assert sol.heading_deg == pytest.approx(math.degrees(0.005), abs=1e-12)
    assert tr.on_message(dvl(0.2, (0.0, 1.0, 0.0)))[0].mode == "no_fix"  # beyond the hold
