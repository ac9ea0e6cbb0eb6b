"""The event loop's own CPU at navd's 1x read rate: the control run beside ``bench/load.py``.

A process that only reads: the five ptys of ``bench/_rig.py`` (IMU 100 Hz, DVL 5 Hz, depth
10 Hz, GPS 1 Hz, USBL 0.25 Hz, the same frames at the same instants), each read on arrival
with ``loop.add_reader`` + ``os.read`` and the bytes dropped, nothing decoded, tracked,
recorded or sent. Its CPU (``utime + stime`` over the window, % of one core) is the floor
under ``navd run`` with every port read on arrival, on this machine and this loop; run with
asyncio's loop and with uvloop's (when installed), alternated::

    .venv/bin/python bench/loop_floor.py                    # 30 s each, 3 rounds
    .venv/bin/python bench/loop_floor.py --seconds 60 --rounds 5

Issue 23's goal for navd itself is <= 1.5 % of a core (``bench/load.py``): what navd adds
to the loop is its figure minus this one.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _rig

from navd.ptys import PtyPort
from tests.e2e import rig as e2e

READER = textwrap.dedent("""
    import asyncio, os, sys
    paths, kind = sys.argv[1].split(","), sys.argv[2]
    async def main():
        loop = asyncio.get_running_loop()
        for p in paths:
            fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
            loop.add_reader(fd, lambda fd=fd: os.read(fd, 65536))
        print("ready", flush=True)
        await asyncio.Event().wait()
    if kind == "uvloop":
        import uvloop
        uvloop.run(main())
    else:
        asyncio.run(main())
""")


def frame_of(port: str, t: float, k: int) -> bytes:
    """The rig's ``k``-th frame of ``port`` at ``t`` (bench/_rig.py's dive)."""
    if port == "imu":
        return e2e.imu_frame(t, k)  # type: ignore[no-any-return]
    if port == "dvl":
        return e2e.dvl_frame(t, k, _rig.SPEED_MPS)  # type: ignore[no-any-return]
    if port == "depth":
        return _rig.depth_frame(t)
    if port == "gps":
        return _rig.ship_gga_frame(t, float(k))
    return _rig.usbl_fix_frame(t - _rig.USBL_DELAY_S, k, 4.0 * k)


def one(kind: str, seconds: float, warmup_s: float = 2.0) -> float:
    """CPU % of one core of a bare reader on ``kind``'s loop over ``seconds``."""
    with tempfile.TemporaryDirectory(prefix="navd-floor-") as tmp:
        names = ["imu", "dvl", "depth", "gps", "usbl"]
        ports = {n: PtyPort(Path(tmp) / f"tty{n}", n) for n in names}
        proc = subprocess.Popen(
            [sys.executable, "-c", READER, ",".join(p.path for p in ports.values()), kind],
            stdout=subprocess.PIPE, text=True)
        try:
            assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
            rates = _rig.NOMINAL_HZ
            periods = {n: 1.0 / r for n, r in rates.items()}
            nxt = dict.fromkeys(names, 0)
            t0 = time.monotonic()
            wall0 = time.time()
            cpu0 = None
            while True:
                el = time.monotonic() - t0
                if cpu0 is None and el >= warmup_s:
                    cpu0, tc0 = _rig.proc_cpu_s(proc.pid), time.monotonic()
                if el >= warmup_s + seconds:
                    break
                for n in names:
                    while nxt[n] * periods[n] <= el:
                        k = nxt[n]
                        nxt[n] += 1
                        t = wall0 + k * periods[n]
                        ports[n].write_all(frame_of(n, t, k), timeout_s=2.0)
                wait = min(nxt[n] * periods[n] for n in names) - (time.monotonic() - t0)
                if wait > 0:
                    time.sleep(wait)
            cpu = _rig.proc_cpu_s(proc.pid) - (cpu0 or 0.0)
            return 100.0 * cpu / (time.monotonic() - tc0)
        finally:
            proc.terminate()
            proc.wait(5)
            for p in ports.values():
                p.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    kinds = ["asyncio"]
    try:
        import uvloop  # noqa: F401
        kinds.append("uvloop")
    except ImportError:
        print("uvloop not installed (the fast extra): asyncio only")
    got: dict[str, list[float]] = {k: [] for k in kinds}
    for r in range(a.rounds):
        for k in kinds:
            got[k].append(one(k, a.seconds))
            print(f"round {r + 1}: {k:<8} {got[k][-1]:.2f} % of one core", flush=True)
    for k, v in got.items():
        print(f"bare reader on {k}'s loop at navd's 1x rates: median {statistics.median(v):.2f} % "
              f"of one core ({', '.join(f'{x:.2f}' for x in v)}), {a.seconds:g} s each")
    return 0


if __name__ == "__main__":
    sys.exit(main())
