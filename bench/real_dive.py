"""The first real dive navd navigates end to end: a moving-boat ADCP survey,
``../shared/upstream-data/pd0/winriver02.PD0`` (WinRiver II, Teledyne RDI): bottom track in
levelled ship axes (EX: ship frame, tilts applied), the ADCP's own magnetic compass, the
boat's GGA embedded (0x2022 blocks, 10 Hz: the vehicle's own GNSS). Issue 19's goals:

1. **Fused, default config**: ``navd replay --port dvl=rdi_pd0:FILE``, as a new user runs
   it (no -c): the track against the boat's own GGA (RMS and max), every GGA accounted for.
   Goal: within 3 m RMS (the GNSS at its HDOP).
2. **Dead reckoning from the first fix** (``filter.absolute_fixes: start_only``) against an
   independent integration of the same file written here in plain numpy (the levelled
   ship-axes velocity turned by the ADCP's heading plus the WMM declination, trapezoid on
   the tangent plane at the start): the two end points apart, as a % of the distance run.
   Goal: within 1 %.
3. **GGA every 10 s** (issue 19's first river transect): the same default replay fed
   only one GGA every 10 s, scored against all of them (the GNSS at its HDOP between the
   fixes it was given). Goal: within 3 m RMS.
4. **The heading offset** the GNSS says (issue 15's figure, and issue 22's reference): the
   dead reckoning with no declination, one rotation about the start fitted on the first
   half of the GNSS track (the magnetic declination plus the ADCP's misalignment), scored
   on the second half; the WMM declination beside it.

The ADCP's clock ran on local time (EDT) and 26.3 s slow: the replay finds it from the
GGAs in the stream; the in-process part uses ``rtc_offset_s=14426.3``
(docs/real-captures.md).

    .venv/bin/python bench/real_dive.py [path/to/winriver02.PD0]
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import drivers  # noqa: E402
from drivers.messages import DvlEnsemble, DvlVelocity, GnssFix  # noqa: E402
from navd import geodesy as g  # noqa: E402
from navd.config import FusionConfig  # noqa: E402
from navd.fusion.filter import FusionTracker  # noqa: E402
from navd.tracker import TrackerConfig  # noqa: E402

CAPTURE = Path(os.environ.get("NAVD_UPSTREAM_DATA") or ROOT.parent / "shared" / "upstream-data"
               ) / "pd0" / "winriver02.PD0"
RTC_OFFSET_S = 14426.3  # RTC + this = UTC (docs/real-captures.md)
NAVD = [sys.executable, "-m", "navd.cli"]
START_ONLY = """\
ports:
  dvl: {url: /dev/null, driver: rdi_pd0}
filter:
  absolute_fixes: start_only
"""


def decode(path: Path) -> list[Any]:
    dec = drivers.make_decoder("rdi_pd0", rtc_offset_s=RTC_OFFSET_S)
    return dec.feed(path.read_bytes(), 0.0)


def ned(lat: np.ndarray, lon: np.ndarray, lat0: float, lon0: float) -> np.ndarray:
    m = g.meridian_radius(lat0)
    n = g.prime_vertical_radius(lat0)
    return np.stack([(lat - lat0) * m, (lon - lon0) * n * math.cos(lat0)], axis=1)


def replay(path: Path, config: str | None, out: Path) -> tuple[np.ndarray, np.ndarray, str]:
    """``navd replay`` of the file as a user runs it: (times, lat/lon rad (n, 2), summary)."""
    cmd = [*NAVD, "replay", "--port", f"dvl=rdi_pd0:{path}", "--track", str(out)]
    if config is not None:
        cfg = out.with_suffix(".yaml")
        cfg.write_text(config)
        cmd += ["-c", str(cfg)]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, check=False)
    rows = [x for x in csv.DictReader(out.open()) if x["lat_deg"]] if out.exists() else []
    t = np.array([float(x["t_unix"]) for x in rows])
    ll = np.radians([[float(x["lat_deg"]), float(x["lon_deg"])] for x in rows]).reshape(-1, 2)
    return t, ll, r.stderr + r.stdout


def at(t: np.ndarray, ll: np.ndarray, tq: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(tq, t, ll[:, 0]), np.interp(tq, t, ll[:, 1])], axis=1)


def numpy_integration(msgs: list[Any], start: GnssFix, decl_deg: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The plain integration: each ping's levelled ship-axes bottom track (x starboard,
    y forward) turned by the ping's heading + the declination, trapezoid between pings
    (not across a silence longer than 2 s), from the first fix's position at the first
    ping. Returns (ping times, north/east from the fix (n, 2))."""
    heading = {m.t_valid: m.heading_deg for m in msgs if isinstance(m, DvlEnsemble)}
    rows = [(m.t_valid, m.vel_mps) for m in msgs if isinstance(m, DvlVelocity)
            and m.kind == "bottom" and m.vel_mps is not None and m.t_valid in heading]
    t = np.array([r[0] for r in rows])
    h = np.radians([heading[r[0]] + decl_deg for r in rows])
    stbd = np.array([r[1][0] for r in rows])
    fwd = np.array([r[1][1] for r in rows])
    vn = np.cos(h) * fwd - np.sin(h) * stbd
    ve = np.sin(h) * fwd + np.cos(h) * stbd
    dt = np.diff(t)
    ok = dt <= 2.0
    dn = np.where(ok, 0.5 * dt * (vn[1:] + vn[:-1]), 0.0)
    de = np.where(ok, 0.5 * dt * (ve[1:] + ve[:-1]), 0.0)
    pos = np.concatenate([[[0.0, 0.0]], np.cumsum(np.stack([dn, de], axis=1), axis=0)])
    return t, pos


