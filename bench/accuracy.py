"""Navigation accuracy against the simulator's truth (issue 4's figures).

For each scenario and seed: simulate (``navd simulate``), decode the capture in process
through the drivers, and run, on exactly the same messages,

- the raw USBL fixes (their error as simulated; outliers left out of the RMS),
- the paper's ECEF dead reckoning (``DeadReckoningTracker``, USBL used once),
- the fusion filter (fixes at their time of validity),
- the fusion filter fed fixes at their arrival time (what time of validity buys),
- the RTS smoother (forward-backward, post-dive),
- the issue's yardstick, "dead reckoning plus a two-state offset filter on the USBL": the
  paper's dead reckoning plus a horizontal offset (random walk) updated by each fix at its
  time of validity, with the same sigma model (a + b x the fix's depth as the slant) and a
  chi-square gate; its random walk picked afterwards as the best of a grid (flattering the
  yardstick, not the filter).

And a sweep of the deep dive's USBL noise (``--tov-sweep``): the time-of-validity gain
against arrival-time fusion as the fix noise falls below the delay error (speed x delay).

Also printed: the same RMS after the first 10 minutes (the steady state, once the start's
few fixes no longer dominate), and the causal bound for white fixes: the RMS over the
dive of the running mean of the good fixes' errors (what an estimator that knew the
motion exactly and averaged every fix so far would get), as a ratio to the raw RMS; and
the non-causal one for the smoother, 1/sqrt(n) for n good fixes (the mean of all of them).

Prints horizontal RMS / 95th percentile / max error, the filter/raw ratios, the outlier
rejection figures and the consistency of the filter: mean NEES (horizontal, 2 dof) and
mean NIS of the fixes against their chi-square 95 % intervals. The NEES interval uses the
effective number of independent samples (the error's autocorrelation time), since
successive solutions are strongly correlated.

    .venv/bin/python bench/accuracy.py                   # all scenarios, 3 seeds
    .venv/bin/python bench/accuracy.py --scenario survey-1000m --seeds 1
"""

from __future__ import annotations

import argparse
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

import drivers  # noqa: E402
from drivers.messages import UsblFix  # noqa: E402
from navd import geodesy as g  # noqa: E402
from navd.capture import iter_merged, read_manifest  # noqa: E402
from navd.config import FusionConfig, Mounting  # noqa: E402
from navd.fusion.filter import FusionTracker  # noqa: E402
from navd.simulate import scenario as sim  # noqa: E402
from navd.solution import Solution  # noqa: E402
from navd.tracker import DeadReckoningTracker, TrackerConfig  # noqa: E402

SCENARIOS = ["survey-1000m", "deep-6000m", "transit-70N"]


# --------------------------------------------------------------------------- running


def simulate(name: str, seed: int, out: Path) -> Path:
    scn = sim.load_scenario(ROOT / "config" / "scenarios" / f"{name}.yaml")
    scn = dataclasses.replace(scn, seed=seed)
    sim.run_scenario(scn, out)
    return out


def decode(capture: Path) -> list[Any]:
    """Every message of the capture, in arrival order (what the daemon's queue holds)."""
    manifest = read_manifest(capture)
    decs = {n: drivers.make_decoder(p.driver, **p.options) for n, p in manifest.ports.items()}
    msgs: list[Any] = []
    for port, chunk in iter_merged(capture):
        msgs.extend(decs[port].feed(chunk.data, chunk.t_rx))
    return msgs


def tracker_config(info: dict[str, Any]) -> TrackerConfig:
    """The mounting the simulator used (sim-info.yaml), as the navigator would configure it."""
    s = info["sensors"]
    m = np.array(s["dvl"]["body_from_instrument"], dtype=float)
    r, p, y = g.dcm_to_euler_t(tuple(tuple(row) for row in m))  # type: ignore[arg-type]
    dvl = Mounting(
        lever_arm_m=tuple(s["dvl"]["lever_arm_m"]),  # type: ignore[arg-type]
        rotation_deg=(math.degrees(r), math.degrees(p), math.degrees(y)),
    )
    depth = Mounting(lever_arm_m=tuple(s["depth"].get("lever_arm_m", (0, 0, 0))))  # type: ignore[arg-type]
    usbl = Mounting(lever_arm_m=tuple(s["usbl"].get("transponder_lever_arm_m", (0, 0, 0))))  # type: ignore[arg-type]
    return TrackerConfig(
        usbl_beacon_id=int(s["usbl"].get("beacon_id", 1)),
        geoid_sep_m=float(info["truth"]["geoid_sep_m"]),
        dvl=dvl,
        depth=depth,
        usbl=usbl,
    )


