"""``navd replay --speed max``: a recording through the daemon's own loop, in process.

The chunks go through :class:`navd.pipeline.Pipeline` (the very decoders, arrival order,
tracker and formatters ``navd run`` uses) as fast as the machine goes; a
:class:`ReplayCollector` listener takes what the loop produces as it comes. A pure function
of the recorded ``(port, bytes, t_rx)`` chunks, so two replays give byte-identical track
and output files (the decoders do not depend on the chunking).

Where the products go is a :class:`Products`: :class:`MemoryProducts` (the default) keeps
every solution, fix and output byte in :class:`ReplayResult` (tests, benches, the identity
pin); ``navd replay`` passes one that writes its files as the loop goes
(:class:`navd.replay.products.FileProducts`), so a replay's memory does not grow with the
dive. Whatever the products, the collector keeps only what is bounded: the counts of the
summary, each port's timeline in at most :data:`MAX_BINS` time bins, a decimated sample
of each track for the plot (:class:`Sample`), the error against a truth accumulated as it
goes, and the fix decisions until they are final.
"""

from __future__ import annotations

import math
import operator
import os
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import drivers
from drivers.messages import DvlVelocity, Message, UsblFix
from navd.capture import read_manifest
from navd.config import Config
from navd.pipeline import Listener, Pipeline, make_tracker, tracker_config
from navd.replay.input import config_from_manifest
from navd.replay.stopping import StopRequest, Terminated
from navd.solution import FixRecord, Solution
from navd.tracker import DeadReckoningTracker, Tracker
from navd.tracks import fix_key, track_errors

T = TypeVar("T")

#: a port's timeline never holds more time bins than this (their width doubles)
MAX_BINS = 2048
#: the first bin width (s)
BIN0_S = 0.05
#: the plot's sample of a track keeps at most twice this many points
SAMPLE_CAP = 2_500
#: the interval bucket of messages that came together (no time between them)
ZERO = -(1 << 30)
#: a raw USBL telegram is kept this long (s of receive time) for the decision made on it
RAW_KEEP_S = 600.0
#: the tracker's decisions are taken out of its fix log this often (s of dive), those that
#: are final handed to the products: each pass asks the tracker which are still undecided
#: (a walk of its history), so not at every solution
DRAIN_EVERY_S = 10.0


# --------------------------------------------------------------------------- bounded series


class Sample(Generic[T]):
    """Every ``stride``-th item of a stream, the stride doubling whenever ``2 * cap``
    items are held, plus the newest item: a plot's worth of a track of any length."""

    def __init__(self, cap: int = SAMPLE_CAP) -> None:
        self.cap = cap
        self.stride = 1
        self.n = 0
        self.kept: list[T] = []
        self.last: T | None = None

    def add(self, item: T) -> None:
        if self.n % self.stride == 0:
            self.kept.append(item)
            if len(self.kept) >= 2 * self.cap:
                self.kept = self.kept[::2]
                self.stride *= 2
        self.n += 1
        self.last = item

    def items(self) -> list[T]:
        """The kept items in order, the newest last (also when the stride skipped it)."""
        if self.last is not None and (not self.kept or self.kept[-1] is not self.last):
            return [*self.kept, self.last]
        return list(self.kept)

    def __len__(self) -> int:
        return self.n


class Bins:
    """Counts per time bin from ``t0``: ``add(t, n)``; the bin width starts at
    :data:`BIN0_S` and doubles (adjacent bins merged) to keep at most :data:`MAX_BINS`."""

    def __init__(self, t0: float) -> None:
        self.t0 = t0
        self.width = BIN0_S
        self.counts: list[int] = []

    def add(self, t: float, n: int = 1) -> None:
        i = int((t - self.t0) / self.width) if t > self.t0 else 0
        if i < len(self.counts):
            self.counts[i] += n
            return
        while i >= MAX_BINS:
            c = self.counts
            if len(c) % 2:
                c.append(0)
            self.counts = [c[k] + c[k + 1] for k in range(0, len(c), 2)]
            self.width *= 2.0
            i //= 2
        if i >= len(self.counts):
            self.counts.extend([0] * (i + 1 - len(self.counts)))
        self.counts[i] += n


