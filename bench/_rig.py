"""Shared rig of ``bench/latency.py``, ``bench/load.py`` and ``bench/memory.py``.

The daemon is run exactly as on the vehicle (``.venv/bin/python -m navd run -c CONFIG``,
fusion tracker, raw capture on with the shipped flush/fsync intervals, sd_notify and a
10 s watchdog as in ``systemd/navd.service``) reading five pseudo-terminals. The pty,
UDP and sd_notify helpers, the daemon process wrapper (``Rig``), the base configuration
(``write_config``) and the IMU/DVL frames are those of the end-to-end tests
(``tests/e2e/rig.py``).

What this module adds:

- a depth port (Paroscientific, 10 Hz nominal) and an uncapped output rate
  (``outputs.max_rate_hz`` far above the DVL rate, so no sample is hidden);
- a straight run east at 1 m/s from the e2e start point, with the ship's GGA above the
  vehicle and USBL fixes *on that track*, each delayed by :data:`USBL_DELAY_S` (its
  ``t_valid`` is 1 s before it is written, as the acoustic travel time + processing makes
  it), so every fix rolls the filter back and is accepted;
- a receiver *process* (not a thread: no GIL between the arrival and its stamp) that
  stamps every JSON / NMEA datagram and every line of gpsd's JSON watch with
  ``time.monotonic_ns()`` right after ``recv`` returns;
- optionally gpsd (``-b -n -N``) reading its own pty, fed a GGA at the DVL rate, half a
  DVL period after each ensemble (so navd and gpsd do not compete for the same instant);
- the analysis: DVL ensemble -> solution datagram, USBL fix -> first datagram reflecting
  it, GGA -> gpsd TPV, percentiles, and the daemon's CPU/RSS from ``/proc``.

Time: the bench stamps writes and arrivals on CLOCK_MONOTONIC (``time.monotonic_ns``, the
same clock as ``time.perf_counter_ns`` on Linux). The daemon's ``t_rx`` is its own
monotonic reading plus the UTC offset it records in the capture manifest
(``clock_offset_ns``), so ``t_valid_unix - clock_offset_ns`` (DVL with ``clock: rx``,
``latency_s: 0``) is the daemon's monotonic stamp of the ensemble's first byte: the
latency splits exactly into "pty -> daemon stamp" and "stamp -> datagram received".
"""

from __future__ import annotations

import bisect
import contextlib
import json
import math
import multiprocessing as mp
import os
import selectors
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from drivers import depth as depth_drv  # noqa: E402
from drivers import posidonia as posidonia_drv  # noqa: E402
from drivers.messages import Depth, UsblFix  # noqa: E402
from navd.outputs.json import status_reports  # noqa: E402
from navd.ptys import PtyPort  # noqa: E402
from navd.receivers import NotifyListener, UdpReceiver  # noqa: E402
from tests.e2e import rig as e2e  # noqa: E402

#: the vehicle's sensor rates at "1x" (Hz); "10x" multiplies every one
NOMINAL_HZ: dict[str, float] = {"imu": 100.0, "dvl": 5.0, "depth": 10.0, "gps": 1.0, "usbl": 0.25}
#: a USBL fix is written this long after its time of validity (s)
USBL_DELAY_S = 1.0
#: the vehicle runs east at this speed (m/s), level, heading 90 (e2e imu/dvl frames)
SPEED_MPS = 1.0
#: the ship's GGA antenna is this far north of the vehicle (m)
SHIP_OFFSET_N_M = 20.0
#: WATCHDOG_USEC given to the daemon: systemd/navd.service has WatchdogSec=10s
WATCHDOG_USEC = 10_000_000
DEPTH_OPTIONS = {"unit": "psi", "latitude_deg": e2e.LAT0, "atmospheric_dbar": 0.0}

_A, _E2 = 6378137.0, 6.69437999014e-3  # WGS-84


def track(dt_s: float) -> tuple[float, float]:
    """(lat, lon) in degrees of the vehicle ``dt_s`` after passing the e2e start point."""
    lat = math.radians(e2e.LAT0)
    n = _A / math.sqrt(1.0 - _E2 * math.sin(lat) ** 2)
    return e2e.LAT0, e2e.LON0 + math.degrees(SPEED_MPS * dt_s / (n * math.cos(lat)))