def scenario_of(cap: Path, info: dict[str, Any]) -> sim.Scenario:
    """The scenario a capture was simulated from, every sensor parameter with its default
    (``--perfect`` applied when it was)."""
    scn = sim.load_scenario(cap / "scenario.yaml")
    return sim.perfect(scn) if info.get("perfect") else scn


def true_noise(scn: sim.Scenario) -> dict[str, Any]:
    """The filter's noise settings from every simulated sensor's TRUE noise (not the
    priors: the filter's own initial uncertainties stay its defaults). The simulator's
    scale factor, current and heading bias are constants: their random walks are 0."""
    s = scn.sensors
    kw: dict[str, Any] = {"scale_rw_per_sqrt_s": 0.0, "current_rw_mps_per_sqrt_s": 0.0}
    if "usbl" in s:
        u = s["usbl"]
        lo, hi = u.outlier_min_m, u.outlier_max_m
        kw.update(
            usbl_sigma_floor_m=u.noise_floor_m,
            usbl_sigma_slant_frac=u.noise_fraction,
            usbl_sigma_model="hypot",
            usbl_outlier_prob=u.outlier_fraction,
            # displaced by lo..hi (uniform) in a random direction: RMS per axis
            usbl_outlier_sigma_m=max(math.sqrt((lo * lo + lo * hi + hi * hi) / 6.0), 1.0),
        )
    if "dvl" in s:
        kw.update(dvl_sigma_mps=s["dvl"].noise_mps, water_sigma_mps=s["dvl"].water_noise_mps)
    if "depth" in s:
        kw.update(depth_sigma_m=s["depth"].noise_m)
    if "ahrs" in s:
        a = s["ahrs"]
        kw.update(
            heading_sigma_deg=a.heading_noise_deg,
            heading_bias_rw_deg_per_sqrt_s=a.heading_random_walk_deg_per_sqrt_h / 60.0,
        )
    return kw


def fusion_config(info: dict[str, Any], **kw: Any) -> FusionConfig:
    """The issue-4 bench's tuning: the USBL's true noise model, the rest the defaults."""
    u = info["sensors"]["usbl"]
    return FusionConfig(
        usbl_sigma_floor_m=float(u.get("noise_floor_m", 1.0)),
        usbl_sigma_slant_frac=float(u.get("noise_fraction", 0.005)),
        **kw,
    )


def run_tracker(tr: Any, msgs: list[Any]) -> list[Solution]:
    out: list[Solution] = []
    for m in msgs:
        out.extend(tr.on_message(m))
    return [s for s in out if s.lat_deg is not None]


# --------------------------------------------------------------------------- truth


class Truth:
    def __init__(self, path: Path) -> None:
        cols: dict[str, list[float]] = {}
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                for k in ("t_unix", "lat_deg", "lon_deg", "depth_m"):
                    cols.setdefault(k, []).append(float(row[k]))
        self.t = np.array(cols["t_unix"])
        self.lat = np.radians(np.array(cols["lat_deg"]))
        self.lon = np.unwrap(np.radians(np.array(cols["lon_deg"])))
        self.depth = np.array(cols["depth_m"])

    def errors_ne(self, sols: list[Solution]) -> np.ndarray:
        """North/east error (m) of each solution against the interpolated truth."""
        t = np.array([s.t_valid for s in sols])
        keep = (t >= self.t[0]) & (t <= self.t[-1])
        t = t[keep]
        lat = np.radians(np.array([s.lat_deg for s in sols]))[keep]
        lon = np.radians(np.array([s.lon_deg for s in sols]))[keep]
        tl = np.interp(t, self.t, self.lat)
        to = np.interp(t, self.t, self.lon)
        dlon = (lon - to + np.pi) % (2 * np.pi) - np.pi
        m = g.meridian_radius(tl)
        n = g.prime_vertical_radius(tl)
        return np.stack([(lat - tl) * m, dlon * n * np.cos(tl)], axis=1)