@dataclass
class PortTimeline:
    """Per port, as the plot's timeline draws it (recorded time): how many messages and
    decoder errors in each time bin, the first and last message, the gaps between
    messages (at least 1 s and 4 typical intervals long; only the longest :data:`MAX_GAPS`
    kept) and the spread of the intervals (quarter octaves, for their median)."""

    t0: float
    messages: Bins = field(init=False)
    errors: Bins = field(init=False)
    n_messages: int = 0
    n_errors: int = 0
    first: float | None = None
    last: float | None = None
    gaps: list[tuple[float, float]] = field(default_factory=list)
    intervals: dict[int, int] = field(default_factory=dict)

    MAX_GAPS = 1000

    def __post_init__(self) -> None:
        self.messages = Bins(self.t0)
        self.errors = Bins(self.t0)
        self._floor = 1.0  # gaps shorter than this are not kept: 4 typical intervals, >= 1 s
        self._n_iv = 0

    def on_messages(self, t: float, n: int) -> None:
        b = self.messages  # Bins.add's usual case (a bin that exists) inline: per chunk
        i = int((t - b.t0) / b.width) if t > b.t0 else 0
        if i < len(b.counts):
            b.counts[i] += n
        else:
            b.add(t, n)
        self.n_messages += n
        iv = self.intervals
        zero = n - 1  # the messages of one chunk: no time between them
        last = self.last
        if last is None:
            self.first = t
            self.last = t
        elif t > last:
            dt = t - last
            m, e = math.frexp(dt)  # dt = m 2^e, m in [0.5, 1): a quarter-octave bucket
            k = 4 * e + int(8.0 * m) - 4
            iv[k] = iv.get(k, 0) + 1
            self._n_iv += 1
            if self._n_iv & 1023 == 0:
                self._floor = max(1.0, 4.0 * (self.typical_interval() or 0.0))
            if dt >= self._floor:
                self.gaps.append((last, dt))
                if len(self.gaps) > 2 * self.MAX_GAPS:
                    self.gaps.sort(key=lambda g: -g[1])
                    del self.gaps[self.MAX_GAPS:]
                    self.gaps.sort()
            self.last = t
        else:
            zero += 1
        if zero:
            iv[ZERO] = iv.get(ZERO, 0) + zero

    def on_errors(self, t: float, n: int) -> None:
        self.errors.add(t, n)
        self.n_errors += n

    def median_interval(self) -> float | None:
        """The median interval between messages (s, to a quarter octave), None if < 2."""
        return self.interval_quantile(0.5)

    def typical_interval(self) -> float | None:
        """The typical interval between messages: their 75th percentile, which a burst of
        messages per frame (a USBL's heading and fix lines, a GNSS epoch's GGA, RMC and
        ZDA) does not shorten the way it does the median (s, to a quarter octave)."""
        return self.interval_quantile(0.75)

    def interval_quantile(self, q: float) -> float | None:
        """The ``q`` quantile of the intervals between messages (s, to a quarter octave),
        None with fewer than two messages."""
        total = sum(self.intervals.values())
        if total == 0:
            return None
        acc = 0
        for k in sorted(self.intervals):
            acc += self.intervals[k]
            if acc >= q * total:
                # bucket k holds m 2^e with 4e + floor(8m) - 4 = k: its middle
                e, r = divmod(k, 4)
                return 0.0 if k == ZERO else (0.5 + (r + 0.5) / 8.0) * 2.0**e
        return None


@dataclass
class PlotFix:
    """A fix as the plot draws it: where, its depth (the raw telegram's), whose and the
    decision (None: none recorded)."""

    t_valid: float
    lat_deg: float
    lon_deg: float
    depth_m: float | None
    beacon_id: int | None
    accepted: bool | None


def plot_fix(rec: FixRecord | UsblFix, raw: UsblFix | None = None) -> PlotFix:
    """A raw :class:`UsblFix`, or a tracker's decision completed by the telegram it was
    made on (its depth)."""
    if isinstance(rec, UsblFix):
        depth, acc = rec.depth_m, None
    else:
        depth = raw.depth_m if raw is not None else None
        acc = None if rec.accepted is None else bool(rec.accepted)
    return PlotFix(float(rec.t_valid), float(rec.lat_deg), float(rec.lon_deg), depth,
                   rec.beacon_id, acc)


