"""``navd run`` end to end: a real subprocess reading real pseudo-terminals, sending real
UDP datagrams, talking sd_notify on a real unix datagram socket, recording a capture.

Every test is bounded (timeouts everywhere, the process killed in the fixture's finally).
"""

from __future__ import annotations

import itertools
import json
import signal
import time

import pytest

from drivers.messages import GnssFix
from drivers.nmea import NmeaDecoder
from navd.capture import recording_bytes
from navd.outputs.json import status_reports

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(40)]


def log_events(text: str) -> list[dict]:
    """The daemon's JSON log lines (``<N>{...}``, journald priority prefix)."""
    out = []
    for line in text.splitlines():
        if line.startswith("<") and ">" in line[:4]:
            out.append(json.loads(line[line.index(">") + 1 :]))
    return out


def json_docs(datagrams: list[tuple[float, bytes]], kind: str) -> list[tuple[float, dict]]:
    """Solutions, or whole status reports (their parts put together)."""
    docs = [(t, json.loads(d)) for t, d in datagrams]
    if kind == "status":
        return status_reports(docs)
    return [(t, d) for t, d in docs if d["type"] == kind]


def test_run_outputs_notify_and_clean_stop(rig) -> None:  # type: ignore[no-untyped-def]
    rig.start()
    ready = rig.wait_notify("READY=1", timeout_s=10)
    assert "STATUS=" in ready
    t_start = time.monotonic()
    rig.feed(5.0)  # the filter starts on the second USBL fix (init_confirm), 2 s in
    t_end = time.monotonic()
    time.sleep(1.2)
    rig.nmea.poll()
    rig.json.poll()
    rig.notify.poll()

    # NMEA: valid checksums, decodable, the vehicle near the start point
    dec = NmeaDecoder()
    ggas = []
    for _t, d in rig.nmea.got:
        ggas += [m for m in dec.feed(d, 0.0) if isinstance(m, GnssFix) and m.sentence == "GGA"]
    assert dec.stats.checksum_errors == 0 and dec.stats.parse_errors == 0
    fixed = [g for g in ggas if g.lat_deg is not None]
    assert len(fixed) >= 10, rig.log_text()
    assert fixed[-1].lat_deg == pytest.approx(43.0, abs=1e-5)
    assert 6.0 < fixed[-1].lon_deg < 6.0 + 1e-4  # a few metres east
    # JSON: one datagram per solution (5 Hz DVL), plus the status datagram
    sols = json_docs(rig.json.got, "solution")
    assert len(sols) >= 15
    assert sols[-1][1]["mode"] == "fused" and sols[-1][1]["source"] == "e2e"
    status = json_docs(rig.json.got, "status")
    assert len(status) >= 6  # every 0.5 s
    last = [d for t, d in status if t < t_end][-1]  # after the feed the IMU goes stale
    assert {n: s["state"] for n, s in last["sensors"].items()} == dict.fromkeys(
        ("imu", "dvl", "gps", "usbl"), "ok"
    )
    assert last["counters"]["capture"]["state"] == "recording"
    assert status[-1][1]["sensors"]["imu"]["state"] == "stale"  # silent > timeout_s 0.5
    # sd_notify: STATUS lines with the sensor summary, watchdog pings every 0.5 s
    statuses = [m for _t, m in rig.notify.got if m.startswith("STATUS=")]
    assert any("imu=ok dvl=ok gps=ok usbl=ok" in m for m in statuses), statuses
    # (stamped when the test polls: every 5 ms during the feed, so only those times count;
    # a gap is the daemon's 0.5 s plus the polling's lateness at either end, measured by
    # the control: the feed loop's own longest gap; well under systemd's 1 s)
    pings = [t for t, m in rig.notify.got if m == "WATCHDOG=1" and t < t_end]
    assert len(pings) >= 6
    gaps = [round(b - a, 3) for a, b in itertools.pairwise(pings)]
    late = rig.poll_gap_max(t_start, t_end)
    assert max(gaps) < 0.5 + 2 * late + 0.1, (gaps, late, rig.log_text())

    # SIGTERM: clean stop, STOPPING=1, capture flushed with every byte we wrote
    assert rig.stop(signal.SIGTERM) == 0
    rig.notify.poll()
    assert any(m == "STOPPING=1" for _t, m in rig.notify.got)
    got = recording_bytes(rig.capture_dir)
    for name, port in rig.ports.items():
        assert got[name] == bytes(port.sent), name
    events = [e["event"] for e in log_events(rig.log_text())]
    assert events[-1] == "stopped" and "capture_closed" in events
    assert "daemon_failed" not in events


