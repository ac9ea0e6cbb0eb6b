"""``navd replay``: the command line (what to replay, how, and what to write).

The rooms it wires: :mod:`navd.replay.input` (a capture or logs, and the configuration),
:mod:`navd.replay.inprocess` (``--speed max``, the default), :mod:`navd.replay.ptyrun`
(``--speed N --pty``: through pseudo-terminals into a real daemon), :mod:`navd.diagnosis`
(why there is no solution); docs/replay.md.

Exit status: 0; 1 when the replay produced no solution at all (saying why), a product
could not be written or the daemon failed; 2 for bad arguments (a product path checked
before any work), a bad config or an unreadable input; 130 / 143 when stopped by SIGINT /
SIGTERM: the products are written as the replay goes, so they then hold the replay up to
there, and it says so (:mod:`navd.replay.stopping`).
"""

from __future__ import annotations

import argparse
import gc
import math
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from navd.bundled import missing_module
from navd.capture import utc_iso
from navd.config import load_config
from navd.diagnosis import fix_lines, warnings
from navd.errors import CaptureError, ConfigError
from navd.pipeline import ERROR_FIELDS
from navd.replay.inprocess import Progress, ReplayResult, Sample, replay_in_process
from navd.replay.input import (
    ReplayConfig,
    ReplayInput,
    cut_ports,
    open_input,
    port_spans,
    replay_config,
    total_duration,
)
from navd.replay.products import FileProducts, check_products
from navd.replay.ptyrun import SolutionReceiver, run_pty_replay, udp_target
from navd.replay.stopping import StopRequest, Terminated
from navd.solution import Solution
from navd.tracks import UtmGrid