@dataclass
class PlotData:
    """What the plot draws, bounded (:class:`Sample`) whatever the dive's length."""

    solutions: Sample[Solution] = field(default_factory=Sample)
    dr: Sample[Solution] | None = None
    smoothed: Sample[Solution] = field(default_factory=Sample)
    fixes: Sample[PlotFix] = field(default_factory=Sample)  # the decisions
    raw_fixes: Sample[PlotFix] = field(default_factory=Sample)  # the telegrams


class TruthErrors:
    """The horizontal error of a track against a simulator truth, accumulated as the
    solutions come (:func:`navd.tracks.track_errors` on batches, the truth read as far as
    the batch needs and forgotten :data:`KEEP_S` behind it): RMS, max and count as
    :func:`navd.tracks.horizontal_errors` gives them for the whole track."""

    BATCH = 256
    KEEP_S = 60.0

    COLUMNS = ("t_unix", "lat_deg", "lon_deg")

    @classmethod
    def check(cls, path: str | os.PathLike[str]) -> None:
        """ValueError unless ``path`` is a CSV whose header names :data:`COLUMNS`."""
        try:
            with open(path, encoding="utf-8") as f:
                head = f.readline().strip().split(",")
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"--truth {path}: cannot read it: {exc}") from None
        missing = [c for c in cls.COLUMNS if c not in head]
        if missing:
            raise ValueError(f"--truth {path}: no column {', '.join(missing)} in its header "
                             "(a simulator truth.csv has t_unix, lat_deg, lon_deg, depth_m)")

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.check(path)
        self._f = open(path, encoding="utf-8")  # noqa: SIM115 - closed in result()
        head = self._f.readline().strip().split(",")
        self._cols = [head.index(c) for c in self.COLUMNS]
        self._depth_col = head.index("depth_m") if "depth_m" in head else None
        self._rows: list[tuple[float, ...]] = []
        self._eof = False
        self._batch: list[Solution] = []
        self.sum2 = 0.0
        self.max = 0.0
        self.n = 0

    def add(self, sol: Solution) -> None:
        if sol.lat_deg is not None and sol.lon_deg is not None:
            self._batch.append(sol)
            if len(self._batch) >= self.BATCH:
                self._flush()

    def _read_until(self, t: float) -> None:
        cols = [*self._cols] + ([self._depth_col] if self._depth_col is not None else [])
        pick = operator.itemgetter(*cols)
        upto = max(max(cols), 2) + 1  # the columns after the last one read stay unsplit
        rows = self._rows
        while not self._eof and (not rows or rows[-1][0] < t):
            lines = self._f.readlines(1 << 18)  # a few thousand rows
            if not lines:
                self._eof = True
                break
            for line in lines:
                v = line.split(",", upto)
                if len(v) >= 3:
                    rows.append(tuple(map(float, pick(v))))

    def _flush(self) -> None:
        import numpy as np

        batch, self._batch = self._batch, []
        if not batch:
            return
        self._read_until(max(s.t_valid for s in batch))
        lo = min(s.t_valid for s in batch) - self.KEEP_S
        k = 0
        while k + 1 < len(self._rows) and self._rows[k + 1][0] < lo:
            k += 1
        del self._rows[:k]
        if not self._rows:
            return
        arr = np.array(self._rows, dtype=float)
        tr = {"t_unix": arr[:, 0], "lat_deg": arr[:, 1], "lon_deg": arr[:, 2]}
        if arr.shape[1] > 3:
            tr["depth_m"] = arr[:, 3]
        e = track_errors(batch, tr)
        if e is not None:
            h = e["horizontal_m"]
            self.sum2 += float(np.sum(h**2))
            self.max = max(self.max, float(np.max(h)))
            self.n += len(h)

    def result(self) -> tuple[float, float, int] | None:
        """(RMS, max, count), None when no solution falls in the truth's span."""
        self._flush()
        self._f.close()
        return (math.sqrt(self.sum2 / self.n), self.max, self.n) if self.n else None


# --------------------------------------------------------------------------- products