def sparse_gga(path: Path, msgs: list[Any], every_s: float) -> list[Any]:
    """The default replay's tracker (``navd replay --port dvl=rdi_pd0:FILE``'s config) in
    process on the file's messages with one GGA kept every ``every_s``: its solutions."""
    from navd.pipeline import make_tracker
    from navd.replay.input import build_config, open_input

    tracker = make_tracker(build_config(open_input(None, [f"dvl=rdi_pd0:{path}"]), None))
    sols: list[Any] = []
    last = -math.inf
    for m in msgs:
        if isinstance(m, GnssFix):
            if m.t_valid - last < every_s - 1e-6:
                continue
            last = m.t_valid
        m = dataclasses.replace(m, t_rx=m.t_valid)  # a file: each arrives when valid
        sols += [s for s in tracker.on_message(m) if s.lat_deg is not None]
    return sols


def dead_reckon(msgs: list[Any], offset_deg: float) -> list[Any]:
    """The filter in process on the ensembles alone, started on the first GGA, with no
    declination and the heading turned by ``offset_deg``."""
    fixes = [m for m in msgs if isinstance(m, GnssFix) and m.lat_deg is not None]
    start = fixes[0]
    stream = [start] + [m for m in msgs if isinstance(m, (DvlEnsemble, DvlVelocity))]
    stream.sort(key=lambda m: m.t_valid)  # a file: every message in its time order
    f = FusionConfig(dvl_attitude_heading_offset_deg=offset_deg, init_confirm=False,
                     magnetic_declination_deg=0.0)
    ft = FusionTracker(TrackerConfig(geoid_sep_m=start.geoid_sep_m or 0.0), f)
    sols = []
    for m in stream:
        m = dataclasses.replace(m, t_rx=m.t_valid)  # a file: each arrives when valid
        sols += [s for s in ft.on_message(m) if s.lat_deg is not None]
    return sols


