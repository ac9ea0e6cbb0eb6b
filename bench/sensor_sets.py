"""Issue 19's sensor sets, replayed as a user would (``navd replay DIR``: the capture's own
configuration, the default filter) against the simulator's truth, two bounds and a plain
integration of the same DVL (issue 19's goals; issue 24 point 7).

Scenarios (``config/scenarios/``): ``glider`` (the DVL's own magnetic attitude, earth frame,
GPS only at the surface, no depth gauge, the DVL starting late), ``survey-boat`` (a surface
vehicle, ship-frame ADCP on its own compass, GGA in the PD0 every 10 s) and
``survey-boat-5hz`` (the same at 5 Hz, RTK float), ``small-rov`` (the DVL's own attitude,
USBL, depth gauge), ``transit-few-fixes`` (6 h, 43 km at 70 N, three fixes in the first
minute) with the sensors' real noise and ``--perfect``.

Per scenario, over ``--draws`` simulations (seed, seed x 1000 + 1, ...; the truth is the
same, every sensor's noise is drawn again):

- the filter's and the smoother's horizontal RMS error, each against two bounds:
  **model** (``bench/pcrb.py`` ``compute``: the filter's own covariance recursion at the
  truth, with the noise and priors it is configured with: "the model's covariance at the
  truth", which shares any modelling error with the filter) and **true** (``true_bound``:
  built from the simulator's sensor parameters alone, independent of the filter: the
  figure to hold it to; goal filter <= 1.10 x, with the fixes' real delays), and the
  true bound without the depth's hold on the DVL scale through the vertical velocity
  (the simulator's DVL has no residual misalignment, so its vertical does teach the
  scale there; the filter forgoes that on purpose);
- the mean NEES of the filter's own sigmas against its 95 % interval;
- every absolute fix accounted for, per source (USBL, vehicle GNSS): sent by the
  simulator, decoded, and what the tracker did with each (its counters and fix log:
  accepted, rejected by reason, re-acquired, submerged, too old, clock, implausible);
  what no counter holds is printed as "unaccounted" (silent);
- **plain integration**: the DVL's bottom track in its own frame and heading, integrated
  with numpy (trapezoid) from the last fix before its first ping, as a user would; and the
  same rotated by the World Magnetic Model's declination where the compass is magnetic. "Never worse than plain integration" compares the filter with the better.

    .venv/bin/python bench/sensor_sets.py                 # everything, 4 draws (transit 1)
    .venv/bin/python bench/sensor_sets.py --quick         # 1 draw, the transit cut to 1 h
    .venv/bin/python bench/sensor_sets.py --scenario glider --draws 8
    .venv/bin/python bench/sensor_sets.py --scenario small-rov --filter dvl_attitude_heading_sigma_deg=0.4
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import pcrb  # noqa: E402
from bench.accuracy import Truth, decode, effective_n, run_tracker  # noqa: E402
from drivers.messages import DvlEnsemble, DvlVelocity, GnssFix, ImuSample, UsblFix  # noqa: E402
from navd import geodesy as g  # noqa: E402
from navd.capture import read_manifest  # noqa: E402
from navd.config import Config  # noqa: E402
from navd.fusion.filter import chi2_mean_interval  # noqa: E402
from navd.pipeline import make_tracker  # noqa: E402
from navd.replay.input import config_from_manifest  # noqa: E402
from navd.simulate import scenario as sim  # noqa: E402

SCENARIOS = ["glider", "survey-boat", "survey-boat-5hz", "small-rov", "transit-few-fixes",
             "transit-few-fixes-perfect"]
#: variant -> (base scenario, sensor changes, perfect)
VARIANTS: dict[str, tuple[str, dict[str, dict[str, Any]], bool]] = {
    "survey-boat-5hz": ("survey-boat", {"gnss": {"rate_hz": 5.0, "quality": 5,
                                                 "noise_m": 0.3, "hdop": 0.7}}, False),
    "transit-few-fixes-perfect": ("transit-few-fixes", {}, True),
}
QUICK_MAX_S = 3600.0
RATIO_GOAL = 1.10


# --------------------------------------------------------------------------- scenarios


def truncate(scn: sim.Scenario, duration_s: float) -> sim.Scenario:
    """``scn`` cut to its first ``duration_s`` seconds (legs shortened or dropped)."""
    legs, t = [], 0.0
    for leg in scn.legs:
        if t >= duration_s:
            break
        legs.append(dataclasses.replace(leg, duration_s=min(leg.duration_s, duration_s - t)))
        t += legs[-1].duration_s
    return dataclasses.replace(scn, legs=legs)


def scenario(name: str, quick: bool) -> sim.Scenario:
    base, changes, perfect = VARIANTS.get(name, (name, {}, False))
    scn = sim.load_scenario(ROOT / "config" / "scenarios" / f"{base}.yaml")
    sensors = {k: dataclasses.replace(v, **changes.get(k, {})) for k, v in scn.sensors.items()}
    scn = dataclasses.replace(scn, name=name, sensors=sensors)
    if perfect:
        scn = sim.perfect(scn)
    if quick and scn.duration_s > QUICK_MAX_S:
        scn = truncate(scn, QUICK_MAX_S)
    return scn


# --------------------------------------------------------------------------- plain integration


@dataclasses.dataclass(frozen=True)
class _Position:
    t_valid: float
    lat_deg: float
    lon_deg: float


def plain_integration(msgs: list[Any], config: Config, declination_deg: float = 0.0
                      ) -> list[_Position]:
    """The DVL's bottom track integrated as a user would with numpy: from the last
    absolute fix before its first ping (else the first fix; its position at its time),
    each valid ping turned to north/east with the DVL's own frame and heading (the IMU's
    where there is one), plus ``declination_deg``; trapezoid over consecutive valid pings
    (a gap, and the time from the fix to the first ping, bridged linearly); each step's
    north/east metres turned into latitude/longitude at the current latitude."""
    fixes = [m for m in msgs if (isinstance(m, UsblFix) and m.beacon_id >= 1)
             or (isinstance(m, GnssFix) and m.antenna == "vehicle"
                 and m.lat_deg is not None and m.quality)]
    t_ping = next((m.t_valid for m in msgs if isinstance(m, DvlVelocity) and m.kind == "bottom"
                   and m.vel_mps is not None), None)
    if not fixes or t_ping is None:
        return []
    before = [m for m in fixes if m.t_valid <= t_ping]
    first = max(before, key=lambda m: m.t_valid) if before else min(fixes, key=lambda m: m.t_valid)
    dvl_port = next(p for p in config.ports.values() if p.driver == "rdi_pd0"
                    or p.driver in ("nortek", "waterlinked"))
    r, p_, y = (math.radians(a) for a in dvl_port.mounting.rotation_deg)
    r_bs = np.array(g.euler_to_dcm_t(r, p_, y))
    imu = [(m.t_valid, m.roll_deg, m.pitch_deg, m.heading_deg) for m in msgs
           if isinstance(m, ImuSample) and m.heading_deg is not None]
    it = np.array([x[0] for x in imu]) if imu else np.zeros(0)
    ih = np.unwrap(np.radians([x[3] for x in imu])) if imu else np.zeros(0)
    ir = np.radians([x[1] for x in imu]) if imu else np.zeros(0)
    ip = np.radians([x[2] for x in imu]) if imu else np.zeros(0)
    att: dict[int | None, tuple[float, float, float]] = {}
    samples: list[tuple[float, str, tuple[float, float, float], Any]] = []
    for m in msgs:
        if isinstance(m, DvlEnsemble) and m.heading_deg is not None:
            att[m.ensemble_number] = (m.roll_deg or 0.0, m.pitch_deg or 0.0, m.heading_deg)
        elif isinstance(m, DvlVelocity) and m.kind == "bottom" and m.vel_mps is not None:
            samples.append((m.t_valid, m.vel_frame or m.coordinate_frame, m.vel_mps,
                            att.get(m.ensemble_number)))
    d = math.radians(declination_deg)
    lat, lon = math.radians(first.lat_deg), math.radians(first.lon_deg)  # type: ignore[arg-type]
    out = [_Position(first.t_valid, first.lat_deg, first.lon_deg)]  # type: ignore[arg-type]
    prev: tuple[float, float, float] | None = None
    for t, frame, v, own in samples:
        if t <= first.t_valid:
            continue
        if frame == "earth":
            vn, ve = v[1], v[0]
        else:
            if frame == "ship":
                vb = np.array([v[1], v[0], -v[2]])
            else:
                vb = r_bs @ np.array(v)
            if len(it):
                rr, pp, hh = (float(np.interp(t, it, a)) for a in (ir, ip, ih))
            elif own is not None:
                rr, pp, hh = (math.radians(a) for a in own)
            else:
                continue
            vn, ve, _ = np.array(g.euler_to_dcm_t(rr, pp, hh)) @ vb
        vn, ve = vn * math.cos(d) - ve * math.sin(d), vn * math.sin(d) + ve * math.cos(d)
        if prev is None:
            prev = (first.t_valid, vn, ve)  # from the fix: the first ping's velocity
        dt = t - prev[0]
        # the step's north/east metres at the current latitude (not one tangent plane: a
        # 43 km transit at 70 N would be 60 m off from the plane's curvature alone)
        lat += 0.5 * dt * (prev[1] + vn) / float(g.meridian_radius(lat))
        lon += 0.5 * dt * (prev[2] + ve) / (float(g.prime_vertical_radius(lat)) * math.cos(lat))
        out.append(_Position(t, math.degrees(lat), math.degrees(lon)))
        prev = (t, vn, ve)
    return out


# --------------------------------------------------------------------------- fixes


def account(msgs: list[Any], tracker: Any, cap: Path) -> dict[str, dict[str, int]]:
    """Per absolute source: sent (the simulator's truth rows), decoded, what the tracker
    received (``counters()["filter"]["sources"]``) and how each fix ended: accepted
    (re-acquired among them), not fused, rejected by reason; implausible ones never reach
    it (counted apart); ``unaccounted`` = decoded minus every one of those (silent)."""
    fs = tracker.counters()["filter"]
    impl = fs["implausible"]
    sources = fs.get("sources", {})
    beacon = tracker.config.usbl_beacon_id
    decoded = {
        "usbl": sum(1 for m in msgs if isinstance(m, UsblFix) and m.beacon_id == beacon),
        "gnss": len({round(m.t_valid, 2) for m in msgs if isinstance(m, GnssFix)
                     and m.antenna == "vehicle" and m.lat_deg is not None and m.quality}),
    }
    sent = {"usbl": len(_rows(cap / "usbl-truth.csv")), "gnss": len(_rows(cap / "gnss-truth.csv"))}
    kinds = {"usbl": "UsblFix", "gnss": "GnssFix"}
    out: dict[str, dict[str, int]] = {}
    for src in ("usbl", "gnss"):
        s = sources.get(src)
        if not (sent[src] or decoded[src] or s):
            continue
        s = s or {"received": 0, "accepted": 0, "reacquired": 0, "not_fused": 0, "rejected": {}}
        d = {"sent": sent[src], "decoded": decoded[src], "received": s["received"],
             "accepted": s["accepted"] - s["reacquired"], "reacquired": s["reacquired"],
             "not_fused": s["not_fused"],
             **{f"rejected {k}": v for k, v in sorted(s["rejected"].items())},
             "implausible": sum(v for k, v in impl.items() if k.startswith(kinds[src]))}
        ended = sum(v for k, v in d.items() if k not in ("sent", "decoded", "received"))
        d["unaccounted"] = d["decoded"] - ended
        out[src] = d
    return out


def _rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# --------------------------------------------------------------------------- one draw


#: ``--filter KEY=VALUE`` settings over the capture's own ``filter:`` (control runs)
FILTER_OVERRIDES: dict[str, Any] = {}


def one_draw(scn: sim.Scenario, work: Path, draw: int) -> dict[str, Any]:
    s = dataclasses.replace(scn, seed=scn.seed if draw == 0 else scn.seed * 1000 + draw)
    t0 = time.perf_counter()
    res = sim.run_scenario(s, work / f"{scn.name}-{draw}")
    cap = res.out_dir
    msgs = decode(cap)
    config = config_from_manifest(read_manifest(cap))
    if FILTER_OVERRIDES:  # --filter KEY=VALUE: a control run beside the default
        config = dataclasses.replace(
            config, filter=dataclasses.replace(config.filter, **FILTER_OVERRIDES))
    tracker = make_tracker(config, smooth=True)
    truth = Truth(cap / "truth.csv")
    sols = truth.keep(run_tracker(tracker, msgs))
    smoothed = truth.keep([x for x in tracker.smoothed() if x.lat_deg is not None])
    out: dict[str, Any] = {"solutions": len(sols), "distance_m": truth.distance_m(),
                           "fixes": account(msgs, tracker, cap)}
    gnss_rows = _rows(cap / "gnss-truth.csv")
    fixes = pcrb.gnss_fixes_of(msgs, gnss_rows)
    # a vehicle GNSS fix says the antenna is out of the water: the depth within the spread
    # of its height above the surface (for the true bound; a USBL fix says nothing of it)
    surface = (max(float(np.std([float(r["antenna_height_m"]) for r in gnss_rows])), 0.05)
               if gnss_rows else None)
    if config.vehicle.usbl_beacon_id is not None:
        fixes += pcrb.fixes_of(msgs, _rows(cap / "usbl-truth.csv"), config.vehicle.usbl_beacon_id)
    dvl = s.sensors["dvl"]
    cur = (dvl.current_mps[0], dvl.current_mps[1]) if dvl.water_track else (0.0, 0.0)
    f = config.filter.fusion_config()
    ahrs = "ahrs" in s.sensors and s.sensors["ahrs"].enabled
    hs = None if ahrs else f.dvl_attitude_heading_sigma_deg * math.pi / 180.0
    bounds: dict[str, pcrb.Bound | None] = {"model": None, "true": None, "true_flat": None}
    if fixes:
        with contextlib.suppress(ValueError):  # no DVL step after the first fix
            bounds["model"] = pcrb.compute(msgs, truth.path(), fixes, f, 1.0 / dvl.scale_factor,
                                           cur, heading_sigma_rad=hs,
                                           depth_gauge="depth" in s.sensors)
        tm = pcrb.true_model(s.sensors)
        bounds["true"] = pcrb.true_bound(msgs, truth.path(), fixes, tm, cur,
                                         surface_fix_depth_sigma_m=surface)
        # the same without the depth's hold on the DVL scale (which the filter forgoes on
        # purpose: the simulator's DVL has no residual misalignment, a real one has)
        bounds["true_flat"] = pcrb.true_bound(msgs, truth.path(), fixes, tm, cur,
                                              surface_fix_depth_sigma_m=surface, vertical=False)
    for key, track, which in (("filter", sols, "delayed"), ("smoother", smoothed, "smoothed")):
        if not track:
            out[key] = None
            continue
        t = np.array([x.t_valid for x in track])
        e = truth.errors_ne(track)
        out[key] = {"t": t, "sq": e[:, 0] ** 2 + e[:, 1] ** 2,
                    "end": float(np.hypot(*e[-1]))}
        for b, bound in bounds.items():
            out[key][b] = bound.at(which, t) if bound is not None else None
        if key == "filter":
            sig = np.array([(x.sigma_north_m, x.sigma_east_m) for x in track], dtype=float)
            out["nees"] = (e[:, 0] / sig[:, 0]) ** 2 + (e[:, 1] / sig[:, 1]) ** 2
    decl = 0.0
    if dvl.magnetic:
        from navd.simulate.magnetic import declination_deg

        decl = declination_deg(s.lat_deg, s.lon_deg, s.t0_unix) + dvl.declination_anomaly_deg
    for key, d in (("plain", 0.0), ("plain_wmm", decl)):
        track = truth.keep(plain_integration(msgs, config, d))
        if len(track) > 1:
            e = truth.errors_ne(track)
            out[key] = {"rms": float(np.sqrt(np.mean(np.sum(e**2, axis=1)))),
                        "end": float(np.hypot(*e[-1])), "t_end": track[-1].t_valid}
        else:
            out[key] = None
    out["nis"] = {k: v["mean"] for k, v in tracker.counters()["nis"].items()}
    out["seconds"] = time.perf_counter() - t0
    return out


def evaluate(scn: sim.Scenario, work: Path, draws: int) -> dict[str, Any]:
    rs = [one_draw(scn, work, d) for d in range(draws)]
    out: dict[str, Any] = {"scenario": scn.name, "draws": draws, "draw0": rs[0],
                           "perfect": scn.perfect,
                           "distance_km": rs[0]["distance_m"] / 1000.0,
                           "duration_min": scn.duration_s / 60.0,
                           "seconds": sum(r["seconds"] for r in rs)}
    for key in ("filter", "smoother"):
        got = [r[key] for r in rs if r[key] is not None]
        if not got:
            out[key] = None
            continue
        sq = np.concatenate([x["sq"] for x in got])
        row = {"rms": float(np.sqrt(sq.mean())), "end": float(np.mean([x["end"] for x in got]))}
        for b in ("model", "true", "true_flat"):
            if all(x[b] is not None for x in got):
                bb = np.concatenate([x[b] for x in got])
                row[b] = float(np.sqrt(np.mean(bb**2)))
            else:
                row[b] = math.nan
        out[key] = row
    nees = [r["nees"] for r in rs if "nees" in r]
    if nees:
        n_eff = sum(effective_n(x) for x in nees)
        out["nees"] = {"mean": float(np.concatenate(nees).mean()), "n_eff": n_eff,
                       "ci": chi2_mean_interval(2, n_eff)}
    for key in ("plain", "plain_wmm"):
        got = [r[key] for r in rs if r[key] is not None]
        out[key] = ({"rms": float(np.sqrt(np.mean([x["rms"] ** 2 for x in got]))),
                     "end": float(np.mean([x["end"] for x in got]))} if got else None)
    return out


# --------------------------------------------------------------------------- printing


def _ratio(e: float, b: float) -> str:
    if not math.isfinite(b):
        return f"{e:8.3f} /        - =     -"
    if b < 1e-3:
        return f"{e:8.3f} / {b:8.4f} = (bound ~0)"
    return f"{e:8.3f} / {b:8.3f} = {e / b:5.2f}x"


def report(results: list[dict[str, Any]]) -> None:
    print("horizontal RMS error (m) of `navd replay DIR` (the capture's own config, the "
          "default filter) over the draws, against the model's covariance at the truth "
          "(bench/pcrb.py compute) and the bound from the simulator's true noise "
          "(true_bound, the figure to hold the filter to; goal filter <= 1.10 x)")
    print(f"{'scenario':26} | {'filter / model bound':>30} | {'filter / TRUE bound':>30} | "
          f"{'smoother / smoothed TRUE':>30} | {'smoother / smoothed model':>30} | "
          f"{'filter / TRUE, no depth-scale tie':>34}")
    for r in results:
        f, sm = r["filter"], r["smoother"]
        if f is None:
            print(f"{r['scenario']:26} | no solution")
            continue
        print(f"{r['scenario']:26} | {_ratio(f['rms'], f['model']):>30} | "
              f"{_ratio(f['rms'], f['true']):>30} | "
              f"{_ratio(sm['rms'], sm['true']) if sm else '-':>30} | "
              f"{_ratio(sm['rms'], sm['model']) if sm else '-':>30} | "
              f"{_ratio(f['rms'], f['true_flat']):>34}")
    print()
    print("goal filter <= 1.10 x the TRUE bound; NEES (2 dof) inside its 95 % interval; "
          "never worse than plain integration (RMS and end error, m)")
    for r in results:
        f = r["filter"]
        if f is None:
            continue
        ratio = f["rms"] / f["true"] if f["true"] and math.isfinite(f["true"]) else math.nan
        verdict = ("met" if ratio <= RATIO_GOAL else "MISSED") if math.isfinite(ratio) else "n/a"
        if r["perfect"]:  # issue 19 point 10: the end error <= 1e-5 of the distance
            frac = f["end"] / (1000.0 * r["distance_km"])
            verdict += f" (perfect: end {frac:.1e} of the distance, goal 1e-5: " \
                       f"{'met' if frac <= 1e-5 else 'MISSED'})"
        ne = r.get("nees")
        nees = "-"
        if ne:
            ok = ne["ci"][0] <= ne["mean"] <= ne["ci"][1]
            nees = (f"{ne['mean']:8.2f} in [{ne['ci'][0]:.2f}, {ne['ci'][1]:.2f}] "
                    f"{'met' if ok else 'MISSED'}")
        plains = [p for p in (r["plain"], r["plain_wmm"]) if p is not None]
        best = min(plains, key=lambda p: p["rms"]) if plains else None
        pl = "-"
        if best is not None:
            worse = f["rms"] > best["rms"] or f["end"] > best["end"]
            pl = (f"filter RMS {f['rms']:.2f} end {f['end']:.2f} | plain RMS "
                  f"{r['plain']['rms'] if r['plain'] else math.nan:.2f} end "
                  f"{r['plain']['end'] if r['plain'] else math.nan:.2f} | plain+WMM RMS "
                  f"{r['plain_wmm']['rms'] if r['plain_wmm'] else math.nan:.2f} end "
                  f"{r['plain_wmm']['end'] if r['plain_wmm'] else math.nan:.2f} -> "
                  f"{'WORSE than plain' if worse else 'not worse'}")
        print(f"{r['scenario']:26} | {ratio:5.2f}x {verdict:6} | NEES {nees} | {pl}")
    print()
    print("every fix used or refused with its reason (draw 0): per source, sent by the "
          "simulator, decoded, then the tracker's counters; unaccounted = silent")
    for r in results:
        for src, d in r["draw0"]["fixes"].items():
            parts = ", ".join(f"{k} {v}" for k, v in d.items()
                              if k not in ("sent", "decoded", "unaccounted") and v)
            used = d.get("accepted", 0) + d.get("reacquired", 0)
            unused = 1.0 - used / d["decoded"] if d["decoded"] else 0.0
            flag = "met" if d["unaccounted"] == 0 else f"MISSED ({d['unaccounted']} silent)"
            print(f"{r['scenario']:26} | {src:4} sent {d['sent']:5}, decoded {d['decoded']:5}"
                  f" | {parts or 'none used'} | unaccounted {d['unaccounted']} {flag}"
                  f" | unused {100 * unused:4.0f} %")
    print()
    for r in results:
        d0 = r["draw0"]
        nis = ", ".join(f"{k} {v:.2f}" for k, v in d0["nis"].items())
        f = r["filter"]
        extra = ""
        if f is not None and r["distance_km"] > 0:
            extra = f" | filter end error {f['end']:.3f} m = {f['end'] / (1000 * r['distance_km']):.1e} of the distance"
        print(f"{r['scenario']:26} | {r['distance_km']:6.2f} km, {r['duration_min']:5.0f} min,"
              f" {r['draws']} draws, {r['seconds']:5.0f} s | NIS {nis or '-'}{extra}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", action="append", help=f"one of {', '.join(SCENARIOS)}")
    ap.add_argument("--draws", type=int, default=None,
                    help="simulations per scenario (4; the 6 h transit 1; --quick 1)")
    ap.add_argument("--quick", action="store_true",
                    help=f"1 draw, scenarios cut to {QUICK_MAX_S / 3600:g} h")
    ap.add_argument("--keep", help="keep the simulated captures in this directory")
    ap.add_argument("--filter", action="append", default=[], metavar="KEY=VALUE",
                    help="a filter setting over the capture's own (a control run), e.g. "
                         "dvl_attitude_heading_sigma_deg=0.4")
    args = ap.parse_args()
    for kv in args.filter:
        key, _, value = kv.partition("=")
        FILTER_OVERRIDES[key] = yaml.safe_load(value)
    names = args.scenario or SCENARIOS
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        ap.error(f"unknown scenario {unknown}; valid: {', '.join(SCENARIOS)}")
    t_all = time.perf_counter()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.keep) if args.keep else Path(tmp)
        for name in names:
            scn = scenario(name, args.quick)
            n = args.draws or (1 if args.quick or scn.duration_s > QUICK_MAX_S else 4)
            results.append(evaluate(scn, work, n))
            print(f"... {name}: {results[-1]['seconds']:.0f} s", file=sys.stderr)
    report(results)
    print(f"total {time.perf_counter() - t_all:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
