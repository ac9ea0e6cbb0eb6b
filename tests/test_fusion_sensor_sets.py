"""The filter with other sensor sets than the paper's (issue 19's causes, each pinned):
a vehicle on its DVL's own compass with its own GNSS and no depth gauge (a glider, a
survey boat), the DVL starting late, water track before bottom track, fixes after the DVL
stops. Hand-built streams with a known truth: a straight run at ``SPEED`` on ``HEADING``."""

from __future__ import annotations

import math
from dataclasses import replace
from itertools import pairwise

import numpy as np
import pytest

from drivers.messages import Depth, DvlEnsemble, DvlVelocity, GnssFix
from navd import geodesy as g
from navd.config import FusionConfig
from navd.fusion.filter import FusionTracker
from navd.solution import Solution
from navd.tracker import TrackerConfig

LAT0, LON0 = math.radians(30.5), math.radians(-80.2)
T0 = 1_800_000_000.0
SPEED, HEADING = 0.5, 30.0


def truth(t: float) -> tuple[float, float]:
    d = SPEED * max(t - T0, 0.0)
    hd = math.radians(HEADING)
    lat, lon, _ = g.ned_to_geodetic(d * math.cos(hd), d * math.sin(hd), 0.0, LAT0, LON0, 0.0)
    return lat, lon


def error_m(s: Solution) -> float:
    lat, lon = truth(s.t_valid)
    assert s.lat_deg is not None and s.lon_deg is not None
    n, e, _ = g.geodetic_to_ned(math.radians(s.lat_deg), math.radians(s.lon_deg), 0.0,
                                lat, lon, 0.0)
    return math.hypot(n, e)


def stream(
    duration_s: float = 600.0,
    gnss_until_s: float = 30.0,
    gnss_after_s: float | None = None,
    gnss_every_s: float = 1.0,
    dvl_from_s: float = 0.0,
    dvl_until_s: float | None = None,
    water_until_s: float = 0.0,
    vz_mps: float = 0.0,
    gauge: bool = False,
    current_ne_mps: tuple[float, float] = (0.0, 0.0),
    seed: int = 3,
) -> list[object]:
    """A vehicle on its DVL's own attitude (true north: the headings say so in the
    config), its GNSS (antenna at the reference point) every ``gnss_every_s`` until
    ``gnss_until_s`` and again from ``gnss_after_s``; the DVL pings at 5 Hz from
    ``dvl_from_s`` to ``dvl_until_s``, on the water track only until ``water_until_s``
    (the water moving at ``current_ne_mps``), with a vertical velocity ``vz_mps`` that
    is the DVL's error, not the vehicle's (which stays at the surface); ``gauge``: a depth
    gauge reading 0 m."""
    rng = np.random.default_rng(seed)
    out: list[tuple[float, int, object]] = []
    hd = math.radians(HEADING)
    cn, ce = current_ne_mps
    k = 0
    t = T0
    while t < T0 + duration_s:
        s = t - T0
        if k % 20 == 0 and s >= dvl_from_s and (dvl_until_s is None or s < dvl_until_s):
            out.append((t, k, DvlEnsemble(t, t, None, "ship", HEADING, 0.0, 0.0, 10.0, None,
                                          1500.0)))
            fwd = SPEED + rng.normal(0, 0.003)
            stb = rng.normal(0, 0.003)
            if s < water_until_s:  # through the water: over ground minus the current
                wf = fwd - (cn * math.cos(hd) + ce * math.sin(hd))
                ws = stb - (-cn * math.sin(hd) + ce * math.cos(hd))
                # RDI's ship frame: x starboard, y forward, z up
                out.append((t, k, DvlVelocity(t, t, "water", "ship", (None,) * 4,
                                              (ws, wf, -vz_mps), "ship")))
                v = None
            else:
                v = (stb, fwd, -vz_mps)
            out.append((t, k + 1, DvlVelocity(t, t, "bottom", "ship", (None,) * 4, v, "ship")))
        if gauge and k % 10 == 5:
            out.append((t, k, Depth(t, t, 0.0)))
        fix_time = k % round(100 * gnss_every_s) == 0
        surfaced = s <= gnss_until_s or (gnss_after_s is not None and s >= gnss_after_s)
        if fix_time and surfaced:
            lat, lon = truth(t)
            e = rng.normal(0, 1.0, 2)
            lat, lon, _ = g.ned_to_geodetic(e[0], e[1], 0.0, lat, lon, 0.0)
            out.append((t + 0.1, k, GnssFix(t + 0.1, t, math.degrees(lat), math.degrees(lon), 1,
                                            hdop=1.0, geoid_sep_m=0.0, alt_msl_m=0.0,
                                            antenna="vehicle")))
        k += 1
        t = T0 + k * 0.01
    out.sort(key=lambda x: (x[0], x[1]))
    return [m for _, _, m in out]


