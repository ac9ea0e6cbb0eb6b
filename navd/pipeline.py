"""The one loop shared by ``navd run`` and ``navd replay``: decode -> track -> format.

::

    (port, bytes, t_rx) --decode--> [message] --track--> [Solution] --format--> [(target, bytes)]
                           |            |                                |
                        on_error    on_messages                     on_solution   (listeners)

Everything here is a pure function of the sequence of ``(port, data, t_rx)`` chunks it is
fed (and of the port events it is told about): no clock, no socket, no sleep. What the
loop produces goes to its :class:`Listener` objects, the way python-can's ``Notifier``
hands messages to ``Listener`` s: the daemon's listener sends the bytes to the outputs and
logs port events; replay's collects the track. The daemon splits the loop at its queue
(:meth:`Pipeline.decode` in the port readers, :meth:`Pipeline.track` in the tracker task);
replay calls :meth:`Pipeline.feed`, which is both.

Ordering: messages from different ports reach the tracker in *arrival order*, i.e. in the
order their chunks were fed (a message is complete when its last byte arrives). The
capture records the chunks with strictly increasing stamps (:class:`navd.clock.Clock`),
so :func:`navd.capture.iter_merged` replays them in exactly the order the daemon processed
them. Re-ordering by ``t_valid`` (sensor latencies, USBL fixes arriving seconds late) is
the fusion filter's job, not this module's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import drivers
from drivers.base import Decoder
from drivers.messages import Message
from navd.config import Config
from navd.health import HealthMonitor, refusals
from navd.outputs import Formatter, RateLimiter, build_formatter, is_ticked
from navd.solution import ShipPose, Solution
from navd.tracker import Tracker, TrackerConfig

#: decoder counters that count as errors (:meth:`Listener.on_error`)
ERROR_FIELDS = ("checksum_errors", "length_errors", "parse_errors")


@dataclass(frozen=True, slots=True)
class SourceEvent:
    """A port changed state (``"open"`` / ``"down"``, with the reason): the daemon's
    sources report it, the pipeline puts it in the health (status) and hands it to the
    listeners (the daemon's logs it)."""

    port: str
    state: str
    t: float
    reason: str | None = None


class Listener:
    """Receives what the pipeline produces; override the hooks you need (the others cost
    nothing: the pipeline calls only overridden ones)."""

    def on_messages(self, port: str, t_rx: float, msgs: list[Message]) -> None:
        """The messages the chunk read from ``port`` at ``t_rx`` completed (in order,
        before the tracker gets them; one call per chunk, not per message)."""

    def on_solution(self, sol: Solution, outputs: list[tuple[str, bytes]]) -> None:
        """A solution and the ``(target name, bytes)`` formatted for it (targets whose rate
        limit let it through)."""

    def on_source_event(self, event: SourceEvent) -> None:
        """A port opened or went down."""

    def on_error(self, port: str, t_rx: float, n: int) -> None:
        """The chunk read from ``port`` at ``t_rx`` made its decoder count ``n`` new errors
        (checksum, length or parse: :data:`ERROR_FIELDS`)."""


def make_tracker(config: Config, *, smooth: bool = False) -> Tracker:
    """The tracker the configuration asks for (``filter.kind``); with ``smooth`` the fusion
    filter keeps its final steps for :meth:`~navd.fusion.filter.FusionTracker.smoothed`."""
    from navd import tracker as tracker_mod

    tcfg = tracker_config(config)
    if config.filter.kind == "fusion":
        from navd.fusion.filter import FusionTracker

        fusion = config.filter.fusion_config()
        if smooth and not fusion.record_for_smoother:
            fusion = dataclasses.replace(fusion, record_for_smoother=True)
        return FusionTracker(tcfg, fusion)
    return tracker_mod.DeadReckoningTracker(tcfg)


def tracker_config(config: Config) -> TrackerConfig:
    """Map navd's configuration onto :class:`navd.tracker.TrackerConfig`: the mounting of
    each sensor port goes to the field of its driver's sensor kind (``drivers.REGISTRY``;
    the first enabled port of a kind wins; a GNSS port with ``antenna: vehicle`` gives
    the vehicle's own antenna), the vehicle's beacon id and geoid separation,
    and the filter's DVL gap."""
    fields = {f.name for f in dataclasses.fields(TrackerConfig)}
    kwargs: dict[str, Any] = {}
    for port in config.ports.values():
        kind = drivers.sensor_kind(port.driver, port.options)
        if port.enabled and kind in fields and kind not in kwargs:
            kwargs[kind] = port.mounting
        if port.enabled and kind == "gnss" and port.options.get("antenna") == "vehicle":
            kwargs.setdefault("vehicle_gnss", port.mounting)  # the vehicle's own antenna
    if config.vehicle.usbl_beacon_id is not None:
        kwargs["usbl_beacon_id"] = config.vehicle.usbl_beacon_id
    kwargs["geoid_sep_m"] = config.vehicle.geoid_sep_m
    kwargs["vehicle_kind"] = config.vehicle.kind
    kwargs["dvl_max_gap_s"] = config.filter.max_dvl_gap_s
    return TrackerConfig(**kwargs)


def _hooks(listeners: Sequence[Listener], name: str) -> list[Callable[..., None]]:
    """The bound ``name`` hooks of the listeners that override it."""
    base = getattr(Listener, name)
    return [getattr(x, name) for x in listeners if getattr(type(x), name) is not base]


class Pipeline:
    """Decoders -> ordered messages -> tracker -> solutions -> formatted outputs.

    ``Pipeline(config)`` builds one decoder per enabled port (``drivers.make_decoder``
    with the port's options and latency), the tracker (:func:`make_tracker`, or
    ``tracker=``), the per-sensor :class:`HealthMonitor`, and one formatter + rate limiter
    per output target. ``now`` is the latest ``t_rx`` fed (the pipeline's only notion of
    time).
    """

    def __init__(
        self,
        config: Config,
        tracker: Tracker | None = None,
        *,
        assume_open: bool = True,
        listeners: Iterable[Listener] = (),
    ) -> None:
        self.config = config
        self.ports = {n: p for n, p in config.ports.items() if p.enabled}
        self.decoders: dict[str, Decoder] = {
            name: drivers.make_decoder(p.driver, **p.decoder_options())
            for name, p in self.ports.items()
        }
        self.health = HealthMonitor({n: p.timeout_s for n, p in self.ports.items()})
        for name, dec in self.decoders.items():
            self.health.attach_stats(name, dec.stats)
        self.tracker: Tracker = tracker if tracker is not None else make_tracker(config)
        self.targets = {t.name: t for t in config.outputs.targets}
        self.formatters: dict[str, Formatter] = {
            name: build_formatter(t, config.vehicle.name) for name, t in self.targets.items()
        }
        self._limiters = {
            name: RateLimiter(
                rate if (rate := getattr(t, "max_rate_hz", None)) is not None
                else config.outputs.max_rate_hz
            )
            for name, t in self.targets.items()
        }
        self._wants_sensors = any(f.wants_sensors for f in self.formatters.values())
        #: the targets that place the vehicle relative to the ship (TTM, ...): they get the
        #: tracker's ship pose at each solution's time (:meth:`Tracker.ship_pose`)
        self._wants_ship = {
            n for n, f in self.formatters.items() if getattr(f, "wants_ship", False)
        }
        #: the targets sent on the daemon's clock (:meth:`tick_outputs`), not per solution
        self.ticked = {n: f for n, f in self.formatters.items() if is_ticked(f)}
        self._per_solution = {n: f for n, f in self.formatters.items() if n not in self.ticked}
        #: replay has no port states: a port counts as open from its first chunk on (the
        #: daemon passes False and reports the real states from its sources)
        self.assume_open = assume_open
        #: the status reports ``no_fix`` once the last solution is older than this: the
        #: fusion filter steps at least every ``dvl_absent_s`` while the IMU or DVL talks
        self.solution_timeout_s = max(2.0, 2.0 * config.filter.dvl_absent_s)
        self.now: float | None = None
        self.messages_tracked = 0
        self.solutions = 0
        self.last_solution: Solution | None = None
        self.listeners: list[Listener] = list(listeners)
        self._errors = dict.fromkeys(self.decoders, 0)
        #: per port, what a chunk touches: its health and its decoder (one lookup a chunk)
        self._parts = {n: (self.health.sensors[n], d) for n, d in self.decoders.items()}
        self._rehook()

    def add_listener(self, listener: Listener) -> None:
        self.listeners.append(listener)
        self._rehook()

    def remove_listener(self, listener: Listener) -> None:
        self.listeners.remove(listener)
        self._rehook()

    def _rehook(self) -> None:
        ls = self.listeners
        self._on_messages = _hooks(ls, "on_messages")
        self._on_solution = _hooks(ls, "on_solution")
        self._on_source_event = _hooks(ls, "on_source_event")
        self._on_error = _hooks(ls, "on_error")

    # ------------------------------------------------------------------ the loop

    def decode(self, port: str, data: bytes, t_rx: float) -> list[Message]:
        """Bytes read from ``port`` at ``t_rx`` -> the messages they complete."""
        now = self.now
        if now is None or t_rx > now:
            self.now = t_rx
        s, dec = self._parts[port]
        if self.assume_open and s.port_state != "open":
            self.health.on_port_state(port, "open", t_rx)
        s.on_chunk(len(data), t_rx)
        msgs = dec.feed(data, t_rx)
        if msgs:
            self._decoded(port, s, dec, msgs, t_rx)
        elif self._on_error:  # no message, but maybe new errors (most chunks: neither)
            st = dec.stats
            if st.checksum_errors + st.length_errors + st.parse_errors != self._errors[port]:
                self._decoded(port, s, dec, msgs, t_rx)
        return msgs

    def _decoded(
        self, port: str, s: Any, dec: Decoder, msgs: list[Message], t_rx: float
    ) -> None:
        """After a chunk's decoding: its messages into the health and to the listeners,
        the decoder's new errors to theirs."""
        if msgs:
            s.on_messages(len(msgs), t_rx)
            m = msgs[-1]  # the newest message: how far its sensor's clock is from ours
            skew = m.t_valid - m.t_rx
            if abs(skew + dec.latency_s) > 1e-6:
                s.clock_skew_s = skew
            for hook in self._on_messages:
                hook(port, t_rx, msgs)
        if self._on_error:
            st = dec.stats
            errs = st.checksum_errors + st.length_errors + st.parse_errors
            if errs != self._errors[port]:
                n, self._errors[port] = errs - self._errors[port], errs
                for hook in self._on_error:
                    hook(port, t_rx, n)

    def feed_run(self, port: str, chunks: Iterable[tuple[bytes, float]]) -> list[Solution]:
        """Consecutive chunks of one port, ``(data, t_rx)`` in arrival order, in one call:
        exactly a :meth:`feed` per chunk, without the call per chunk (for a replay, which
        reads a port's chunks in runs between other ports'). Each chunk still goes to the
        decoder and then its messages to the tracker before the next chunk: a message's
        ``t_rx`` is its first byte's chunk's, the health counts it at the chunk that
        completed it, and a solution's outputs (the sensors' ages in the JSON) see the
        feed where a per-chunk feed would have it (``tests/test_pipeline.py`` pins it)."""
        s = self.health.sensors[port]
        dec = self.decoders[port]
        feed, on_chunk, track = dec.feed, s.on_chunk, self.track
        errors = bool(self._on_error)
        out: list[Solution] = []
        for data, t_rx in chunks:
            if self.now is None or t_rx > self.now:
                self.now = t_rx
            if self.assume_open and s.port_state != "open":
                self.health.on_port_state(port, "open", t_rx)
            on_chunk(len(data), t_rx)
            msgs = feed(data, t_rx)
            if msgs or errors:
                self._decoded(port, s, dec, msgs, t_rx)
            for msg in msgs:
                out += track(port, msg)
        return out

    def track(self, port: str, msg: Message) -> list[Solution]:
        """One message (in arrival order) -> the solutions it produces, each formatted for
        the outputs and handed to the listeners."""
        self.messages_tracked += 1
        sols = self.tracker.on_message(msg)
        if sols:
            self.solutions += len(sols)
            self.last_solution = sols[-1]
            on_solution = self._on_solution
            for sol in sols:
                outputs = self.outputs_for(sol)
                for hook in on_solution:
                    hook(sol, outputs)
        return sols

    def feed(self, port: str, data: bytes, t_rx: float) -> list[Solution]:
        """:meth:`decode` then :meth:`track` every message: the whole loop, in process."""
        msgs = self.decode(port, data, t_rx)
        if len(msgs) == 1:  # the usual chunk (most complete nothing or one frame)
            return self.track(port, msgs[0])
        out: list[Solution] = []
        for msg in msgs:
            out += self.track(port, msg)
        return out

    def on_source_event(self, event: SourceEvent) -> None:
        """A port changed state: into the health (the status), then to the listeners."""
        self.health.on_port_state(event.port, event.state, event.t, event.reason)
        for hook in self._on_source_event:
            hook(event)

    def finish(self) -> None:
        """End of input (a replay): the tracker's pending steps become final."""
        self.tracker.finish()

    # ------------------------------------------------------------------ formatting

    def outputs_for(self, solution: Solution) -> list[tuple[str, bytes]]:
        """``(target name, bytes)`` for every target whose rate limit (on the solution's
        ``t_valid``) lets this solution through."""
        out: list[tuple[str, bytes]] = []
        if not self._per_solution:
            return out
        sensors = self.sensor_brief() if self._wants_sensors else None
        limiters = self._limiters
        ship: ShipPose | None = None
        ship_done = False
        for name, fmt in self._per_solution.items():
            if limiters[name].allow(solution.t_valid):
                if name in self._wants_ship and not ship_done:
                    ship, ship_done = self.tracker.ship_pose(solution.t_valid), True
                out.append((name, fmt.solution(solution, sensors, ship)))
        return out

    def sensor_brief(self, now: float | None = None) -> dict[str, Any]:
        """Per sensor ``{"state", "age_s"}``, the compact form put in each JSON solution."""
        t = self.now if now is None else now
        if t is None:
            return {}
        out: dict[str, Any] = {}
        for n, s in self.health.sensors.items():
            age = s.age_s(t)
            out[n] = {"state": s.state(t), "age_s": None if age is None else round(age, 3)}
        return out

    def status_outputs(
        self, now: float, counters: dict[str, Any] | None = None
    ) -> list[tuple[str, bytes]]:
        """The status report for every target that takes one: JSON targets with
        ``status: true`` (the report in datagrams of at most 1,400 bytes), every NMEA
        target (its no-fix sentences while there is no solution)."""
        out: list[tuple[str, bytes]] = []
        mode = self.current_mode(now)
        report: dict[str, Any] | None = None
        for name, fmt in self._per_solution.items():
            if fmt.status_opt_in and not getattr(self.targets[name], "status", False):
                continue
            if report is None:
                report = self.status_report(now, counters)
            for data in fmt.status(now, mode, **report):
                out.append((name, data))
        return out

    def tick_outputs(self, name: str, now: float) -> list[bytes]:
        """What the ticked target ``name`` sends at ``now`` (the daemon's clock) with the
        latest solution: a pure function of the times and solutions it is given."""
        fmt: Any = self.ticked[name]
        out: list[bytes] = fmt.tick(now, self.last_solution)
        return out

    def status_report(self, now: float, counters: dict[str, Any] | None = None) -> dict[str, Any]:
        """What a status report carries besides its time and mode: ``sensors`` (the health
        summary plus ``refused``, by reason, :func:`navd.health.refusals`), ``counters``
        and ``last_fix`` (the newest decision on an absolute fix of this vehicle, USBL or
        its own GNSS: ``source``; or None)."""
        counters = counters if counters is not None else self.counters()
        tracker_counters = counters.get("tracker")
        if not isinstance(tracker_counters, dict):
            tracker_counters = self.tracker.counters()
        sensors = self.health.summary(now)
        for name, summary in sensors.items():
            port = self.ports[name]
            kind = drivers.sensor_kind(port.driver, port.options)
            summary["refused"] = refusals(kind, tracker_counters)
        fix_log = self.tracker.fix_log
        last = fix_log[-1] if fix_log else None
        last_fix = None
        if last is not None:
            last_fix = {
                "t_valid_unix": round(last.t_valid, 3),
                "age_s": round(max(0.0, now - last.t_valid), 3),
                "accepted": last.accepted,
                "reason": last.reason,
                "nis": None if last.nis is None else round(last.nis, 3),
                "sigma_m": round(last.sigma_m, 3),
                "slant_range_m": round(last.slant_range_m, 1),
                "source": last.source,
            }
        return {"sensors": sensors, "counters": counters, "last_fix": last_fix}

    def current_mode(self, now: float) -> str | None:
        """The mode the status reports: the last solution's, or ``no_fix`` when it is older
        than :attr:`solution_timeout_s`; None before the first solution."""
        last = self.last_solution
        if last is None:
            return None
        if now - last.t_valid > self.solution_timeout_s:
            return "no_fix"
        return last.mode

    def counters(self, tracker: dict[str, Any] | None = None) -> dict[str, Any]:
        """The loop's counts and the tracker's counters (``tracker``: those, when the
        caller has them already)."""
        out: dict[str, Any] = {
            "messages_tracked": self.messages_tracked,
            "solutions": self.solutions,
            "tracker": self.tracker.counters() if tracker is None else tracker,
        }
        withheld = {n: dict(w) for n, f in self.formatters.items()
                    if (w := getattr(f, "withheld", None))}
        if withheld:  # target sentences not sent, per target: {"TTM.no_ship": n}
            out["withheld"] = withheld
        return out

    # ------------------------------------------------------------------ in process

    def run(
        self, chunks: Iterable[tuple[str, bytes, float]]
    ) -> Iterator[tuple[Solution, list[tuple[str, bytes]]]]:
        """Feed ``(port, data, t_rx)`` chunks (those of unknown ports are skipped); yield
        each solution with its outputs, as they come."""
        got: list[tuple[Solution, list[tuple[str, bytes]]]] = []

        class _Collect(Listener):
            def on_solution(self, sol: Solution, outputs: list[tuple[str, bytes]]) -> None:
                got.append((sol, outputs))

        collect = _Collect()
        self.add_listener(collect)
        try:
            for port, data, t_rx in chunks:
                if port in self.decoders:
                    self.feed(port, data, t_rx)
                    yield from got
                    got.clear()
        finally:
            self.remove_listener(collect)