class Products:
    """Where a replay's products go as the loop makes them: every solution (and the dead
    reckoning's beside it, and the smoothed track at the end), every output target's
    bytes, every raw USBL telegram and, in the tracker's fix-log order, every decision on
    a fix once it is final. This one keeps nothing."""

    def solution(self, sol: Solution) -> None:
        """A solution of the configured tracker."""

    def dr_solution(self, sol: Solution) -> None:
        """A solution of the paper's dead reckoning run beside it."""

    def smoothed(self, sol: Solution) -> None:
        """A solution of the smoothed track (after the last chunk, in time order)."""

    def output(self, target: str, data: bytes) -> None:
        """Bytes the output target ``target`` would have been sent."""

    def raw_fix(self, fix: UsblFix) -> None:
        """A USBL telegram as received."""

    def fix(self, rec: FixRecord, raw: UsblFix | None) -> None:
        """The tracker's final decision on a fix, with the telegram it was made on."""


class MemoryProducts(Products):
    """Everything kept in lists (what :class:`ReplayResult` returns)."""

    def __init__(self, targets: Iterable[str] = ()) -> None:
        self.solutions: list[Solution] = []
        self.dr_solutions: list[Solution] = []
        self.smoothed_solutions: list[Solution] = []
        self.outputs: dict[str, bytearray] = {name: bytearray() for name in targets}
        self.usbl_fixes: list[UsblFix] = []
        self.fix_records: list[FixRecord] = []

    def solution(self, sol: Solution) -> None:
        self.solutions.append(sol)

    def dr_solution(self, sol: Solution) -> None:
        self.dr_solutions.append(sol)

    def smoothed(self, sol: Solution) -> None:
        self.smoothed_solutions.append(sol)

    def output(self, target: str, data: bytes) -> None:
        self.outputs.setdefault(target, bytearray()).extend(data)

    def raw_fix(self, fix: UsblFix) -> None:
        self.usbl_fixes.append(fix)

    def fix(self, rec: FixRecord, raw: UsblFix | None) -> None:
        self.fix_records.append(rec)


# --------------------------------------------------------------------------- the result


@dataclass
class ReplayResult:
    """What a replay produced. ``solutions``, ``outputs``, ``usbl_fixes``,
    ``fix_records``, ``smoothed`` and ``dr_solutions`` hold everything with
    :class:`MemoryProducts` and are empty (or None) with products written as they come;
    the counts, the timeline and ``plot`` are there either way."""

    solutions: list[Solution]
    outputs: dict[str, bytearray]
    usbl_fixes: list[UsblFix]
    stats: dict[str, dict[str, Any]]
    messages: dict[str, int]
    timeline: dict[str, PortTimeline]
    t_first: float | None
    t_last: float | None
    wall_s: float
    tracker: Tracker
    chunks: int = 0
    #: the tracker's decision on each USBL fix (empty for the paper's dead reckoning)
    fix_records: list[FixRecord] = field(default_factory=list)
    smoothed: list[Solution] | None = None
    #: the paper's dead reckoning on the same messages, when the tracker is another one
    dr_solutions: list[Solution] | None = None
    #: per port, the frames its DVL velocities came in (instrument, ship, earth)
    dvl_frames: dict[str, set[str]] = field(default_factory=dict)
    #: why there was no solution, or what was refused (navd.diagnosis), at the end
    diagnosis: list[str] = field(default_factory=list)
    #: solutions per mode, solutions with a position, smoothed solutions
    modes: dict[str, int] = field(default_factory=dict)
    positions: int = 0
    n_smoothed: int = 0
    #: USBL telegrams received; the tracker's decisions (None: it records none)
    fixes_received: int = 0
    fix_decisions: tuple[int, int] | None = None
    plot: PlotData = field(default_factory=PlotData)
    #: (RMS, max, count) of the horizontal error against the truth given, if any
    truth_errors: tuple[float, float, int] | None = None
    #: the signal that stopped the replay before the end of its input (SIGINT, SIGTERM)
    interrupted: str | None = None

    @property
    def duration_s(self) -> float:
        if self.t_first is None or self.t_last is None:
            return 0.0
        return self.t_last - self.t_first

    @property
    def speed_x(self) -> float:
        return self.duration_s / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def total_messages(self) -> int:
        return sum(self.messages.values())

    @property
    def n_solutions(self) -> int:
        return sum(self.modes.values())

    def fixes_accepted(self) -> tuple[int | None, int | None]:
        """(accepted, rejected) from the tracker's fix records, (None, None) when it kept
        none for the fixes it received (the paper's dead reckoning)."""
        acc, rej = self.fix_decisions or (0, 0)
        if acc + rej == 0 and self.fixes_received:
            return None, None
        return acc, rej


# --------------------------------------------------------------------------- the collector


