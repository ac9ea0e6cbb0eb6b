"""Fault injection against ``navd run`` (issue 7): the long versions, one result line each.

    .venv/bin/python bench/faults.py            # 100 unplugs, 120 s DVL silence, 20 kills
    .venv/bin/python bench/faults.py --quick    # the sizes of tests/e2e/test_faults.py
    .venv/bin/python bench/faults.py unplug kill9 --unplugs 300

Each scenario runs the real daemon (a subprocess) on real pseudo-terminals, with the
helpers of ``tests/e2e/rig.py``, and returns a dict of observations.
``tests/e2e/test_faults.py`` calls the same functions with short sizes and asserts on
them; this script prints them. What each scenario checks, and why that is the truth, is in
docs/faults.md.

Scenarios: ``unplug`` (pty closed and recreated at the same symlink, N times: resume time,
fd / task / thread counts), ``silence`` (a DVL silent for S s, the DVL alone, the USBL
alone, all silent: mode, sigma, health), ``clock`` (wall clock stepped +1 h / -1 h under
libfaketime: stamps and solution unchanged), ``kill9`` (SIGKILL at random moments: the
capture is a byte-exact prefix of what was written), ``diskfull`` (a 256 KiB tmpfs under
the capture directory fills up: navigation goes on, the failure is reported).
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import hashlib
import itertools
import json
import math
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from navd.capture import CaptureReader, read_manifest, recording_bytes  # noqa: E402
from navd.outputs.json import status_reports  # noqa: E402
from tests.e2e import rig as e2e  # noqa: E402

Rig = e2e.Rig
make_rig = e2e.make_rig

#: flush interval of the e2e configuration (tests/e2e/rig.write_config)
FLUSH_S = 0.05


class _Done(Exception):
    """Raised from an ``on_tick`` callback to end ``Rig.feed`` early."""


# --------------------------------------------------------------------------- plumbing


def stop_quietly(rig: Any) -> None:
    if rig.proc is not None and rig.proc.poll() is None:
        rig.proc.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            rig.proc.wait(timeout=5)


def log_events(text: str) -> list[dict[str, Any]]:
    """The daemon's JSON log lines (``<N>{...}``, journald priority prefix)."""
    out = []
    for line in text.splitlines():
        if line.startswith("<") and ">" in line[:4]:
            with contextlib.suppress(ValueError):
                out.append(json.loads(line[line.index(">") + 1 :]))
    return out


def docs(rig: Any, kind: str | None = None) -> list[tuple[float, dict[str, Any]]]:
    """``(t_arrival monotonic, document)`` of every JSON datagram received so far; for
    ``kind="status"`` the whole status reports (their parts put together)."""
    out = [(t, json.loads(d)) for t, d in rig.json.got]
    if kind == "status":
        return status_reports(out)
    return [(t, d) for t, d in out if kind is None or d["type"] == kind]


