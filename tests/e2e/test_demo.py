"""``navd demo`` (``make demo``): a subprocess, bounded, must exit 0 in under a minute,
leave the track CSV and the plot, and read clean: its daemon's log has no warning that is
the demo's own doing (a replay clock taken for a stepped wall clock, sd_notify sends to a
socket nobody read)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PYTHON = str(ROOT / ".venv" / "bin" / "python")
if not Path(PYTHON).exists():
    PYTHON = sys.executable

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(58)]


def test_demo_runs_and_reports(tmp_path: Path) -> None:
    out = tmp_path / "demo-out"
    t0 = time.monotonic()
    proc = subprocess.Popen([PYTHON, "-m", "navd", "demo", "--out", str(out),
                             "--duration", "15"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    try:
        text, _ = proc.communicate(timeout=50)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
    log = text.decode(errors="replace")
    assert proc.returncode == 0, log
    assert time.monotonic() - t0 < 55
    ggas = [ln for ln in log.splitlines() if ln.startswith("$INGGA,")]
    assert len(ggas) > 60, log
    assert "horizontal error vs truth: RMS" in log
    rows = (out / "track.csv").read_text().splitlines()
    assert len(rows) > 1000
    png = (out / "track.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000
    daemon = (out / "daemon.log").read_text(errors="replace")
    for noise in ("wall_clock_stepped", "sd_notify send failed", "no_solution", "Traceback"):
        assert noise not in daemon, noise
    assert "warning" not in log.lower() and "Traceback" not in log, log
