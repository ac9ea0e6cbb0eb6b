"""The end-to-end rig: a synthetic dive made with the drivers' encoders, and ``navd run``
as a subprocess reading it from pseudo-terminals at stable paths (:class:`navd.ptys.PtyPort`),
sending to UDP receivers and a notify socket (:mod:`navd.receivers`).

Used by the e2e tests (``tests/e2e/conftest.py`` makes :func:`make_rig` a fixture), by
``tests/test_pipeline.py`` (the in-process pipeline and the daemon are tested on the same
bytes) and by the benches (``bench/_rig.py``, ``bench/faults.py``): ``from tests.e2e import
rig``.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from drivers import nmea as nmea_drv
from drivers import posidonia as posidonia_drv
from drivers import rdi_pd0, xsens
from drivers.messages import GnssFix, ImuSample, UsblFix
from navd import geodesy
from navd.clock import Clock
from navd.ptys import PtyPort
from navd.receivers import NotifyListener, UdpReceiver

ROOT = Path(__file__).resolve().parents[2]
PYTHON = str(ROOT / ".venv" / "bin" / "python")
if not Path(PYTHON).exists():
    PYTHON = sys.executable

#: this process's UNIX - monotonic offset, for Rig.now() before a daemon has logged its own
_OWN_OFFSET_NS = Clock.measure_offset_ns()
BEACON = 3
LAT0, LON0, DEPTH0 = 43.0, 6.0, 100.0


# --------------------------------------------------------------------------- the dive


def imu_frame(t: float, k: int) -> bytes:
    """A level vehicle heading east (90 deg), no rotation."""
    return xsens.encode(
        ImuSample(
            t,
            t,
            packet_counter=k & 0xFFFF,
            sample_time_fine=round(t * 10_000) % 2**32,  # the MT's 10 kHz sample clock
            roll_deg=0.0,
            pitch_deg=0.0,
            heading_deg=90.0,
            rate_body_radps=(0.0, 0.0, 0.0),
        )
    )


def dvl_frame(t: float, k: int, speed_mps: float = 1.0) -> bytes:
    """Bottom track in the earth frame: ``speed_mps`` east."""
    bt = rdi_pd0.make_bottom_track(
        t, t, (speed_mps, 0.0, 0.0), frame="earth", ensemble_number=k + 1
    )
    return rdi_pd0.encode(bt)


def usbl_frame(t: float, k: int, t_start: float | None = None, speed_mps: float = 1.0) -> bytes:
    """A $PTSAG fix of the vehicle at ``t``: at (LAT0, LON0) at ``t_start`` (the first fix,
    by default ``t`` itself), moving east at ``speed_mps`` like the DVL says."""
    east = speed_mps * (t - t_start) if t_start is not None else 0.0
    lat, lon, _h = geodesy.ned_to_geodetic(
        0.0, east, 0.0, math.radians(LAT0), math.radians(LON0), -DEPTH0
    )
    return posidonia_drv.encode(
        UsblFix(
            t,
            t,
            frame_number=k,
            beacon_id=BEACON,
            lat_deg=math.degrees(lat),
            lon_deg=math.degrees(lon),
            hydrophone_flags=0xF,
            depth_m=DEPTH0,
            depth_validity=1,
            sensor_depth_m=None,
        )
    )


def gga_frame(t: float, lat_deg: float | None = None, lon_deg: float | None = None) -> bytes:
    """The ship's DGPS GGA at ``t`` (by default just north of the vehicle's start)."""
    return nmea_drv.encode(
        GnssFix(
            t,
            t,
            lat_deg=LAT0 + 0.001 if lat_deg is None else lat_deg,
            lon_deg=LON0 if lon_deg is None else lon_deg,
            quality=2,
            num_sats=9,
            hdop=0.9,
            alt_msl_m=12.0,
            geoid_sep_m=47.0,
            talker="GP",
        )
    )


RATES_HZ = {"imu": 50.0, "dvl": 5.0, "usbl": 0.5, "gps": 1.0}
#: the ports' timeout_s in :func:`write_config` (a port silent longer goes stale)
PORT_TIMEOUT_S = {"imu": 0.5, "dvl": 1.0, "gps": 3.0, "usbl": 5.0}
#: the config's outputs.status_interval_s: a status datagram and STATUS line this often
STATUS_INTERVAL_S = 0.5


def dive_frames(t0: float, duration_s: float) -> list[tuple[float, str, bytes]]:
    """``(t, port, frame)`` for a straight run east, time-ordered: IMU 50 Hz, DVL 5 Hz
    (after the IMU sample of the same instant), USBL every 2 s, GGA 1 Hz."""
    out: list[tuple[float, int, str, bytes]] = []
    for port, rate in RATES_HZ.items():
        n = int(duration_s * rate)
        for k in range(n):
            t = t0 + k / rate + (0.01 if port == "usbl" else 0.0)
            if port == "imu":
                frame = imu_frame(t, k)
            elif port == "dvl":
                frame = dvl_frame(t + 0.001, k)
            elif port == "usbl":
                frame = usbl_frame(t, k, t0 + 0.01)
            else:
                frame = gga_frame(t)
            out.append((t, list(RATES_HZ).index(port), port, frame))
    out.sort(key=lambda x: (x[0], x[1]))
    return [(t, p, f) for t, _i, p, f in out]


# --------------------------------------------------------------------------- the daemon


@dataclass
class Rig:
    """Everything one e2e test needs: ptys, receivers, notify socket, config, process."""

    tmp: Path
    ports: dict[str, PtyPort]
    nmea: UdpReceiver
    json: UdpReceiver
    notify: NotifyListener
    config: Path
    capture_dir: Path
    proc: subprocess.Popen[bytes] | None = None
    log_path: Path | None = None
    k: dict[str, int] = field(default_factory=dict)
    clock_offset_ns: int | None = None
    #: the monotonic time of every tick of each :meth:`feed` (its 5 ms sleep loop): the
    #: control a timing assert measures against (:meth:`poll_gap_max`)
    ticks: list[list[float]] = field(default_factory=list)

    def poll_gap_max(self, t0: float = 0.0, t1: float = float("inf")) -> float:
        """The longest gap between two ticks of a feed between ``t0`` and ``t1``
        (monotonic): how late this process's own 5 ms sleep loop woke up under the load
        of the moment, and so how late it may have stamped what it received."""
        gaps = [b - a for ts in self.ticks for a, b in itertools.pairwise(ts)
                if t0 <= a and b <= t1]  # fmt: skip
        return max(gaps, default=0.0)

    def now(self) -> float:
        """UNIX time on the running daemon's time base: monotonic + the offset it logged at
        start (``starting`` event), which a wall-clock step does not move. Phase bounds and
        frame times use it, so a step of this VM's wall clock during a test (seen in CI: the
        guest clock is corrected by seconds at a time) cannot shift them against the
        daemon's stamps. Before the daemon has logged it: this process's own offset."""
        if self.clock_offset_ns is None:
            for line in self.log_text().splitlines():
                if '"clock_offset_ns"' in line and '"starting"' in line:
                    with contextlib.suppress(ValueError, KeyError, TypeError):
                        doc = json.loads(line[line.index("{"):])  # after "<6>"
                        self.clock_offset_ns = int(doc["clock_offset_ns"])
                        break
        off = self.clock_offset_ns if self.clock_offset_ns is not None else _OWN_OFFSET_NS
        return (time.monotonic_ns() + off) / 1e9

    def start(
        self, watchdog_usec: int = 1_000_000, extra_env: dict[str, str] | None = None
    ) -> None:
        """``navd run -c CONFIG`` as systemd would start it (NOTIFY_SOCKET, WATCHDOG_USEC;
        ``extra_env``, e.g. LD_PRELOAD for libfaketime), its output into ``daemon.log``."""
        env = {
            **os.environ,
            "NOTIFY_SOCKET": str(self.notify.path),
            "WATCHDOG_USEC": str(watchdog_usec),
            "PYTHONUNBUFFERED": "1",
            **(extra_env or {}),
        }
        env.pop("WATCHDOG_PID", None)
        env.pop("JOURNAL_STREAM", None)
        self.log_path = self.tmp / "daemon.log"
        self.clock_offset_ns = None
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(
                [PYTHON, "-m", "navd", "run", "-c", str(self.config)],
                cwd=ROOT,
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path else ""

    def wait_notify(self, prefix: str, timeout_s: float) -> str:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.notify.poll()
            for _t, msg in self.notify.got:
                for line in msg.splitlines():
                    if line.startswith(prefix):
                        return msg
            self.check_alive()
            time.sleep(0.02)
        raise AssertionError(f"no {prefix!r} from the daemon in {timeout_s} s;\n{self.log_text()}")

    def check_alive(self) -> None:
        if self.proc is not None and self.proc.poll() is not None:
            raise AssertionError(f"daemon exited with {self.proc.returncode}:\n{self.log_text()}")

    def feed(
        self,
        duration_s: float,
        skip: frozenset[str] = frozenset(),
        on_tick: object = None,
        until: Callable[[], bool] | None = None,
    ) -> float:
        """Write the dive live for ``duration_s``: frames stamped on the daemon's time base
        (:meth:`now`; PTSAG carries its own UTC), paced on the monotonic clock. With
        ``until``, stop as soon as it returns true (asked on every tick, after the
        receivers are polled): ``duration_s`` is then the deadline. Returns the seconds
        fed."""
        rates = RATES_HZ
        start = time.monotonic()
        t_wall0 = self.now()
        next_k = dict.fromkeys(rates, 0)
        ticks: list[float] = []
        self.ticks.append(ticks)
        while True:
            ticks.append(time.monotonic())
            now = ticks[-1] - start
            if now >= duration_s:
                break
            for port, rate in rates.items():
                while next_k[port] / rate <= now:
                    k = self.k.get(port, 0)
                    t = t_wall0 + next_k[port] / rate
                    if port not in skip:
                        if port == "imu":
                            frame = imu_frame(t, k)
                        elif port == "dvl":
                            frame = dvl_frame(t, k)
                        elif port == "usbl":
                            frame = usbl_frame(self.now(), k, t_wall0)
                        else:
                            frame = gga_frame(t)
                        self.ports[port].write_all(frame)
                    self.k[port] = k + 1
                    next_k[port] += 1
            if callable(on_tick):
                on_tick(now)
            self.nmea.poll()
            self.json.poll()
            self.notify.poll()
            if until is not None and until():
                break
            time.sleep(0.005)
        return ticks[-1] - start

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int:
        assert self.proc is not None
        self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5)
            raise AssertionError(f"daemon did not stop on {sig}:\n{self.log_text()}") from None


def write_config(
    tmp: Path,
    links: dict[str, Path],
    nmea_port: int,
    json_port: int,
    capture_dir: Path,
    extra: str = "",
    targets: str = "",
) -> Path:
    """The rig's config; ``targets``: more output targets (YAML flow mappings, one per
    line, e.g. ``- {name: view, format: json, ...}``), ``extra``: more top-level keys."""
    more = "".join(f"    {line.strip()}\n" for line in targets.splitlines() if line.strip())
    text = f"""\