def ship_lat(lat_deg: float) -> float:
    m_per_deg = (
        math.pi / 180.0 * _A * (1 - _E2) / (1 - _E2 * math.sin(math.radians(lat_deg)) ** 2) ** 1.5
    )
    return lat_deg + SHIP_OFFSET_N_M / m_per_deg


# --------------------------------------------------------------------------- frames


def depth_frame(t: float, depth_m: float = e2e.DEPTH0) -> bytes:
    """A Paroscientific P4 reply for ``depth_m`` (decoded with :data:`DEPTH_OPTIONS`)."""
    return depth_drv.encode_paroscientific(
        Depth(t, t, depth_m),
        unit="psi",
        latitude_deg=DEPTH_OPTIONS["latitude_deg"],
        atmospheric_dbar=DEPTH_OPTIONS["atmospheric_dbar"],
    )


def ship_gga_frame(t: float, dt_s: float) -> bytes:
    """The ship's DGPS GGA at ``t``, above the vehicle ``dt_s`` into the run."""
    lat, lon = track(dt_s)
    return e2e.gga_frame(t, ship_lat(lat), lon)  # type: ignore[no-any-return]


def usbl_fix_frame(t_valid: float, k: int, dt_s: float) -> bytes:
    """$PTSAG of the vehicle's beacon, valid at ``t_valid`` = ``dt_s`` into the run."""
    lat, lon = track(dt_s)
    return posidonia_drv.encode(
        UsblFix(
            t_valid,
            t_valid,
            frame_number=k % 100000,
            beacon_id=e2e.BEACON,
            lat_deg=lat,
            lon_deg=lon,
            hydrophone_flags=0xF,
            depth_m=e2e.DEPTH0,
            depth_validity=1,
            sensor_depth_m=None,
        )
    )


#: GGA k given to gpsd has latitude GPSD_LAT0 + k * GPSD_LAT_STEP (k mod GPSD_K_MOD)
GPSD_LAT0, GPSD_LAT_STEP, GPSD_K_MOD = 43.0, 1e-6, 100_000


def gpsd_gga_frame(t: float, k: int) -> bytes:
    """A GGA whose latitude encodes ``k`` (so each TPV names the GGA it reflects)."""
    return e2e.gga_frame(t, GPSD_LAT0 + (k % GPSD_K_MOD) * GPSD_LAT_STEP, 6.0)  # type: ignore[no-any-return]


# --------------------------------------------------------------------------- config


def make_config(
    tmp: Path,
    links: dict[str, Path],
    nmea_port: int,
    json_port: int,
    capture_dir: Path,
    *,
    max_rate_hz: float = 1000.0,
    capture: bool = True,
    poll: Sequence[str] = (),
    poll_interval_s: float = 0.1,
) -> Path:
    """The e2e configuration (``write_config``) plus a depth port, outputs uncapped, the
    shipped capture intervals (flush 0.1 s, fsync 1 s) and the 10 s stats line; the ports
    in ``poll`` read on the daemon's shared tick (``poll: true``), the IMU then on its own
    sample clock (``clock: sample_time_fine``), which a late read does not shift."""
    path = e2e.write_config(tmp, links, nmea_port, json_port, capture_dir)
    doc = yaml.safe_load(path.read_text())
    doc["ports"]["depth"] = {
        "url": str(links["depth"]),
        "driver": "paroscientific",
        "options": dict(DEPTH_OPTIONS),
        "serial": {"baud": 9600},
        "timeout_s": 3.0,
    }
    doc["ports"]["imu"]["timeout_s"] = 1.0
    doc["outputs"]["max_rate_hz"] = max_rate_hz
    doc["outputs"]["status_interval_s"] = 0.5
    doc["capture"].update(enabled=capture, flush_interval_s=0.1, fsync_interval_s=1.0)
    doc["logging"]["stats_interval_s"] = 10.0
    if poll:
        doc["daemon"] = {"poll_interval_s": poll_interval_s}
    for name in poll:
        doc["ports"][name]["poll"] = True
        if name == "imu":
            doc["ports"]["imu"]["options"] = {"clock": "sample_time_fine"}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


# --------------------------------------------------------------------------- receiver


