"""``navd decode``: JSON Lines from a raw byte file or a capture port (real subprocesses)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import drivers
from navd.capture import Chunk, PortInfo, write_capture
from tests.upstream import upstream

ROOT = Path(__file__).resolve().parents[1]



def navd(*args: str, stdin: bytes | None = None) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run(
        [sys.executable, "-m", "navd", "decode", *args],
        cwd=ROOT,
        capture_output=True,
        timeout=60,
        input=stdin,
    )


def lines(out: bytes) -> list[dict[str, object]]:
    return [json.loads(x) for x in out.decode().splitlines()]


def test_pd0_file_every_ensemble_and_the_worked_example() -> None:
    r = navd("--driver", "rdi_pd0", str(upstream("pd0/RDI_withBT.000")))
    assert r.returncode == 0, r.stderr
    objs = lines(r.stdout)
    stats = objs[-1]
    assert stats["type"] == "stats" and stats["frames"] == 1721 and stats["checksum_errors"] == 0
    bt = [o for o in objs if o["type"] == "DvlVelocity"]
    assert len(bt) == 1721
    assert all({"ensemble_number", "coordinate_frame", "bt_velocity_mps"} <= o.keys() for o in bt)
    # docs/protocols.md (PD0) worked example: the first valid bottom track,
    # (+52, +62, +91, -3) mm/s, earth
    first = next(o for o in bt if o["vel_mps"] is not None)
    assert first["coordinate_frame"] == "earth"
    assert first["bt_velocity_mps"] == [0.052, 0.062, 0.091, -0.003]
    assert first["vel_mps"] == [-0.052, -0.062, -0.091]  # the vehicle's, not the bottom's
    invalid = next(o for o in bt if o["vel_mps"] is None)
    assert invalid["bt_velocity_mps"] == [None, None, None, None]  # -32768 is null, never 0


def test_pd0_winriver_file_lists_its_embedded_gga_fixes_in_utc() -> None:
    path = str(upstream("pd0/winriver02.PD0"))
    r = navd("--driver", "rdi_pd0", path)
    assert r.returncode == 0, r.stderr
    objs = lines(r.stdout)
    stats = objs[-1]
    assert stats["type"] == "stats" and stats["frames"] == 75 and stats["length_errors"] == 0
    fixes = [o for o in objs if o["type"] == "GnssFix"]
    assert len(fixes) == 611 and all(o["sentence"] == "GGA" for o in fixes)
    # UTC from the GGA's time of day on the ADCP clock's day (2017-04-06; the clock reads
    # local time, 4 h behind): 20:23:58.70Z .. 20:25:05.70Z at 10 Hz, a boat at 44.92 N
    assert fixes[0]["t_valid"] == 1491510238.7 and fixes[-1]["t_valid"] == 1491510305.7
    assert fixes[0]["lat_deg"] == 44.91829535499999 and fixes[0]["lon_deg"] == -66.9881038865
    assert {o["quality"] for o in fixes} == {1, 2}
    ens = [o for o in objs if o["type"] == "DvlEnsemble"]
    assert ens[0]["rtc_unix"] == 1491495814.96  # 16:23:34.96, local
    # every GGA follows the ensemble it was recorded in
    kinds = [o["type"] for o in objs[:-1]]
    assert kinds[:3] == ["DvlEnsemble", "DvlVelocity", "DvlWaterProfile"] and kinds[3] == "GnssFix"
    r = navd("--driver", "rdi_pd0", "-o", "rtc_offset_s=14426.3", path)
    assert r.returncode == 0, r.stderr
    ens = [o for o in lines(r.stdout) if o["type"] == "DvlEnsemble"]
    assert ens[0]["t_valid"] == 1491495814.96 + 14426.3  # the ADCP clock corrected to UTC


def test_xsens_file_packet_counter_and_ned_angles() -> None:
    r = navd("--driver", "xsens_mtdata2", str(upstream("xbus/testdata_1/output.bin")))
    assert r.returncode == 0, r.stderr
    objs = [o for o in lines(r.stdout) if o["type"] == "ImuSample"]
    assert len(objs) == 100
    counters = [o["packet_counter"] for o in objs]
    assert counters == sorted(counters)
    with_euler = [o for o in objs if o["heading_deg"] is not None]
    assert len(with_euler) == 95  # 5 frames of this capture carry no EulerAngles
    assert all(0.0 <= o["heading_deg"] < 360.0 for o in with_euler)  # type: ignore[operator]


def test_capture_port_uses_the_manifest(tmp_path: Path) -> None:
    data = upstream("nmea/saab-r4.log").read_bytes()
    body = b"".join(line + b"\n" for line in data.splitlines() if not line.startswith(b"#"))
    write_capture(
        tmp_path, {"gps": (PortInfo("nmea", "gps.navcap"), [Chunk(1_700_000_000 * 10**9, body)])}
    )
    r = navd(str(tmp_path), "--port", "gps")
    assert r.returncode == 0, r.stderr
    objs = lines(r.stdout)
    assert any(o["type"] == "GnssFix" and o["quality"] == 2 for o in objs)
    assert all(o["t_rx"] == 1_700_000_000.0 for o in objs if o["type"] != "stats")


def test_errors_exit_2_with_one_clear_message(tmp_path: Path) -> None:
    raw = tmp_path / "dvl.bin"
    raw.write_bytes(b"\x7f\x7f" * 100)
    r = navd("--driver", "rdi_pd9", str(raw))
    valid = ", ".join(sorted(drivers.REGISTRY)).encode()
    assert r.returncode == 2 and b"valid drivers: " + valid in r.stderr
    r = navd(str(raw))
    assert r.returncode == 2 and b"--driver is required" in r.stderr
    r = navd("--driver", "nmea", str(tmp_path / "missing.log"))
    assert r.returncode == 2 and b"missing.log" in r.stderr


def test_a_closed_pipe_is_not_an_error() -> None:
    """``navd decode ... | head -1``: exit 0, nothing on stderr."""
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "navd",
            "decode",
            "--driver",
            "rdi_pd0",
            str(upstream("pd0/RDI_withBT.000")),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert p.stdout is not None and p.stderr is not None
    p.stdout.readline()
    p.stdout.close()
    assert p.wait(timeout=60) == 0
    assert p.stderr.read() == b""