def test_kill9_keeps_everything_flushed(rig) -> None:  # type: ignore[no-untyped-def]
    rig.start(watchdog_usec=0)
    rig.wait_notify("READY=1", timeout_s=10)
    rig.feed(2.0)
    # everything written has been read (the ptys are empty), then flushed within
    # flush_interval_s (0.05) of the daemon's tick: waited for 3 ticks, each stretched by
    # what the load does to a sleep right now (the control: our own sleeps' overshoot)
    end = time.monotonic() + 10
    while any(p.unread() for p in rig.ports.values()) and time.monotonic() < end:
        time.sleep(0.005)
    t0 = time.monotonic()
    for _ in range(5):
        time.sleep(0.01)
    over = max(0.0, (time.monotonic() - t0) - 0.05)
    time.sleep(3 * (0.05 + over))
    rig.stop(signal.SIGKILL)
    got = recording_bytes(rig.capture_dir)
    for name, port in rig.ports.items():
        assert len(port.sent) > 0
        assert got[name] == bytes(port.sent), name


@pytest.mark.alone  # a pty unplugged under its reader: no other test beside it
def test_pty_lost_and_recreated(rig) -> None:  # type: ignore[no-untyped-def]
    rig.start()
    rig.wait_notify("READY=1", timeout_s=10)
    rig.feed(2.0)
    n_before = len(json_docs(rig.json.got, "solution"))
    assert n_before >= 5

    # the DVL's pty dies mid-frame (USB unplug); the others go on
    dvl = rig.ports["dvl"]
    dvl.write_all(b"\x7f\x7f\x8c\x00\x00\x06")
    dvl.unplug()
    t_lost = time.monotonic()
    rig.feed(1.5, skip=frozenset({"dvl"}))
    # the other sensors never stalled: the IMU count grows in every status datagram
    status = [d for t, d in json_docs(rig.json.got, "status") if t > t_lost + 0.3]
    assert len(status) >= 2
    imu_counts = [d["sensors"]["imu"]["messages"] for d in status]
    assert all(b > a for a, b in itertools.pairwise(imu_counts)), imu_counts
    assert status[-1]["sensors"]["dvl"]["state"] == "down"
    assert status[-1]["sensors"]["imu"]["state"] == "ok"
    assert any("dvl=down" in m for _t, m in rig.notify.got if m.startswith("STATUS="))

    # recreated at the same path: solutions resume within 2 s
    dvl.reopen()
    t_back = time.monotonic()
    resumed: list[float] = []

    def tick(_now: float) -> None:
        if not resumed:
            for t, d in json_docs(rig.json.got, "solution"):
                if t > t_back and d["mode"] == "fused":
                    resumed.append(t)
                    break

    rig.feed(2.5, on_tick=tick, until=lambda: bool(resumed))  # 2.5 s at most
    assert resumed, rig.log_text()
    # the reopen backoff and the first fused solution, plus how late the feed loop that
    # stamped its arrival was (the control, measured over the same seconds)
    assert resumed[0] - t_back < 2.0 + rig.poll_gap_max(t_back), rig.poll_gap_max(t_back)
    events = log_events(rig.log_text())
    lost = [e for e in events if e["event"] == "port_lost"]
    assert [e["port"] for e in lost] == ["dvl"]
    assert "EIO" in lost[0]["reason"] or "end of file" in lost[0]["reason"]  # pty: EOF
    assert any(
        e["event"] == "port_open" and e["port"] == "dvl" and e["previous"] == "down" for e in events
    )
    assert rig.stop() == 0