class ReplayCollector(Listener):
    """Takes what the loop produces (module doc) and hands it to ``products``; with
    ``dead_reckoning`` the paper's tracker is fed the same messages beside the configured
    one. ``truth``: a simulator truth the forward track's error is accumulated against."""

    def __init__(self, pipeline: Pipeline, dead_reckoning: DeadReckoningTracker | None,
                 products: Products | None = None,
                 truth: str | os.PathLike[str] | None = None, plot: bool = True) -> None:
        self.pipeline = pipeline
        self.products = products if products is not None else MemoryProducts(pipeline.targets)
        self.timeline: dict[str, PortTimeline] = {}
        self.counts = dict.fromkeys(pipeline.decoders, 0)
        kind = {n: drivers.sensor_kind(p.driver, p.options) for n, p in pipeline.ports.items()}
        self._usbl_ports = {n for n, k in kind.items() if k == "usbl"}
        self._dvl_ports = {n for n, k in kind.items() if k == "dvl"}
        self._watched = self._usbl_ports | self._dvl_ports  # whose messages it looks into
        self.dr = dead_reckoning
        self.dvl_frames: dict[str, set[str]] = {}
        self.modes: dict[str, int] = {}
        self.positions = 0
        self.plot = PlotData(dr=Sample() if dead_reckoning is not None else None)
        self.sampling = plot  # the plot's samples filled (a bounded few MB) or left empty
        self.truth = TruthErrors(truth) if truth is not None else None
        self.t0: float | None = None
        # fixes: the telegrams of the last RAW_KEEP_S by key, decisions not yet final
        self.fixes_received = 0
        self._raw: dict[tuple[float, int], UsblFix] = {}
        self._raw_order: deque[tuple[float, tuple[float, int]]] = deque()
        self._pending: deque[FixRecord] = deque()
        self._decisions = [0, 0]
        self._records = hasattr(pipeline.tracker, "fix_log") and not isinstance(
            pipeline.tracker.fix_log, tuple)
        self._next_drain = -math.inf

    def _port_timeline(self, port: str, t: float) -> PortTimeline:
        if self.t0 is None:
            self.t0 = t
            self.timeline = {n: PortTimeline(t) for n in self.pipeline.decoders}
        return self.timeline[port]

    def on_messages(self, port: str, t_rx: float, msgs: list[Message]) -> None:
        n = len(msgs)
        self.counts[port] += n
        tl = self.timeline[port] if self.t0 is not None else self._port_timeline(port, t_rx)
        tl.on_messages(t_rx, n)
        if port in self._watched:
            if port in self._usbl_ports:
                for m in msgs:
                    if type(m) is UsblFix:
                        self._on_raw_fix(m)
            if port in self._dvl_ports:
                for m in msgs:
                    if type(m) is DvlVelocity:
                        self.dvl_frames.setdefault(port, set()).add(m.vel_frame)
        if self.dr is not None:
            on_message, keep = self.dr.on_message, self.products.dr_solution
            sample = self.plot.dr if self.sampling else None
            for m in msgs:
                for s in on_message(m):
                    keep(s)
                    if sample is not None:
                        sample.add(s)

    def on_solution(self, sol: Solution, outputs: list[tuple[str, bytes]]) -> None:
        self.products.solution(sol)
        self.modes[sol.mode] = self.modes.get(sol.mode, 0) + 1
        if sol.lat_deg is not None:
            self.positions += 1
        if self.sampling:
            self.plot.solutions.add(sol)
        if self.truth is not None:
            self.truth.add(sol)
        for target, data in outputs:
            self.products.output(target, data)
        if self._records and sol.t_valid >= self._next_drain:
            self.drain_due(sol.t_valid)

    def on_error(self, port: str, t_rx: float, n: int) -> None:
        self._port_timeline(port, t_rx).on_errors(t_rx, n)

    # ------------------------------------------------------------------ fixes

    def _on_raw_fix(self, m: UsblFix) -> None:
        self.fixes_received += 1
        self.products.raw_fix(m)
        if self.sampling:
            self.plot.raw_fixes.add(plot_fix(m))
        key = fix_key(m)
        self._raw[key] = m
        self._raw_order.append((m.t_rx, key))
        horizon = m.t_rx - RAW_KEEP_S
        if self._pending:
            horizon = min(horizon, self._pending[0].t_rx - RAW_KEEP_S)
        while self._raw_order and self._raw_order[0][0] < horizon:
            _t, old = self._raw_order.popleft()
            if old in self._raw and self._raw[old].t_rx < horizon:
                del self._raw[old]

    def drain_due(self, t: float) -> None:
        """:meth:`drain_fixes` when :data:`DRAIN_EVERY_S` have passed since the last
        pass (``t``: a solution's ``t_valid`` or a chunk's ``t_rx``)."""
        if self._records and t >= self._next_drain:
            self.drain_fixes()
            self._next_drain = t + DRAIN_EVERY_S

    def drain_fixes(self, final: bool = False) -> None:
        """Take the decisions out of the tracker's fix log (all but its newest, which its
        status reads) and hand those that are final to the products, in the log's order:
        a decision is final once its fix has left the filter's history (the tracker's
        ``undecided()``; all of them at the end, ``final``)."""
        if not self._records:
            return
        log: Any = self.pipeline.tracker.fix_log
        pend = self._pending
        if final:
            pend.extend(log)
        elif len(log) > 1:
            n = len(log) - 1
            if isinstance(log, deque):
                for _ in range(n):
                    pend.append(log.popleft())
            else:
                pend.extend(log[:n])
                del log[:n]
        if not pend:
            return
        undecided: Callable[[], set[int]] | None = getattr(
            self.pipeline.tracker, "undecided", None)
        busy = undecided() if undecided is not None and not final else set()
        while pend and id(pend[0]) not in busy:
            rec = pend.popleft()
            raw = self._raw.get(fix_key(rec))
            self._decisions[0 if rec.accepted else 1] += 1
            self.products.fix(rec, raw)
            if self.sampling:
                self.plot.fixes.add(plot_fix(rec, raw))