def _receiver(conn: Connection, udp: dict[str, socket.socket], gpsd_port: int | None) -> None:
    """Child process: stamp every datagram / gpsd line until told to stop, then send all."""
    got: dict[str, list[tuple[int, bytes]]] = {name: [] for name in udp}
    sel = selectors.DefaultSelector()
    for name, s in udp.items():
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ, name)
    gpsd: socket.socket | None = None
    buf = b""
    if gpsd_port is not None:
        got["gpsd"] = []
        gpsd = socket.create_connection(("127.0.0.1", gpsd_port), timeout=5)
        gpsd.sendall(b'?WATCH={"enable":true,"json":true}\n')
        gpsd.setblocking(False)
        sel.register(gpsd, selectors.EVENT_READ, "gpsd")
    sel.register(conn, selectors.EVENT_READ, "ctl")
    conn.send("ready")
    mono = time.monotonic_ns
    while True:
        stop = False
        for key, _ev in sel.select():
            name = key.data
            if name == "ctl":
                stop = True
            elif name == "gpsd":
                assert gpsd is not None
                try:
                    data = gpsd.recv(65536)
                except BlockingIOError:
                    continue
                t = mono()
                buf += data
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    got["gpsd"].append((t, line))
            else:
                s = udp[name]
                while True:
                    try:
                        data = s.recv(65536)
                    except BlockingIOError:
                        break
                    got[name].append((mono(), data))
        if stop:
            break
    conn.recv()
    conn.send(got)


# --------------------------------------------------------------------------- /proc


def proc_cpu_s(pid: int) -> float:
    """utime + stime of ``pid`` (all its threads) in seconds."""
    text = Path(f"/proc/{pid}/stat").read_text()
    fields = text[text.rindex(")") + 2 :].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def proc_mem_kb(pid: int) -> dict[str, int]:
    """VmRSS and VmHWM of ``pid`` (kB)."""
    out: dict[str, int] = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, rest = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = int(rest.split()[0])
    return out


def loadavg() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def machine() -> dict[str, str]:
    cpu = "?"
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    return {
        "nproc": str(os.cpu_count()),
        "cpu": cpu,
        "python": sys.version.split()[0],
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }


# --------------------------------------------------------------------------- the run


@dataclass
class RunResult:
    scale: float
    seconds: float
    warmup_s: float
    t_start_ns: int  # monotonic start of the feed
    clock_offset_ns: int  # the daemon's (capture manifest)
    dvl_writes: list[int]  # monotonic ns of each DVL ensemble's write, index = k
    fix_writes: list[tuple[int, int]]  # (monotonic ns, DVL k written right after it)
    gpsd_writes: list[int]
    frames_written: dict[str, int]
    write_stalls: int
    received: dict[str, list[tuple[int, bytes]]]
    cpu_s: float  # daemon CPU over the measurement window
    window_s: float
    rss_kb: list[int] = field(default_factory=list)  # sampled every second
    mem_end: dict[str, int] = field(default_factory=dict)
    loadavg_start: str = ""
    loadavg_end: str = ""
    exit_code: int | None = None
    daemon_log: str = ""

    @property
    def t_measure_ns(self) -> int:
        return self.t_start_ns + int(self.warmup_s * 1e9)


def _wait_tcp(port: int, proc: subprocess.Popen[bytes], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"gpsd exited early with {proc.returncode}")
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.2):
            return
        time.sleep(0.05)
    raise RuntimeError(f"gpsd did not listen on {port} within {timeout} s")


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def gpsd_exe() -> str | None:
    return shutil.which("gpsd") or shutil.which("gpsd", path="/usr/sbin:/sbin")


def _manifest_offset(capture_dir: Path, timeout_s: float = 5.0) -> int:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for m in sorted(capture_dir.glob("*/manifest.yaml")):
            doc = yaml.safe_load(m.read_text())
            if doc and "clock_offset_ns" in doc:
                return int(doc["clock_offset_ns"])
        time.sleep(0.05)
    raise RuntimeError(f"no clock_offset_ns in a manifest under {capture_dir}")