vehicle:
  name: e2e
  usbl_beacon_id: {BEACON}
ports:
  imu:
    url: {links["imu"]}
    driver: xsens_mtdata2
    serial: {{baud: 921600}}
    timeout_s: {PORT_TIMEOUT_S["imu"]}
  dvl:
    url: {links["dvl"]}
    driver: rdi_pd0
    options: {{clock: rx}}
    serial: {{baud: 115200}}
    timeout_s: {PORT_TIMEOUT_S["dvl"]}
  gps:
    url: {links["gps"]}
    driver: nmea
    serial: {{baud: 4800}}
    timeout_s: {PORT_TIMEOUT_S["gps"]}
  usbl:
    url: {links["usbl"]}
    driver: posidonia
    timeout_s: {PORT_TIMEOUT_S["usbl"]}
outputs:
  max_rate_hz: 10.0
  status_interval_s: {STATUS_INTERVAL_S}
  targets:
    - {{name: nmea, format: nmea, transport: udp, host: 127.0.0.1, port: {nmea_port},
        sentences: [GGA, RMC, ZDA]}}
    - {{name: json, format: json, transport: udp, host: 127.0.0.1, port: {json_port},
        status: true}}
{more}capture:
  directory: {capture_dir}
  flush_interval_s: 0.05
  fsync_interval_s: 0