def run(msgs: list[object], kind: str = "underwater",
        **fusion: object) -> tuple[FusionTracker, list[Solution]]:
    cfg = FusionConfig(gnss_uere_m=1.0, dvl_heading_reference="true_north", **fusion)  # type: ignore[arg-type]
    ft = FusionTracker(TrackerConfig(vehicle_kind=kind), cfg)
    sols: list[Solution] = []
    for m in msgs:
        sols += [s for s in ft.on_message(m) if s.lat_deg is not None]
    ft.finish()
    return ft, sols


def test_gnss_never_gated_on_a_depth_no_gauge_measured() -> None:
    """No depth gauge, the DVL's vertical velocity 2 cm/s off (a 2.3 deg misalignment at
    0.5 m/s): the integrated depth drifts (12 m in 10 min), but every GNSS fix is used,
    and each says the antenna is at the surface, so the depth stays there. (Before: fixes
    ignored as "submerged" once the integrated depth passed 0.5 m.)"""
    ft, sols = run(stream(gnss_until_s=600.0, vz_mps=0.02))
    src = ft.counters()["filter"]["sources"]["gnss"]
    assert src["received"] == 600 and src["accepted"] == 600 and not src["rejected"]
    assert all(abs(s.depth_m or 0.0) < 1.0 for s in sols[50:])
    assert max(error_m(s) for s in sols[50:]) < 1.5


def test_a_gauge_below_the_antenna_depth_still_refuses_as_submerged() -> None:
    """With a gauge that says 5 m, the fixes are refused as submerged and counted so."""
    msgs = [replace(m, depth_m=5.0) if isinstance(m, Depth) else m
            for m in stream(gnss_until_s=600.0, gauge=True)]
    ft, _ = run(msgs)
    src = ft.counters()["filter"]["sources"]["gnss"]
    assert src["rejected"] == {"submerged": 600} and src["accepted"] == 0


def test_surface_vehicle_depth_is_the_surface() -> None:
    """A boat (``vehicle.kind: surface``) whose ADCP reports 5 cm/s of vertical velocity,
    GNSS only for the first 30 s: its depth stays at the surface all along."""
    _ft, sols = run(stream(gnss_until_s=30.0, vz_mps=0.05), kind="surface")
    assert max(abs(s.depth_m or 0.0) for s in sols) < 1.0  # within 2 x wave_sigma_m
    _ft, under = run(stream(gnss_until_s=30.0, vz_mps=0.05))
    assert (under[-1].depth_m or 0.0) > 20.0  # underwater and no gauge: the DVL's drift


def test_gnss_fixes_reacquire_like_usbl() -> None:
    """The first 20 s of GNSS fixes 150 m off (a wrong fix the receiver held), then none
    for 5 minutes: the good fixes that return are rejected by the gate, then re-acquired
    as a run of fixes that agree (before: only USBL fixes re-acquired; these stayed
    rejected for ever)."""
    msgs = [_shifted(m, 150.0) if isinstance(m, GnssFix) and m.t_valid - T0 <= 20.0 else m
            for m in stream(duration_s=600.0, gnss_until_s=20.0, gnss_after_s=320.0)]
    ft, sols = run(msgs)
    src = ft.counters()["filter"]["sources"]["gnss"]
    assert src["reacquired"] == 1 and src["rejected"] == {"gate": 4}  # reacquire_after 5
    assert src["accepted"] == src["received"] - 4
    assert error_m(sols[-1]) < 1.0
    # each solution says how many times the filter reset (MAVLink's reset_counter)
    assert sols[0].resets == 0 and sols[-1].resets == 1


def _shifted(m: GnssFix, north_m: float) -> GnssFix:
    lat, lon, _ = g.ned_to_geodetic(north_m, 0.0, 0.0, math.radians(m.lat_deg or 0.0),
                                    math.radians(m.lon_deg or 0.0), 0.0)
    return replace(m, lat_deg=math.degrees(lat), lon_deg=math.degrees(lon))