def fd_count(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


def thread_count(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/task"))


def latest_status(rig: Any, timeout_s: float = 2.0) -> dict[str, Any]:
    """A status datagram sent after this call (keeps the ports fed meanwhile)."""
    n = len(rig.json.got)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        rig.feed(0.1)
        for _t, d in status_reports(docs_since(rig, n)):
            return d
    raise AssertionError(f"no status datagram in {timeout_s} s;\n{rig.log_text()}")


def docs_since(rig: Any, n: int) -> list[tuple[float, dict[str, Any]]]:
    return [(t, json.loads(d)) for t, d in rig.json.got[n:]]


def capture_stamps(capture_dir: Path) -> dict[str, list[int]]:
    """``t_rx_ns`` of every chunk, per port, over all segments."""
    out: dict[str, list[int]] = {}
    for seg in sorted(p for p in capture_dir.iterdir() if p.is_dir()):
        m = read_manifest(seg)
        for name, info in m.ports.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = CaptureReader(seg / info.file)
                out.setdefault(name, []).extend(c.t_rx_ns for c in r)
                r.close()
    return out


def watchdog_gap_max(rig: Any, t0: float, t1: float) -> float | None:
    """Longest interval between two WATCHDOG=1 received in [t0, t1] (monotonic; the test
    polls the socket every 5 ms while feeding), None if fewer than two."""
    pings = [t for t, m in rig.notify.got if m == "WATCHDOG=1" and t0 <= t <= t1]
    return max((b - a for a, b in itertools.pairwise(pings)), default=None)


def sigma_h(d: dict[str, Any]) -> float | None:
    sn, se = d.get("sigma_north_m"), d.get("sigma_east_m")
    return None if sn is None or se is None else math.hypot(sn, se)


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


# --------------------------------------------------------------------------- 1. unplug


def unplug(
    rig: Any,
    n: int,
    port: str = "dvl",
    down_s: float = 0.3,
    up_s: float = 0.4,
    give_up_s: float = 5.0,
    remove_link: bool = False,
) -> dict[str, Any]:
    """Close ``port``'s pty and recreate it at the same symlink, ``n`` times in a row.

    Resume time: from the recreation of the pty to the arrival (at the test's UDP socket)
    of the first ``fused`` solution whose newest ``port`` message was read after it
    (``t_valid - sensors[port].age_s`` >= the recreation, on the daemon's time base). fds: ``/proc/<pid>/fd`` entries, tasks: the status
    datagram's ``counters.tasks``, threads: ``/proc/<pid>/task``; before the first unplug
    and after the last (all ports open both times). ``remove_link``: the symlink vanishes
    while unplugged (as /dev/serial/by-id/... does), instead of dangling."""
    rig.start()
    rig.wait_notify("READY=1", timeout_s=10)
    rig.feed(2.5)
    assert rig.proc is not None
    pid = rig.proc.pid
    before = latest_status(rig)["counters"]
    fds0, thr0 = fd_count(pid), thread_count(pid)
    p = rig.ports[port]
    st: dict[str, Any] = {"phase": "up", "t": time.monotonic(), "i": 0, "idx": 0}
    resumes: list[float | None] = []

    def tick(_now: float) -> None:
        m = time.monotonic()
        if st["phase"] == "up" and m - st["t"] >= up_s:
            if st["i"] >= n:
                raise _Done
            p.unplug()
            if remove_link:
                p.link.unlink(missing_ok=True)
            st.update(phase="down", t=m)
        elif st["phase"] == "down" and m - st["t"] >= down_s:
            p.reopen()
            # on the daemon's time base (rig.now), the one of t_valid
            st.update(phase="wait", t=time.monotonic(), wall=rig.now(), idx=len(rig.json.got))
        elif st["phase"] == "wait":
            for t, d in docs_since(rig, st["idx"]):
                age = (d.get("sensors", {}).get(port) or {}).get("age_s")
                if (
                    d["type"] == "solution"
                    and d["mode"] == "fused"
                    and age is not None
                    and d["t_valid_unix"] - age >= st["wall"]  # the port's newest message
                ):
                    resumes.append(t - st["t"])
                    st.update(phase="up", t=m, i=st["i"] + 1)
                    return
            st["idx"] = len(rig.json.got)
            if m - st["t"] > give_up_s:
                resumes.append(None)
                st.update(phase="up", t=m, i=st["i"] + 1)

    with contextlib.suppress(_Done):
        rig.feed(n * (down_s + up_s + give_up_s) + 10, on_tick=tick)
    rig.feed(1.0)
    after = latest_status(rig)["counters"]
    fds1, thr1 = fd_count(pid), thread_count(pid)
    rig.check_alive()
    code = rig.stop()
    events = log_events(rig.log_text())
    ok = [r for r in resumes if r is not None]
    return {
        "n": n,
        "resumed": len(ok),
        "not_resumed": len(resumes) - len(ok),
        "resume_p50_s": statistics.median(ok) if ok else None,
        "resume_p95_s": pct(ok, 0.95) if ok else None,
        "resume_max_s": max(ok) if ok else None,
        "fds": (fds0, fds1),
        "tasks": (before.get("tasks"), after.get("tasks")),
        "threads": (thr0, thr1),
        "threads_counter": (before.get("threads"), after.get("threads")),
        "opens": after["ports"][port]["opens"],
        "losses": after["ports"][port]["losses"],
        "port_lost_logged": sum(
            1 for e in events if e["event"] == "port_lost" and e.get("port") == port
        ),
        "failed": [e for e in events if e["event"] == "daemon_failed"],
        "exit": code,
    }


# --------------------------------------------------------------------------- 2. silence


def silence(rig: Any, phases: list[tuple[str, float, frozenset[str]]]) -> dict[str, Any]:
    """Run the daemon through ``phases`` = ``[(label, seconds, silent ports)]`` and collect
    the solution and status datagrams, the STATUS lines and the phase boundaries (wall
    time, the time base of ``t_valid``)."""
    rig.start()
    rig.wait_notify("READY=1", timeout_s=10)
    rig.now()
    assert rig.clock_offset_ns is not None, "the daemon did not log its clock offset"
    bounds: list[tuple[str, float, float, frozenset[str]]] = []
    for label, secs, skip in phases:
        w0 = rig.now()  # the daemon's time base, the one of t_valid
        rig.feed(secs, skip=skip)
        bounds.append((label, w0, rig.now(), skip))
    rig.check_alive()
    code = rig.stop()
    rig.notify.poll()
    return {
        "bounds": bounds,
        "solutions": [d for _t, d in docs(rig, "solution")],
        "status": [d for _t, d in docs(rig, "status")],
        "notify": [m for _t, m in rig.notify.got if m.startswith("STATUS=")],
        "events": log_events(rig.log_text()),
        "wall_clock_stepped": wall_steps(rig),
        "exit": code,
    }


def wall_steps(rig: Any) -> list[Any]:
    """Skews the daemon logged as ``wall_clock_stepped`` (this VM's clock corrected under
    it), to print beside a failed timing assertion."""
    return [e.get("skew_s") for e in log_events(rig.log_text()) if e["event"] == "wall_clock_stepped"]


def in_phase(
    res: dict[str, Any],
    label: str,
    kind: str = "solutions",
    skip_s: float = 0.0,
    tail_s: float = 0.0,
) -> list[dict[str, Any]]:
    """Documents of ``kind`` whose t_valid lies in phase ``label`` (its first ``skip_s``
    and last ``tail_s`` seconds left out)."""
    for lab, w0, w1, _skip in res["bounds"]:
        if lab == label:
            return [d for d in res[kind] if w0 + skip_s <= d["t_valid_unix"] < w1 - tail_s]
    raise KeyError(label)


def silence_summary(res: dict[str, Any]) -> dict[str, Any]:
    """Per phase: modes seen, sigma_h range and monotony, health states in the last status."""
    out: dict[str, Any] = {}
    for lab, _w0, _w1, _skip in res["bounds"]:
        sols = in_phase(res, lab)
        sig = [s for s in (sigma_h(d) for d in sols) if s is not None]
        sts = in_phase(res, lab, "status")
        moved = None
        pos = [d for d in sols if d["lat_deg"] is not None]
        if len(pos) >= 2:
            a, b = pos[0], pos[-1]
            k = 111_320.0
            moved = math.hypot(
                (b["lat_deg"] - a["lat_deg"]) * k,
                (b["lon_deg"] - a["lon_deg"]) * k * math.cos(math.radians(a["lat_deg"])),
            )
        out[lab] = {
            "solutions": len(sols),
            "moved_m": None if moved is None else round(moved, 2),
            "modes": sorted({d["mode"] for d in sols}),
            "sigma_h_first": round(sig[0], 3) if sig else None,
            "sigma_h_last": round(sig[-1], 3) if sig else None,
            "sigma_h_max": round(max(sig), 3) if sig else None,
            "status_mode_last": sts[-1]["mode"] if sts else None,
            "health_last": {k: v["state"] for k, v in sts[-1]["sensors"].items()} if sts else None,
        }
    return out


# --------------------------------------------------------------------------- 3. clock


def faketime_lib() -> str | None:
    """libfaketime's multi-threaded preload library, if installed (Debian ``faketime``)."""
    for pat in (
        "/usr/lib/*/faketime/libfaketimeMT.so.1",
        "/usr/lib/*/faketime/libfaketime.so.1",
        "/usr/local/lib/faketime/libfaketimeMT.so.1",
    ):
        hits = glob.glob(pat)
        if hits:
            return hits[0]
    return None


def faketime_env(lib: str, stamp_file: Path) -> dict[str, str]:
    """Step CLOCK_REALTIME at run time by rewriting ``stamp_file`` ("+3600", "-3600");
    CLOCK_MONOTONIC untouched. Caveat (libfaketime 0.9.10, wolfcw/libfaketime#426): with
    DONT_FAKE_MONOTONIC, ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` fails with
    EINVAL, so ``time.sleep`` raises under Python >= 3.11; the daemon never calls it
    (asyncio sleeps in epoll), :func:`faketime_probe` checks what it relies on."""
    return {
        "LD_PRELOAD": lib,
        "FAKETIME_TIMESTAMP_FILE": str(stamp_file),
        "FAKETIME_NO_CACHE": "1",
        "FAKETIME_DONT_FAKE_MONOTONIC": "1",
    }


_PROBE = """
import asyncio, sys, time
async def main():
    await asyncio.to_thread(lambda: None)
    for _ in range(int(sys.argv[1])):
        print(time.time(), time.monotonic(), flush=True)
        await asyncio.sleep(0.1)
asyncio.run(main())
"""


def faketime_probe(lib: str, tmp: Path) -> dict[str, float]:
    """Does the step reach ``time.time()`` in a child, and leave ``time.monotonic()`` and
    asyncio's sleeps alone? Returns the child's (wall - real) offsets and monotonic drift."""
    stamp = tmp / "probe.faketime"
    stamp.write_text("+0\n")
    env = {**os.environ, **faketime_env(lib, stamp)}
    proc = subprocess.Popen(
        [e2e.PYTHON, "-c", _PROBE, "20"], env=env, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    rows = []
    for i, line in enumerate(proc.stdout):
        w, m = map(float, line.split())
        rows.append((w - time.time(), m - time.monotonic()))
        if i == 5:
            stamp.write_text("+3600\n")
        if i == 12:
            stamp.write_text("-3600\n")
    proc.wait(timeout=10)
    return {
        "offset_start_s": rows[0][0],
        "offset_mid_s": rows[10][0],
        "offset_end_s": rows[-1][0],
        "mono_drift_max_s": max(abs(r[1]) for r in rows),
        "rc": proc.returncode,
        "lines": len(rows),
    }


def clock_step(
    rig: Any, lib: str, steps: tuple[str, ...] = ("+3600", "-3600"), phase_s: float = 3.0
) -> dict[str, Any]:
    """Run the daemon under libfaketime; step its wall clock to each offset of ``steps``
    in turn, ``phase_s`` apart, while feeding the dive. Returns solution timing relative to
    the (unstepped) wall clock of this process, the time-base jumps, the log timestamps'
    offsets (proof that the step reached the daemon) and the capture stamps."""
    stamp = rig.tmp / "navd.faketime"
    stamp.write_text("+0\n")
    rig.start(extra_env=faketime_env(lib, stamp))
    rig.wait_notify("READY=1", timeout_s=10)
    mono_to_wall = time.time() - time.monotonic()
    t_feed0 = time.monotonic()
    rig.feed(phase_s)
    step_walls = []
    for s in steps:
        stamp.write_text(s + "\n")
        step_walls.append(time.time())
        rig.feed(phase_s)
    wd_gap = watchdog_gap_max(rig, t_feed0, time.monotonic())
    rig.check_alive()
    code = rig.stop()
    sols = docs(rig, "solution")
    status = docs(rig, "status")
    # latency of each solution: arrival (real wall) - t_valid (the daemon's stamp)
    lat = [t + mono_to_wall - d["t_valid_unix"] for t, d in sols]
    tv = [d["t_valid_unix"] for _t, d in sols]
    jumps = [b - a for a, b in itertools.pairwise(tv)]
    st_lat = [t + mono_to_wall - d["t_valid_unix"] for t, d in status]
    events = log_events(rig.log_text())
    # log timestamps vs the real time of the step, to prove the daemon's wall clock moved
    offsets = []
    for e in events:
        ts = e.get("timestamp")
        if isinstance(ts, str):
            import datetime as dt

            offsets.append(dt.datetime.fromisoformat(ts.replace("Z", "+00:00")).timestamp())
    stamps = capture_stamps(rig.capture_dir)
    all_stamps = sorted(t for v in stamps.values() for t in v)
    gaps = [(b - a) / 1e9 for a, b in itertools.pairwise(all_stamps)]
    after_first = [d for t, d in sols if t + mono_to_wall > step_walls[0] + 0.5]
    return {
        "solutions": len(sols),
        "latency_min_s": min(lat),
        "latency_max_s": max(lat),
        "t_valid_max_jump_s": max(jumps),
        "t_valid_min_jump_s": min(jumps),
        "status_latency_range_s": (min(st_lat), max(st_lat)),
        "modes_after_step": sorted({d["mode"] for d in after_first}),
        "sigma_h_after_step_max": max(
            (s for s in (sigma_h(d) for d in after_first) if s is not None), default=None
        ),
        "log_offsets": offsets,
        "step_walls": step_walls,
        "watchdog_gap_max_s": wd_gap,
        "wall_clock_stepped": [
            e.get("skew_s") for e in events if e["event"] == "wall_clock_stepped"
        ],
        "status_skew_last_s": status[-1][1]["counters"].get("wall_clock_skew_s")
        if status
        else None,
        "segments": len([p for p in rig.capture_dir.iterdir() if p.is_dir()]),
        "capture_gap_max_s": max(gaps),
        "capture_span_vs_real": (all_stamps[0] / 1e9, all_stamps[-1] / 1e9),
        "failed": [e for e in events if e["event"] == "daemon_failed"],
        "exit": code,
    }


def log_step_seen(res: dict[str, Any], offset_s: float) -> bool:
    """Did a log line get a timestamp ``offset_s`` away from the real time (the step
    reached the daemon's wall clock)?"""
    lo, hi = res["step_walls"][0] - 5.0, time.time() + 5.0
    return any(lo <= t - offset_s <= hi for t in res["log_offsets"])


# --------------------------------------------------------------------------- 4. kill -9


def kill9(
    rig: Any, n: int, seed: int = 7, min_s: float = 0.5, max_s: float = 2.5, slack_s: float = 0.2
) -> dict[str, Any]:
    """``n`` times: start the daemon on fresh ptys and a fresh capture directory, feed the
    dive, SIGKILL it at a random moment while bytes are flowing, then compare the capture
    with what was written: per port, capture == the first N bytes written (hash), and N >=
    the bytes written up to ``t_kill - flush_interval - slack_s``. ``lag`` is how long
    before the kill the first byte missing from the capture was written."""
    rng = random.Random(seed)
    runs = []
    for i in range(n):
        for p in rig.ports.values():
            p.reopen()
            p.sent = bytearray()
        cap = rig.tmp / f"captures-{i:02d}"
        rig.capture_dir = cap
        rig.config = e2e.write_config(
            rig.tmp, {k: p.link for k, p in rig.ports.items()}, rig.nmea.port, rig.json.port, cap
        )
        rig.start(watchdog_usec=0)
        rig.wait_notify("READY=1", timeout_s=10)
        rig.notify.got.clear()
        t_kill_at = rng.uniform(min_s, max_s)
        marks: list[tuple[float, dict[str, int]]] = []
        killed: dict[str, float] = {}

        def tick(
            now: float,
            t_kill_at: float = t_kill_at,
            marks: list[tuple[float, dict[str, int]]] = marks,
            killed: dict[str, float] = killed,
        ) -> None:
            marks.append((time.monotonic(), {k: len(p.sent) for k, p in rig.ports.items()}))
            if now >= t_kill_at:
                assert rig.proc is not None
                os.kill(rig.proc.pid, signal.SIGKILL)
                killed["t"] = time.monotonic()
                raise _Done

        with contextlib.suppress(_Done):
            rig.feed(max_s + 5, on_tick=tick)
        assert rig.proc is not None
        rig.proc.wait(timeout=10)
        t_kill = killed["t"]
        got = recording_bytes(cap)
        per_port = {}
        for name, p in rig.ports.items():
            sent = bytes(p.sent)
            g = got.get(name, b"")
            need = max((m[name] for t, m in marks if t <= t_kill - FLUSH_S - slack_s), default=0)
            first_missing_t = next((t for t, m in marks if m[name] > len(g)), None)
            per_port[name] = {
                "written": len(sent),
                "captured": len(g),
                "required": need,
                "prefix_ok": hashlib.sha256(g).digest() == hashlib.sha256(sent[: len(g)]).digest(),
                "lag_s": None if first_missing_t is None else t_kill - first_missing_t,
            }
        runs.append({"t_kill_s": t_kill_at, "ports": per_port, "rc": rig.proc.returncode})
        rig.proc = None
    lags = [pp["lag_s"] for r in runs for pp in r["ports"].values() if pp["lag_s"] is not None]
    return {
        "n": n,
        "runs": runs,
        "all_prefix_ok": all(pp["prefix_ok"] for r in runs for pp in r["ports"].values()),
        "all_required": all(
            pp["captured"] >= pp["required"] for r in runs for pp in r["ports"].values()
        ),
        "bytes_compared": sum(pp["captured"] for r in runs for pp in r["ports"].values()),
        "bytes_written": sum(pp["written"] for r in runs for pp in r["ports"].values()),
        "lag_max_s": max(lags) if lags else 0.0,
        "lag_p50_s": statistics.median(lags) if lags else 0.0,
    }


# --------------------------------------------------------------------------- 5. disk full


class MountRefused(Exception):
    pass


@contextlib.contextmanager
def small_tmpfs(path: Path, size: str = "256k") -> Iterator[Path]:
    """A real tmpfs of ``size`` mounted at ``path`` (root only); unmounted at exit."""
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size},mode=0755", "tmpfs", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    if r.returncode != 0:
        raise MountRefused((r.stderr or r.stdout).strip() or f"mount exit {r.returncode}")
    try:
        yield path
    finally:
        r = subprocess.run(["umount", str(path)], capture_output=True, check=False)
        if r.returncode != 0:
            subprocess.run(["umount", "-l", str(path)], capture_output=True, check=False)


def fill(path: Path, leave_bytes: int) -> int:
    """Fill the filesystem of ``path`` with a file, leaving about ``leave_bytes`` free."""
    sv = os.statvfs(path)
    free = sv.f_bavail * sv.f_frsize
    n = max(0, free - leave_bytes)
    with open(path / "filler", "wb") as f, contextlib.suppress(OSError):
        f.write(b"\0" * n)
    return n


def disk_full(
    rig: Any, leave_bytes: int = 24 * 1024, run_s: float = 12.0, prefilled: bool = False
) -> dict[str, Any]:
    """The capture directory is a 256 KiB tmpfs, filled up to ``leave_bytes`` before the
    start (``prefilled``: to 0, so even the manifest cannot be written). Feed the dive
    until the capture fails, then on for a few seconds: navigation must go on and the
    failure be reported (log, STATUS, status datagram)."""
    with small_tmpfs(rig.capture_dir):
        fill(rig.capture_dir, 0 if prefilled else leave_bytes)
        rig.start()
        rig.wait_notify("READY=1", timeout_s=10)
        t_fail: list[float] = []

        def tick(_now: float) -> None:
            if not t_fail and "capture_failed" in rig.log_text():
                t_fail.append(time.monotonic())
            if t_fail and time.monotonic() - t_fail[0] > 4.0:
                raise _Done

        with contextlib.suppress(_Done):
            rig.feed(run_s, on_tick=tick)
        wd_gap = watchdog_gap_max(rig, t_fail[0], time.monotonic()) if t_fail else None
        rig.check_alive()
        rig.notify.poll()
        code = rig.stop()
        rig.notify.poll()
        events = log_events(rig.log_text())
        sols = docs(rig, "solution")
        status = [d for _t, d in docs(rig, "status")]
        after = [d for t, d in sols if t_fail and t > t_fail[0] + 0.5]
        got = recording_bytes(rig.capture_dir) if not prefilled else {}
        prefix = {
            n: got.get(n, b"") == bytes(p.sent)[: len(got.get(n, b""))]
            for n, p in rig.ports.items()
        }
        return {
            "watchdog_gap_after_failure_s": wd_gap,
            "capture_failed_logged": [e for e in events if e["event"] == "capture_failed"],
            "solutions_after_failure": len(after),
            "modes_after_failure": sorted({d["mode"] for d in after}),
            "status_capture_last": status[-1]["counters"]["capture"] if status else None,
            "notify_failed": [
                m for _t, m in rig.notify.got if m.startswith("STATUS=") and "capture=FAILED" in m
            ],
            "captured_prefix_ok": prefix,
            "captured_bytes": {n: len(v) for n, v in got.items()},
            "daemon_failed": [e for e in events if e["event"] == "daemon_failed"],
            "exit": code,
            "events": [e["event"] for e in events],
        }


# --------------------------------------------------------------------------- main


def _line(name: str, fields: dict[str, Any]) -> None:
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3f}"
        if isinstance(v, tuple):
            return "/".join(fmt(x) for x in v)
        return str(v)

    print(f"{name:9s} " + " ".join(f"{k}={fmt(v)}" for k, v in fields.items()), flush=True)


SCENARIOS: dict[str, Callable[[argparse.Namespace, Path], None]] = {}


def _scenario(fn: Callable[[argparse.Namespace, Path], None]) -> Callable[..., None]:
    SCENARIOS[fn.__name__.removeprefix("run_")] = fn
    return fn


@_scenario
def run_unplug(a: argparse.Namespace, tmp: Path) -> None:
    with make_rig(tmp) as rig:
        r = unplug(rig, a.unplugs)
    _line(
        "unplug",
        {
            k: r[k]
            for k in (
                "n",
                "resumed",
                "not_resumed",
                "resume_p50_s",
                "resume_p95_s",
                "resume_max_s",
                "fds",
                "tasks",
                "threads",
                "opens",
                "losses",
                "exit",
            )
        },
    )


@_scenario
def run_silence(a: argparse.Namespace, tmp: Path) -> None:
    s = a.silence_s
    every = frozenset()
    phases = [
        ("all", 3.0, every),
        ("dvl_silent", s, frozenset({"dvl"})),
        ("dvl_back", 3.0, every),
        ("dvl_alone", s / 4, frozenset({"imu", "usbl", "gps"})),
        ("all2", 3.0, every),
        ("usbl_alone", s / 4, frozenset({"imu", "dvl", "gps"})),
        ("all3", 3.0, every),
        ("all_silent", s / 4, frozenset(e2e.RATES_HZ)),
        ("all4", 3.0, every),
        ("dr_alone", s / 2, frozenset({"dvl", "usbl"})),
    ]
    with make_rig(tmp, "filter:\n  dvl_absent_s: 1.0\n") as rig:
        r = silence(rig, phases)
    for lab, v in silence_summary(r).items():
        _line(f"silence:{lab}", v)


@_scenario
def run_clock(a: argparse.Namespace, tmp: Path) -> None:
    lib = faketime_lib()
    if lib is None:
        print("clock     SKIPPED: libfaketime not installed (apt-get install faketime)")
        return
    p = faketime_probe(lib, tmp)
    _line("clock:probe", p)
    with make_rig(tmp / "rig") as rig:
        r = clock_step(rig, lib, phase_s=a.clock_s)
    _line(
        "clock",
        {
            k: r[k]
            for k in (
                "solutions",
                "latency_min_s",
                "latency_max_s",
                "t_valid_min_jump_s",
                "t_valid_max_jump_s",
                "modes_after_step",
                "segments",
                "capture_gap_max_s",
                "wall_clock_stepped",
                "status_skew_last_s",
                "exit",
            )
        }
        | {"log_step_+1h": log_step_seen(r, 3600), "log_step_-1h": log_step_seen(r, -3600)},
    )


@_scenario
def run_kill9(a: argparse.Namespace, tmp: Path) -> None:
    with make_rig(tmp) as rig:
        r = kill9(rig, a.kills)
    _line(
        "kill9",
        {
            k: r[k]
            for k in (
                "n",
                "all_prefix_ok",
                "all_required",
                "bytes_compared",
                "bytes_written",
                "lag_p50_s",
                "lag_max_s",
            )
        },
    )


@_scenario
def run_diskfull(a: argparse.Namespace, tmp: Path) -> None:
    for prefilled in (False, True):
        try:
            with make_rig(tmp / f"rig{int(prefilled)}") as rig:
                r = disk_full(rig, prefilled=prefilled)
        except MountRefused as exc:
            print(f"diskfull  SKIPPED: mount refused ({exc})")
            return
        cf = r["capture_failed_logged"]
        _line(
            "diskfull" + (":pre" if prefilled else ""),
            {
                "capture_failed_logged": len(cf),
                "error": cf[0]["error"] if cf else None,
                "solutions_after_failure": r["solutions_after_failure"],
                "modes_after_failure": r["modes_after_failure"],
                "status_capture_state": (r["status_capture_last"] or {}).get("state"),
                "notify_failed_lines": len(r["notify_failed"]),
                "captured_bytes": sum(r["captured_bytes"].values()),
                "prefix_ok": all(r["captured_prefix_ok"].values()),
                "exit": r["exit"],
            },
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenarios", nargs="*", help=f"any of {', '.join(SCENARIOS)} (default: all)")
    ap.add_argument("--quick", action="store_true", help="the sizes of the e2e tests")
    ap.add_argument("--unplugs", type=int, default=None)
    ap.add_argument("--kills", type=int, default=None)
    ap.add_argument("--silence-s", type=float, default=None)
    ap.add_argument("--clock-s", type=float, default=None)
    a = ap.parse_args(argv)
    a.unplugs = a.unplugs or (5 if a.quick else 100)
    a.kills = a.kills or (3 if a.quick else 20)
    a.silence_s = a.silence_s or (6.0 if a.quick else 120.0)
    a.clock_s = a.clock_s or (3.0 if a.quick else 10.0)
    names = a.scenarios or list(SCENARIOS)
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        ap.error(f"unknown scenario(s) {unknown}; choose from {list(SCENARIOS)}")
    for name in names:
        with tempfile.TemporaryDirectory(prefix=f"navd-faults-{name}-") as d:
            t0 = time.monotonic()
            SCENARIOS[name](a, Path(d))
            print(f"{'':9s} ({name}: {time.monotonic() - t0:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