logging:
  level: info
  json: true
  stats_interval_s: 1.0
{extra}"""
    path = tmp / "navd.yaml"
    path.write_text(text)
    return path


#: no datagram the daemon sends may be larger (docs/json-output.md): checked at the end of
#: every rig run that did not fail otherwise
MAX_DATAGRAM_BYTES = 1400


def oversized(datagrams: list[tuple[float, bytes]]) -> list[int]:
    """Sizes of the datagrams over :data:`MAX_DATAGRAM_BYTES`."""
    return [len(d) for _t, d in datagrams if len(d) > MAX_DATAGRAM_BYTES]


@contextlib.contextmanager
def make_rig(tmp: Path, extra: str = "", targets: str = "") -> Iterator[Rig]:
    """A rig in ``tmp`` (ptys, receivers, notify socket, :func:`write_config` with
    ``extra`` and ``targets``); the daemon, if started, is killed and everything closed on
    exit. A run that ends without an exception fails if the daemon sent a datagram over
    :data:`MAX_DATAGRAM_BYTES` to the rig's receivers."""
    tmp.mkdir(parents=True, exist_ok=True)
    links = {name: tmp / f"tty{name.upper()}" for name in RATES_HZ}
    ports = {name: PtyPort(link, name, keep_sent=True) for name, link in links.items()}
    nmea, js = UdpReceiver(), UdpReceiver()
    notify = NotifyListener(tmp / "notify.sock")
    capture_dir = tmp / "captures"
    config = write_config(tmp, links, nmea.port, js.port, capture_dir, extra, targets)
    r = Rig(tmp, ports, nmea, js, notify, config, capture_dir)
    try:
        yield r
        for recv in (nmea, js):
            recv.poll()
            big = oversized(recv.got)
            assert not big, f"datagrams over {MAX_DATAGRAM_BYTES} bytes: {big}"
    finally:
        if r.proc is not None and r.proc.poll() is None:
            r.proc.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                r.proc.wait(timeout=5)
        for p in ports.values():
            p.close()
        nmea.close()
        js.close()
        notify.close()