def test_a_late_dvl_is_not_applied_backwards_over_its_silence() -> None:
    """One GNSS fix, then the DVL starts 60 s later: its first velocity is not applied
    over those 60 s (it moves nothing at its first ping; the covariance grows instead)."""
    msgs = [m for m in stream(duration_s=120.0, gnss_until_s=0.5, dvl_from_s=60.0)]
    _ft, sols = run(msgs)
    first = sols[0]
    start = next(m for m in msgs if isinstance(m, GnssFix))
    n, e, _ = g.geodetic_to_ned(math.radians(first.lat_deg or 0.0),
                                math.radians(first.lon_deg or 0.0), 0.0,
                                math.radians(start.lat_deg or 0.0),
                                math.radians(start.lon_deg or 0.0), 0.0)
    assert math.hypot(n, e) < 0.5  # before: 30 m (0.5 m/s x 60 s)
    assert (first.sigma_north_m or 0.0) > 10.0  # what 60 s of unknown motion means
    # and no step afterwards: ping to ping, the motion
    steps = [_distance(a, b) / (b.t_valid - a.t_valid) for a, b in pairwise(sols[1:])]
    assert max(steps) < 1.2 * SPEED


def test_a_first_ping_soon_after_the_start_fix_dead_reckons_from_it() -> None:
    """The start fix, then the DVL's first ping 2.6 s later (winriver02: an ADCP pinging
    every 1.3 s): its velocity carries the fix to it, as the paper's dead reckoning does
    (before: the wait coasted at no velocity, the first solutions 1.3 m behind here, 6.9 m
    on winriver02's boat at 2.7 m/s); a wait longer than ``dvl_start_gap_s`` is coasted."""
    for wait_s, moved in ((2.6, True), (8.0, False)):
        msgs = stream(duration_s=30.0, gnss_until_s=0.5, dvl_from_s=wait_s)
        _ft, sols = run(msgs)
        start = next(m for m in msgs if isinstance(m, GnssFix))
        first = sols[0]
        n, e, _ = g.geodetic_to_ned(math.radians(first.lat_deg or 0.0),
                                    math.radians(first.lon_deg or 0.0), 0.0,
                                    math.radians(start.lat_deg or 0.0),
                                    math.radians(start.lon_deg or 0.0), 0.0)
        dr = SPEED * (first.t_valid - start.t_valid)  # 1.3 m, 4 m
        assert math.hypot(n, e) == pytest.approx(dr if moved else 0.0, abs=0.1)


def _distance(a: Solution, b: Solution) -> float:
    n, e, _ = g.geodetic_to_ned(math.radians(b.lat_deg or 0.0), math.radians(b.lon_deg or 0.0),
                                0.0, math.radians(a.lat_deg or 0.0),
                                math.radians(a.lon_deg or 0.0), 0.0)
    return math.hypot(n, e)


def test_no_step_at_the_first_bottom_track_ping_after_water_track() -> None:
    """A glider's descent: 200 s on the water track in a 0.1 m/s current nobody measured,
    then bottom lock, whose first ping measures the current: the forward track does not
    jump (before: 0.1 m/s x 200 s = 20 m at once); the smoother carries it back."""
    msgs = stream(duration_s=400.0, gnss_until_s=0.5, water_until_s=200.0,
                  current_ne_mps=(0.1, 0.0))
    ft, sols = run(msgs, record_for_smoother=True)
    steps = [_distance(a, b) - SPEED * (b.t_valid - a.t_valid) for a, b in pairwise(sols)]
    assert max(abs(x) for x in steps) < 0.1
    assert ft.state is not None and ft.state.current_ned_mps[0] == pytest.approx(0.1, abs=0.02)


def test_the_current_measured_at_the_bottom_corrects_the_water_track_phase() -> None:
    """The same descent: the current the bottom-track pings measure corrects the position
    integrated on the water track before them. The smoothed track has it where it belongs
    and the forward track bleeds it in (``current_bleed_s``) instead of keeping the error
    (before: both 19.6 m off to the end, the correction a consider update lost)."""
    msgs = stream(duration_s=400.0, gnss_until_s=0.5, water_until_s=200.0,
                  current_ne_mps=(0.1, 0.0))
    ft, sols = run(msgs, record_for_smoother=True)
    smoothed = [s for s in ft.smoothed() if s.lat_deg is not None]
    assert max(error_m(s) for s in smoothed) < 1.5
    assert error_m(sols[-1]) < 3.0  # 200 s after the first ping: e^-200/60 of 19.6 m, + noise
    at_ping = [s for s in sols if 199.0 < s.t_valid - T0 < 201.0]
    assert min(error_m(s) for s in at_ping) > 15.0  # shown bled in, not as a step
    assert all((s.sigma_north_m or 0.0) > 10.0 for s in at_ping)  # and its sigma says so