@dataclasses.dataclass(frozen=True)
class _Position:
    t_valid: float
    lat_deg: float
    lon_deg: float


def offset_filter(
    dr: list[Solution], fixes: list[UsblFix], info: dict[str, Any], q_m2_per_s: float
) -> list[_Position]:
    """The yardstick: dead reckoning + a two-state (north, east) offset, random walk
    ``q_m2_per_s``, updated by each fix (at its t_valid, once it has arrived)."""
    u = info["sensors"]["usbl"]
    a, b = float(u.get("noise_floor_m", 1.0)), float(u.get("noise_fraction", 0.005))
    td = np.array([s.t_valid for s in dr])
    pending = sorted(fixes, key=lambda m: m.t_rx)
    x = np.zeros(2)
    P: float | None = None
    t_last = 0.0
    out: list[_Position] = []
    k = 0
    for s in dr:
        while k < len(pending) and pending[k].t_rx <= s.t_valid:
            m = pending[k]
            k += 1
            j = min(int(np.searchsorted(td, m.t_valid)), len(dr) - 1)
            ref = dr[j]
            dn, de, _ = g.geodetic_to_ned(
                math.radians(m.lat_deg), math.radians(m.lon_deg), 0.0,
                math.radians(ref.lat_deg), math.radians(ref.lon_deg), 0.0,  # type: ignore[arg-type]
            )
            z = np.array([dn, de])
            r2 = (a + b * abs(m.depth_m or 0.0)) ** 2
            if P is None:
                x, P, t_last = z, r2, m.t_valid
                continue
            P += q_m2_per_s * max(0.0, m.t_valid - t_last)
            t_last = max(t_last, m.t_valid)
            if float(np.sum((z - x) ** 2)) / (P + r2) > 13.82:
                continue
            gain = P / (P + r2)
            x = x + gain * (z - x)
            P = (1.0 - gain) * P
        if P is None or s.lat_deg is None or s.lon_deg is None:
            continue
        lat = math.radians(s.lat_deg)
        out.append(_Position(
            s.t_valid,
            s.lat_deg + math.degrees(x[0] / float(g.meridian_radius(lat))),
            s.lon_deg + math.degrees(x[1] / (float(g.prime_vertical_radius(lat)) * math.cos(lat))),
        ))
    return out


def running_mean_bound(good: np.ndarray) -> float:
    """RMS over the fixes of the running mean of the good fixes' (N, E) errors."""
    c = np.cumsum(good, axis=0) / np.arange(1, len(good) + 1)[:, None]
    return float(np.sqrt(np.mean(np.sum(c**2, axis=1))))


def stats(err_ne: np.ndarray) -> dict[str, float]:
    e = np.hypot(err_ne[:, 0], err_ne[:, 1])
    return {
        "rms": float(np.sqrt(np.mean(e**2))),
        "p95": float(np.percentile(e, 95)),
        "max": float(e.max()),
    }