def run(
    seconds: float,
    scale: float = 1.0,
    *,
    gpsd: bool = False,
    warmup_s: float = 3.0,
    drain_s: float = 1.5,
    log: Any = None,
    poll: Sequence[str] = (),
    poll_interval_s: float = 0.1,
    stagger: bool = False,
) -> RunResult:
    """Start the daemon on ptys, feed the dive at ``scale`` x :data:`NOMINAL_HZ` for
    ``warmup_s + seconds``, collect every datagram (and gpsd's TPVs with ``gpsd``).

    Every sensor's first frame is at t = 0, so each DVL ensemble is written right after an
    IMU frame (and every other one after a depth line): the worst case, where the ensemble
    waits for the daemon's work on them. ``stagger`` offsets depth, DVL and GPS by 1/4,
    1/2 and 3/4 of an IMU period, as free-running sensors mostly are."""
    rates = {k: v * scale for k, v in NOMINAL_HZ.items()}
    dvl_per_fix = round(rates["dvl"] / rates["usbl"])
    say = log or (lambda *_a: None)
    with tempfile.TemporaryDirectory(prefix="navd-bench-") as tmp_s:
        tmp = Path(tmp_s)
        names = ["imu", "dvl", "depth", "gps", "usbl"]
        links = {n: tmp / f"tty{n.upper()}" for n in names}
        ports = {n: PtyPort(links[n], n) for n in names}
        nmea, js = UdpReceiver(), UdpReceiver()
        for r in (nmea, js):
            r.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        notify = NotifyListener(tmp / "notify.sock")
        capture_dir = tmp / "captures"
        config = make_config(
            tmp, links, nmea.port, js.port, capture_dir, poll=poll, poll_interval_s=poll_interval_s
        )
        rig = e2e.Rig(tmp, ports, nmea, js, notify, config, capture_dir)
        gpsd_proc: subprocess.Popen[bytes] | None = None
        gpsd_pty = None
        recv_proc = None
        ctl: Connection | None = None
        try:
            rig.start(watchdog_usec=WATCHDOG_USEC)
            rig.wait_notify("READY=1", timeout_s=20)
            assert rig.proc is not None
            pid = rig.proc.pid
            offset_ns = _manifest_offset(capture_dir)
            gport = None
            if gpsd:
                exe = gpsd_exe()
                if exe is None:
                    raise RuntimeError("gpsd not installed (apt-get install -y gpsd gpsd-clients)")
                gpsd_pty = PtyPort(tmp / "ttyGPSD")
                gport = _free_tcp_port()
                gpsd_proc = subprocess.Popen(
                    [
                        exe,
                        "-N",
                        "-n",
                        "-b",
                        "-S",
                        str(gport),
                        "-F",
                        str(tmp / "gpsd.sock"),
                        "-P",
                        str(tmp / "gpsd.pid"),
                        os.ttyname(gpsd_pty.slave),
                    ],
                    stdout=(tmp / "gpsd.log").open("wb"),
                    stderr=subprocess.STDOUT,
                )
                _wait_tcp(gport, gpsd_proc, 10)
            ctx = mp.get_context("fork")
            ctl, child = ctx.Pipe()
            recv_proc = ctx.Process(
                target=_receiver,
                args=(child, {"json": js.sock, "nmea": nmea.sock}, gport),
                daemon=True,
            )
            recv_proc.start()
            if not ctl.poll(10):
                raise RuntimeError("receiver process did not start")
            ctl.recv()
            say(f"daemon pid {pid} ready; feeding {warmup_s + seconds:.0f} s at {scale:g}x")

            dvl_writes: list[int] = []
            fix_writes: list[tuple[int, int]] = []
            gpsd_writes: list[int] = []
            written = dict.fromkeys(names, 0)
            stalls = 0
            rss: list[int] = []
            n_next = dict.fromkeys([*names, "gpsd"], 0)
            periods = {n: 1.0 / rates[n] for n in names if n != "usbl"}
            periods["gpsd"] = periods["dvl"]
            phase = {n: 0.0 for n in periods}
            phase["gpsd"] = 0.5 * periods["dvl"]
            if stagger:  # free-running sensors: no write shares an instant with an IMU frame
                imu_p = periods["imu"]
                phase.update(depth=0.25 * imu_p, dvl=0.5 * imu_p, gps=0.75 * imu_p)
                phase["gpsd"] += 0.5 * imu_p
            total_s = warmup_s + seconds
            load0 = loadavg()
            mono = time.monotonic_ns
            t0 = mono()
            t_wall0 = time.time()
            t_measure = t0 + int(warmup_s * 1e9)
            cpu0: float | None = None
            t_cpu0 = 0
            next_sample = t0
            order = ["imu", "depth", "gps", "dvl", "gpsd"]

            def write(port: Any, frame: bytes) -> None:
                nonlocal stalls
                if not port.write_all(frame, timeout_s=2.0):
                    stalls += 1

            while True:
                now = mono()
                el = (now - t0) / 1e9
                done = el >= total_s
                if done:  # a last pass writes every event due before total_s, exactly
                    el = total_s - 1e-9
                if cpu0 is None and now >= t_measure:
                    cpu0, t_cpu0 = proc_cpu_s(pid), mono()
                if now >= next_sample:
                    rss.append(proc_mem_kb(pid).get("VmRSS", 0))
                    next_sample += 1_000_000_000
                for n in order:
                    if n == "gpsd" and gpsd_pty is None:
                        continue
                    while phase[n] + n_next[n] * periods[n] <= el:
                        k = n_next[n]
                        n_next[n] += 1
                        t_ev = phase[n] + k * periods[n]
                        t_wall = t_wall0 + t_ev
                        if n == "imu":
                            write(ports["imu"], e2e.imu_frame(t_wall, k))
                        elif n == "depth":
                            write(ports["depth"], depth_frame(t_wall))
                        elif n == "gps":
                            write(ports["gps"], ship_gga_frame(t_wall, t_ev))
                        elif n == "gpsd":
                            assert gpsd_pty is not None
                            frame = gpsd_gga_frame(time.time(), k)
                            gpsd_writes.append(mono())
                            write(gpsd_pty, frame)
                        else:  # dvl, preceded by the USBL fix every dvl_per_fix ensembles
                            dvl = e2e.dvl_frame(t_wall, k, SPEED_MPS)
                            if k % dvl_per_fix == 0:
                                fk = k // dvl_per_fix
                                fix = usbl_fix_frame(
                                    time.time() - USBL_DELAY_S, fk, t_ev - USBL_DELAY_S
                                )
                                fix_writes.append((mono(), k))
                                write(ports["usbl"], fix)
                                written["usbl"] += 1
                            dvl_writes.append(mono())
                            write(ports["dvl"], dvl)
                        if n in written:
                            written[n] += 1
                if done:
                    break
                nxt = min(
                    phase[n] + n_next[n] * periods[n]
                    for n in order
                    if n != "gpsd" or gpsd_pty is not None
                )
                wait = nxt - (mono() - t0) / 1e9
                if wait > 0:
                    time.sleep(wait)
            t_cpu1 = mono()
            cpu1 = proc_cpu_s(pid)
            if cpu0 is None:
                cpu0, t_cpu0 = cpu1, t_cpu1
            load1 = loadavg()
            time.sleep(drain_s)
            mem_end = proc_mem_kb(pid)
            ctl.send("stop")
            if not ctl.poll(30):
                raise RuntimeError("receiver process did not report")
            received = ctl.recv()
            recv_proc.join(5)
            code = rig.stop(signal.SIGTERM, timeout_s=15)
            return RunResult(
                scale=scale,
                seconds=seconds,
                warmup_s=warmup_s,
                t_start_ns=t0,
                clock_offset_ns=offset_ns,
                dvl_writes=dvl_writes,
                fix_writes=fix_writes,
                gpsd_writes=gpsd_writes,
                frames_written=written,
                write_stalls=stalls,
                received=received,
                cpu_s=cpu1 - cpu0,
                window_s=(t_cpu1 - t_cpu0) / 1e9,
                rss_kb=rss,
                mem_end=mem_end,
                loadavg_start=load0,
                loadavg_end=load1,
                exit_code=code,
                daemon_log=rig.log_text(),
            )
        finally:
            if recv_proc is not None and recv_proc.is_alive():
                recv_proc.kill()
            if rig.proc is not None and rig.proc.poll() is None:
                rig.proc.kill()
                rig.proc.wait(timeout=5)
            if gpsd_proc is not None and gpsd_proc.poll() is None:
                gpsd_proc.terminate()
                try:
                    gpsd_proc.wait(timeout=3)
                except subprocess.TimeoutExpired:
                    gpsd_proc.kill()
                    gpsd_proc.wait(timeout=3)
            for p in ports.values():
                p.close()
            if gpsd_pty is not None:
                gpsd_pty.close()
            nmea.close()
            js.close()
            notify.close()


