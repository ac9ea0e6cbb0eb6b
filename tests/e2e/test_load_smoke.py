"""Smoke versions of ``bench/latency.py``, ``bench/load.py`` and ``bench/memory.py``: each
bench's core path, briefly, so the bench code cannot rot. Sanity only (every ensemble
reflected, nothing lost, figures finite and positive), never the performance goals:
those are the benches' own output (docs/performance.md).
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"
sys.path.insert(0, str(BENCH))

import _rig  # noqa: E402
import latency  # noqa: E402
import load  # noqa: E402
import memory  # noqa: E402

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]


def _finite_positive(s: dict[str, float]) -> None:
    assert s["n"] > 0
    for k in ("p50", "p99", "p99.9", "max"):
        assert math.isfinite(s[k]) and 0 < s[k] < 2000.0, s
    assert s["p50"] <= s["p99"] <= s["p99.9"] <= s["max"]


@pytest.mark.parametrize("poll", [(), ("imu", "depth", "gps")], ids=["on-arrival", "polled"])
def test_latency_and_load_core_path(poll: tuple[str, ...]) -> None:
    """One short daemon run at 10x (with gpsd when installed): latency.analyse and
    load.analyse on it; again with the IMU, depth and GPS on the poll tick (bench/load.py
    --poll), where nothing may be lost either."""
    gpsd = _rig.gpsd_exe() is not None
    if not gpsd and os.environ.get("NAVD_REQUIRE_GPSD") == "1":
        pytest.fail("gpsd not found but NAVD_REQUIRE_GPSD=1")
    res = _rig.run(2.0, 10.0, gpsd=gpsd, warmup_s=1.0, drain_s=1.2, poll=poll)
    assert res.exit_code == 0, res.daemon_log[-3000:]

    lat = latency.analyse(res)
    d = lat["dvl"]
    assert d["expected"] >= 90  # 50 Hz for 2 s
    assert d["missing"] == 0  # every ensemble reflected by a datagram
    _finite_positive(d["json"])
    _finite_positive(lat["nmea"]["nmea"])
    assert lat["nmea"]["nmea"]["n"] == d["json"]["n"]
    u = lat["usbl"]
    assert u["usbl"]["n"] >= 3 and u["unreflected"] == 0  # 2.5 Hz: fixes at 1.0, 1.4, 1.8 s
    _finite_positive(u["usbl"])
    if gpsd:
        g = lat["gpsd"]
        assert g["gpsd"]["n"] >= 90 and g["missing"] == 0
        _finite_positive(g["gpsd"])
        assert math.isfinite(lat["ratio"]["p50"])

    ld = load.analyse(res)
    a = ld["accounting"]
    assert a["ok"], a  # frames written == decoded, decoded == tracked + queued, no overflow
    assert a["ports"]["imu"]["written"] == 3000 and a["ports"]["dvl"]["written"] == 150
    assert 0 < ld["cpu_pct"] < 200 and 5 < ld["hwm_mb"] < 500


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