class Progress:
    """A tqdm bar on a terminal (messages, simulated time, x real time); silent otherwise."""

    def __init__(self, total_s: float | None, enabled: bool | None = None) -> None:
        if enabled is None:
            enabled = sys.stderr.isatty()
        self.bar: Any = None
        self._last = 0.0
        if enabled:
            try:
                from tqdm import tqdm
            except ImportError:
                return
            self.bar = tqdm(
                total=round(total_s or 0.0, 1) or None,
                unit="s",
                unit_scale=False,
                desc="replay",
                file=sys.stderr,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s "
                "[{elapsed}<{remaining}{postfix}]",
            )

    def update(self, sim_s: float, messages: int, wall_s: float) -> None:
        if self.bar is None or wall_s - self._last < 0.2:
            return
        self._last = wall_s
        self.bar.n = round(sim_s, 1)
        self.bar.set_postfix_str(f"{messages} msgs, x{sim_s / wall_s if wall_s else 0:.0f}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def replay_in_process(
    config: Config,
    chunks: Iterable[tuple[str, bytes, float]],
    tracker: Tracker | None = None,
    progress: Progress | None = None,
    dead_reckoning: bool = True,
    smooth: bool = False,
    products: Products | None = None,
    truth: str | os.PathLike[str] | None = None,
    stop: StopRequest | None = None,
    plot: bool = True,
    say: Callable[[str], None] | None = None,
    listeners: Iterable[Listener] = (),
) -> ReplayResult:
    """Feed ``(port, data, t_rx)`` chunks through a fresh :class:`~navd.pipeline.Pipeline`
    and hand what it makes to ``products`` (default :class:`MemoryProducts`: all of it in
    the result); ``smooth``: the fusion filter keeps its steps for the smoothed track,
    which goes to the products after the last chunk. With ``dead_reckoning`` and a tracker
    that is not the paper's dead reckoning, a :class:`~navd.tracker.DeadReckoningTracker`
    is fed the same messages beside it, for comparison (``dr_solutions``). ``truth``: the
    forward track's error against it (``truth_errors``). ``stop``: a signal it notes ends
    the loop before the next chunk (``interrupted``), the products completed up to
    there. ``plot``: keep the plot's bounded samples (``plot``; False: none). ``say``:
    where to tell that the smoothing starts (its backward pass is silent for minutes on a
    long dive). ``listeners`` are added to the pipeline too (e.g. :mod:`navd.dive` keeps
    the decoded messages)."""
    p = Pipeline(config, tracker=tracker or make_tracker(config, smooth=smooth),
                 listeners=listeners)
    beside = None
    if dead_reckoning and type(p.tracker) is not DeadReckoningTracker:
        beside = DeadReckoningTracker(tracker_config(config))
    keep = products if products is not None else MemoryProducts(p.targets)
    col = ReplayCollector(p, beside, keep, truth, plot)
    p.add_listener(col)
    # the loop's two stages, as the daemon calls them (one call less per chunk than feed)
    decoders, decode, track = p.decoders, p.decode, p.track
    t_first: float | None = None
    t_last: float | None = None
    n_chunks = 0
    wall0 = time.perf_counter()
    interrupted: str | None = None
    for port, data, t_rx in chunks:
        if stop is not None and stop.signum is not None:
            interrupted = stop.name
            break
        if port not in decoders:
            continue
        n_chunks += 1
        if t_first is None:
            t_first = t_rx
        t_last = t_rx
        msgs = decode(port, data, t_rx)
        if msgs:  # most chunks complete nothing
            for msg in msgs:
                track(port, msg)
        if not n_chunks & 511:
            col.drain_due(t_rx)
            if progress is not None:
                progress.update(t_rx - t_first, sum(col.counts.values()),
                                time.perf_counter() - wall0)
    p.finish()
    if col.t0 is None:
        col.timeline = {n: PortTimeline(t_first or 0.0) for n in decoders}
    tr = p.tracker
    col.drain_fixes(final=True)
    if stop is not None and stop.signum is not None:  # noted after the last chunk
        interrupted = stop.name
    n_smoothed = 0
    if smooth and interrupted is None:
        smoothed: Iterator[Solution] | None = None
        it = getattr(tr, "iter_smoothed", None)
        if it is not None:
            smoothed = it()
        elif hasattr(tr, "smoothed"):
            smoothed = iter(tr.smoothed() or ())
        if say is not None:
            say(f"navd replay: smoothing (the forward pass is done: "
                f"{sum(col.modes.values()):,} solutions)")
        deferring = stop.deferring if stop is not None else False
        if stop is not None:  # the backward pass has no chunks to stop between: it raises
            stop.deferring = False
        try:
            for s in smoothed or ():
                keep.smoothed(s)
                if plot:
                    col.plot.smoothed.add(s)
                n_smoothed += 1
        except (KeyboardInterrupt, Terminated):
            if stop is None:
                raise
            interrupted = stop.name
        finally:
            if stop is not None:
                stop.deferring = deferring
    wall = time.perf_counter() - wall0
    from navd.diagnosis import diagnose, snapshot

    reasons = diagnose(snapshot(p, t_last, live=False)) if t_last is not None else [
        "no data: the input has no chunk for the configured ports"]
    mem = keep if isinstance(keep, MemoryProducts) else None
    return ReplayResult(
        solutions=mem.solutions if mem else [],
        outputs=mem.outputs if mem else {},
        usbl_fixes=mem.usbl_fixes if mem else [],
        stats={n: d.stats.as_dict() for n, d in decoders.items()},
        messages=col.counts,
        timeline=col.timeline,
        t_first=t_first,
        t_last=t_last,
        wall_s=wall,
        tracker=tr,
        chunks=n_chunks,
        fix_records=mem.fix_records if mem else [],
        smoothed=((mem.smoothed_solutions if mem else []) or None) if smooth else None,
        dr_solutions=(mem.dr_solutions if mem else []) if beside is not None else None,
        dvl_frames=col.dvl_frames,
        diagnosis=reasons,
        modes=col.modes,
        positions=col.positions,
        n_smoothed=n_smoothed,
        fixes_received=col.fixes_received,
        fix_decisions=(col._decisions[0], col._decisions[1]) if col._records else None,
        plot=col.plot,
        truth_errors=col.truth.result() if col.truth is not None else None,
        interrupted=interrupted,
    )


def replay_capture(
    directory: str | os.PathLike[str], config: Config | None = None
) -> Iterator[tuple[Solution, list[tuple[str, bytes]]]]:
    """A capture directory through a fresh pipeline, in process, as fast as possible:
    each solution with its outputs."""
    from navd.capture import iter_merged

    cfg = config_from_manifest(read_manifest(directory), config)
    yield from Pipeline(cfg).run(
        (port, chunk.data, chunk.t_rx) for port, chunk in iter_merged(directory)
    )