# --------------------------------------------------------------------------- analysis


def pct(values: Sequence[float], p: float) -> float:
    """Nearest-rank percentile (``p`` in %): with n < 100 / (100 - p) it is the maximum."""
    if not values:
        return math.nan
    s = sorted(values)
    return s[min(len(s) - 1, max(0, math.ceil(p / 100.0 * len(s)) - 1))]


def summary_ms(values_ns: Sequence[int]) -> dict[str, float]:
    ms = [v / 1e6 for v in values_ns]
    return {
        "n": len(ms),
        "p50": pct(ms, 50),
        "p99": pct(ms, 99),
        "p99.9": pct(ms, 99.9),
        "max": max(ms) if ms else math.nan,
    }


@dataclass
class Solutions:
    """The JSON solution datagrams of a run, each matched to the DVL ensemble it reflects."""

    arrivals: list[int]  # monotonic ns
    docs: list[dict[str, Any]]
    dvl_k: list[int | None]  # the ensemble whose t_rx is the solution's t_valid


def solutions(res: RunResult) -> Solutions:
    arr, docs, ks = [], [], []
    writes = res.dvl_writes
    for t, data in res.received.get("json", []):
        d = json.loads(data)
        if d.get("type") != "solution":
            continue
        t_rx_mono = round(d["t_valid_unix"] * 1e9) - res.clock_offset_ns
        i = bisect.bisect_right(writes, t_rx_mono + 2_000) - 1  # JSON t: 1 us
        # the latest ensemble written before the daemon's stamp (of its chunk)
        k: int | None = i if i >= 0 and t_rx_mono - writes[i] < 2e9 else None
        arr.append(t)
        docs.append(d)
        ks.append(k)
    return Solutions(arr, docs, ks)


