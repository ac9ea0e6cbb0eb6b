"""The deterministic core: same chunks -> same solutions and output bytes, however the
bytes are chunked, and the same again after a round trip through a capture (what the
daemon records is what replay reproduces)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import random
import sys
from pathlib import Path

import pytest

from drivers.messages import GnssFix
from drivers.nmea import NmeaDecoder
from navd.capture import PortInfo, iter_merged, read_manifest
from navd.config import Config, parse_config
from navd.health import HealthMonitor
from navd.outputs.json import MAX_DATAGRAM_BYTES, merge_parts
from navd.outputs.nmea import NmeaFormatter
from navd.pipeline import Pipeline, tracker_config
from navd.recorder import Recorder
from navd.replay.inprocess import replay_capture
from navd.solution import Solution
from tests.e2e import rig as dive

T0 = 1_700_000_000.0


def make_config(tmp: Path, extra: str = "filter: {kind: dead_reckoning}") -> Config:
    links = {n: tmp / f"tty{n}" for n in dive.RATES_HZ}
    path = dive.write_config(tmp, links, 5000, 5001, tmp / "cap", extra)
    return parse_config(path.read_text(), str(path))


@pytest.fixture
def config(tmp_path: Path) -> Config:
    return make_config(tmp_path)


def run(
    config: Config, chunks: list[tuple[str, bytes, float]]
) -> list[tuple[Solution, list[tuple[str, bytes]]]]:
    return list(Pipeline(config).run(chunks))


def frames(duration_s: float = 8.0) -> list[tuple[str, bytes, float]]:
    return [(port, data, t) for t, port, data in dive.dive_frames(T0, duration_s)]


def test_dive_produces_solutions(config: Config) -> None:
    out = run(config, frames())
    sols = [s for s, _ in out]
    assert len(sols) == 40  # one per DVL sample, 5 Hz x 8 s
    assert sols[0].mode == "init"  # before the first USBL fix
    dr = [s for s in sols if s.mode == "dead_reckoning"]
    assert len(dr) >= 35
    # 1 m/s east for ~7.8 s from (43, 6): the longitude grows by ~7.8 m
    last = dr[-1]
    assert last.lat_deg == pytest.approx(43.0, abs=1e-7)
    east_m = (last.lon_deg - 6.0) * 111_320 * 0.7313537
    assert east_m == pytest.approx(last.t_valid - (T0 + 0.01), abs=0.3)


def test_fusion_is_the_default_tracker(tmp_path: Path) -> None:
    config = make_config(tmp_path, extra="")
    sols = [s for s, _ in run(config, frames())]
    fused = [s for s in sols if s.mode == "fused"]
    assert len(fused) >= 30  # from the second fix, which confirms the first (init_confirm)
    last = fused[-1]
    assert last.lat_deg == pytest.approx(43.0, abs=1e-6)
    east_m = (last.lon_deg - 6.0) * 111_320 * 0.7313537
    assert east_m == pytest.approx(last.t_valid - (T0 + 0.01), abs=0.5)
    assert last.sigma_north_m is not None and 0.0 < last.sigma_north_m < 10.0


def test_same_input_same_output(config: Config) -> None:
    a = run(config, frames())
    b = run(config, frames())
    assert a == b
    assert any(out for _s, out in a)


def test_chunking_does_not_change_output(config: Config) -> None:
    """Every frame cut into random pieces (same arrival time): identical results."""
    rng = random.Random(5)
    chunked: list[tuple[str, bytes, float]] = []
    for port, data, t in frames():
        cuts = sorted(rng.sample(range(1, len(data)), k=min(3, len(data) - 1)))
        prev = 0
        for c in [*cuts, len(data)]:
            chunked.append((port, data[prev:c], t))
            prev = c
    assert run(config, chunked) == run(config, frames())


def test_capture_roundtrip_replays_identically(tmp_path: Path, config: Config) -> None:
    """Record the chunks as the daemon does, replay the capture: the same outputs."""
    direct = run(config, frames())
    ports = {n: PortInfo(p.driver, "", p.decoder_options()) for n, p in config.ports.items()}
    rec = Recorder(tmp_path / "caps", ports)
    chunks = frames()
    rec.start(int(chunks[0][2] * 1e9))
    for port, data, t in chunks:
        rec.write(port, round(t * 1e9), data)
    rec.close()
    (seg,) = rec.segments
    assert set(read_manifest(seg).ports) == set(config.ports)
    replayed = list(replay_capture(seg, config))
    # t_rx goes through integer nanoseconds: compare the output bytes, which carry
    # centiseconds (NMEA) and microseconds (JSON)
    assert [o for _s, o in replayed] == [o for _s, o in direct]
    assert len(list(iter_merged(seg))) == len(chunks)


def test_rate_limit_on_t_valid(tmp_path: Path) -> None:
    cfg = make_config(tmp_path)
    text = Path(cfg.source).read_text().replace("max_rate_hz: 10.0", "max_rate_hz: 1.0")
    cfg = parse_config(text, "x.yaml")
    out = run(cfg, frames(8.0))
    nmea = [b for _s, o in out for name, b in o if name == "nmea"]
    # 5 Hz solutions limited to one per UTC second
    assert 7 <= len(nmea) <= 9


def test_nmea_output_decodes_back(config: Config) -> None:
    """Our GGA read by our own NMEA decoder gives the solution's position back."""
    out = run(config, frames())
    dec = NmeaDecoder()
    checked = 0
    for sol, outputs in out:
        for name, data in outputs:
            if name != "nmea" or sol.lat_deg is None:
                continue
            fixes = [
                m for m in dec.feed(data, 0.0) if isinstance(m, GnssFix) and m.sentence == "GGA"
            ]
            assert len(fixes) == 1
            assert fixes[0].lat_deg == pytest.approx(sol.lat_deg, abs=1e-6)
            assert fixes[0].lon_deg == pytest.approx(sol.lon_deg, abs=1e-6)
            checked += 1
    assert checked > 30
    assert dec.stats.checksum_errors == 0


