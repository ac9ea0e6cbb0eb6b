"""Latency of ``navd run`` as the vehicle uses it: pty write -> UDP datagram, beside gpsd.

The daemon (fusion tracker, capture on, watchdog on) reads five ptys; this bench writes
the dive into them at the nominal rates (IMU 100 Hz, DVL 5 Hz, depth 10 Hz, GPS 1 Hz,
USBL 0.25 Hz) and then at 10x, and a separate process stamps every datagram on arrival
(``bench/_rig.py``). Printed, per rate:

- **DVL ensemble -> solution**: every ensemble gives one solution, sent as one JSON and
  one NMEA datagram (``outputs.max_rate_hz`` is 1000, above the DVL rate, so none is held
  back). Matched on the solution's ``t_valid``, which is the daemon's stamp of the
  ensemble (``clock: rx``); that also splits the latency into pty -> daemon stamp
  (kernel + event-loop wake-up) and stamp -> datagram (decode, queue, filter, format,
  send, receive).
- **USBL fix -> first solution reflecting it**: the fusion filter emits nothing on a fix
  (the fix rolls the filter back to its ``t_valid``, 1 s earlier, and re-propagates); it
  shows in the next solution, whose horizontal sigma drops. To time the processing and
  not the wait for the next ensemble, each fix is written immediately before a DVL
  ensemble; the figure is fix write -> the first datagram after it whose sigma is below
  its predecessor's, and ``paired`` counts the fixes reflected by the solution of that
  very ensemble. A fix arriving at a random phase is reflected one DVL ensemble later
  at most: add up to 1/f_DVL (200 ms nominal) to this figure.
- **gpsd**: gpsd 3.22 (``-b -n -N``) reads its own pty; a GGA whose latitude encodes its
  index is written to it at the DVL rate, half a DVL period after each ensemble; the
  figure is write -> the TPV with that latitude on gpsd's JSON watch (127.0.0.1). The
  ratio is navd's DVL -> JSON figure over it (both: one sentence/frame in, one position
  out, same machine, same run).

    .venv/bin/python bench/latency.py                      # 120 s at 1x, 40 s at 10x
    .venv/bin/python bench/latency.py --seconds-1x 400 --repeat 3
    .venv/bin/python bench/latency.py --scales 10 --seconds-10x 40 --json out.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _rig

GOAL_P99_MS = {1.0: 1.0, 10.0: 5.0}
#: issue 23, at 1x: the daemon's own stamp -> datagram p50 (ms), and DVL -> JSON p50 over
#: gpsd's GGA -> TPV p50 in the same run
GOAL_STAMP_P50_MS = 0.25
GOAL_GPSD_RATIO_P50 = 2.0


def issue23_goals(stamp_p50: float, ratio_p50: float | None) -> str:
    """Issue 23's two p50 goals at 1x, as one line."""
    ok = "MET" if stamp_p50 <= GOAL_STAMP_P50_MS else "MISSED"
    line = f"goal (issue 23) stamp -> datagram p50 <= {GOAL_STAMP_P50_MS:g} ms: {ok} ({stamp_p50:.3f} ms)"
    if ratio_p50 is not None:
        ok = "MET" if ratio_p50 <= GOAL_GPSD_RATIO_P50 else "MISSED"
        line += f"; DVL -> JSON p50 <= {GOAL_GPSD_RATIO_P50:g}x gpsd: {ok} ({ratio_p50:.2f}x)"
    return line


def measure(
    scale: float, seconds: float, gpsd: bool = True, stagger: bool = False
) -> dict[str, Any]:
    """One run at ``scale`` x nominal: every latency figure of the module docstring."""
    res = _rig.run(
        seconds, scale, gpsd=gpsd, log=lambda m: print("  " + m, flush=True), stagger=stagger
    )
    return analyse(res)


def analyse(res: _rig.RunResult) -> dict[str, Any]:
    sols = _rig.solutions(res)
    out: dict[str, Any] = {
        "scale": res.scale,
        "seconds": res.seconds,
        "dvl": _rig.dvl_latency(res, sols),
        "nmea": _rig.nmea_latency(res, sols),
        "usbl": _rig.usbl_latency(res, sols),
        "write_stalls": res.write_stalls,
        "loadavg": f"{res.loadavg_start} -> {res.loadavg_end}",
        "exit_code": res.exit_code,
    }
    if res.gpsd_writes:
        out["gpsd"] = _rig.gpsd_latency(res)
        g, n = out["gpsd"]["gpsd"], out["dvl"]["json"]
        out["ratio"] = {p: n[p] / g[p] if g[p] else float("nan") for p in ("p50", "p99", "p99.9")}
    return out


