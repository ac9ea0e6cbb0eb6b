"""Replaying what users bring, end to end: every command a real ``navd`` subprocess, every
message asserted as the user reads it on stderr.

Self-describing captures (the README recipe without ``-c``; an old capture's one warning
line), plain logs on their own clocks and timestamped logs (``--port``), ``navd import``
and what decode/replay do with its capture, a replay with no solution (exit 1, why), and
the bad input of issue 12: a cut or missing port file, a truncated last record, an unknown
decoder option, ``simulate --check`` without ``--out``, two outputs on one port and one
device read by two ports.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from navd.logs import export_capture
from tests.e2e.rig import PYTHON, ROOT

DEMO = ROOT / "fixtures" / "sim" / "demo"
CONFIG = DEMO / "navd.yaml"

#: the CLI on files: untimed (make test runs them on both cores), but for the daemon's own
#: capture, recorded live
pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]
UNTIMED = pytest.mark.untimed


def navd(*args: str | Path, timeout: float = 90) -> tuple[int, str, str]:
    r = subprocess.run([PYTHON, "-m", "navd", *map(str, args)], cwd=ROOT, capture_output=True,
                       text=True, timeout=timeout)
    return r.returncode, r.stdout, r.stderr


def one_line(err: str) -> str:
    """stderr must be one line and no traceback."""
    assert "Traceback" not in err and "Warning:" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@UNTIMED
def test_readme_recipe_needs_no_c(tmp_path: Path) -> None:
    """``navd simulate ... --out sim/`` then ``navd replay sim/ --track ... --smooth``: the
    capture carries the simulated vehicle's configuration, so the track without ``-c`` is
    the track with the configuration written by hand for it (fixtures/sim/demo/navd.yaml),
    byte for byte, smoothed track too."""
    sim = tmp_path / "sim"
    rc, _, err = navd("simulate", ROOT / "config" / "scenarios" / "demo.yaml", "--out", sim,
                      "-q")
    assert rc == 0, err
    rc, _, err = navd("replay", sim, "--track", tmp_path / "a.csv", "--smooth")
    assert rc == 0, err
    assert f"configuration: the capture's ({sim / 'manifest.yaml'}: vehicle, filter, " \
           "mountings)" in err
    assert "warning" not in err
    rc, _, err2 = navd("replay", sim, "-c", CONFIG, "--track", tmp_path / "b.csv", "--smooth")
    assert rc == 0, err2
    assert f"configuration: -c {CONFIG} (overriding the capture's own)" in err2
    for name in ("{}.csv", "{}-smoothed.csv"):
        a = (tmp_path / name.format("a")).read_bytes()
        assert a == (tmp_path / name.format("b")).read_bytes() and len(a) > 50_000
    rms = [ln for ln in err.splitlines() if "vs truth" in ln]
    assert rms and float(rms[0].split("RMS ")[1].split(" m")[0]) < 3.0


@UNTIMED
def test_old_capture_without_mounting_warns_in_one_line(tmp_path: Path) -> None:
    old = tmp_path / "old"
    shutil.copytree(DEMO, old)
    doc = yaml.safe_load((old / "manifest.yaml").read_text())
    doc.pop("navigation")
    for p in doc["ports"].values():
        p.pop("mounting", None)
        p.pop("timeout_s", None)
    (old / "manifest.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    rc, _, err = navd("replay", old)
    assert rc == 0, err
    warnings = [ln for ln in err.splitlines() if "warning" in ln]
    assert warnings[0] == (
        "navd replay: warning: dvl: DVL velocities in the instrument frame and no mounting "
        "known for it (none in the capture, none in -c): the track is likely wrong; give -c "
        "with ports.dvl.mounting")
    # and what it costs: the fixes the wrong track then refuses, said in one line
    assert len(warnings) == 2 and warnings[1].startswith("  warning: USBL fixes: "), warnings
    assert "most gate" in warnings[1]
    assert "configuration: defaults: the capture records no configuration" in err
    rc, _, err = navd("replay", old, "-c", CONFIG, "-q")  # the mounting given: silent
    assert rc == 0 and err == "", err


@UNTIMED
def test_plain_logs_on_their_own_clocks_and_import(tmp_path: Path) -> None:
    """The demo capture as five plain log files: replayed on the clocks they carry (not
    squeezed at the baud rate), imported into a capture that replays to the same track
    without -c, decodes and plots."""
    specs = export_capture(DEMO, tmp_path / "logs")
    ports = [a for s in specs for a in ("--port", s)]
    rc, _, err = navd("replay", *ports, "-c", CONFIG, "--track", tmp_path / "logs.csv")
    assert rc == 0, err
    assert "navd replay: dvl: 1,201 of 1,201 frames on their own time (1,201 DvlEnsemble)" in err
    assert ("navd replay: ahrs: 24,001 frames on their sample clock (24,001 ImuSample), "
            "started with the other ports at 2024-06-01T12:00:00.000Z") in err
    assert "navd replay: depth: no time in the data: 2,401 frames spread over the other " \
           "ports' 240.0 s" in err
    assert "USBL fixes: 56 received, 54 accepted, 2 rejected" in err
    cap = tmp_path / "imported"
    rc, _, err = navd("import", *ports, "-c", CONFIG, "--out", cap)
    assert rc == 0, err
    assert f"navd import: wrote {cap} (5 ports" in err and f"navd replay {cap}" in err
    rc, _, err = navd("replay", cap, "--track", tmp_path / "imported.csv", "--plot",
                      tmp_path / "imported.png")
    assert rc == 0, err
    assert "configuration: the capture's" in err
    assert (tmp_path / "imported.csv").read_bytes() == (tmp_path / "logs.csv").read_bytes()
    assert (tmp_path / "imported.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rc, out, err = navd("decode", cap, "--port", "usbl")
    assert rc == 0 and out.count('"type": "UsblFix"') == 56, err
    rc, _, err = navd("import", *ports, "--out", cap)  # never over a capture
    assert rc == 2 and "exists and is not an empty directory" in one_line(err)


@UNTIMED
@pytest.mark.parametrize("fmt", ["iso", "unix", "scs"])
def test_timestamped_logs_detected_or_named(tmp_path: Path, fmt: str) -> None:
    specs = dict(s.split("=", 1) for s in export_capture(DEMO, tmp_path, fmt, decimals=3))
    usbl = specs["usbl"]
    rc, _, err = navd("replay", "--port", f"usbl={usbl}", "--port", f"gps={specs['gps']}")
    assert f"navd replay: usbl: receive times from its {fmt} prefixes (56 lines)" in err
    assert "gps: receive times from its" in err
    # no motion sensor: the fixes alone, one solution at each (fused, or coasting at one
    # the constant-velocity model refused: the demo's vehicle turns between fixes)
    assert rc == 0, err
    n = re.search(r"solutions: (\d+) \(coasting (\d+), fused (\d+)\)", err)
    assert n is not None and int(n[1]) <= 56 and int(n[3]) >= 40, err
    driver, _, rest = usbl.partition(":")
    rc, _, err = navd("replay", "--port", f"usbl={driver},timestamps={fmt}:{rest}")
    assert f"usbl: receive times from its {fmt} prefixes" in err


@UNTIMED
def test_replay_without_any_solution_exits_1_saying_why(tmp_path: Path) -> None:
    gps = next(s for s in export_capture(DEMO, tmp_path) if s.startswith("gps="))
    rc, _, err = navd("replay", "--port", gps)
    assert rc == 1, err
    assert err.strip().splitlines()[-1] == (
        "navd replay: no position solution: no absolute fix (no USBL port, no fix of the "
        "vehicle's own GNSS: an NMEA port or a DVL stream with antenna: vehicle)")


@UNTIMED
def test_bad_captures_one_line_each(tmp_path: Path) -> None:
    cap = tmp_path / "cap"
    shutil.copytree(DEMO, cap)
    (cap / "usbl.navcap").write_bytes((cap / "usbl.navcap").read_bytes()[:-10])
    rc, _, err = navd("replay", cap, "-q")
    assert rc == 0  # replayed up to the cut (a crash while recording), said once, prefixed
    assert one_line(err) == (
        "navd replay: warning: usbl: usbl.navcap is cut (truncated last record of 13 bytes, 3 "
        "present ignored): its data ends at 2024-06-01T12:03:58Z, 1.7 s before the capture's "
        "last chunk (2024-06-01T12:04:00Z); replayed up to the cut")
    (cap / "depth.navcap").write_bytes(b"NAVC")
    rc, _, err = navd("replay", cap)
    assert rc == 2 and one_line(err) == (f"navd replay: {cap / 'depth.navcap'}: not a navd "
                                         "capture file (truncated magic (4 of 8 bytes))")
    (cap / "depth.navcap").unlink()
    for args in (("replay", cap), ("replay", cap, "--pty", "--speed", "4")):
        rc, _, err = navd(*args)
        assert rc == 2 and one_line(err) == (
            f"navd replay: {cap / 'depth.navcap'}: missing (the manifest lists it)")
    rc, _, err = navd("decode", cap, "--port", "depth")
    assert rc == 2 and "missing (the manifest lists it)" in one_line(err)


@UNTIMED
def test_cli_bad_input_one_clear_line(tmp_path: Path) -> None:
    rc, _, err = navd("decode", "--driver", "rdi_pd0", "-o", "foo=1", DEMO / "dvl.navcap")
    import inspect

    from drivers.rdi_pd0 import Pd0Decoder

    valid = ", ".join(p for p in inspect.signature(Pd0Decoder.__init__).parameters if p != "self")
    assert rc == 2 and one_line(err) == (
        f"navd decode: unknown option 'foo' for driver 'rdi_pd0'; valid options: {valid}")
    rc, out, err = navd("simulate", ROOT / "config" / "scenarios" / "demo.yaml", "--check")
    assert rc == 0 and out.startswith(f"{ROOT / 'config' / 'scenarios' / 'demo.yaml'}: ok"), err
    rc, _, err = navd("simulate", ROOT / "config" / "scenarios" / "demo.yaml")
    assert rc == 2 and "--out DIR is required" in one_line(err)
    rc, _, err = navd("replay", DEMO, "--pty", "--speed", "4", "--smooth")
    assert rc == 2 and "--smooth: made by the in-process replay" in one_line(err)
    rc, _, err = navd("replay", DEMO, "--pty-only", "--speed", "4", "--track", "t.csv")
    assert rc == 2 and "--track: --pty-only only serves the ptys" in one_line(err)
    rc, _, err = navd("replay", "--port", "dvl=rdi_pd0,clock=bad:x.pd0")
    assert rc == 2 and "rejects the options: clock must be" in one_line(err)


@UNTIMED
def test_check_config_refuses_shared_ports_and_devices(tmp_path: Path) -> None:
    base = """\