def test_json_solution_and_status(config: Config) -> None:
    p = Pipeline(config)
    out = list(p.run(frames()))
    doc = json.loads(dict(out[-1][1])["json"])
    assert doc["type"] == "solution" and doc["source"] == "e2e"
    assert doc["sensors"]["dvl"]["state"] == "ok"
    status = p.status_outputs(p.now or 0.0)
    assert {target for target, _ in status} == {"json"}  # a solution: no NMEA no-fix
    parts = [data for _, data in status]
    assert all(len(d) <= MAX_DATAGRAM_BYTES for d in parts)
    st = merge_parts(parts)
    assert st["type"] == "status" and st["version"] == 2
    assert st["sensors"]["imu"]["messages"] == 400
    assert st["sensors"]["imu"]["rate_hz"] == pytest.approx(50.0, rel=0.05)
    assert st["sensors"]["dvl"]["refused"] == {}
    assert st["counters"]["solutions"] == 40
    assert st["last_fix"] is None  # dead reckoning keeps no fix log


def test_status_report_has_the_last_fix_and_refusals(tmp_path: Path) -> None:
    """The fusion filter's newest fix decision, and each sensor's refusals by reason: a
    DVL ensemble at 20 m/s is refused as implausible and counted on the DVL's line."""
    p = Pipeline(make_config(tmp_path, extra=""))
    chunks = frames(12.0)
    t_bad = chunks[len(chunks) // 2][2]
    chunks.insert(len(chunks) // 2, ("dvl", dive.dvl_frame(t_bad, 999, speed_mps=20.0), t_bad))
    for port, data, t in chunks:
        p.feed(port, data, t)
    report = p.status_report(p.now or 0.0)
    fix = report["last_fix"]
    assert fix is not None and fix["accepted"] is True and fix["nis"] is not None
    assert 0.0 <= fix["age_s"] < 3.0 and fix["sigma_m"] > 0
    sensors = report["sensors"]
    assert set(sensors) == {"imu", "dvl", "gps", "usbl"}
    assert sensors["dvl"]["refused"] == {"implausible_speed": 1}
    assert sensors["usbl"]["refused"] == {} and sensors["imu"]["refused"] == {}


def test_nmea_targets_get_no_fix_sentences_while_there_is_no_solution(config: Config) -> None:
    """Before any solution (and once the last is stale) every NMEA target gets the no-fix
    GGA/RMC/ZDA at the status period, JSON targets their status report."""
    p = Pipeline(config)
    out = p.status_outputs(1_700_000_000.0)
    nmea = [data for target, data in out if target == "nmea"]
    assert nmea == [NmeaFormatter(sentences=("GGA", "RMC", "ZDA")).format(
        Solution(1_700_000_000.0, None, None, None, None))]
    assert nmea[0].startswith(b"$INGGA,221320.00,,,,,0,,,,,,,,*")
    list(p.run(frames()))
    assert not [t for t, _ in p.status_outputs(p.now or 0.0) if t == "nmea"]
    late = (p.now or 0.0) + p.solution_timeout_s + 0.5
    assert p.current_mode(late) == "no_fix"
    assert [t for t, _ in p.status_outputs(late) if t == "nmea"] == ["nmea"]


def test_health_states() -> None:
    h = HealthMonitor({"dvl": 1.0, "usbl": 5.0})
    assert h.status_line(0.0) == "dvl=down usbl=down"
    h.on_port_state("dvl", "open", 10.0)
    h.on_port_state("usbl", "open", 10.0)
    assert h.changes(10.0) == [("dvl", None, "ok"), ("usbl", None, "ok")]
    h.on_messages("dvl", 1, 10.5)
    h.on_messages("usbl", 1, 10.5)
    assert h.status_line(11.0) == "dvl=ok usbl=ok"
    assert h.status_line(22.5) == "dvl=stale 12s usbl=stale 12s"
    assert h.changes(22.5) == [("dvl", "ok", "stale"), ("usbl", "ok", "stale")]
    assert h.changes(22.6) == []  # each change once
    h.on_port_state("usbl", "down", 23.0, "read error: EIO")
    assert h.status_line(26.0) == "dvl=stale 16s usbl=down 3s"
    assert h["usbl"].summary(26.0)["port_reason"] == "read error: EIO"


def test_tracker_config_mapping(tmp_path: Path) -> None:
    extra = ""
    cfg = make_config(tmp_path, extra)
    text = (
        Path(cfg.source)
        .read_text()
        .replace(
            "    options: {clock: rx}\n",
            "    options: {clock: rx}\n"
            "    mounting: {lever_arm_m: [1.0, 0.0, 0.5], rotation_deg: [180, 0, 90]}\n",
        )
    )
    tc = tracker_config(parse_config(text, "x.yaml"))
    assert tc.dvl.lever_arm_m == (1.0, 0.0, 0.5) and tc.dvl.rotation_deg == (180.0, 0.0, 90.0)
    assert tc.usbl_beacon_id == dive.BEACON and tc.imu.lever_arm_m == (0.0, 0.0, 0.0)


# ----------------------------------------------------------------------------- daemon glue


def test_queue_overflow_is_counted_and_never_blocks(config: Config) -> None:
    """The reader callback with a full queue: put_nowait, overflow counted per port."""
    from navd.daemon import Daemon
    from navd.sdnotify import Notifier

    cfg = dataclasses.replace(
        config,
        capture=dataclasses.replace(config.capture, enabled=False),
        daemon=dataclasses.replace(config.daemon, queue_size=16),
    )
    d = Daemon(cfg, notifier=Notifier(None))
    imu = [(data, t) for port, data, t in frames(2.0) if port == "imu"]
    for data, t in imu:  # 100 messages into a queue of 16, nobody draining
        d.on_chunk("imu", data, round(t * 1e9))
    assert d.queue.qsize() == 16
    assert d.overflow["imu"] == len(imu) - 16
    assert d.pipeline.health["imu"].queue_overflow == len(imu) - 16
    assert "overflow=84" in d.status_line(T0 + 2.0)


def test_event_loop_is_uvloop_when_installed_unless_told(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """navd run's loop: uvloop's when importable (the ``fast`` extra), asyncio's with
    NAVD_EVENT_LOOP=asyncio or without uvloop."""
    import importlib.util

    from navd.daemon import loop_factory

    monkeypatch.delenv("NAVD_EVENT_LOOP", raising=False)
    if importlib.util.find_spec("uvloop") is not None:
        import uvloop

        assert loop_factory() is uvloop.new_event_loop
    else:
        assert loop_factory() is None
    monkeypatch.setenv("NAVD_EVENT_LOOP", "asyncio")
    assert loop_factory() is None
    monkeypatch.delenv("NAVD_EVENT_LOOP")
    monkeypatch.setitem(sys.modules, "uvloop", None)  # not installed: import fails
    assert loop_factory() is None


def test_status_pass_asks_the_tracker_once(config: Config) -> None:
    """One status pass: the tracker's counters asked once, the same report as before."""
    from navd.daemon import Daemon
    from navd.sdnotify import Notifier

    cfg = dataclasses.replace(config, capture=dataclasses.replace(config.capture,
                                                                 enabled=False))
    d = Daemon(cfg, notifier=Notifier(None))
    for listener in list(d.pipeline.listeners):  # no transports started: keep the bytes
        d.pipeline.remove_listener(listener)
    for port, data, t in frames(3.0):
        d.on_chunk(port, data, round(t * 1e9))
    while not d.queue.empty():
        d.pipeline.track(*d.queue.get_nowait())
    now = T0 + 3.0
    want = d.pipeline.status_outputs(now, d.counters())
    calls = []
    real = d.pipeline.tracker.counters

    def counting() -> dict[str, object]:
        calls.append(1)
        return real()

    d.pipeline.tracker.counters = counting  # type: ignore[method-assign]
    tracker = d.pipeline.tracker.counters()
    d._diagnose(now, tracker)
    assert d.pipeline.status_outputs(now, d.counters(tracker)) == want
    assert len(calls) == 1


def test_clock_is_monotonic_utc() -> None:
    import time

    from navd.clock import Clock

    c = Clock()
    assert abs(c.now() - time.time()) < 0.01
    stamps = [c.now_ns() for _ in range(1000)]
    assert all(b > a for a, b in itertools.pairwise(stamps))  # strictly increasing
    # derived from the monotonic clock with a fixed offset: a wall-clock step cannot move it
    m = time.monotonic_ns()
    assert abs(c.now_ns() - (m + c.offset_ns)) < 5_000_000
    assert Clock(offset_ns=0).now_ns() < 10**18  # monotonic seconds since boot, not 1970


def test_feed_run_is_feeding_chunk_by_chunk(tmp_path: Path) -> None:
    """A port's consecutive chunks fed in one call (Pipeline.feed_run) against a feed per
    chunk, the frames cut into pieces with times of their own (so a message's t_rx is its
    first byte's chunk's), bad bytes in between, the fusion filter and both targets: the
    same messages with the same t_rx, hooks, solutions, output bytes, health and stats."""
    from navd.pipeline import Listener

    config = make_config(tmp_path, extra="")
    rng = random.Random(7)
    # each port's bytes of every 0.3 s, cut anywhere (a chunk ends one frame and starts
    # the next, a run completes several messages), garbage now and then, a time per chunk
    windows: dict[tuple[int, str], list[tuple[bytes, float]]] = {}
    for port, data, t in frames(6.0):
        windows.setdefault((int((t - T0) / 0.3), port), []).append((data, t))
    chunked: list[tuple[str, bytes, float]] = []
    for (_w, port), parts in sorted(windows.items()):
        blob = b"".join(d for d, _ in parts)
        if rng.random() < 0.1:
            blob = blob[:7] + b"\x7f\x7f\xff$GPGGA,*00\r\n" + blob[7:]  # garbage
        cuts = sorted(rng.sample(range(1, len(blob)), k=min(6, len(blob) - 1)))
        t0 = parts[0][1]
        for k, (a, b) in enumerate(itertools.pairwise([0, *cuts, len(blob)])):
            chunked.append((port, blob[a:b], t0 + 0.01 * k))

    class Record(Listener):
        def __init__(self) -> None:
            self.seen: list[tuple[object, ...]] = []

        def on_messages(self, port: str, t_rx: float, msgs: list[object]) -> None:
            self.seen.append(("messages", port, t_rx, tuple(msgs)))

        def on_solution(self, sol: Solution, outputs: list[tuple[str, bytes]]) -> None:
            self.seen.append(("solution", sol, tuple(outputs)))

        def on_error(self, port: str, t_rx: float, n: int) -> None:
            self.seen.append(("error", port, t_rx, n))

    def outcome(batched: bool) -> tuple[object, ...]:
        p, rec = Pipeline(config), Record()
        p.add_listener(rec)
        sols = []
        if batched:
            for port, run_ in itertools.groupby(chunked, key=lambda c: c[0]):
                sols += p.feed_run(port, [(data, t) for _, data, t in run_])
        else:
            for port, data, t in chunked:
                sols += p.feed(port, data, t)
        stats = {n: d.stats.as_dict() for n, d in p.decoders.items()}
        return sols, rec.seen, p.health.summary(p.now or 0.0), stats, p.counters()

    want = outcome(batched=False)
    assert any(kind == "error" for kind, *_ in want[1])  # the garbage was counted
    assert sum(1 for kind, *_ in want[1] if kind == "solution") >= 25
    assert outcome(batched=True) == want