def report(r: dict[str, Any]) -> None:
    s = r["scale"]
    d, u = r["dvl"], r["usbl"]
    print(f"--- {s:g}x nominal, {r['seconds']:.0f} s measured, load {r['loadavg']}")
    print(_rig.fmt_row("DVL ensemble -> JSON solution", d["json"]))
    print(_rig.fmt_row("DVL ensemble -> NMEA datagram", r["nmea"]["nmea"]))
    print(_rig.fmt_row("  ensembles not written after a fix", d["json_no_fix_before"]))
    print(_rig.fmt_row("  of which pty -> daemon stamp", d["pty_to_stamp"]))
    print(_rig.fmt_row("  of which stamp -> datagram", d["stamp_to_datagram"]))
    print(_rig.fmt_row("USBL fix -> reflecting solution", u["usbl"]))
    print(
        f"{'':34} fixes reflected by the paired ensemble: {u['paired']}/{u['usbl']['n']},"
        f" unreflected {u['unreflected']}, sigma drops without a fix {u['spurious_drops']}"
    )
    if "gpsd" in r:
        print(_rig.fmt_row("gpsd: GGA -> TPV", r["gpsd"]["gpsd"]))
        ra = r["ratio"]
        print(
            f"{'navd/gpsd (DVL->JSON vs GGA->TPV)':34} p50 {ra['p50']:.2f}  p99 {ra['p99']:.2f}"
            f"  p99.9 {ra['p99.9']:.2f}"
        )
    print(
        f"{'':34} DVL ensembles {d['expected']}: {d['coalesced']} coalesced (read in one "
        f"chunk with the next, reflected by its datagram), {d['missing']} never reflected;"
        f" NMEA unpaired {r['nmea']['unpaired']}, pty write stalls {r['write_stalls']}"
        + (
            f", gpsd TPV missing {r['gpsd']['missing']}/{r['gpsd']['expected']}"
            if "gpsd" in r
            else ""
        )
    )
    goal = GOAL_P99_MS.get(s)
    if goal is not None:
        p99 = d["json"]["p99"]
        ok = "MET" if p99 <= goal else "MISSED"
        line = f"goal navd p99 <= {goal:g} ms: {ok} ({p99:.3f} ms)"
        if "gpsd" in r:
            slower = r["ratio"]["p99"] > 1.0 or r["ratio"]["p50"] > 1.0
            line += f"; navd no slower than gpsd: {'MISSED' if slower else 'MET'}"
        print(line)
    if s < 5:
        print(issue23_goals(d["stamp_to_datagram"]["p50"],
                            r["ratio"]["p50"] if "ratio" in r else None))


def medians(runs: list[dict[str, Any]]) -> None:
    print(f"=== medians over {len(runs)} runs at {runs[0]['scale']:g}x")
    rows = [
        ("DVL ensemble -> JSON solution", lambda r: r["dvl"]["json"]),
        ("DVL ensemble -> NMEA datagram", lambda r: r["nmea"]["nmea"]),
        ("  ensembles not written after a fix", lambda r: r["dvl"].get("json_no_fix_before")),
        ("  of which pty -> daemon stamp", lambda r: r["dvl"]["pty_to_stamp"]),
        ("  of which stamp -> datagram", lambda r: r["dvl"]["stamp_to_datagram"]),
        ("USBL fix -> reflecting solution", lambda r: r["usbl"]["usbl"]),
        ("gpsd: GGA -> TPV", lambda r: r["gpsd"]["gpsd"] if "gpsd" in r else None),
    ]
    for name, get in rows:
        vals = [get(r) for r in runs if get(r) is not None]
        if not vals:
            continue
        med = {
            k: statistics.median(v[k] for v in vals) for k in ("n", "p50", "p99", "p99.9", "max")
        }
        print(_rig.fmt_row(name, med))
    if all("ratio" in r for r in runs):
        print(
            f"{'navd/gpsd':34} "
            + "  ".join(
                f"{p} {statistics.median(r['ratio'][p] for r in runs):.2f}"
                for p in ("p50", "p99", "p99.9")
            )
        )
    if runs[0]["scale"] < 5:
        stamp = statistics.median(r["dvl"]["stamp_to_datagram"]["p50"] for r in runs)
        ratio = (statistics.median(r["ratio"]["p50"] for r in runs)
                 if all("ratio" in r for r in runs) else None)
        print(issue23_goals(stamp, ratio) + f" (medians of {len(runs)} runs)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 10.0])
    ap.add_argument("--seconds-1x", type=float, default=120.0)
    ap.add_argument("--seconds-10x", type=float, default=40.0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--no-gpsd", action="store_true")
    ap.add_argument(
        "--stagger",
        action="store_true",
        help="depth, DVL, GPS written between IMU frames (default: at the same instants)",
    )
    ap.add_argument("--json", type=Path, help="also write every figure to this file")
    a = ap.parse_args(argv)
    m = _rig.machine()
    print(f"machine: {m['nproc']} x {m['cpu']}, Python {m['python']}, {m['date']}")
    gpsd = not a.no_gpsd and _rig.gpsd_exe() is not None
    if not gpsd and not a.no_gpsd:
        print("gpsd not found: navd only")
    results: dict[str, list[dict[str, Any]]] = {}
    for rep in range(a.repeat):
        for scale in a.scales:
            seconds = a.seconds_1x if scale < 5 else a.seconds_10x
            tag = " staggered" if a.stagger else ""
            print(f"run {rep + 1}/{a.repeat} at {scale:g}x{tag}", flush=True)
            r = measure(scale, seconds, gpsd, a.stagger)
            report(r)
            results.setdefault(f"{scale:g}x", []).append(r)
    if a.repeat > 1:
        for runs in results.values():
            medians(runs)
    if a.json:
        a.json.write_text(json.dumps({"machine": m, "runs": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
