"""``navd replay --pty`` end to end: the bundled simulated dive written into real ptys on
the absolute schedule, read by a real daemon subprocess through pyserial, its UDP JSON and
NMEA (127.0.0.1, ephemeral ports) checked against the truth and against the in-process
``--speed max`` replay of the same capture. Bounded: timeouts everywhere, the daemon
killed in ``run_pty_replay``'s finally."""

from __future__ import annotations

import json
import re
import shutil
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from drivers.messages import GnssFix
from drivers.nmea import NmeaDecoder
from navd.capture import read_chunks, read_manifest, write_capture
from navd.replay.inprocess import replay_in_process
from navd.replay.input import build_config, open_input
from navd.tracks import horizontal_errors, solution_from_json
from tests.e2e.rig import PYTHON, ROOT

DEMO = ROOT / "fixtures" / "sim" / "demo"
CONFIG = DEMO / "navd.yaml"
#: the part of the demo's 240 s the whole-dive replays play: as long as the accuracy and
#: count asserts need (the in-process replay of the first 120 s: 0.230 m RMS, 0.457 m max,
#: 601 solutions; of all 240 s: 0.221, 0.457, 1201)
PART_S = 120.0

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(55)]

#: x real time: 240 s in 24 s. The daemon stamps the IMU (rx clock) when it reads it, so a
#: read delay of d on this loaded machine is d x SPEED of recorded time; at x16 a 70 ms
#: stall already looked like a 1 s DVL gap to the fusion filter.
SPEED = 10.0


