"""systemd/navd.service: ``systemd-analyze verify`` is clean and
``systemd-analyze security --offline=yes`` rates it 2.0 or lower; the udev rules parse.

``verify`` checks that ExecStart's binary exists, and /opt/navd/bin/navd (what ``make
install`` writes) does not exist on a build machine; so the unit is verified here as a
copy in tmp_path whose ExecStart points at an executable that does exist (navd's venv
entry point, else /bin/true). Every other line is the shipped file, byte for byte. The
installed unit itself is verified by .ci/install-check, after the README's install steps.

Skipped when systemd-analyze is absent, unless NAVD_REQUIRE_SYSTEMD=1 (CI sets it): then
its absence is a failure.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "systemd" / "navd.service"
RULES = ROOT / "systemd" / "99-navd.rules"
MAX_EXPOSURE = 2.0


@pytest.fixture(scope="module")
def analyze() -> str:
    exe = shutil.which("systemd-analyze")
    if exe is None:
        if os.environ.get("NAVD_REQUIRE_SYSTEMD") == "1":
            pytest.fail("systemd-analyze not found but NAVD_REQUIRE_SYSTEMD=1")
        pytest.skip("systemd-analyze not installed (apt-get install systemd)")
    return exe


def unit_copy(tmp_path: Path) -> Path:
    text = UNIT.read_text()
    venv_navd = Path(sys.executable).with_name("navd")
    exe = str(venv_navd) if os.access(venv_navd, os.X_OK) else "/bin/true"
    new, n = re.subn(r"^ExecStart=/opt/navd/bin/navd ", f"ExecStart={exe} ", text, flags=re.M)
    assert n == 1, "ExecStart=/opt/navd/bin/navd ... must appear exactly once"
    out = tmp_path / "navd.service"  # same name: verify derives the unit name from it
    out.write_text(new)
    return out


def run(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, SYSTEMD_PAGER="cat", SYSTEMD_COLORS="0", LANG="C.UTF-8")
    return subprocess.run(args, capture_output=True, text=True, timeout=60, env=env)


def test_verify_is_clean(analyze: str, tmp_path: Path) -> None:
    p = run(analyze, "verify", "--man=no", str(unit_copy(tmp_path)))
    assert p.returncode == 0, p.stderr
    # warnings (unknown key, key in the wrong section) do not change the exit code
    assert p.stderr.strip() == "" and p.stdout.strip() == "", p.stderr + p.stdout


def test_verify_catches_a_bad_unit(analyze: str, tmp_path: Path) -> None:
    """The check can fail: a misspelt key is reported."""
    bad = unit_copy(tmp_path)
    bad.write_text(bad.read_text().replace("NoNewPrivileges=yes", "NoNewPrivilege=yes"))
    p = run(analyze, "verify", "--man=no", str(bad))
    assert "NoNewPrivilege" in p.stderr


def test_security_exposure_at_most_2(analyze: str, tmp_path: Path) -> None:
    unit = unit_copy(tmp_path)
    p = run(analyze, "security", "--offline=yes", str(unit))
    m = re.search(r"Overall exposure level for navd\.service: (\d+\.\d+)", p.stdout)
    assert m, p.stdout + p.stderr
    assert float(m.group(1)) <= MAX_EXPOSURE, p.stdout
    # and systemd's own threshold check agrees (threshold is exposure x 10)
    p2 = run(analyze, "security", "--offline=yes", f"--threshold={int(MAX_EXPOSURE * 10)}",
             str(unit))
    assert p2.returncode == 0, p2.stdout


def test_unit_contract() -> None:
    """The settings the daemon relies on (independent of systemd-analyze)."""
    kv: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        if line and not line.startswith(("#", "[")) and "=" in line:
            k, v = line.split("=", 1)
            kv.setdefault(k, []).append(v)
    assert kv["Type"] == ["notify"] and kv["NotifyAccess"] == ["main"]
    assert kv["WatchdogSec"] == ["10s"] and kv["Restart"] == ["on-failure"]
    assert kv["ExecStart"] == ["/opt/navd/bin/navd run -c /etc/navd/navd.yaml"]
    # a config error exits 2 (navd.config): not restarted in a loop
    assert kv["RestartPreventExitStatus"] == ["2"]
    assert kv["StateDirectory"] == ["navd"]
    assert kv["User"] == ["navd"] and kv["SupplementaryGroups"] == ["dialout"]
    assert "PrivateDevices" not in kv  # it would hide the serial ports
    assert {"char-ttyUSB rw", "char-ttyS rw", "char-pts rw"} <= set(kv["DeviceAllow"])
    assert kv["ReadWritePaths"] == ["/var/lib/navd"]
    assert kv["RestrictAddressFamilies"] == ["AF_UNIX AF_INET AF_INET6"]


def test_udev_rules_are_well_formed() -> None:
    """Each rule line: comma-separated KEY op "value" pairs, one assignment at least, the
    FTDI latency rule present. (udevadm verify needs systemd >= 254; Debian 12 has 252.)"""
    pair = re.compile(r'^\s*([A-Z_]+(?:\{[^}]+\})?)\s*(==|!=|\+=|-=|:=|=)\s*"([^"]*)"\s*$')
    rules = [ln for ln in RULES.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    assert rules
    for ln in rules:
        parts = ln.split(", ")
        ops = []
        for part in parts:
            m = pair.match(part)
            assert m, f"bad pair {part!r} in {ln!r}"
            ops.append(m.group(2))
        assert any(op in ("=", "+=", ":=") for op in ops), ln
        assert any(op == "==" for op in ops), ln
    assert any('ATTR{latency_timer}="1"' in ln and 'DRIVER=="ftdi_sio"' in ln for ln in rules)
    assert any('SYMLINK+="navd/dvl"' in ln for ln in rules)


def test_documentation_names_files_make_install_writes() -> None:
    """Documentation= points at the docs make install copies into PREFIX/share/doc/navd
    (README.md and docs/*.md): each exists in the source."""
    docs = [ln.split("=", 1)[1] for ln in UNIT.read_text().splitlines()
            if ln.startswith("Documentation=")]
    assert docs
    makefile = (ROOT / "Makefile").read_text()
    assert "install -m 0644 README.md docs/*.md $(D)$(DOCDIR)/" in makefile
    for url in docs:
        assert url.startswith("file:///opt/navd/share/doc/navd/"), url
        name = url.rsplit("/", 1)[1]
        assert (ROOT / name).exists() or (ROOT / "docs" / name).exists(), url


def test_sysusers_gives_the_unit_its_user_and_group() -> None:
    lines = [ln.split() for ln in (ROOT / "systemd" / "navd.sysusers").read_text().splitlines()
             if ln.strip() and not ln.startswith("#")]
    assert lines[0][:3] == ["u", "navd", "-"] and "/var/lib/navd" in lines[0]
    assert ["m", "navd", "dialout"] in lines
