"""Replay figures: in-process speed and pty schedule accuracy. Prints them.

    .venv/bin/python bench/replay.py [--runs 5] [--no-long] [--no-whole] [--pty-seconds 10]

1. ``--speed max`` (in process, the daemon's decoders + pipeline + tracker): x real time
   and messages/s, median of ``--runs`` runs, on the bundled demo capture
   (fixtures/sim/demo, 240 s) and on a longer simulated dive (config/scenarios/
   survey-1000m.yaml, simulated into a temporary directory first; ``--no-long`` skips it).
2. pty replay schedule accuracy at ``--pty-speed`` (default 10) for ``--pty-seconds`` of
   wall time: the capture (the demo's, or the 40-minute dive when that is longer than the
   demo) written into real ptys on the absolute schedule, each read back by a ``cat``
   process; lateness of each chunk's write vs its scheduled instant (p50 / p99 / max),
   the drift (median lateness of the first vs the last minute, and its slope), and
   beside it, in a second process at the same time, a bare sleep loop on the same
   schedule: the machine's own wake-up lateness, the floor under any pacing.
   ``--pty-speed 1 --pty-seconds 600`` is the issue's 10 minutes at real time.

3. ``navd replay`` of the 40-minute survey (survey-1000m, 2,400 s) as a whole process,
   the way a navigator runs it (``navd replay DIR -q --track track.csv``: interpreter
   start, imports, the capture, the fusion filter, the track file and the error against
   the capture's truth), and the same with ``--smooth``, alternated, ``--whole-runs``
   each: x real time on wall and on CPU time (the process's user + system), and the
   smoother's share on top of the forward replay. Issue 23's goals: >= x1,000 real time,
   the smoother <= 25 % on top (``--no-whole`` skips it).

The in-process figures are printed on wall time and, beside it, on the process's CPU time
(``time.process_time``), which another job on the machine disturbs far less; issue 23's
goal there is <= 1.0 ms per second of dive on the demo capture.

With ``--speed max`` the profile of where the time goes is printed too: the same replay
cut into its stages (read + merge the capture; each port's decoder fed chunk by chunk; the
tracker fed the messages in arrival order; the output formatters), each timed alone, best
of ``--runs``, then the top functions of one full run under cProfile.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from navd.clock import Schedule  # noqa: E402
from navd.ptys import PtyPlayer  # noqa: E402
from navd.replay.inprocess import replay_in_process  # noqa: E402
from navd.replay.input import build_config, open_input  # noqa: E402

DEMO = ROOT / "fixtures" / "sim" / "demo"
#: issue 23's goals: in process, ms per second of dive (demo); whole process, x real time
#: (survey-1000m); the smoother's share on top of the forward replay
GOAL_MS_PER_S = 1.0
GOAL_WHOLE_X = 1000.0
GOAL_SMOOTH_SHARE = 0.25


def speed_max(capture: Path, config: str | None, runs: int, goal: bool = False) -> None:
    inp = open_input(capture)
    cfg = build_config(inp, config)
    xs, mps, cpu = [], [], []
    for _ in range(runs):
        c0 = time.process_time()
        res = replay_in_process(cfg, open_input(capture).chunks(), dead_reckoning=False)
        cpu.append(time.process_time() - c0)
        xs.append(res.speed_x)
        mps.append(res.total_messages / res.wall_s)
    kind = type(res.tracker).__name__
    dur = res.duration_s
    print(f"  {capture.name}: {dur:.0f} s recorded, {res.total_messages} messages, "
          f"{res.chunks} chunks, tracker {kind}")
    print(f"    x{statistics.median(xs):.0f} real time (min x{min(xs):.0f}, max x{max(xs):.0f}), "
          f"{statistics.median(mps):.0f} messages/s  (median of {runs})")
    ms_wall = dur / statistics.median(xs) / dur * 1e3
    ms_cpu = statistics.median(cpu) / dur * 1e3
    print(f"    per second of dive: {ms_wall:.3f} ms wall, {ms_cpu:.3f} ms CPU "
          f"(x{dur / statistics.median(cpu):.0f} on CPU time; median of {runs})")
    if goal:
        ok = "MET" if ms_cpu <= GOAL_MS_PER_S else "MISSED"
        print(f"    goal (issue 23) <= {GOAL_MS_PER_S:g} ms per s of dive: {ok} "
              f"({ms_cpu:.3f} ms CPU, {ms_wall:.3f} ms wall)")


def whole_process(capture: Path, runs: int) -> None:
    """``navd replay CAPTURE -q --track T`` and the same with ``--smooth``, alternated:
    wall and CPU time of the whole process (module doc, 3.)."""
    from navd.replay.input import total_duration

    dur = total_duration(open_input(capture)) or 0.0
    exe = str(Path(sys.executable).with_name("navd"))
    with tempfile.TemporaryDirectory() as tmp:
        times: dict[str, list[tuple[float, float]]] = {"forward": [], "smooth": []}
        for _ in range(runs):
            for kind, extra in (("forward", []), ("smooth", ["--smooth"])):
                cmd = [exe, "replay", str(capture), "-q", "--track", str(Path(tmp) / "t.csv"),
                       *extra]
                t0 = time.perf_counter()
                proc = subprocess.Popen(cmd)
                _pid, status, ru = os.wait4(proc.pid, 0)
                wall = time.perf_counter() - t0
                proc.returncode = os.waitstatus_to_exitcode(status)
                if proc.returncode != 0:
                    raise SystemExit(f"{' '.join(cmd)}: exit {proc.returncode}")
                times[kind].append((wall, ru.ru_utime + ru.ru_stime))
    print(f"  navd replay {capture.name} -q --track t.csv [--smooth]: {dur:.0f} s of dive, "
          f"{runs} runs each, alternated")
    med: dict[str, tuple[float, float]] = {}
    for kind, ts in times.items():
        w = statistics.median(t[0] for t in ts)
        c = statistics.median(t[1] for t in ts)
        med[kind] = (w, c)
        print(f"    {kind:<8} {w:6.2f} s wall (x{dur / w:.0f} real time), {c:6.2f} s CPU "
              f"(x{dur / c:.0f}); runs: " + ", ".join(f"{t[0]:.2f}/{t[1]:.2f}" for t in ts))
    share_w = med["smooth"][0] / med["forward"][0] - 1.0
    share_c = med["smooth"][1] / med["forward"][1] - 1.0
    x_cpu = dur / med["forward"][1]
    print(f"    the smoother on top: {share_w * 100:+.1f} % wall, {share_c * 100:+.1f} % CPU")
    print(f"    goal (issue 23) >= x{GOAL_WHOLE_X:,.0f} real time as a whole process: "
          f"{'MET' if x_cpu >= GOAL_WHOLE_X else 'MISSED'} (x{x_cpu:.0f} CPU, "
          f"x{dur / med['forward'][0]:.0f} wall); smoother <= {GOAL_SMOOTH_SHARE:.0%} on top: "
          f"{'MET' if share_c <= GOAL_SMOOTH_SHARE else 'MISSED'} ({share_c:+.1%} CPU)")


def profile_stages(capture: Path, config: str | None, runs: int) -> None:
    """Where the time of ``--speed max`` goes, stage by stage (best of ``runs``)."""
    import cProfile
    import io
    import pstats

    from navd.pipeline import Pipeline

    inp = open_input(capture)
    cfg = build_config(inp, config)

    def best(fn) -> float:  # type: ignore[no-untyped-def]
        ts = []
        for _ in range(runs):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        return min(ts)

    chunks: list[tuple[str, bytes, float]] = []
    t_read = best(lambda: chunks.__setitem__(slice(None), list(open_input(capture).chunks())))
    duration = chunks[-1][2] - chunks[0][2]
    msgs: list = []
    per_port: dict[str, float] = {}
    for port in Pipeline(cfg).decoders:
        mine = [(d, t) for p, d, t in chunks if p == port]

        def dec(port: str = port, mine: list[tuple[bytes, float]] = mine) -> None:
            feed = Pipeline(cfg).decoders[port].feed
            for d, t in mine:
                feed(d, t)

        per_port[port] = best(dec)

    def decode_all() -> None:
        p = Pipeline(cfg)
        decode = p.decode
        for port, d, t in chunks:
            decode(port, d, t)

    t_decode = best(decode_all)
    p0 = Pipeline(cfg)
    msgs[:] = [m for port, d, t in chunks for m in p0.decode(port, d, t)]
    sols: list = []

    def track_all() -> None:
        p = Pipeline(cfg)
        sols[:] = [s for m in msgs for s in p.track("", m)]

    t_track = best(track_all)
    per_type: dict[str, float] = {}
    n_type: dict[str, int] = {}
    for _ in range(runs):  # the tracker's cost per message type (best of runs)
        on_message = Pipeline(cfg).tracker.on_message
        acc: dict[str, float] = {}
        clock = time.perf_counter
        for m in msgs:
            t = clock()
            on_message(m)
            k = type(m).__name__
            acc[k] = acc.get(k, 0.0) + clock() - t
        for k, v in acc.items():
            per_type[k] = min(per_type.get(k, math.inf), v)
    for m in msgs:
        n_type[type(m).__name__] = n_type.get(type(m).__name__, 0) + 1

    def outputs_all() -> None:
        p = Pipeline(cfg)
        for s in sols:
            p.outputs_for(s)

    t_out = best(outputs_all)
    t_full = best(lambda: replay_in_process(cfg, iter(chunks), dead_reckoning=False))
    print(f"  where the time goes ({capture.name}, {duration:.0f} s of capture; best of {runs}):")
    rows = [("read + merge the capture", t_read),
            ("decode, all ports (Pipeline.decode: + health)", t_decode)]
    rows += [(f"  decoder {p} ({sum(1 for c in chunks if c[0] == p)} chunks)", t)
             for p, t in per_port.items()]
    rows += [(f"tracker ({len(msgs)} messages -> {len(sols)} solutions)", t_track),
             ("output formatting", t_out), ("replay_in_process, all of it", t_full)]
    for what, t in rows:
        print(f"    {what:<44} {t * 1e3:8.1f} ms  {t / duration * 1e6:7.1f} us per s of dive")
    print("    the tracker per message type (us per message, best of runs): " + ", ".join(
        f"{k} {per_type[k] / n_type[k] * 1e6:.1f}" for k in sorted(per_type, key=per_type.get,
                                                               reverse=True)))
    prof = cProfile.Profile()
    prof.enable()
    replay_in_process(cfg, iter(chunks), dead_reckoning=False)
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(12)
    lines = [ln for ln in out.getvalue().splitlines() if ln.strip()]
    start = next(i for i, ln in enumerate(lines) if ln.lstrip().startswith("ncalls"))
    print("    cProfile, top functions by own time (one full run, profiler overhead included):")
    for ln in lines[start : start + 13]:
        print("      " + ln.replace(str(ROOT) + "/", ""))


def _control_loop(offsets: list[float], start: float, out: str) -> None:
    """The machine's own floor: sleep to each instant of the same schedule, write nothing,
    and record how late each wake-up was (run beside the player, in another process)."""
    import array

    clock = time.perf_counter
    lat = array.array("d")
    for off in offsets:
        due = start + off
        wait = due - clock()
        if wait > 0:
            time.sleep(wait)
        lat.append(clock() - due)
    with open(out, "wb") as f:
        lat.tofile(f)


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q / 100.0 * len(s)))]


def pty_accuracy(capture: Path, seconds: float, speed: float) -> None:
    """Write ``seconds`` of ``capture`` into ptys at ``speed`` (``cat`` readers), with a
    bare sleep loop on the same schedule in a second process, side by side."""
    import array
    import multiprocessing

    inp = open_input(capture)
    chunks = list(inp.chunks())
    t0 = chunks[0][2]
    chunks = [c for c in chunks if c[2] - t0 <= seconds * speed]
    player = PtyPlayer(list(inp.manifest.ports))
    # readers in other processes (``cat``; the slaves are already raw), so that the GIL
    # of reader threads does not count as the writer's lateness
    readers = [
        subprocess.Popen(["cat", p.path], stdout=subprocess.DEVNULL)
        for p in player.ports.values()
    ]
    sched = Schedule([c[2] for c in chunks], speed, None)
    offsets = [sched.offset(c[2]) for c in chunks]
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "control.f64")
        try:
            time.sleep(0.3)
            start = time.perf_counter() + 0.5
            ctl = multiprocessing.get_context("fork").Process(
                target=_control_loop, args=(offsets, start, out)
            )
            ctl.start()
            st = player.play(chunks, sched, start)
            drained = player.wait_drained(5.0)
            ctl.join(timeout=seconds + 30)
        finally:
            for r in readers:
                r.terminate()
                r.wait(timeout=5)
            player.close()
        control = array.array("d")
        with open(out, "rb") as f:
            control.frombytes(f.read())
    lat = st.lateness_s
    print(f"  {capture.name}: {st.chunks} chunks, {st.bytes} bytes, {st.recorded_s:.0f} s "
          f"recorded at x{speed:g} in {st.wall_s:.2f} s (schedule {sched.duration_wall_s:.2f} "
          f"s); {'all read' if drained else 'NOT all read'}")
    print(f"    write lateness vs schedule: p50 {_pct(lat, 50) * 1e3:.3f} ms, "
          f"p99 {_pct(lat, 99) * 1e3:.3f} ms, max {max(lat) * 1e3:.3f} ms")
    # drift: does lateness accumulate? medians of the first and the last minute (wall)
    # of writes, and the least-squares slope through the per-minute medians (robust to
    # the machine's stalls, which a fit through every write is not)
    win = min(60.0, sched.duration_wall_s / 4)
    n = len(lat)
    full = max(1, int(offsets[-1] // win))  # whole windows only: a last partial one holds
    bins: dict[int, list[float]] = {}  # a handful of writes, and says nothing
    for x, o in zip(lat, offsets, strict=True):
        if int(o // win) < full:
            bins.setdefault(int(o // win), []).append(x)
    mids = [(k + 0.5) * win for k in sorted(bins)]
    meds = [_pct(bins[k], 50) for k in sorted(bins)]
    mo = sum(mids) / len(mids)
    ml = sum(meds) / len(meds)
    var = sum((o - mo) ** 2 for o in mids) or 1.0
    slope = sum((o - mo) * (x - ml) for o, x in zip(mids, meds, strict=True)) / var
    print(f"    drift: median lateness {meds[0] * 1e3:.3f} ms in the first {win:.0f} s, "
          f"{meds[-1] * 1e3:.3f} ms in the last {win:.0f} s; slope of the per-{win:.0f}-s "
          f"medians {slope * 3600e3:+.3f} ms per hour of schedule")
    if len(control) == n:
        c = list(control)
        cb: dict[int, list[float]] = {}
        for x, o in zip(c, offsets, strict=True):
            if int(o // win) < full:
                cb.setdefault(int(o // win), []).append(x)
        cmeds = [_pct(cb[k], 50) for k in sorted(cb)]
        print(f"    beside it, a bare sleep loop on the same schedule (no pty, no write): "
              f"p50 {_pct(c, 50) * 1e3:.3f} ms, p99 {_pct(c, 99) * 1e3:.3f} ms, "
              f"max {max(c) * 1e3:.3f} ms: the machine's floor; its median lateness "
              f"{cmeds[0] * 1e3:.3f} ms in the first {win:.0f} s, {cmeds[-1] * 1e3:.3f} ms in "
              f"the last")
        worst = max(range(len(meds)), key=meds.__getitem__)
        print(f"    the player's worst {win:.0f}-s median: {meds[worst] * 1e3:.3f} ms at "
              f"{worst * win:.0f} s, the sleep loop's in the same window "
              f"{cmeds[worst] * 1e3:.3f} ms")
    else:
        print(f"    (the control loop recorded {len(control)} of {n} wake-ups)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--no-long", action="store_true", help="skip the 40-minute dive")
    ap.add_argument("--no-whole", action="store_true",
                    help="skip the whole-process navd replay of the 40-minute dive")
    ap.add_argument("--whole-runs", type=int, default=3)
    ap.add_argument("--pty-seconds", type=float, default=10.0)
    ap.add_argument("--pty-speed", type=float, default=10.0)
    a = ap.parse_args()
    print("navd replay --speed max (in process):")
    speed_max(DEMO, str(DEMO / "navd.yaml"), a.runs, goal=True)
    profile_stages(DEMO, str(DEMO / "navd.yaml"), a.runs)
    demo_s = 240.0
    need_long = not a.no_long or not a.no_whole or a.pty_seconds * a.pty_speed > demo_s
    with tempfile.TemporaryDirectory() as tmp:
        long_capture = Path(tmp) / "survey-1000m"
        if need_long:
            from navd.simulate.scenario import load_scenario, run_scenario

            scn = load_scenario(ROOT / "config" / "scenarios" / "survey-1000m.yaml")
            run_scenario(scn, long_capture)
        if not a.no_long:
            speed_max(long_capture, None, max(1, a.runs // 2))
        if not a.no_whole:
            print("navd replay as a whole process:")
            whole_process(long_capture, a.whole_runs)
        print(f"pty replay schedule accuracy (x{a.pty_speed:g}, cat readers, no daemon):")
        capture = long_capture if a.pty_seconds * a.pty_speed > demo_s else DEMO
        pty_accuracy(capture, a.pty_seconds, a.pty_speed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