def test_accepted_fixes_give_solutions_after_the_dvl_stops() -> None:
    """The DVL stops at 300 s (a glider at the surface); the GNSS fixes after that are
    accepted and each gives a fused solution (before: accepted, never in the track)."""
    msgs = stream(duration_s=400.0, gnss_until_s=10.0, gnss_after_s=330.0, dvl_until_s=300.0)
    ft, sols = run(msgs)
    late = [s for s in sols if s.t_valid - T0 >= 330.0]
    assert len(late) >= 65 and all(s.mode == "fused" for s in late)
    assert error_m(late[-1]) < 3.0
    assert ft.counters()["filter"]["sources"]["gnss"]["accepted"] >= 80


def test_start_only_dead_reckons_and_logs_each_fix_with_its_residual() -> None:
    """``absolute_fixes: start_only``: the first fix starts, the others are logged with
    their residual against the dead reckoning and counted as not fused."""
    msgs = [replace(m, heading_deg=HEADING + 2.0) if isinstance(m, DvlEnsemble) else m
            for m in stream(duration_s=300.0, gnss_until_s=300.0)]
    ft, sols = run(msgs, absolute_fixes="start_only")
    src = ft.counters()["filter"]["sources"]["gnss"]
    assert src["accepted"] == 1 and src["not_fused"] >= 280
    # fused only within fused_timeout_s of the start
    assert all(s.mode == "dead_reckoning" for s in sols if s.t_valid - T0 > 61.0)
    # the track is the dead reckoning: 2 deg off makes 150 m x sin 2 deg = 5.2 m at the end
    assert error_m(sols[-1]) == pytest.approx(SPEED * 300 * math.sin(math.radians(2.0)), abs=1.0)
    late = [r for r in ft.fix_log if r.t_valid - T0 > 290]
    assert late and all(r.reason == "not_fused" and math.isfinite(r.resid_north_m) for r in late)
    assert math.hypot(late[-1].resid_north_m, late[-1].resid_east_m) > 3.0


def test_a_ship_compass_hdg_is_a_true_heading() -> None:
    """HDG (a magnetic compass): true heading from its own variation when it sends one,
    else from the World Magnetic Model's declination at the first position."""
    from drivers.messages import MagneticHeading
    from navd import magnetic

    ft = FusionTracker(TrackerConfig(), FusionConfig())
    ft.on_message(MagneticHeading(T0, T0, 100.0, 1.0, -4.0, 97.0))
    assert math.degrees(ft.ship.heading(T0) or 0.0) == pytest.approx(97.0)
    ft.on_message(MagneticHeading(T0 + 1, T0 + 1, 100.0, None, None, None))  # no position yet
    assert math.degrees(ft.ship.heading(T0 + 1) or 0.0) == pytest.approx(97.0)  # unchanged
    ft.on_message(GnssFix(T0 + 2, T0 + 2, math.degrees(LAT0), math.degrees(LON0), 1, hdop=1.0))
    ft.on_message(MagneticHeading(T0 + 3, T0 + 3, 100.0, None, None, None))
    decl = magnetic.declination(math.degrees(LAT0), math.degrees(LON0), T0 + 2).deg
    assert math.degrees(ft.ship.heading(T0 + 3) or 0.0) == pytest.approx(100.0 + decl)


def test_the_solution_carries_the_velocity_sigma() -> None:
    """Each fused solution's sigma_speed_mps (MAVLink's speed_accuracy): on the bottom
    track the DVL's noise plus the scale's and heading bias's share (here mostly the
    compass's 8 deg prior: 0.07 m/s at 0.5 m/s), larger once the DVL has stopped and the
    fixes alone hold the velocity."""
    msgs = stream(duration_s=400.0, gnss_until_s=10.0, gnss_after_s=330.0, dvl_until_s=300.0)
    _ft, sols = run(msgs)
    on_dvl = [s.sigma_speed_mps for s in sols if 100.0 < s.t_valid - T0 < 290.0]
    held = [s.sigma_speed_mps for s in sols if s.t_valid - T0 > 330.0]
    assert on_dvl and all(x is not None and 0.005 < x < 0.1 for x in on_dvl)
    assert held and all(x is not None and x > max(on_dvl) for x in held)  # type: ignore[operator]
