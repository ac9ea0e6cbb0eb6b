"""The first real dive navd navigates end to end (issue 15, "Real data"): a moving-boat
ADCP survey, ``../shared/upstream-data/pd0/winriver02.PD0`` (WinRiver II, Teledyne RDI):
bottom track in ship axes, the ADCP's own magnetic heading, pitch and roll (PD0 variable
leader), the boat's GGA embedded (0x2022 blocks, 10 Hz: the vehicle's own GNSS).

navd dead-reckons it: the fusion filter given the first GGA (its start) and nothing else
but the ADCP's ensembles: no attitude port, so the DVL's own attitude (``dvl_attitude``),
no later fix. Against the boat's own GNSS track: one alignment offset (the magnetic
declination plus the ADCP's heading misalignment, ``dvl_attitude_heading_offset_deg``)
fitted on the first half of the GNSS track, the dead reckoning run again with it and
scored on the second half: end and max error, as a % of the distance the boat ran.

The ADCP's clock ran on local time (EDT) and 26.3 s slow: ``rtc_offset_s=14426.3``
(docs/real-captures.md) puts the ensembles on UTC with the GGAs.

    .venv/bin/python bench/real_dive.py [path/to/winriver02.PD0]
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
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


def decode(path: Path) -> list[Any]:
    dec = drivers.make_decoder("rdi_pd0", rtc_offset_s=RTC_OFFSET_S)
    return dec.feed(path.read_bytes(), 0.0)


def dead_reckon(msgs: list[Any], offset_deg: float) -> tuple[Any, list[Any]]:
    """The filter on the ensembles alone, started on the first GGA."""
    fixes = [m for m in msgs if isinstance(m, GnssFix) and m.lat_deg is not None]
    start = fixes[0]
    stream = [start] + [m for m in msgs if isinstance(m, (DvlEnsemble, DvlVelocity))]
    stream.sort(key=lambda m: m.t_valid)  # a file: every message in its time order
    f = FusionConfig(dvl_attitude_heading_offset_deg=offset_deg, init_confirm=False)
    ft = FusionTracker(TrackerConfig(geoid_sep_m=start.geoid_sep_m or 0.0), f)
    sols = []
    for m in stream:
        m = _arrived(m)
        sols += [s for s in ft.on_message(m) if s.lat_deg is not None]
    return ft, sols


def _arrived(m: Any) -> Any:
    """A file has no arrival times: each message arrives when it was valid."""
    return dataclasses.replace(m, t_rx=m.t_valid)


def ned(lat: np.ndarray, lon: np.ndarray, lat0: float, lon0: float) -> np.ndarray:
    m = g.meridian_radius(lat0)
    n = g.prime_vertical_radius(lat0)
    return np.stack([(lat - lat0) * m, (lon - lon0) * n * math.cos(lat0)], axis=1)


def track(sols: list[Any], t: np.ndarray, lat0: float, lon0: float) -> np.ndarray:
    ts = np.array([s.t_valid for s in sols])
    la = np.interp(t, ts, np.radians([s.lat_deg for s in sols]))
    lo = np.interp(t, ts, np.radians([s.lon_deg for s in sols]))
    return ned(la, lo, lat0, lon0)


def main() -> int:
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else CAPTURE
    if not path.exists():
        print(f"{path}: not found (the real captures are in ../shared/upstream-data)")
        return 1
    msgs = decode(path)
    fixes = [m for m in msgs if isinstance(m, GnssFix) and m.lat_deg is not None]
    lat0, lon0 = math.radians(fixes[0].lat_deg), math.radians(fixes[0].lon_deg)
    _ft0, sols0 = dead_reckon(msgs, 0.0)
    t_sol = np.array([s.t_valid for s in sols0])
    scored = [f for f in fixes if t_sol[0] <= f.t_valid <= t_sol[-1]]
    t = np.array([f.t_valid for f in scored])
    gnss = ned(np.radians([f.lat_deg for f in scored]), np.radians([f.lon_deg for f in scored]),
               lat0, lon0)
    step = np.hypot(*np.diff(gnss, axis=0).T)
    dist = np.concatenate([[0.0], np.cumsum(step)])
    half = t <= t[0] + (t[-1] - t[0]) / 2
    # one alignment offset on the first half: the rotation about the start that best puts
    # the dead-reckoned track on the GNSS track (least squares, closed form)
    p = track(sols0, t[half], lat0, lon0)
    q = gnss[half]
    cross = float(np.sum(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]))
    dot = float(np.sum(p[:, 0] * q[:, 0] + p[:, 1] * q[:, 1]))
    offset = math.degrees(math.atan2(cross, dot))
    ft, sols = dead_reckon(msgs, offset)
    e = np.hypot(*(track(sols, t, lat0, lon0) - gnss).T)
    e0 = np.hypot(*(track(sols0, t, lat0, lon0) - gnss).T)
    second = ~half
    d2 = dist[second]  # the distance run from the start at each scored GGA
    run2 = dist[-1] - dist[second][0]
    c = ft.counters()
    print(f"{path.name}: {len(msgs)} messages, {c['tracker']['dvl_used']} ensembles dead-"
          f"reckoned on the ADCP's own attitude (attitude source {c['attitude']['source']}),"
          f" started on the first of {len(fixes)} GGAs; scored against the {len(scored)} GGAs"
          f" inside the track ({t[-1] - t[0]:.1f} s, {dist[-1]:.1f} m)")
    print(f"alignment offset fitted on the first half ({int(half.sum())} GGAs, "
          f"{dist[half][-1]:.1f} m): {offset:+.2f} deg (magnetic declination + the ADCP's"
          " heading misalignment)")
    print(f"second half ({int(second.sum())} GGAs, {run2:.1f} m): end error {e[-1]:.2f} m ="
          f" {100 * e[-1] / dist[-1]:.2f} % of the {dist[-1]:.1f} m run, max "
          f"{e[second].max():.2f} m = {100 * float(np.max(e[second] / d2)):.2f} % of the "
          f"distance at that point")
    print(f"(without the offset: end {e0[-1]:.2f} m = {100 * e0[-1] / dist[-1]:.2f} %, "
          f"first half max {e0[half].max():.2f} m)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
