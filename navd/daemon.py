"""``navd run -c /etc/navd/navd.yaml``: the navigation daemon.

The python-can split: sources (the "bus") read the ports and call back into the daemon
(the "notifier"), which records every byte, decodes it and puts ``(port, message)`` on ONE
bounded queue; the tracker task (the "listener") drains it in arrival order and sends each
solution to the outputs. All tasks live in one :class:`asyncio.TaskGroup`: a port problem
is handled inside its source (reopen with backoff), anything unexpected ends the group, is
logged, and the process exits 1 so systemd restarts it (an error never silently kills a
reader while the rest waits forever).

Tasks: one :class:`~navd.sources.SerialSource` per port (and the :class:`~navd.sources.Poller`
tick when a port has ``poll: true``), the tracker, the capture flush
(every ``capture.flush_interval_s``) and fsync, the 1 Hz status (JSON status datagram,
systemd STATUS, sensor state changes logged once), the 10 s per-sensor stats line, and the
systemd watchdog (``WATCHDOG=1`` only while the tracker is making progress, timed on
``loop.time()``). SIGTERM/SIGINT: ``STOPPING=1``, tasks cancelled, capture flushed and
closed, outputs closed, exit 0.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import errno
import gc
import os
import signal
import sys
import threading
import time
from typing import Any

import structlog

from drivers.messages import Message
from navd import __version__
from navd.clock import Clock
from navd.config import Config, load_config
from navd.diagnosis import ReasonLog, diagnose, shape_of, snapshot, warnings
from navd.errors import ConfigError
from navd.outputs import Output, build_output
from navd.pipeline import Listener, Pipeline, SourceEvent
from navd.recorder import Recorder, manifest_ports, navigation_block
from navd.solution import Solution
from navd.sources import Poller, SerialSource

log = structlog.get_logger("navd.daemon")


class DaemonListener(Listener):
    """The daemon's end of the loop: solutions to the output transports, port events to
    the log (with the port's URL)."""

    def __init__(self, outputs: dict[str, Output], urls: dict[str, str]) -> None:
        self.outputs = outputs
        self.urls = urls
        self._state: dict[str, str] = {}

    def on_solution(self, sol: Solution, outputs: list[tuple[str, bytes]]) -> None:
        targets = self.outputs
        for target, data in outputs:
            targets[target].send(data)

    def on_source_event(self, event: SourceEvent) -> None:
        old = self._state.get(event.port, "down")
        self._state[event.port] = event.state
        fields = {"port": event.port, "url": self.urls.get(event.port), "reason": event.reason}
        if event.state == "open":
            log.info("port_open", previous=old, **fields)
        elif old == "open":
            log.warning("port_lost", **fields)
        else:
            log.warning("port_open_failed", **fields)


#: a wall clock this far (s) from navd's time base is reported as stepped
WALL_CLOCK_STEP_S = 1.0


def _task_count() -> int | None:
    """asyncio tasks not yet done in the running loop (None outside a loop)."""
    try:
        return len(asyncio.all_tasks())
    except RuntimeError:
        return None


class _Stop(Exception):
    """Raised inside the TaskGroup to end it on SIGTERM/SIGINT."""


class _OutputFailed(Exception):
    """An output target could not start (its port is held, its address is not ours)."""

    def __init__(self, name: str, target: Any, exc: OSError) -> None:
        where = getattr(target, "url", None) or (
            f"{getattr(target, 'bind', None) or getattr(target, 'host', '')}:"
            f"{getattr(target, 'port', '')}")
        why = exc.strerror or str(exc)
        if exc.errno == errno.EADDRINUSE:
            why += " (another program holds the port)"
        self.fields = {"target": name, "transport": target.transport, "address": where,
                       "error": why, "exit_status": 2}
        super().__init__(f"output {name} ({target.transport} {where}): {why}")


class Daemon:
    """The running daemon. ``await Daemon(config).run()`` returns the exit status."""

    def __init__(self, config: Config, notifier: Any = None, clock: Clock | None = None) -> None:
        self.config = config
        if notifier is None:
            from navd.sdnotify import Notifier

            notifier = Notifier.from_env()
        self.notifier = notifier
        self.clock = clock or Clock()
        self.outputs: dict[str, Output] = {}
        self.pipeline = Pipeline(config, assume_open=False)
        self.pipeline.add_listener(
            DaemonListener(self.outputs, {n: p.url for n, p in self.pipeline.ports.items()})
        )
        self.queue: asyncio.Queue[tuple[str, Message]] = asyncio.Queue(
            maxsize=config.daemon.queue_size
        )
        self.overflow: dict[str, int] = dict.fromkeys(self.pipeline.ports, 0)
        self.recorder: Recorder | None = None
        self.sources: list[SerialSource] = []
        #: the shared tick of the ports with ``poll: true`` (None when no port is polled)
        self.poller = (
            Poller(config.daemon.poll_interval_s)
            if any(p.poll for p in self.pipeline.ports.values())
            else None
        )
        self.stop_event = asyncio.Event()
        self.ready = False
        # tracker progress, on loop.time(); waiting = the tracker task awaits an empty queue
        self._tracker_waiting = False
        self._last_progress = 0.0
        self._watchdog_ok = True
        self._overflow_logged: set[str] = set()
        self._wall_skew_s = 0.0
        self._wall_stepped = False
        self._reasons: list[str] = []
        self._reason_log = ReasonLog()
        self._warned: tuple[str, ...] = ()

    # ------------------------------------------------------------------ data path

    def on_chunk(self, port: str, data: bytes, t_rx_ns: int) -> None:
        """Called by a source for every chunk read: capture, decode, enqueue (never blocks).

        When the tracker is idle (waiting on an empty queue) the messages are tracked right
        here, saving the queue hop (one event-loop pass per message, its CPU and ~0.1 ms):
        with nothing queued the arrival order is the same either way."""
        if self.recorder is not None:
            self.recorder.write(port, t_rx_ns, data)
        msgs = self.pipeline.decode(port, data, t_rx_ns / 1e9)
        if not msgs:
            return
        if self._tracker_waiting and self.queue.empty():
            track = self.pipeline.track
            for msg in msgs:
                track(port, msg)
            self._last_progress = asyncio.get_running_loop().time()
            return
        for msg in msgs:
            self._put(port, msg)

    def _put(self, port: str, item: Message) -> None:
        try:
            self.queue.put_nowait((port, item))
        except asyncio.QueueFull:
            self.overflow[port] = self.overflow.get(port, 0) + 1
            self.pipeline.health.on_overflow(port)
            if port not in self._overflow_logged:
                self._overflow_logged.add(port)
                log.warning(
                    "queue_overflow",
                    port=port,
                    queue_size=self.queue.maxsize,
                    note="tracker behind; messages dropped, counted in stats",
                )

    def on_state(self, port: str, state: str, reason: str | None) -> None:
        """A source's port opened or went down: to the pipeline (status, log) at once, not
        through the queue, so a full queue cannot lose it."""
        self.pipeline.on_source_event(SourceEvent(port, state, self.clock.now(), reason))

    async def _tracker_loop(self) -> None:
        loop = asyncio.get_running_loop()
        track, queue = self.pipeline.track, self.queue
        while True:
            self._tracker_waiting = True
            port, msg = await queue.get()
            self._tracker_waiting = False
            track(port, msg)
            self._last_progress = loop.time()

    def tracker_progressing(self, now_loop: float, max_age_s: float) -> bool:
        """True while the tracker is idle-waiting for input or has consumed a message
        within ``max_age_s`` (loop time)."""
        return self._tracker_waiting or now_loop - self._last_progress <= max_age_s

    # ------------------------------------------------------------------ periodic tasks

    async def _flush_loop(self) -> None:
        assert self.recorder is not None
        period = self.config.capture.flush_interval_s
        while True:
            await asyncio.sleep(period)
            self.recorder.flush()

    async def _fsync_loop(self) -> None:
        assert self.recorder is not None
        period = self.config.capture.fsync_interval_s
        while True:
            await asyncio.sleep(period)
            self.recorder.flush()
            await asyncio.to_thread(self.recorder.fsync)

    def status_line(self, now: float) -> str:
        line = self.pipeline.health.status_line(now)
        if self.recorder is not None and self.recorder.state == "failed":
            line += f" capture=FAILED({self.recorder.error})"
        total = sum(self.overflow.values())
        if total:
            line += f" overflow={total}"
        return line

    def counters(self, tracker: dict[str, Any] | None = None) -> dict[str, Any]:
        """What the status reports; ``tracker``: the tracker's counters when the caller has
        them already (one status pass asks once)."""
        return {
            **self.pipeline.counters(tracker),
            # leak checks (docs/faults.md): asyncio tasks alive, OS threads of the process
            "tasks": _task_count(),
            "threads": threading.active_count(),
            # wall clock minus navd's time base (docs/faults.md): stamps do not follow a step
            "wall_clock_skew_s": round(self._wall_skew_s, 3),
            "queue_depth": self.queue.qsize(),
            "queue_overflow": dict(self.overflow),
            "capture": self._capture_status(),
            "outputs": {name: o.stats.as_dict() for name, o in self.outputs.items()},
            "ports": {
                s.name: {"state": s.state, "reason": s.reason, "opens": s.opens, "losses": s.losses}
                for s in self.sources
            },
            # why there is no solution (navd/diagnosis.py; docs/json-output.md)
            "diagnosis": list(self._reasons),
        }

    def _capture_status(self) -> dict[str, Any]:
        """The recorder's state, plus the free space where it writes (``navd status``)."""
        if self.recorder is None:
            return {"state": "disabled"}
        status = self.recorder.status()
        try:
            st = os.statvfs(self.config.capture.directory)
            status["disk_free_bytes"] = st.f_bavail * st.f_frsize
        except OSError:
            status["disk_free_bytes"] = None
        return status

    def _diagnose(self, now: float, tracker: dict[str, Any] | None = None) -> None:
        """The reasons of :mod:`navd.diagnosis` for the status; logged when solutions stop
        or never start (within 10 s, then at most once a minute unless they change).
        ``tracker``: the tracker's counters of this status pass."""
        snap = snapshot(self.pipeline, now, tracker_counters=tracker)
        self._reasons = diagnose(snap)
        event = self._reason_log.update(now, snap.navigating, self._reasons)
        if event is not None and event[0] == "no_solution":
            log.warning("no_solution", reasons=event[1])
        elif event is not None:
            log.info(event[0])
        # a source whose fixes mostly go unused, data against the configuration: said
        # once, and again when what is said changes (the figures move on their own)
        said = warnings(snap.tracker)
        shape = tuple(shape_of(w) for w in said)
        if shape != self._warned:
            self._warned = shape
            if said:
                log.warning("warnings", warnings=said)

    def _log_changes(self, now: float) -> None:
        for port, old, new in self.pipeline.health.changes(now):
            if old is None and new != "ok":
                continue  # the start-up state is not news; the port_* lines tell it
            fields = {"port": port, "previous": old, "state": new}
            if new == "ok":
                log.info("sensor_ok", **fields)
            else:
                age = self.pipeline.health[port].age_s(now)
                log.warning(f"sensor_{new}", age_s=None if age is None else round(age, 1), **fields)

    def _check_wall_clock(self, now: float) -> None:
        """Log once when the wall clock leaves navd's time base (stepped by chrony, the GPS
        or an operator) and once when it agrees again. The stamps do not follow the step
        (docs/daemon.md, Timestamps); sensors that carry their own UTC ($PTSAG) disagree
        with them by the skew until navd is restarted. A replay clock (``--replay-clock``)
        is recorded time by design: nothing to compare."""
        if not self.clock.follows_wall_clock:
            return
        self._wall_skew_s = time.time() - now
        stepped = abs(self._wall_skew_s) > WALL_CLOCK_STEP_S
        if stepped == self._wall_stepped:
            return
        self._wall_stepped = stepped
        if stepped:
            log.warning(
                "wall_clock_stepped",
                skew_s=round(self._wall_skew_s, 3),
                note="stamps keep the start-up time base; restart navd to adopt the new clock",
            )
        else:
            log.info("wall_clock_agrees", skew_s=round(self._wall_skew_s, 3))

    async def _status_loop(self) -> None:
        period = self.config.outputs.status_interval_s
        while True:
            await asyncio.sleep(period)
            now = self.clock.now()
            self._log_changes(now)
            self._check_wall_clock(now)
            tracker = self.pipeline.tracker.counters()  # once a pass (they build dicts)
            if self.ready:
                self._diagnose(now, tracker)
                self.notifier.status(self.status_line(now))
            for target, data in self.pipeline.status_outputs(now, self.counters(tracker)):
                self.outputs[target].send(data)

    async def _tick_loop(self, name: str, rate_hz: float) -> None:
        """A target on the daemon's clock (a MAVLink autopilot link): its frames
        ``rate_hz`` times a second, with the latest solution (or none)."""
        period = 1.0 / rate_hz
        loop = asyncio.get_running_loop()
        out = self.outputs[name]
        due = loop.time()
        while True:
            due += period
            await asyncio.sleep(max(0.0, due - loop.time()))
            for data in self.pipeline.tick_outputs(name, self.clock.now()):
                out.send(data)

    async def _stats_loop(self) -> None:
        period = self.config.logging.stats_interval_s
        while True:
            await asyncio.sleep(period)
            now = self.clock.now()
            for port, s in self.pipeline.health.summary(now).items():
                log.info("sensor_stats", port=port, **s)
            c = self.counters()
            log.info(
                "daemon_stats",
                messages=c["messages_tracked"],
                solutions=c["solutions"],
                queue_depth=c["queue_depth"],
                queue_overflow=sum(self.overflow.values()),
                capture=c["capture"]["state"],
            )

    async def _watchdog_loop(self, interval_s: float) -> None:
        loop = asyncio.get_running_loop()
        period = interval_s / 2
        while True:
            await asyncio.sleep(period)
            ok = self.tracker_progressing(loop.time(), period)
            if ok:
                self.notifier.watchdog()
            if ok != self._watchdog_ok:
                self._watchdog_ok = ok
                if ok:
                    log.info("tracker_progressing", note="watchdog pings resumed")
                else:
                    log.error(
                        "tracker_stalled",
                        queue_depth=self.queue.qsize(),
                        note="watchdog pings withheld",
                    )

    async def _ready_when_set_up(self) -> None:
        await asyncio.gather(*(s.first_attempt.wait() for s in self.sources))
        self.ready = True
        now = self.clock.now()
        line = self.status_line(now)
        self.notifier.ready(line)
        log.info("ready", status=line, ports={s.name: s.state for s in self.sources})

    # ------------------------------------------------------------------ lifecycle

    def _start_recorder(self) -> None:
        cap = self.config.capture
        if not cap.enabled:
            return
        self.recorder = Recorder(
            cap.directory,
            manifest_ports(self.config),
            rotate_bytes=int(cap.rotate_size_mb * 1024 * 1024),
            rotate_interval_s=cap.rotate_interval_s,
            extra={
                "navd_version": __version__,
                "config": self.config.source,
                "clock_offset_ns": self.clock.offset_ns,
            },
            navigation=navigation_block(self.config),
        )
        self.recorder.start(self.clock.now_ns())

    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, self.stop_event.set)
        log.info(
            "starting",
            version=__version__,
            config=self.config.source,
            ports=list(self.pipeline.ports),
            outputs=list(self.pipeline.targets),
            clock_offset_ns=self.clock.offset_ns,
            event_loop=type(loop).__module__.split(".")[0],
        )
        try:
            await self._start_outputs()
        except _OutputFailed as exc:
            # an output that cannot start (a TCP port held by another program) is a
            # configuration problem of this host: one line, exit 2, and systemd does not
            # restart into the same wall (RestartPreventExitStatus=2; docs/daemon.md)
            log.error("output_failed", **exc.fields)
            for out in self.outputs.values():
                with contextlib.suppress(Exception):
                    await out.close()
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.remove_signal_handler(sig)
            return 2
        self._start_recorder()
        # what the start loaded (modules, config, tables) lives as long as the daemon: out
        # of the garbage collector's full passes (shorter pauses on the data path)
        gc.freeze()
        try:
            self.sources = [
                SerialSource(p, self.clock, self.on_chunk, self.on_state, poller=self.poller)
                for p in self.pipeline.ports.values()
            ]
            try:
                async with asyncio.TaskGroup() as tg:
                    for s in self.sources:
                        tg.create_task(s.run(), name=f"source:{s.name}")
                    tg.create_task(self._tracker_loop(), name="tracker")
                    if self.poller is not None:
                        tg.create_task(self.poller.run(), name="poller")
                    tg.create_task(self._status_loop(), name="status")
                    tg.create_task(self._stats_loop(), name="stats")
                    for name in self.pipeline.ticked:
                        rate = float(getattr(self.pipeline.targets[name], "rate_hz", 5.0))
                        tg.create_task(self._tick_loop(name, rate), name=f"tick:{name}")
                    tg.create_task(self._ready_when_set_up(), name="ready")
                    if self.recorder is not None:
                        poller = self.poller
                        if poller and poller.interval_s <= self.config.capture.flush_interval_s:
                            # flushed on the poll tick (as often or more): one wake-up for both
                            poller.after_tick.append(self.recorder.flush)
                        else:
                            tg.create_task(self._flush_loop(), name="capture-flush")
                        if self.config.capture.fsync_interval_s > 0:
                            tg.create_task(self._fsync_loop(), name="capture-fsync")
                    wd = getattr(self.notifier, "watchdog_interval_s", None)
                    if wd:
                        tg.create_task(self._watchdog_loop(wd), name="watchdog")
                    await self.stop_event.wait()
                    log.info("stopping", reason="signal")
                    self.notifier.stopping()
                    raise _Stop
            except* _Stop:
                pass
            return 0
        except Exception:
            log.exception("daemon_failed")
            with contextlib.suppress(Exception):
                self.notifier.stopping()
            return 1
        finally:
            await self._shutdown()
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.remove_signal_handler(sig)

    async def _start_outputs(self) -> None:
        for name, target in self.pipeline.targets.items():
            out = build_output(target)
            self.outputs[name] = out
            try:
                await out.start()
            except OSError as exc:
                raise _OutputFailed(name, target, exc) from None

    async def _shutdown(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
            log.info("capture_closed", **self.recorder.status())
        for out in self.outputs.values():
            with contextlib.suppress(Exception):
                await out.close()
        log.info("stopped", **{k: v for k, v in self.pipeline.counters().items()})


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``navd run -c FILE``."""
    parser.add_argument(
        "-c",
        "--config",
        default="/etc/navd/navd.yaml",
        help="configuration file (default: %(default)s)",
    )
    parser.add_argument(
        "--log-level", default=None, help="override logging.level (debug, info, warning, error)"
    )
    parser.add_argument("--no-capture", action="store_true", help="do not record the raw capture")
    parser.add_argument(
        "--replay-clock",
        metavar="FILE",
        help="take time from a replay schedule written by `navd replay --pty` (bench and "
        "demo only: recorded sensor clocks then agree with the daemon's stamps)",
    )


def main(args: argparse.Namespace) -> int:
    import dataclasses

    from navd.log import configure_logging

    try:
        config = load_config(args.config)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    if args.no_capture:
        config = dataclasses.replace(
            config, capture=dataclasses.replace(config.capture, enabled=False)
        )
    configure_logging(args.log_level or config.logging.level, json=config.logging.json)

    clock = None
    if args.replay_clock:
        from navd.clock import ReplayClock

        clock = ReplayClock.from_file(args.replay_clock)

    async def _run() -> int:
        return await Daemon(config, clock=clock).run()

    with asyncio.Runner(loop_factory=loop_factory()) as runner:
        return runner.run(_run())


def loop_factory() -> Any:
    """uvloop's event loop when it is installed (the ``fast`` extra: libuv in C, the
    loop's own cost per wake-up about halved; docs/performance.md), else None (asyncio's
    own). ``NAVD_EVENT_LOOP=asyncio`` in the environment keeps asyncio's (a side-by-side
    measurement, or a platform where uvloop misbehaves)."""
    if os.environ.get("NAVD_EVENT_LOOP", "").strip().lower() == "asyncio":
        return None
    try:
        import uvloop
    except ImportError:
        return None
    return uvloop.new_event_loop