#: products only the in-process replay makes, and the option naming each
IN_PROCESS_ONLY = (("usbl_fixes", "--fixes"), ("smooth", "--smooth"),
                   ("outputs", "--outputs"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``navd replay [-c CONFIG] CAPTURE [options]``."""
    parser.add_argument("capture", nargs="?", help="navd capture directory")
    parser.add_argument("-c", "--config",
                        help="navd config (mounting, vehicle, filter, outputs); overrides "
                        "what the capture records")
    parser.add_argument(
        "--port",
        action="append",
        default=[],
        metavar="NAME=DRIVER[,KEY=VALUE...]:FILE[@BAUD]",
        help="a log file instead of a capture (repeatable): plain bytes, replayed on the "
        "clock they carry, or lines with time prefixes (ISO 8601, UNIX, SCS); KEY=VALUE: "
        "driver options and timestamps=, clock_offset_s=, rate_hz= (docs/replay.md)",
    )
    parser.add_argument(
        "--start-utc",
        default=None,
        help="where logs without any time of their own start (default: with the other "
        "ports, else 2000-01-01T00:00:00Z)",
    )
    parser.add_argument(
        "--speed",
        default="max",
        help="'max' (in process, default) or a factor of real time for --pty (1 = real time)",
    )
    parser.add_argument("--pty", action="store_true", help="replay through ptys into a daemon")
    parser.add_argument("--pty-only", action="store_true",
                        help="only serve the ptys, for a daemon you run (prints its command)")
    parser.add_argument("--pty-dir", type=Path, help="directory for the pty symlinks")
    parser.add_argument(
        "--skip-gaps", type=float, default=None, metavar="S", help="cap idle gaps at S seconds"
    )
    parser.add_argument(
        "--start-delay",
        type=float,
        default=None,
        metavar="S",
        help="--pty-only: start S seconds after printing the paths (default: once a "
        "program has opened every pty)",
    )
    parser.add_argument("--udp-nmea", action="append", default=[], metavar="HOST:PORT",
                        help="--pty: also send NMEA to HOST:PORT")
    parser.add_argument("--udp-json", action="append", default=[], metavar="HOST:PORT",
                        help="--pty: also send JSON to HOST:PORT")
    parser.add_argument("--daemon-log", type=Path, help="--pty: keep the daemon's log here")
    parser.add_argument("--track", action="append", default=[], metavar="FILE",
                        help="write the track: .csv, .geojson or .kml (repeatable; with --pty "
                        "the daemon's own solutions)")
    parser.add_argument("--utm", metavar="ZONE", default=None,
                        help="CSV tracks: also UTM easting/northing (pyproj) in ZONE (e.g. "
                        "31N) or 'auto' (the zone of the first position)")
    parser.add_argument("--fixes", "--usbl-fixes", dest="usbl_fixes", metavar="FILE",
                        help="write the fix log (CSV): every absolute fix, USBL and vehicle "
                             "GNSS, its decision, reason and residual")
    parser.add_argument("--smooth", action="store_true",
                        help="write the forward-backward smoothed track (fusion filter)")
    parser.add_argument("--plot", metavar="PNG", help="write a plot of the replay")
    parser.add_argument("--truth", metavar="CSV",
                        help="truth.csv of a simulated dive for the plot and the error "
                        "figures (default: CAPTURE/truth.csv if present)")
    parser.add_argument("--outputs", type=Path, metavar="DIR",
                        help="--speed max: write each output target's bytes to DIR/NAME.out")
    parser.add_argument("-q", "--quiet", action="store_true", help="no summary")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress bar (default: when stderr is a terminal)")


def _nis_line(counters: Mapping[str, Any]) -> str | None:
    """The tracker's per-sensor NIS summary (``counters()["nis"]``, what
    :meth:`~navd.fusion.filter.FusionTracker.nis_summary` returns: sensor -> ``n``,
    ``mean``, ``expected``, ``ci95``), if it keeps one: a mean outside its 95 % interval is
    marked, a mis-tuned filter on the user's own data."""
    nis = counters.get("nis")
    if not isinstance(nis, Mapping) or not nis:
        return None
    parts = []
    for sensor, v in nis.items():
        try:
            mean, exp, n = float(v["mean"]), float(v["expected"]), int(v["n"])
            lo, hi = (float(x) for x in v["ci95"])
        except (TypeError, ValueError, KeyError):
            continue
        mark = "" if lo <= mean <= hi else (" (too high)" if mean > hi else " (too low)")
        parts.append(f"{sensor} {mean:.2f} / {exp:g} in [{lo:.2f}, {hi:.2f}]{mark} ({n:,})")
    return "  NIS mean / expected, 95 % interval (n): " + ", ".join(parts) if parts else None


def summary_lines(res: ReplayResult) -> list[str]:
    lines = []
    width = max((len(n) for n in res.messages), default=4)
    for name, n in res.messages.items():
        st = res.stats[name]
        errs = ", ".join(f"{k.replace('_errors', '')} {st[k]}" for k in ERROR_FIELDS if st[k])
        extra = f", discarded {st['discarded_bytes']} B" if st.get("discarded_bytes") else ""
        lines.append(
            f"  {name:<{width}}  {n:7d} messages  {st['frames']:7d} frames  "
            f"errors: {errs or 'none'}{extra}"
        )
    counters = res.tracker.counters()
    per_source = fix_lines(counters)
    if per_source:
        lines += [f"  {ln}" for ln in per_source]
    elif res.fixes_received:
        lines.append(f"  USBL fixes: {res.fixes_received} received (the paper's dead "
                     "reckoning uses only the first)")
    nis = _nis_line(counters)
    if nis:
        lines.append(nis)
    lines.append(
        f"  solutions: {res.n_solutions} ("
        + ", ".join(f"{k} {v}" for k, v in sorted(res.modes.items())) + ")"
    )
    lines.append(
        f"  {res.total_messages} messages, {res.duration_s:.1f} s recorded in "
        f"{res.wall_s:.2f} s: x{res.speed_x:.0f} real time, "
        f"{res.total_messages / res.wall_s if res.wall_s > 0 else 0:.0f} messages/s"
    )
    for reason in res.diagnosis:
        lines.append(f"  why: {reason}")
    for warning in warnings(counters):
        lines.append(f"  warning: {warning}")
    return lines


def mounting_warnings(rc: ReplayConfig, dvl_frames: Mapping[str, set[str]]) -> list[str]:
    """One line per DVL port reporting in the instrument or ship frame with no mounting
    known from anywhere (the capture, ``-c``)."""
    out = []
    for port, frames in dvl_frames.items():
        body = sorted(frames & {"instrument", "ship"})
        if body and port not in rc.mounted:
            out.append(
                f"warning: {port}: DVL velocities in the {' and '.join(body)} frame and no "
                f"mounting known for it (none in the capture, none in -c): the track is "
                f"likely wrong; give -c with ports.{port}.mounting"
            )
    return out


def main(args: argparse.Namespace) -> int:
    """The command (module doc): SIGINT and SIGTERM stop it the same way
    (:class:`~navd.replay.stopping.StopRequest`)."""
    stop = StopRequest().installed()
    try:
        return _main(args, stop)
    except (KeyboardInterrupt, Terminated) as exc:
        sig, status = ("SIGINT", 130) if isinstance(exc, KeyboardInterrupt) else ("SIGTERM", 143)
        print(f"navd replay: stopped by {sig} before the replay ran: nothing written",
              file=sys.stderr)
        return status
    finally:
        stop.restore()


def _main(args: argparse.Namespace, stop: StopRequest) -> int:
    def say(s: str) -> None:
        if not args.quiet:
            print(s, file=sys.stderr)

    def fail(s: str, rc: int = 2) -> int:
        print(f"navd replay: {s}", file=sys.stderr)
        return rc

    pty = args.pty or args.pty_only
    if args.speed == "max" and pty:
        return fail("--pty needs a --speed factor (e.g. --speed 1)")
    if args.speed != "max" and not pty:
        return fail("a --speed factor needs --pty or --pty-only")
    if args.pty_only:
        given = [opt for attr, opt in (*IN_PROCESS_ONLY, ("plot", "--plot"))
                 if getattr(args, attr)] + (["--track"] if args.track else [])
        if given:
            return fail(f"{', '.join(given)}: --pty-only only serves the ptys; the daemon you "
                        "run writes the outputs (or use --pty, which writes --track and "
                        "--plot from the daemon's solutions)")
    elif args.pty:
        given = [opt for attr, opt in IN_PROCESS_ONLY if getattr(args, attr)]
        if given:
            return fail(f"{', '.join(given)}: made by the in-process replay (--speed max), "
                        "not through ptys; --pty writes --track and --plot")
    for needed in (args.plot and missing_module("matplotlib", "--plot"),
                   args.progress and missing_module("tqdm", "--progress")):
        if needed:
            return fail(needed)
    try:
        utm = UtmGrid.parse(args.utm) if args.utm else None
        check_products(args.track, args.usbl_fixes, args.outputs, args.smooth)
        if args.plot:
            from navd.tracks import check_output_path

            check_output_path(args.plot, "--plot")
        if args.start_utc is not None:
            from navd.logs import parse_start_utc

            parse_start_utc(args.start_utc)
        if args.truth is not None:
            from navd.replay.inprocess import TruthErrors

            TruthErrors.check(args.truth)
    except ValueError as exc:
        return fail(str(exc))
    try:
        base = load_config(args.config) if args.config else None
        inp = open_input(args.capture, args.port, args.start_utc, base)
        rc = replay_config(inp, args.config)
    except (ConfigError, CaptureError, ValueError, OSError) as exc:
        return fail(str(exc))
    say(f"navd replay: configuration: {rc.source}")
    spans = port_spans(inp)
    for line in cut_ports(inp, spans):
        print(f"navd replay: warning: {line}", file=sys.stderr)
    for name, log in inp.logs.items():
        say(f"navd replay: {name}: {log.clock}")
        for w in log.warnings:
            print(f"navd replay: warning: {w}", file=sys.stderr)
    truth = args.truth
    if truth is None and inp.directory is not None and (inp.directory / "truth.csv").exists():
        truth = str(inp.directory / "truth.csv")

    if args.speed == "max":
        return _in_process(args, inp, rc, truth, utm, stop, total_duration(inp, spans), say,
                           fail)
    try:
        speed = float(args.speed)
        if not speed > 0 or not math.isfinite(speed):
            raise ValueError
    except ValueError:
        return fail(f"--speed must be 'max' or a positive number, got {args.speed!r}")
    return _through_ptys(args, inp, rc, speed, truth, utm, say, fail)


def _in_process(args: argparse.Namespace, inp: ReplayInput, rc: ReplayConfig,
                truth: str | None, utm: UtmGrid | None, stop: StopRequest,
                duration_s: float | None, say: Callable[[str], None],
                fail: Callable[..., int]) -> int:
    """The loop with its products written as it goes; a signal stops it before the next
    chunk (the products then hold the replay up to there: closed, said, 130 / 143)."""
    smooth = args.smooth and rc.config.filter.kind == "fusion"
    if args.smooth and not smooth:
        say("--smooth: the tracker offers no smoothed track (needs filter.kind: fusion)")
    try:
        products = FileProducts(args.track, args.usbl_fixes, args.outputs,
                                [t.name for t in rc.config.outputs.targets], smooth, utm)
    except (OSError, ValueError) as exc:
        return fail(str(exc), 1)
    prog = Progress(duration_s if args.progress is not False else None, enabled=args.progress)
    stop.deferring = True  # from here a signal is noted, and acted on where it can be
    written: list[str] = []
    # what is loaded now (modules, the config) lives as long as the process: out of the
    # garbage collector's full passes, which the loop's millions of objects trigger
    gc.freeze()
    res: ReplayResult | None = None
    try:
        res = replay_in_process(rc.config, inp.chunks(), progress=prog, smooth=smooth,
                                dead_reckoning=bool(args.plot), products=products,
                                truth=truth, stop=stop, plot=bool(args.plot), say=say)
    except CaptureError as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(str(exc), 1)
    finally:
        prog.close()
        if res is None or res.interrupted:
            products.discard_smoothed()
        written = products.close()
    for w in mounting_warnings(rc, res.dvl_frames):
        print(f"navd replay: {w}", file=sys.stderr)
    if not args.quiet:
        print("navd replay: summary" + (" (interrupted)" if res.interrupted else ""),
              file=sys.stderr)
        for line in summary_lines(res):
            print(line, file=sys.stderr)
        if res.truth_errors is not None:
            rms, mx, _n = res.truth_errors
            say(f"  vs truth: horizontal RMS {rms:.2f} m, max {mx:.2f} m")
    for line in written:
        say(line)
    if res.interrupted:
        where = f"at {utc_iso(res.t_last)[:19]}Z" if res.t_last is not None else "before any data"
        made = [what for what, given in (("the track", args.track), ("the fix log",
                args.usbl_fixes), ("the outputs", args.outputs)) if given]
        listed = (", ".join(made[:-1]) + " and " + made[-1]) if len(made) > 1 else "".join(made)
        held = f": {listed} hold the replay up to there" if made else ""
        skipped = [what for what, given in (("no smoothed track", smooth),
                                            ("no plot", args.plot)) if given]
        print(f"navd replay: interrupted by {res.interrupted} {where} ({res.duration_s:,.1f} s "
              f"replayed){held}" + ("; " + ", ".join(skipped) if skipped else ""),
              file=sys.stderr)
        return stop.exit_status
    if args.plot:
        try:
            from navd.plot import plot_replay

            plot_replay(res, args.plot, truth=truth)
            say(f"plot: {args.plot}")
        except (OSError, ValueError) as exc:
            return fail(str(exc), 1)
    if stop.signum is not None:  # during the summary or the plot: all written by now
        print(f"navd replay: interrupted by {stop.name} after the replay: its products are "
              "written", file=sys.stderr)
        return stop.exit_status
    if not res.positions:
        return fail(f"no position solution: {_why(res.diagnosis)}", 1)
    return 0


def _why(reasons: list[str]) -> str:
    text = "; ".join(reasons) or "no reason found"
    return text.removeprefix("no position: ")


class _PtyTrack:
    """The daemon's solutions (its JSON over UDP) into the ``--track`` files as they come,
    a sample kept for ``--plot``."""

    def __init__(self, paths: list[str], utm: UtmGrid | None) -> None:
        from navd.tracks import open_track

        self.paths = paths
        self.writers = []
        try:
            for p in paths:
                self.writers.append(open_track(p, utm))
        except BaseException:
            self.close()
            raise
        self.sample: Sample[Solution] = Sample()
        self.positions = 0

    def add(self, sol: Solution) -> None:
        for w in self.writers:
            w.add(sol)
        self.sample.add(sol)
        if sol.lat_deg is not None:
            self.positions += 1

    def close(self) -> None:
        for w in self.writers:
            w.close()


def _through_ptys(args: argparse.Namespace, inp: ReplayInput, rc: ReplayConfig, speed: float,
                  truth: str | None, utm: UtmGrid | None, say: Callable[[str], None],
                  fail: Callable[..., int]) -> int:
    try:
        targets = [udp_target("nmea", s, i) for i, s in enumerate(args.udp_nmea)]
        targets += [udp_target("json", s, i) for i, s in enumerate(args.udp_json)]
    except ValueError as exc:
        return fail(str(exc))
    track: _PtyTrack | None = None
    receiver = None
    if (args.track or args.plot) and args.pty:
        try:
            track = _PtyTrack(args.track, utm)
        except (OSError, ValueError) as exc:
            return fail(str(exc), 1)
        receiver = SolutionReceiver(on_solution=track.add)
        targets.append(receiver.target)

    def tick() -> None:
        if receiver is not None:
            receiver.poll()

    stopped: BaseException | None = None
    try:
        r = run_pty_replay(
            inp,
            speed,
            args.skip_gaps,
            config_path=args.config,
            extra_targets=targets,
            pty_dir=args.pty_dir,
            pty_only=args.pty_only,
            start_delay_s=args.start_delay,
            daemon_log=args.daemon_log,
            announce=say,
            on_tick=tick,
        )
        tick()
    except (KeyboardInterrupt, Terminated) as exc:
        stopped = exc  # the daemon is stopped (finally): what it sent is still in the socket
    except (RuntimeError, CaptureError, OSError) as exc:
        return fail(str(exc), 1)
    finally:
        if receiver is not None:
            try:
                tick()
            finally:
                receiver.close()
        if track is not None:
            track.close()
    if stopped is not None:
        sig, rc_ = ("SIGINT", 130) if isinstance(stopped, KeyboardInterrupt) else ("SIGTERM", 143)
        if track is not None and args.track:
            last = track.sample.last
            where = f" up to {utc_iso(last.t_valid)[:19]}Z" if last is not None else ""
            print(f"navd replay: interrupted by {sig}: the daemon's {track.sample.n} "
                  f"solutions{where} are in {', '.join(args.track)}"
                  + ("; no plot" if args.plot else ""), file=sys.stderr)
        else:
            print(f"navd replay: interrupted by {sig}: cleaned up", file=sys.stderr)
        return rc_
    st = r.play
    say(
        f"navd replay: {st.chunks} chunks, {st.bytes} bytes, {st.recorded_s:.1f} s recorded "
        f"in {st.wall_s:.1f} s (x{st.recorded_s / st.wall_s if st.wall_s else 0:.1f}); "
        f"lateness p50 {st.percentile(50) * 1e3:.2f} ms, p99 {st.percentile(99) * 1e3:.2f} ms; "
        f"{'all bytes read' if r.drained else 'NOT all bytes were read'}"
    )
    if r.stopped_why:
        return fail(f"stopped: {r.stopped_why}", 1)
    if r.returncode not in (None, 0):
        return fail(f"the daemon exited with {r.returncode}:\n{r.daemon_log_tail}", 1)
    if track is not None:
        say(f"navd replay: the daemon sent {track.sample.n} solutions")
        for reason in r.daemon_reasons:
            say(f"  why: {reason}")
        for path in args.track:
            say(f"track: {path} (the daemon's solutions)")
        if args.plot:
            try:
                from navd.plot import plot_replay
                from navd.replay.inprocess import Products

                res = replay_in_process(rc.config, inp.chunks(), products=Products())
                res.solutions = track.sample.items()
                plot_replay(res, args.plot, truth=truth,
                            title="navd replay: the daemon's track via ptys")
                say(f"plot: {args.plot}")
            except (OSError, ValueError) as exc:
                return fail(str(exc), 1)
        if not track.positions:
            why = _why(r.daemon_reasons) if r.daemon_reasons else "see --daemon-log"
            return fail(f"no position solution from the daemon: {why}", 1)
    return 0 if r.drained else 1