ports:
  dvl: {url: /dev/ttyUSB0, driver: rdi_pd0}
  gps: {url: %s, driver: nmea}
outputs:
  targets:
    - {name: a, format: nmea, transport: tcp_server, port: 10110}
    - {name: b, format: json, transport: %s}
"""
    cases = {
        ("/dev/ttyUSB1", "tcp_server, bind: 127.0.0.1, port: 10110"):
            ":7: outputs.targets[1].port: TCP port 10110 is also the port of "
            "outputs.targets[0] (a): two servers cannot listen on one port",
        ("/dev/ttyUSB0", "udp, host: 127.0.0.1, port: 5005"):
            ":3: ports.gps.url: /dev/ttyUSB0 is also the device of ports.dvl: one device "
            "cannot be read by two ports",
        ("/dev/ttyUSB1", "serial, url: /dev/ttyUSB1"):
            ":7: outputs.targets[1].url: /dev/ttyUSB1 is also the device of ports.gps: one "
            "device cannot be used twice",
    }
    for (url, out), want in cases.items():
        path = tmp_path / "navd.yaml"
        path.write_text(base % (url, out))
        rc, _, err = navd("check-config", path)
        assert rc == 2 and one_line(err) == f"{path}{want}", err
    link = tmp_path / "by-id-dvl"  # the same device through a by-id style link
    link.symlink_to(tmp_path / "ttyREAL")
    (tmp_path / "ttyREAL").write_text("")
    path.write_text(base.replace("/dev/ttyUSB0", str(tmp_path / "ttyREAL")) % (
        link, "udp, host: 127.0.0.1, port: 5005"))
    rc, _, err = navd("check-config", path)
    assert rc == 2 and f"({tmp_path / 'ttyREAL'}) is also the device of ports.dvl" in err


def test_daemon_capture_describes_itself(rig) -> None:  # type: ignore[no-untyped-def]
    """What ``navd run`` records replays without ``-c``: the segment's manifest carries the
    daemon's vehicle (its beacon 3 is not the default 1), filter and each port's mounting,
    latency and timeout."""
    import signal

    rig.start()
    rig.wait_notify("READY=1", timeout_s=10)
    rig.feed(4.0)
    assert rig.stop(signal.SIGTERM) == 0
    (seg,) = sorted(p for p in rig.capture_dir.iterdir() if p.is_dir())
    doc = yaml.safe_load((seg / "manifest.yaml").read_text())
    assert doc["navigation"]["vehicle"] == {"name": "e2e", "usbl_beacon_id": 3,
                                            "geoid_sep_m": 0.0, "kind": "underwater"}
    assert doc["navigation"]["filter"]["kind"] == "fusion"
    assert doc["ports"]["dvl"]["mounting"] == {"lever_arm_m": [0.0, 0.0, 0.0],
                                               "rotation_deg": [0.0, 0.0, 0.0]}
    assert doc["ports"]["imu"]["timeout_s"] == 0.5 and "mounting" not in doc["ports"]["gps"]
    rc, _, err = navd("replay", seg, "--track", rig.tmp / "t.csv")
    assert rc == 0, err
    assert "configuration: the capture's" in err and "warning" not in err
    assert "fused" in err