def dvl_latency(res: RunResult, sols: Solutions) -> dict[str, Any]:
    """DVL write -> the first JSON solution reflecting it, and the split at the daemon's
    stamp.

    Normally ensemble k gives its own solution. When the daemon reads late (more than a
    DVL period), several ensembles come in one chunk with one stamp; their solutions
    share one ``t_valid`` and the output rate limiter (one per ``t_valid`` slot) sends only
    the first. Every ensemble of the chunk is then reflected by that datagram: its
    latency is that datagram's arrival minus its own write (counted as ``coalesced``).
    """
    n = len(res.dvl_writes)
    own: dict[int, tuple[int, int]] = {}  # k -> (arrival, daemon stamp)
    for t, d, k in zip(sols.arrivals, sols.docs, sols.dvl_k, strict=True):
        if k is not None and k not in own:
            own[k] = (t, round(d["t_valid_unix"] * 1e9) - res.clock_offset_ns)
    total, inbound, daemon, unpaired = [], [], [], []
    after_fix = {k for _w, k in res.fix_writes}
    coalesced = unreflected = 0
    nxt: tuple[int, int] | None = None
    for k in range(n - 1, -1, -1):  # the first datagram of an ensemble >= k
        if k in own:
            nxt = own[k]
        if res.dvl_writes[k] < res.t_measure_ns:
            continue
        if nxt is None:
            unreflected += 1
            continue
        t, t_rx = nxt
        w = res.dvl_writes[k]
        total.append(t - w)
        if k not in after_fix:
            unpaired.append(t - w)
        if k in own:
            inbound.append(t_rx - w)
            daemon.append(t - t_rx)
        else:
            coalesced += 1
    expected = sum(1 for w in res.dvl_writes if w >= res.t_measure_ns)
    return {
        "json": summary_ms(total),
        "pty_to_stamp": summary_ms(inbound),
        "stamp_to_datagram": summary_ms(daemon),
        "json_no_fix_before": summary_ms(unpaired),
        "expected": expected,
        "coalesced": coalesced,
        "missing": unreflected,
    }


def _gga_sod(data: bytes) -> float | None:
    for line in data.split(b"\r\n"):
        if line[3:6] == b"GGA":
            tod = line.split(b",")[1]
            if len(tod) >= 6:
                return int(tod[0:2]) * 3600 + int(tod[2:4]) * 60 + float(tod[4:])
    return None


