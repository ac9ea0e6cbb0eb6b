"""Smoke versions of ``bench/latency.py``, ``bench/load.py`` and ``bench/memory.py``: each
bench's core path, briefly, so the bench code cannot rot. Sanity only (every ensemble
reflected, nothing lost), and the figures within ~2x of what the benches measure
(docs/performance.md, 10x: DVL -> JSON p50 0.81 ms, p99 6.53 ms, p99.9 9.16 ms; VmHWM
48.1 MB; this smoke run measured 0.44-0.72 ms p50, 8-12 ms max, 4.0-6.5 % CPU, 53 MB on a
machine at load 5), the tails plus what a control measures beside the run: how late a
bare 5 ms sleep loop in this process wakes up meanwhile. The goals themselves are the
benches' own output.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"
sys.path.insert(0, str(BENCH))

import _rig  # noqa: E402
import latency  # noqa: E402
import load  # noqa: E402
import loop_floor  # noqa: E402
import memory  # noqa: E402

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]


#: ms: 2x the bench's 10x DVL -> JSON figures (docs/performance.md, bench/latency.py)
P50_MS, P99_MS, MAX_MS = 2.0, 13.0, 18.5


@contextlib.contextmanager
def sleep_floor() -> Iterator[list[float]]:
    """The control: a bare 5 ms sleep loop in a thread beside the run; yields the list
    that holds, at the end, the longest overshoot seen (ms)."""
    worst = [0.0]
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            t = time.perf_counter()
            time.sleep(0.005)
            worst[0] = max(worst[0], (time.perf_counter() - t - 0.005) * 1000.0)

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    try:
        yield worst
    finally:
        stop.set()
        th.join(timeout=2)


def _within(s: dict[str, float], late_ms: float, p50_ms: float = P50_MS) -> None:
    """Finite, ordered, and within the bounds above (the tails + the control's lateness)."""
    assert s["n"] > 0
    for k in ("p50", "p99", "p99.9", "max"):
        assert math.isfinite(s[k]) and s[k] > 0, s
    assert s["p50"] <= s["p99"] <= s["p99.9"] <= s["max"]
    assert s["p50"] < p50_ms + late_ms / 4, (s, late_ms)
    assert s["p99"] < P99_MS + late_ms, (s, late_ms)
    assert s["max"] < MAX_MS + late_ms, (s, late_ms)


@pytest.mark.parametrize("poll", [(), ("imu", "depth", "gps")], ids=["on-arrival", "polled"])
def test_latency_and_load_core_path(poll: tuple[str, ...]) -> None:
    """One short daemon run at 10x (with gpsd when installed): latency.analyse and
    load.analyse on it; again with the IMU, depth and GPS on the poll tick (bench/load.py
    --poll), where nothing may be lost either."""
    gpsd = _rig.gpsd_exe() is not None
    if not gpsd and os.environ.get("NAVD_REQUIRE_GPSD") == "1":
        pytest.fail("gpsd not found but NAVD_REQUIRE_GPSD=1")
    with sleep_floor() as floor:
        res = _rig.run(2.0, 10.0, gpsd=gpsd, warmup_s=1.0, drain_s=1.2, poll=poll)
    late = floor[0]
    assert res.exit_code == 0, res.daemon_log[-3000:]

    lat = latency.analyse(res)
    d = lat["dvl"]
    assert d["expected"] >= 90  # 50 Hz for 2 s
    assert d["missing"] == 0  # every ensemble reflected by a datagram
    _within(d["json"], late)
    _within(lat["nmea"]["nmea"], late)
    assert lat["nmea"]["nmea"]["n"] == d["json"]["n"]
    u = lat["usbl"]
    assert u["usbl"]["n"] >= 3 and u["unreflected"] == 0  # 2.5 Hz: fixes at 1.0, 1.4, 1.8 s
    # a fix waits for its rollback and re-run (docs/performance.md): its median is a tail
    _within(u["usbl"], late, p50_ms=P99_MS)
    if gpsd:
        g = lat["gpsd"]
        assert g["gpsd"]["n"] >= 90 and g["missing"] == 0
        _within(g["gpsd"], late)
        assert math.isfinite(lat["ratio"]["p50"])

    ld = load.analyse(res)
    a = ld["accounting"]
    assert a["ok"], a  # frames written == decoded, decoded == tracked + queued, no overflow
    assert a["ports"]["imu"]["written"] == 3000 and a["ports"]["dvl"]["written"] == 150
    # % of a core at 10x (measured 4.0-6.5) and VmHWM (bench 48.1 MB, here 53): ~2x
    assert 0.5 < ld["cpu_pct"] < 15.0 and 20 < ld["hwm_mb"] < 100, (ld["cpu_pct"], ld["hwm_mb"])


def test_memory_core_path() -> None:
    """Two short "hours" (60 s each) through the in-process pipeline: RSS per hour and
    bounded buffers reported."""
    lines: list[str] = []
    r = memory.run(2, log=lines.append, span_s=60.0)
    assert len(r["rss_mb"]) == 2 and len(lines) == 2
    assert all(m > 5 for m in r["rss_mb"]) and math.isfinite(r["ratio"])
    b = r["buffers"]
    assert 1 < b["history steps"] <= 30 * 5 + 2  # history_s 30 s of 5 Hz steps
    assert b["fix_log"] == 30  # 0.25 Hz over 120 s, all logged
    assert r["messages"] == 120 * (100 + 5 * 2 + 10 + 1) + 30  # a PD0 ensemble: 2 messages


def test_loop_floor_core_path() -> None:
    """bench/loop_floor.py's control: a bare reader of the rig's ptys for a few seconds
    costs some CPU, far from a whole core."""
    pct = loop_floor.one("asyncio", 2.0, warmup_s=0.5)
    assert 0.0 <= pct < 50.0
