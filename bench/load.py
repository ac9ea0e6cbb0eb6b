"""CPU, memory and message accounting of ``navd run`` under the vehicle's load.

The same rig as ``bench/latency.py`` (``bench/_rig.py``: the daemon on five ptys, fusion
tracker, capture on with fsync every second, watchdog on), without gpsd. Two runs:

- **1x** (IMU 100 Hz, DVL 5 Hz, depth 10 Hz, GPS 1 Hz, USBL 0.25 Hz): the daemon's CPU
  over the measurement window, from ``/proc/<pid>/stat`` ``utime + stime`` (every thread;
  10 ms ticks) over wall time, in % of one core; RSS (``VmRSS``, sampled every second,
  and at the end) and its high-water mark ``VmHWM`` from ``/proc/<pid>/status``.
  Goals: <= 2 % of one core, RSS <= 60 MB.
- **10x** (IMU 1 kHz, DVL 50 Hz, depth 100 Hz, GPS 10 Hz, USBL 2.5 Hz): the same, plus
  the accounting from the daemon's last JSON status datagram (sent after the feed has
  drained): per port, frames written by the bench vs frames and messages decoded; the
  messages decoded over every port vs the messages the tracker consumed
  (``messages_tracked``) plus what is still queued (``queue_depth``); the queue overflow
  counters. Goal: no overflow, nothing lost between port and tracker. And the DVL / USBL
  latency of the run (as in latency.py).

    .venv/bin/python bench/load.py                  # 60 s at 1x, 60 s at 10x
    .venv/bin/python bench/load.py --seconds 20     # shorter
    .venv/bin/python bench/load.py --repeat 3 --json out.json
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
import latency

GOAL_CPU_PCT = 2.0
#: issue 23: <= 1.5 % of a core at 1x with every port read on arrival (no ``--poll``)
GOAL_CPU_PCT_ARRIVAL = 1.5
GOAL_RSS_MB = 60.0


def accounting(res: _rig.RunResult) -> dict[str, Any]:
    """Frames written vs decoded vs tracked, from the last status datagram."""
    st = _rig.status_docs(res)
    if not st:
        return {"ok": False, "error": "no status datagram"}
    doc = st[-1][1]
    sensors, counters = doc["sensors"], doc["counters"]
    ports = {}
    for name, written in res.frames_written.items():
        s = sensors.get(name, {})
        errors = sum(s.get("errors", {}).values())
        ports[name] = {
            "written": written,
            "frames": s.get("frames"),
            "messages": s.get("messages"),
            "errors": errors,
            "overflow": s.get("queue_overflow"),
        }
    decoded = sum(s.get("messages", 0) for s in sensors.values())
    tracked = counters["messages_tracked"]
    depth = counters["queue_depth"]
    overflow = sum(counters["queue_overflow"].values())
    ok = (
        all(p["written"] == p["frames"] and p["errors"] == 0 for p in ports.values())
        and decoded == tracked + depth
        and overflow == 0
        and res.write_stalls == 0
    )
    return {
        "ports": ports,
        "decoded": decoded,
        "tracked": tracked,
        "queue_depth": depth,
        "overflow": overflow,
        "solutions": counters.get("solutions"),
        "capture": counters.get("capture", {}).get("state"),
        "ok": ok,
    }


def measure(
    scale: float, seconds: float, poll: tuple[str, ...] = (), poll_interval_s: float = 0.1
) -> dict[str, Any]:
    res = _rig.run(
        seconds,
        scale,
        log=lambda m: print("  " + m, flush=True),
        poll=poll,
        poll_interval_s=poll_interval_s,
    )
    return {**analyse(res), "poll": list(poll)}


def analyse(res: _rig.RunResult) -> dict[str, Any]:
    cpu_pct = 100.0 * res.cpu_s / res.window_s if res.window_s > 0 else float("nan")
    rss = [r for r in res.rss_kb if r]
    return {
        "scale": res.scale,
        "seconds": res.window_s,
        "cpu_pct": cpu_pct,
        "cpu_s": res.cpu_s,
        "rss_mb_max_sampled": max(rss) / 1024 if rss else float("nan"),
        "rss_mb_end": res.mem_end.get("VmRSS", 0) / 1024,
        "hwm_mb": res.mem_end.get("VmHWM", 0) / 1024,
        "accounting": accounting(res),
        "latency": latency.analyse(res),
        "loadavg": f"{res.loadavg_start} -> {res.loadavg_end}",
        "exit_code": res.exit_code,
    }


def report(r: dict[str, Any]) -> None:
    a = r["accounting"]
    print(f"--- {r['scale']:g}x nominal, {r['seconds']:.1f} s measured, load {r['loadavg']}")
    print(
        f"CPU  {r['cpu_pct']:.2f} % of one core ({r['cpu_s']:.2f} s)   RSS end "
        f"{r['rss_mb_end']:.1f} MB, max sampled {r['rss_mb_max_sampled']:.1f} MB, "
        f"VmHWM {r['hwm_mb']:.1f} MB   exit {r['exit_code']}"
    )
    if "ports" in a:
        for name, p in a["ports"].items():
            print(
                f"  {name:<6} written {p['written']:>7}  decoded frames {p['frames']:>7}  "
                f"messages {p['messages']:>7}  errors {p['errors']}  overflow {p['overflow']}"
            )
        print(
            f"  messages decoded {a['decoded']} = tracked {a['tracked']} + queued "
            f"{a['queue_depth']}: {'yes' if a['decoded'] == a['tracked'] + a['queue_depth'] else 'NO'}"
            f"; queue overflow {a['overflow']}; capture {a['capture']}; "
            f"nothing lost: {'yes' if a['ok'] else 'NO'}"
        )
    lat = r["latency"]
    print(_rig.fmt_row("  DVL ensemble -> JSON solution", lat["dvl"]["json"]))
    print(_rig.fmt_row("  USBL fix -> reflecting solution", lat["usbl"]["usbl"]))
    if r["scale"] < 5:
        cpu_ok = r["cpu_pct"] <= GOAL_CPU_PCT
        rss_ok = r["hwm_mb"] <= GOAL_RSS_MB
        print(
            f"goal CPU <= {GOAL_CPU_PCT:g} %: {'MET' if cpu_ok else 'MISSED'}; "
            f"RSS (VmHWM) <= {GOAL_RSS_MB:g} MB: {'MET' if rss_ok else 'MISSED'}"
        )
        if not r.get("poll"):
            ok = r["cpu_pct"] <= GOAL_CPU_PCT_ARRIVAL
            print(f"goal (issue 23) CPU <= {GOAL_CPU_PCT_ARRIVAL:g} % with every port read on "
                  f"arrival: {'MET' if ok else 'MISSED'} ({r['cpu_pct']:.2f} %)")
    else:
        print(
            f"goal no overflow, nothing lost: {'MET' if a.get('ok') else 'MISSED'}; "
            f"p99 <= 5 ms: {'MET' if lat['dvl']['json']['p99'] <= 5.0 else 'MISSED'}"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="measured seconds per run")
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 10.0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", type=Path)
    ap.add_argument(
        "--poll",
        default="",
        help="comma-separated ports read on the daemon's shared tick (poll: true), e.g. "
        "imu,depth,gps",
    )
    ap.add_argument("--poll-interval", type=float, default=0.1, help="daemon.poll_interval_s")
    ap.add_argument(
        "--ab",
        action="store_true",
        help="alternate runs without and with --poll, side by side in one run",
    )
    a = ap.parse_args(argv)
    poll = tuple(p for p in a.poll.split(",") if p)
    variants: list[tuple[str, ...]] = [(), poll] if a.ab else [poll]
    m = _rig.machine()
    print(f"machine: {m['nproc']} x {m['cpu']}, Python {m['python']}, {m['date']}")
    results: dict[str, list[dict[str, Any]]] = {}
    for rep in range(a.repeat):
        for scale in a.scales:
            for pv in variants:
                tag = f" polled {','.join(pv)} every {a.poll_interval:g} s" if pv else ""
                print(f"run {rep + 1}/{a.repeat} at {scale:g}x{tag}", flush=True)
                r = measure(scale, a.seconds, pv, a.poll_interval)
                report(r)
                results.setdefault(f"{scale:g}x{tag}", []).append(r)
    if a.repeat > 1:
        for key, runs in results.items():
            med = {
                k: statistics.median(r[k] for r in runs)
                for k in ("cpu_pct", "rss_mb_end", "hwm_mb")
            }
            p99 = statistics.median(r["latency"]["dvl"]["json"]["p99"] for r in runs)
            lost = sum(not r["accounting"].get("ok") for r in runs)
            print(
                f"=== medians over {len(runs)} runs at {key}: CPU {med['cpu_pct']:.2f} %, RSS end "
                f"{med['rss_mb_end']:.1f} MB, VmHWM {med['hwm_mb']:.1f} MB, DVL p99 "
                f"{p99:.3f} ms; runs with a loss/overflow: {lost}"
            )
            if runs[0]["scale"] < 5 and not runs[0].get("poll"):
                ok = med["cpu_pct"] <= GOAL_CPU_PCT_ARRIVAL
                print(f"goal (issue 23) CPU <= {GOAL_CPU_PCT_ARRIVAL:g} % with every port read "
                      f"on arrival: {'MET' if ok else 'MISSED'} (median {med['cpu_pct']:.2f} %)")
    if a.json:
        a.json.write_text(json.dumps({"machine": m, "runs": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