@pytest.fixture(scope="module")
def demo_part(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The demo capture's first :data:`PART_S` seconds: every port's chunks received
    before then, the manifest and the truth as they are."""
    m = read_manifest(DEMO)
    chunks = {n: read_chunks(DEMO / p.file) for n, p in m.ports.items()}
    t0 = min(c[0].t_rx_ns for c in chunks.values() if c)
    end_ns = t0 + round(PART_S * 1e9)
    out = tmp_path_factory.mktemp("demo") / "demo-part"
    write_capture(out, {n: (p, [c for c in chunks[n] if c.t_rx_ns < end_ns])
                        for n, p in m.ports.items()}, m.start_utc, m.extra, m.navigation)
    shutil.copy(DEMO / "truth.csv", out / "truth.csv")
    return out


class Udp:
    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port: int = self.sock.getsockname()[1]
        self.got: list[bytes] = []

    def poll(self) -> None:
        while True:
            try:
                self.got.append(self.sock.recv(65536))
            except BlockingIOError:
                return


@pytest.mark.timeout(100)  # 24 s played, the plot's replay, the in-process reference
def test_pty_replay_into_daemon_matches_truth_and_in_process(demo_part: Path,
                                                             tmp_path: Path) -> None:
    """``navd replay DEMO --pty`` (the demo's first :data:`PART_S` s) as a user runs it
    (the command: its own daemon, its track and plot from that daemon's solutions), the
    config adding two outputs to us: the daemon's JSON against the truth and against
    ``--speed max``, its NMEA decoded."""
    nmea, js = Udp(), Udp()
    cfg = tmp_path / "navd.yaml"
    cfg.write_text(CONFIG.read_text() + (
        "outputs:\n  targets:\n"
        f"    - {{name: n, format: nmea, transport: udp, host: 127.0.0.1, port: {nmea.port},"
        " sentences: [GGA], max_rate_hz: 1.0}\n"
        f"    - {{name: j, format: json, transport: udp, host: 127.0.0.1, port: {js.port},"
        " max_rate_hz: 100.0, status: false}\n"))
    err_path = tmp_path / "replay.err"
    try:
        with err_path.open("w") as err:
            proc = subprocess.Popen(
                [PYTHON, "-m", "navd", "replay", str(demo_part), "--pty", "--speed", str(SPEED),
                 "--skip-gaps", "5", "-c", str(cfg), "--daemon-log", str(tmp_path / "daemon.log"),
                 "--track", str(tmp_path / "t.csv"), "--plot", str(tmp_path / "t.png")],
                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err, text=True)
            end = time.monotonic() + 80
            while proc.poll() is None and time.monotonic() < end:
                nmea.poll()
                js.poll()
                time.sleep(0.02)
            rc = _stop(proc)  # SIGTERM if still running: the command stops its daemon
        nmea.poll()
        js.poll()
    finally:
        nmea.sock.close()
        js.sock.close()
    stderr = err_path.read_text()
    log = (tmp_path / "daemon.log").read_text(errors="replace")
    assert rc == 0, stderr + log[-3000:]
    assert "all bytes read" in stderr and "NOT all bytes" not in stderr, stderr
    lateness = re.search(r"lateness p50 ([\d.]+) ms", stderr)
    assert lateness is not None, stderr
    assert float(lateness[1]) < 20.0, "the writer fell behind its schedule: " + lateness[0]
    # the command's products: the daemon's track and the plot of it
    assert "navd replay: the daemon sent " in stderr
    rows = (tmp_path / "t.csv").read_text().splitlines()
    assert len(rows) > 500  # 601 solutions (was > 1000 of the whole demo's 1201)
    assert (tmp_path / "t.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    sols = [solution_from_json(d) for d in map(json.loads, js.got) if d["type"] == "solution"]
    ref = replay_in_process(build_config(open_input(demo_part), str(CONFIG)),
                            open_input(demo_part).chunks()).solutions
    assert len(sols) >= 0.95 * len(ref), (len(sols), len(ref))
    # against the truth
    err = horizontal_errors(sols, DEMO / "truth.csv")
    assert err is not None
    # it fuses, and follows the truth at ~2x the figure the in-process replay of the same
    # capture measures (0.230 m RMS for these 120 s, PART_S; 0.22 m for the whole demo,
    # tests/test_replay.py; through the daemon at x10 the stamps add millimetres:
    # measured 0.224 m over the whole demo). Issue 19 changes the filter: move this bound
    # with the in-process figure
    assert any(s.mode == "fused" for s in sols)
    assert err[0] < 0.5, err
    # against --speed max: the DVL drives the solutions and stamps them with its own
    # clock, so they pair by t_valid; the rest differs by the daemon's stamps (ms)
    by_t = {round(s.t_valid, 3): s for s in ref if s.lat_deg is not None}
    pairs = [(s, by_t[round(s.t_valid, 3)]) for s in sols
             if s.lat_deg is not None and round(s.t_valid, 3) in by_t]
    assert len(pairs) >= 0.93 * len(by_t)
    dn = np.array([(a.lat_deg - b.lat_deg) * 111_100 for a, b in pairs])  # type: ignore[operator]
    de = np.array([(a.lon_deg - b.lon_deg) * 81_200 for a, b in pairs])  # type: ignore[operator]
    d = np.hypot(dn, de)
    # centimetres: the IMU (rx clock) is stamped by the daemon a few ms x speed off its
    # recorded t_rx, which moves the attitude interpolation; a decision taken at such a
    # stamp (which depth sample initialises, when the DVL gap closes) may shift a
    # stretch by < 1 m
    assert float(np.percentile(d, 95)) < 0.3, np.percentile(d, [50, 95, 99, 100])
    assert float(np.max(d)) < 1.5
    # NMEA: every GGA decodes with a valid checksum; fixed ones near the JSON track
    dec = NmeaDecoder()
    ggas = [m for d in nmea.got for m in dec.feed(d, 0.0)
            if isinstance(m, GnssFix) and m.sentence == "GGA"]
    assert dec.stats.checksum_errors == 0 and len(ggas) >= 50  # 1 Hz of ~120 s simulated
    fixed = [g for g in ggas if g.lat_deg is not None]
    assert len(fixed) > 25  # (> 50 of the whole demo's ~240)
    assert all(43.0495 < g.lat_deg < 43.0510 and 6.1195 < g.lon_deg < 6.1210  # type: ignore[operator]
               for g in fixed)


# --------------------------------------------------------------------------- --pty-only


def _player(tmp_path: Path, *extra: str,
            capture: Path = DEMO) -> tuple[subprocess.Popen[str], list[str]]:
    """``navd replay DEMO --pty-only`` as a subprocess; its stderr lines collected by a
    thread (the player blocks waiting for a reader, so nothing may block on its pipe)."""
    proc = subprocess.Popen(
        [PYTHON, "-m", "navd", "replay", str(capture), "--pty-only", "--speed", "16",
         "--skip-gaps", "5", "--pty-dir", str(tmp_path / "ptys"), *extra],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []

    def read() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line.rstrip("\n"))

    threading.Thread(target=read, daemon=True).start()
    return proc, lines


def _command(lines: list[str], timeout_s: float = 30.0) -> list[str]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for line in lines:
            if line.strip().startswith("navd run -c ") and "--replay-clock" in line:
                return line.split()
        time.sleep(0.05)
    raise AssertionError(f"no navd run command printed: {lines}")


def _their_config(tmp_path: Path, json_port: int) -> Path:
    """The user's own configuration: the demo vehicle, a JSON output to us."""
    text = CONFIG.read_text() + (
        "outputs:\n  targets:\n    - {name: mine, format: json, transport: udp, "
        f"host: 127.0.0.1, port: {json_port}, status: true, max_rate_hz: 100}}\n"
        "logging: {json: true, level: info}\n")
    path = tmp_path / "their.yaml"
    path.write_text(text)
    return path


def _stop(proc: subprocess.Popen[str], sig: int = signal.SIGTERM) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)
        raise


def test_pty_only_into_the_users_own_daemon(demo_part: Path, tmp_path: Path) -> None:
    """The player serves the ptys and prints the exact command; the user's daemon started
    with it navigates the old capture (its replay clock makes the 2024 sensor clocks agree
    with its stamps). The demo's first :data:`PART_S` s."""
    js = Udp()
    player, lines = _player(tmp_path, "-c", str(_their_config(tmp_path, js.port)),
                            capture=demo_part)
    daemon: subprocess.Popen[bytes] | None = None
    try:
        cmd = _command(lines)
        assert cmd[:3] == ["navd", "run", "-c"]
        log = open(tmp_path / "daemon.log", "wb")  # noqa: SIM115 - closed below
        daemon = subprocess.Popen([PYTHON, "-m", "navd", *cmd[1:]], cwd=ROOT, stdout=log,
                                  stderr=subprocess.STDOUT)
        end = time.monotonic() + 45
        while player.poll() is None and time.monotonic() < end:
            js.poll()
            time.sleep(0.05)
        assert player.wait(timeout=5) == 0, lines
        time.sleep(0.5)
        js.poll()
    finally:
        _stop(player)
        if daemon is not None:
            assert _stop(daemon) == 0  # type: ignore[arg-type]
            log.close()
        js.sock.close()
    assert "navd replay: every pty has a reader: playing" in lines
    docs = [json.loads(d) for d in js.got]
    sols = [d for d in docs if d["type"] == "solution" and d["lat_deg"] is not None]
    # > 250 of the 568 with a position in these 120 s (was > 500 of the whole demo's 1168)
    assert len(sols) > 250, (len(sols), lines, (tmp_path / "daemon.log").read_text()[-3000:])
    assert any(d["mode"] == "fused" for d in sols)
    err = horizontal_errors([solution_from_json(d) for d in sols], DEMO / "truth.csv")
    assert err is not None and err[0] < 3.0, err


def test_pty_only_without_the_clock_the_daemon_says_so_and_sigterm_cleans_up(
    tmp_path: Path,
) -> None:
    """The same daemon started without --replay-clock: every recorded sensor clock is two
    and a half years behind its host clock; within 10 s it logs the one offset they share
    and what to do. Then the player, stopped with SIGTERM, leaves no link, no temp dir."""
    js = Udp()
    player, lines = _player(tmp_path, "-c", str(_their_config(tmp_path, js.port)))
    daemon: subprocess.Popen[bytes] | None = None
    said: list[dict] = []
    try:
        cmd = _command(lines)
        work = Path(cmd[cmd.index("--replay-clock") + 1]).parent
        assert work.is_dir() and (tmp_path / "ptys" / "ttydvl").is_symlink()
        log_path = tmp_path / "daemon.log"
        log = open(log_path, "wb")  # noqa: SIM115 - closed below
        daemon = subprocess.Popen([PYTHON, "-m", "navd", *cmd[1:4]], cwd=ROOT, stdout=log,
                                  stderr=subprocess.STDOUT)
        while not any("every pty has a reader" in ln for ln in lines):
            assert player.poll() is None, lines
            time.sleep(0.05)
        t_play = time.monotonic()
        while not said and time.monotonic() - t_play < 12:
            for line in log_path.read_text(errors="replace").splitlines():
                if '"no_solution"' in line:
                    said.append(json.loads(line[line.index("{"):]))
            time.sleep(0.1)
        t_said = time.monotonic()
        assert player.poll() is None  # still playing: 240 s at x16
        assert _stop(player) == 143
    finally:
        _stop(player)
        if daemon is not None:
            _stop(daemon)  # type: ignore[arg-type]
            log.close()
        js.sock.close()
    assert said, log_path.read_text()[-3000:]
    assert t_said - t_play < 10.0
    first = said[0]["reasons"][0]
    assert first.startswith("dvl, usbl: one clock offset, ") and "behind the host" in first
    assert "--replay-clock" in first
    assert "navd replay: interrupted by SIGTERM: cleaned up" in lines
    assert not work.exists()
    assert not list((tmp_path / "ptys").iterdir())