def main() -> int:
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else CAPTURE
    if not path.exists():
        print(f"{path}: not found (the real captures are in ../shared/upstream-data)")
        return 1
    msgs = decode(path)
    fixes = [m for m in msgs if isinstance(m, GnssFix) and m.lat_deg is not None]
    lat0, lon0 = math.radians(fixes[0].lat_deg), math.radians(fixes[0].lon_deg)
    tf = np.array([f.t_valid for f in fixes])
    gnss = ned(np.radians([f.lat_deg for f in fixes]), np.radians([f.lon_deg for f in fixes]),
               lat0, lon0)
    with tempfile.TemporaryDirectory() as tmp:
        t_a, ll_a, summary = replay(path, None, Path(tmp) / "fused.csv")
        t_b, ll_b, _ = replay(path, START_ONLY, Path(tmp) / "dr.csv")
    # 1. fused, default config
    inside = (tf >= t_a[0]) & (tf <= t_a[-1])
    p = at(t_a, ll_a, tf[inside])
    e = np.hypot(*(ned(p[:, 0], p[:, 1], lat0, lon0) - gnss[inside]).T)
    used = [ln.strip() for ln in summary.splitlines() if "gnss" in ln.lower() and "fix" in ln]
    print(f"{path.name}: {len(msgs)} messages, {len(fixes)} GGAs; default replay, no -c")
    print(f"1. fused track vs the boat's own GGA ({int(inside.sum())} inside the track): RMS "
          f"{math.sqrt(float(np.mean(e**2))):.2f} m, max {e.max():.2f} m (goal: RMS <= 3 m)")
    for ln in used[:2]:
        print(f"   summary: {ln}")
    # 2. dead reckoning from the first fix vs a plain numpy integration
    from navd import magnetic

    decl = magnetic.declination(fixes[0].lat_deg, fixes[0].lon_deg, fixes[0].t_valid)
    t_np, pos_np = numpy_integration(msgs, fixes[0], decl.deg)
    last_gga = tf[-1]
    span = (t_np >= t_b[0]) & (t_np <= min(t_b[-1], last_gga))
    q = at(t_b, ll_b, t_np[span])
    d = np.hypot(*(ned(q[:, 0], q[:, 1], lat0, lon0) - pos_np[span]).T)
    run = float(np.sum(np.hypot(*np.diff(pos_np[span], axis=0).T)))
    print(f"2. dead reckoning from the first fix (start_only) vs the numpy integration "
          f"({int(span.sum())} pings, {run:.1f} m run, declination {decl.deg:+.2f} deg "
          f"{decl.model}): end {d[-1]:.3f} m = {100 * d[-1] / run:.3f} % of the distance, "
          f"max {d.max():.3f} m (goal <= 1 %)")
    # 3. one GGA every 10 s, scored against every GGA
    sparse = sparse_gga(path, msgs, 10.0)
    t_s = np.array([x.t_valid for x in sparse])
    ll_s = np.radians([[x.lat_deg, x.lon_deg] for x in sparse])
    inside = (tf >= t_s[0]) & (tf <= t_s[-1])
    p = at(t_s, ll_s, tf[inside])
    e = np.hypot(*(ned(p[:, 0], p[:, 1], lat0, lon0) - gnss[inside]).T)
    print(f"3. fused on one GGA every 10 s, against all {int(inside.sum())}: RMS "
          f"{math.sqrt(float(np.mean(e**2))):.2f} m, max {e.max():.2f} m (goal: RMS <= 3 m)")
    # 4. the heading offset against the GNSS (no declination: the whole of it)
    sols0 = dead_reckon(msgs, 0.0)
    t_sol = np.array([s.t_valid for s in sols0])
    scored = (tf >= t_sol[0]) & (tf <= t_sol[-1])
    t = tf[scored]
    gn = gnss[scored]
    gn = gn - gn[0]  # about the first scored fix
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(gn, axis=0).T))])
    half = t <= t[0] + (t[-1] - t[0]) / 2

    def track(sols: list[Any]) -> np.ndarray:
        ts = np.array([s.t_valid for s in sols])
        ll = np.radians([[s.lat_deg, s.lon_deg] for s in sols])
        p = at(ts, ll, t)
        xy = ned(p[:, 0], p[:, 1], lat0, lon0)
        return xy - xy[0]

    pa, qa = track(sols0)[half], gn[half]
    cross = float(np.sum(pa[:, 0] * qa[:, 1] - pa[:, 1] * qa[:, 0]))
    dot = float(np.sum(pa[:, 0] * qa[:, 0] + pa[:, 1] * qa[:, 1]))
    offset = math.degrees(math.atan2(cross, dot))
    e3 = np.hypot(*(track(dead_reckon(msgs, offset)) - gn).T)
    e0 = np.hypot(*(track(sols0) - gn).T)
    second = ~half
    print(f"4. heading offset fitted on the first half of the GNSS track ({int(half.sum())} "
          f"GGAs, {dist[half][-1]:.1f} m): {offset:+.2f} deg = declination {decl.deg:+.2f} "
          f"(WMM) + misalignment {offset - decl.deg:+.2f}")
    print(f"   second half ({int(second.sum())} GGAs): end error {e3[-1]:.2f} m = "
          f"{100 * e3[-1] / dist[-1]:.2f} % of the {dist[-1]:.1f} m run, max "
          f"{e3[second].max():.2f} m (without the offset: end {e0[-1]:.2f} m = "
          f"{100 * e0[-1] / dist[-1]:.2f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