def nmea_latency(res: RunResult, sols: Solutions) -> dict[str, Any]:
    """DVL write -> the first NMEA datagram reflecting it. NMEA datagram i is the same
    solution as JSON solution i (both targets are sent in the same tracker step); checked
    on the GGA time (10 ms on the wire) against the JSON t_valid. A datagram that matches
    no solution ahead (the NMEA target's no-fix status sentences before the first
    solution: ``Pipeline.status_outputs``) is counted ``unpaired`` and skipped, without
    losing its place in the solutions."""
    own: dict[int, int] = {}
    mismatched = 0
    j = 0
    docs = sols.docs
    for t, data in res.received.get("nmea", []):
        sod = _gga_sod(data)
        if sod is None:
            mismatched += 1
            continue
        for i in range(j, min(len(docs), j + 64)):  # the solutions sent around it
            tv = docs[i]["t_valid_unix"] % 86400.0
            diff = abs(sod - tv)
            if min(diff, 86400.0 - diff) <= 0.0151:
                break
        else:
            mismatched += 1
            continue
        j = i
        k = sols.dvl_k[j]
        if k is not None and k not in own:
            own[k] = t
        j += 1
    out = []
    nxt: int | None = None
    for k in range(len(res.dvl_writes) - 1, -1, -1):
        nxt = own.get(k, nxt)
        if nxt is not None and res.dvl_writes[k] >= res.t_measure_ns:
            out.append(nxt - res.dvl_writes[k])
    return {"nmea": summary_ms(out), "unpaired": mismatched}


def usbl_latency(res: RunResult, sols: Solutions) -> dict[str, Any]:
    """USBL fix write -> the first solution datagram that reflects it: the first received
    after the write whose horizontal sigma is below the previous solution's (only a
    position update lowers it). ``paired``: that solution is the one of the DVL ensemble
    written right after the fix."""
    sig = []
    for d in sols.docs:
        sn, se = d.get("sigma_north_m"), d.get("sigma_east_m")
        sig.append(math.hypot(sn, se) if sn is not None and se is not None else math.inf)
    lat, paired, unreflected = [], 0, 0
    drops = {i for i in range(1, len(sig)) if sig[i] < sig[i - 1]}
    used: set[int] = set()
    for w, k in res.fix_writes:
        if w < res.t_measure_ns:
            continue
        i = bisect.bisect_right(sols.arrivals, w)
        hit = None
        while i < len(sig) and sols.arrivals[i] - w < 3e9:
            if i in drops:
                hit = i
                break
            i += 1
        if hit is None:
            unreflected += 1
            continue
        used.add(hit)
        lat.append(sols.arrivals[hit] - w)
        paired += sols.dvl_k[hit] == k
    spurious = sum(1 for i in drops if i not in used and sols.arrivals[i] >= res.t_measure_ns)
    return {
        "usbl": summary_ms(lat),
        "paired": paired,
        "unreflected": unreflected,
        "spurious_drops": spurious,
    }


def gpsd_latency(res: RunResult) -> dict[str, Any]:
    """GGA write to gpsd's pty -> the TPV carrying its latitude on gpsd's JSON watch."""
    out: list[int] = []
    seen: set[int] = set()
    for t, line in res.received.get("gpsd", []):
        try:
            d = json.loads(line)
        except ValueError:
            continue
        if d.get("class") != "TPV" or "lat" not in d:
            continue
        k = round((d["lat"] - GPSD_LAT0) / GPSD_LAT_STEP)
        # k mod GPSD_K_MOD: runs are far shorter than 100000 GGAs
        if k in seen or not 0 <= k < len(res.gpsd_writes):
            continue
        seen.add(k)
        w = res.gpsd_writes[k]
        if w >= res.t_measure_ns and t >= w:
            out.append(t - w)
    expected = sum(1 for w in res.gpsd_writes if w >= res.t_measure_ns)
    return {"gpsd": summary_ms(out), "expected": expected, "missing": expected - len(out)}


def status_docs(res: RunResult) -> list[tuple[int, dict[str, Any]]]:
    docs = [(t, json.loads(data)) for t, data in res.received.get("json", [])]
    return status_reports(docs)


def fmt_row(name: str, s: dict[str, float]) -> str:
    return (
        f"{name:<34} n={s['n']:>5}  p50 {s['p50']:7.3f}  p99 {s['p99']:7.3f}  "
        f"p99.9 {s['p99.9']:7.3f}  max {s['max']:7.3f} ms"
        + ("  (p99.9 = max: n < 1000)" if 0 < s["n"] < 1000 else "")
    )