def effective_n(x: np.ndarray) -> float:
    """Number of independent samples in a correlated series (integrated autocorrelation)."""
    x = x - x.mean()
    n = len(x)
    if n < 4 or not np.any(x):
        return float(n)
    f = np.fft.rfft(x, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[:n]
    ac /= ac[0]
    tau = 1.0
    for k in range(1, n):
        if ac[k] < 0.05:
            break
        tau += 2 * ac[k]
    return max(n / tau, 1.0)


def chi2_interval_mean(dof: int, n: float) -> tuple[float, float]:
    """95 % interval of the mean of n chi-square(dof) samples (Wilson-Hilferty)."""
    k = dof * n

    def q(z: float) -> float:
        return k * (1 - 2 / (9 * k) + z * math.sqrt(2 / (9 * k))) ** 3 / n

    return q(-1.959964), q(1.959964)


# --------------------------------------------------------------------------- one run


def evaluate(name: str, seed: int, work: Path) -> dict[str, Any]:
    cap = simulate(name, seed, work / f"{name}-{seed}")
    info = yaml.safe_load((cap / "sim-info.yaml").read_text())
    truth = Truth(cap / "truth.csv")
    t0 = time.perf_counter()
    msgs = decode(cap)
    t_decode = time.perf_counter() - t0
    tcfg = tracker_config(info)

    res: dict[str, Any] = {"scenario": name, "seed": seed, "messages": len(msgs)}
    # raw USBL: the simulator's own error of each fix, outliers left out
    with open(cap / "usbl-truth.csv", newline="") as f:
        fixes = list(csv.DictReader(f))
    good = np.array(
        [(float(r["error_n_m"]), float(r["error_e_m"])) for r in fixes if r["outlier"] == "False"]
    )
    res["raw"] = stats(good) if len(good) else None
    outlier_t = {round(float(r["t_valid_unix"]), 3) for r in fixes if r["outlier"] == "True"}
    big_outlier_t = {
        round(float(r["t_valid_unix"]), 3)
        for r in fixes
        if r["outlier"] == "True"
        and math.hypot(float(r["error_n_m"]), float(r["error_e_m"])) > 5 * float(r["sigma_h_m"])
    }

    t0 = time.perf_counter()
    dr = run_tracker(DeadReckoningTracker(tcfg), msgs)
    res["dr"] = stats(truth.errors_ne(dr))
    ft = FusionTracker(tcfg, fusion_config(info, record_for_smoother=True))
    filt = run_tracker(ft, msgs)
    t_filter = time.perf_counter() - t0
    e_f = truth.errors_ne(filt)
    res["filter"] = stats(e_f)
    smooth = [s for s in ft.smoothed() if s.lat_deg is not None]
    res["smoother"] = stats(truth.errors_ne(smooth))
    arr = run_tracker(FusionTracker(tcfg, fusion_config(info, time_of_validity=False)), msgs)
    res["arrival"] = stats(truth.errors_ne(arr))
    fix_msgs = [m for m in msgs if isinstance(m, UsblFix) and m.beacon_id == tcfg.usbl_beacon_id]
    best = None
    for q in (0.0, 1e-5, 1e-4, 1e-3, 1e-2, 3e-2, 1e-1):
        o = stats(truth.errors_ne(offset_filter(dr, fix_msgs, info, q)))  # type: ignore[arg-type]
        if best is None or o["rms"] < best[1]["rms"]:
            best = (q, o)
    assert best is not None
    res["offset"], res["offset_q"] = best[1], best[0]
    # the steady state: after the first 10 minutes
    t_f = np.array([s.t_valid for s in filt])
    t_f = t_f[(t_f >= truth.t[0]) & (t_f <= truth.t[-1])]
    t_s = np.array([s.t_valid for s in smooth])
    t_s = t_s[(t_s >= truth.t[0]) & (t_s <= truth.t[-1])]
    e_s = truth.errors_ne(smooth)
    late_f = e_f[t_f >= truth.t[0] + 600.0]
    late_s = e_s[t_s >= truth.t[0] + 600.0]
    good_t = np.array([float(r["t_valid_unix"]) for r in fixes if r["outlier"] == "False"])
    late_raw = good[good_t >= truth.t[0] + 600.0] if len(good) else good
    res["steady"] = {
        "filter": stats(late_f) if len(late_f) else None,
        "smoother": stats(late_s) if len(late_s) else None,
        "raw": stats(late_raw) if len(late_raw) else None,
    }
    res["bound"] = running_mean_bound(good) if len(good) else math.nan
    res["n_good"] = len(good)

    # outliers: decisions on each fix (after the filter has finished)
    recs = [r for r in ft.fix_log if r.reason != "init"]
    is_out = [round(r.t_valid, 3) in outlier_t for r in recs]
    n_big = sum(round(r.t_valid, 3) in big_outlier_t for r in recs)
    rej_big = sum(round(r.t_valid, 3) in big_outlier_t and not r.accepted for r in recs)
    n_good = sum(not o for o in is_out)
    rej_good = sum((not o) and (not r.accepted) for r, o in zip(recs, is_out, strict=True))
    res["outliers"] = {
        "big": n_big,
        "big_rejected": rej_big,
        "good": n_good,
        "good_rejected": rej_good,
        "reacquired": sum(r.reason == "reacquired" for r in recs),
    }
    # consistency
    keep = [s for s in filt if s.t_valid >= truth.t[0] and s.t_valid <= truth.t[-1]]
    sn = np.array([s.sigma_north_m for s in keep])
    se = np.array([s.sigma_east_m for s in keep])
    nees = (e_f[:, 0] / sn) ** 2 + (e_f[:, 1] / se) ** 2
    n_eff = effective_n(nees)
    res["nees"] = {"mean": float(nees.mean()), "n_eff": n_eff, "ci": chi2_interval_mean(2, n_eff)}
    nis = np.array([r.nis for r in recs if r.nis is not None and r.accepted and r.reason == ""])
    res["nis"] = {
        "mean": float(nis.mean()) if len(nis) else math.nan,
        "n": len(nis),
        "ci": chi2_interval_mean(2, len(nis)) if len(nis) else (math.nan, math.nan),
    }
    dur = msgs[-1].t_rx - msgs[0].t_rx if msgs else 0.0
    res["timing"] = {"decode_s": t_decode, "trackers_s": t_filter, "sim_duration_s": dur}
    st = ft.state
    sc = info["sensors"]
    res["estimates"] = {
        "dvl_scale_true": 1.0 / float(sc["dvl"]["scale_factor"]),
        "dvl_scale_est": st.scale if st else math.nan,
        "heading_bias_true_deg": float(sc["ahrs"]["heading_bias_deg"]),
        "heading_bias_est_deg": math.degrees(st.heading_bias_rad) if st else math.nan,
    }
    dist = float(
        np.sum(
            np.hypot(
                np.diff(truth.lat) * 6.37e6, np.diff(truth.lon) * 6.37e6 * np.cos(truth.lat[1:])
            )
        )
    )
    res["distance_km"] = dist / 1000.0
    return res


def tov_sweep(name: str, seed: int, fractions: list[float], work: Path) -> list[str]:
    """Time of validity vs arrival time as the fix noise falls: the scenario with its USBL
    ``noise_fraction`` replaced (everything else, outliers included, as it is)."""
    lines = []
    base = yaml.safe_load((ROOT / "config" / "scenarios" / f"{name}.yaml").read_text())
    for frac in fractions:
        raw = dict(base)
        raw["sensors"] = {**base["sensors"], "usbl": {**base["sensors"]["usbl"],
                                                       "noise_fraction": frac}}
        path = work / f"{name}-noise-{frac:g}.yaml"
        path.write_text(yaml.safe_dump(raw))
        scn = dataclasses.replace(sim.load_scenario(path), seed=seed)
        cap = work / f"{name}-noise-{frac:g}-{seed}"
        sim.run_scenario(scn, cap)
        info = yaml.safe_load((cap / "sim-info.yaml").read_text())
        truth = Truth(cap / "truth.csv")
        msgs = decode(cap)
        tcfg = tracker_config(info)
        rms = {}
        for tov in (True, False):
            tr = FusionTracker(tcfg, fusion_config(info, time_of_validity=tov))
            rms[tov] = stats(truth.errors_ne(run_tracker(tr, msgs)))["rms"]
        lines.append(
            f"{name:14} {seed:4d} | USBL noise {100 * frac:5.2f} % of slant range | filter "
            f"{rms[True]:7.2f} m at t_valid, {rms[False]:7.2f} m at arrival | ToV gain "
            f"{100 * (1 - rms[True] / rms[False]):5.1f} %"
        )
    return lines


def fmt(s: dict[str, float] | None) -> str:
    if s is None:
        return "      -        -        -"
    return f"{s['rms']:8.3f} {s['p95']:8.3f} {s['max']:8.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", action="append", help="scenario name (repeatable)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--keep", help="keep the simulated captures in this directory")
    ap.add_argument("--tov-sweep", default="0.005,0.002,0.0005",
                    help="USBL noise fractions for the time-of-validity sweep on the deep "
                    "dive (seed 1); empty to skip")
    args = ap.parse_args()
    names = args.scenario or SCENARIOS
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.keep) if args.keep else Path(tmp)
        results = [evaluate(n, seed, work) for n in names for seed in range(1, args.seeds + 1)]
        fracs = [float(x) for x in args.tov_sweep.split(",") if x.strip()]
        sweep = tov_sweep("deep-6000m", 1, fracs, work) if fracs and "deep-6000m" in names else []
    print("horizontal error vs truth (m): RMS, 95th percentile, max")
    print(
        f"{'scenario':14} {'seed':>4} | {'raw USBL (good)':>26} | {'dead reckoning':>26} | "
        f"{'DR + offset filter':>26} | {'filter':>26} | {'filter @arrival':>26} | "
        f"{'smoother':>26}"
    )
    for r in results:
        print(
            f"{r['scenario']:14} {r['seed']:4d} | {fmt(r['raw'])} | {fmt(r['dr'])} | "
            f"{fmt(r['offset'])} | {fmt(r['filter'])} | {fmt(r['arrival'])} | "
            f"{fmt(r['smoother'])}"
        )
    print()
    print("ratios to the raw RMS: whole dive, and after the first 10 minutes (steady state)")
    for r in results:
        raw = r["raw"]["rms"] if r["raw"] else math.nan
        st = r["steady"]
        sraw = st["raw"]["rms"] if st["raw"] else math.nan

        def ratio(x: dict[str, float] | None, ref: float) -> str:
            return f"{x['rms'] / ref:6.3f}" if x else "     -"

        print(
            f"{r['scenario']:14} {r['seed']:4d} | whole: filter {ratio(r['filter'], raw)}"
            f"  smoother {ratio(r['smoother'], raw)}  DR+offset {ratio(r['offset'], raw)}"
            f" (q {r['offset_q']:g} m²/s)  bounds: causal {r['bound'] / raw:6.3f}"
            f" non-causal {1 / math.sqrt(max(r['n_good'], 1)):6.3f}"
            f" | after 10 min: filter {ratio(st['filter'], sraw)}"
            f"  smoother {ratio(st['smoother'], sraw)}"
        )
    print()
    print("ratios (RMS), outliers and consistency")
    for r in results:
        raw = r["raw"]["rms"] if r["raw"] else math.nan
        f, s, a = r["filter"]["rms"], r["smoother"]["rms"], r["arrival"]["rms"]
        o = r["outliers"]
        n, i = r["nees"], r["nis"]
        print(
            f"{r['scenario']:14} {r['seed']:4d} | filter/raw {f / raw:6.3f}  smoother/raw {s / raw:6.3f}"
            f"  ToV gain {100 * (1 - f / a):5.1f} %"
            f" | outliers>5σ rejected {o['big_rejected']}/{o['big']}"
            f"  good rejected {o['good_rejected']}/{o['good']}  reacq {o['reacquired']}"
            f" | NEES {n['mean']:5.2f} in [{n['ci'][0]:.2f}, {n['ci'][1]:.2f}] (n_eff {n['n_eff']:.0f})"
            f"  NIS {i['mean']:5.2f} in [{i['ci'][0]:.2f}, {i['ci'][1]:.2f}] (n {i['n']})"
        )
    if sweep:
        print()
        print("time of validity vs arrival time as the USBL noise falls (deep dive, seed 1)")
        for line in sweep:
            print(line)
    print()
    print("estimated sensor errors, distance and time")
    for r in results:
        e, t = r["estimates"], r["timing"]
        print(
            f"{r['scenario']:14} {r['seed']:4d} | DVL scale true {e['dvl_scale_true']:.5f} est"
            f" {e['dvl_scale_est']:.5f} | heading bias true {e['heading_bias_true_deg']:.3f}° est"
            f" {e['heading_bias_est_deg']:.3f}° | {r['distance_km']:.1f} km,"
            f" {t['sim_duration_s'] / 60:.0f} min simulated; decode {t['decode_s']:.1f} s,"
            f" trackers {t['trackers_s']:.1f} s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