async def test_socket_source_reads_and_reconnects() -> None:
    """``socket://`` (a serial device server) through the same fd reader: data arrives
    stamped, the server closing the connection is "port lost", and the source reconnects."""
    import asyncio

    from navd.clock import Clock
    from navd.config import PortConfig
    from navd.sources import SerialSource

    conns: list[asyncio.StreamWriter] = []

    async def serve(_r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        conns.append(w)

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    got: list[tuple[bytes, int]] = []
    states: list[tuple[str, str | None]] = []
    src = SerialSource(
        PortConfig(url=f"socket://127.0.0.1:{port}", driver="nmea", name="gps"),
        Clock(),
        lambda _n, data, t: got.append((data, t)),
        lambda _n, st, why: states.append((st, why)),
    )
    task = asyncio.create_task(src.run())
    try:
        async with asyncio.timeout(10):
            while not conns:
                await asyncio.sleep(0.01)
            conns[0].write(b"$GPGGA,hello*00\r\n")
            while not got:
                await asyncio.sleep(0.01)
            conns[0].close()  # the device server drops us
            while len(conns) < 2:  # ... and we come back
                await asyncio.sleep(0.01)
            conns[1].write(b"again")
            while len(got) < 2:
                await asyncio.sleep(0.01)
    finally:
        task.cancel()
        server.close()
    assert b"".join(d for d, _ in got) == b"$GPGGA,hello*00\r\nagain"
    assert [s for s, _ in states] == ["open", "down", "open"]
    assert "end of file" in (states[1][1] or "")
    assert src.opens == 2 and src.losses == 1


@pytest.mark.alone  # a pty unplugged under its reader: no other test beside it
async def test_polled_port_read_on_the_tick_and_drained_first(rig) -> None:  # type: ignore[no-untyped-def]
    """``poll: true`` (navd.sources.Poller): the port is read on the shared tick, never
    mistakes "nothing yet" for end of file (a raw tty with VMIN = 0 reads 0 bytes), is
    drained before another port's chunk is stamped (arrival order kept, stamps increasing),
    and is still "lost" when its pty goes away and back when it returns."""
    import asyncio

    from navd.clock import Clock
    from navd.config import PortConfig
    from navd.sources import Poller, SerialSource

    poller = Poller(0.3)
    got: list[tuple[str, bytes, int]] = []
    states: list[tuple[str, str, str | None]] = []
    imu, dvl = rig.ports["imu"], rig.ports["dvl"]
    clock = Clock()
    sources = [
        SerialSource(
            PortConfig(url=str(p.link), driver=d, name=n, poll=(n == "imu")),
            clock,
            lambda n, data, t: got.append((n, data, t)),
            lambda n, st, why: states.append((n, st, why)),
            poller=poller,
        )
        for n, p, d in (("imu", imu, "xsens_mtdata2"), ("dvl", dvl, "rdi_pd0"))
    ]
    tasks = [asyncio.create_task(s.run()) for s in sources] + [asyncio.create_task(poller.run())]

    async def until(cond, timeout_s: float = 5.0) -> None:  # type: ignore[no-untyped-def]
        async with asyncio.timeout(timeout_s):
            while not cond():
                await asyncio.sleep(0.005)

    try:
        await until(lambda: all(s.state == "open" for s in sources))
        ticks0 = poller.ticks
        await until(lambda: poller.ticks >= ticks0 + 3)  # idle ticks: no false end of file
        assert [s.state for s in sources] == ["open", "open"] and got == []
        imu.write_all(b"A1")
        await asyncio.sleep(0.02)  # in the imu pty before the dvl bytes are written
        dvl.write_all(b"B1")
        await until(lambda: any(n == "dvl" for n, _d, _t in got))
        assert [(n, d) for n, d, _t in got] == [("imu", b"A1"), ("dvl", b"B1")]
        assert got[0][2] < got[1][2]
        imu.write_all(b"A2")  # alone: the tick reads it, within one interval
        t0 = time.monotonic()
        await until(lambda: len(got) == 3)
        # (slack for this VM's stalls of a few hundred ms)
        assert got[2][:2] == ("imu", b"A2") and time.monotonic() - t0 < 0.3 + 1.0
        imu.unplug()  # unplugged: hung up, seen at the next tick as add_reader would see it
        await until(lambda: sources[0].state == "down")
        why = sources[0].reason or ""
        assert "end of file" in why or "read error" in why, why
        imu.open()
        await until(lambda: sources[0].state == "open")
        imu.write_all(b"A3")
        await until(lambda: len(got) == 4)
        assert got[3][:2] == ("imu", b"A3")
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    assert [(n, st) for n, st, _w in states if n == "imu"] == [
        ("imu", "open"), ("imu", "down"), ("imu", "open")
    ]


def test_run_with_polled_ports_loses_nothing(rig) -> None:  # type: ignore[no-untyped-def]
    """The daemon with the IMU (on its sample clock) and the GPS on the poll tick: every
    byte captured, the solution fused, the IMU timed by SampleTimeFine. The tick (0.05 s,
    = capture.flush_interval_s) also flushes the capture: what was read is in the files
    while the daemon still runs."""
    import yaml

    doc = yaml.safe_load(rig.config.read_text())
    assert doc["capture"]["flush_interval_s"] == 0.05
    doc["daemon"] = {"poll_interval_s": 0.05}
    doc["ports"]["imu"].update(poll=True, options={"clock": "sample_time_fine"})
    doc["ports"]["gps"]["poll"] = True
    rig.config.write_text(yaml.safe_dump(doc))
    rig.start()
    rig.wait_notify("READY=1", timeout_s=10)
    rig.feed(4.0)
    time.sleep(0.5)
    rig.json.poll()
    running = recording_bytes(rig.capture_dir)  # flushed by the tick, before any stop
    assert rig.stop(signal.SIGTERM) == 0
    got = recording_bytes(rig.capture_dir)
    for name, port in rig.ports.items():
        assert got[name] == bytes(port.sent) == running[name], name
    sols = json_docs(rig.json.got, "solution")
    assert len(sols) >= 15 and sols[-1][1]["mode"] == "fused", rig.log_text()[-2000:]
    stats = [e for e in log_events(rig.log_text()) if e["event"] == "stopped"]
    assert stats and stats[0]["tracker"]["tracker"]["imu_out_of_order"] == 0, stats
    events = [e for e in log_events(rig.log_text()) if e["event"] in ("port_lost", "daemon_failed")]
    assert events == [], events
