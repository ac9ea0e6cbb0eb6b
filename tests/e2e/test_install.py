"""The installed navd, not the checkout: ``make install`` into a DESTDIR staging tree (the
Makefile's own recipe, a virtual environment of the system's Python with navd built from
this checkout), then the staged navd run from elsewhere, so nothing of the checkout is on
its path. It must find what its commands read (the demo capture, the scenarios), and an
option whose library is not installed (``EXTRAS=``: no matplotlib, no tqdm, no pyais) must
stop before the work with one line saying how to get it. The installed unit, the default
extras and systemd are checked by .ci/install-check.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PREFIX = "/opt/navd"

#: untimed (make test runs them on both cores): a build and installed commands on files;
#: the installed demo's pty replay asserts no time, only its products
pytestmark = [pytest.mark.e2e, pytest.mark.untimed, pytest.mark.timeout(120)]


@pytest.fixture(scope="module")
def staged(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The staged PREFIX of ``make install DESTDIR=... EXTRAS=``."""
    if shutil.which("make") is None or not Path("/usr/bin/python3").exists():
        pytest.skip("make or /usr/bin/python3 missing (apt-get install -y make python3-venv)")
    dest = tmp_path_factory.mktemp("stage")
    p = subprocess.run(["make", "-s", "-C", str(ROOT), "install", f"DESTDIR={dest}",
                        f"PREFIX={PREFIX}", "EXTRAS="], capture_output=True, text=True,
                       timeout=100)
    assert p.returncode == 0, p.stdout + p.stderr
    return dest / PREFIX.lstrip("/")


def navd(prefix: Path, cwd: Path, *argv: str | Path,
         timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(prefix / "bin" / "python"), "-m", "navd", *map(str, argv)],
                          cwd=cwd, capture_output=True, text=True, timeout=timeout)


def test_the_installed_demo_finds_its_capture(staged: Path, tmp_path: Path) -> None:
    """Before: CaptureError (site-packages/fixtures/sim/demo: not a capture directory)."""
    share = staged / "share" / "navd"
    assert (share / "demo" / "manifest.yaml").is_file()
    assert (share / "scenarios" / "demo.yaml").is_file()
    p = navd(staged, tmp_path, "demo", "--out", tmp_path / "out", "--duration", "3",
             "--no-plot", "-q")
    assert p.returncode == 0, p.stdout + p.stderr
    assert f"replaying {share / 'demo'}" in p.stdout
    assert "horizontal error vs truth: RMS" in p.stdout
    assert (tmp_path / "out" / "track.csv").stat().st_size > 10_000
    # a bundled scenario by name, as the installed help says
    p = navd(staged, tmp_path, "simulate", "demo", "--check")
    assert p.returncode == 0 and p.stdout.startswith("demo: ok (240 s"), p.stderr
    p = navd(staged, tmp_path, "simulate", "nosuch", "--check")
    # every scenario of config/scenarios is installed and named
    names = ", ".join(sorted(x.stem for x in (ROOT / "config" / "scenarios").glob("*.yaml")))
    assert p.returncode == 2 and f"bundled: {names}" in p.stderr, p.stderr


def test_an_option_whose_library_is_missing_stops_before_the_work(staged: Path,
                                                                  tmp_path: Path) -> None:
    """Before: ImportError for matplotlib after the whole replay had run."""
    demo = staged / "share" / "navd" / "demo"
    pip = f"{staged / 'bin' / 'python'} -m pip install"
    ais = tmp_path / "ais.yaml"  # an AIS report target: pyais, the ais extra
    ais.write_text("ports: {gps: {url: /dev/ttyS0, driver: nmea}}\noutputs:\n  targets:\n"
                   "    - {transport: udp, format: nmea, host: 127.0.0.1, port: 10112,\n"
                   "       sentences: [TLL, VDM], target: {mmsi: 982571234}}\n")
    for argv, needs in (
        (("replay", demo, "--plot", tmp_path / "p.png"), "--plot needs matplotlib"),
        (("replay", demo, "--progress"), "--progress needs tqdm"),
        (("demo", "--out", tmp_path / "d"), "the plot needs matplotlib"),
        (("check-config", ais), "VDM (the AIS report) needs pyais"),
        (("run", "-c", ais), "VDM (the AIS report) needs pyais"),
    ):
        t0 = time.monotonic()
        p = navd(staged, tmp_path, *argv)
        assert p.returncode == 2, p.stdout + p.stderr
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and needs in lines[0] and pip in lines[0], p.stderr
        assert p.stdout == "" and time.monotonic() - t0 < 10  # nothing replayed
    assert not (tmp_path / "p.png").exists() and not (tmp_path / "d").exists()
