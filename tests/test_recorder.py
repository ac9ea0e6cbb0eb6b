"""Raw capture: flushed bytes are on disk for another reader, rotation into complete
capture directories, and a full disk stops the capture without raising.

Two real kernel error paths are used, no mocks:

- ``ENOSPC``: the port files are opened on ``/dev/full``, whose every write fails with
  ``ENOSPC`` (the error a full disk gives; a small tmpfs cannot be mounted here);
- ``EFBIG``: a subprocess with ``RLIMIT_FSIZE`` (``SIGXFSZ`` ignored) records to real files
  until the kernel refuses to grow them: the file keeps every byte up to the failure.
"""

from __future__ import annotations

import errno
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import structlog

from navd.capture import (
    CaptureReader,
    CaptureWriter,
    PortInfo,
    iter_merged,
    read_chunks,
    read_manifest,
)
from navd.recorder import Recorder, segment_name

PORTS = {"dvl": PortInfo("rdi_pd0", ""), "gps": PortInfo("nmea", "", {"latency_s": 0.1})}
T0 = 1_700_000_000_000_000_000


def chunk(i: int) -> bytes:
    return bytes([i % 251]) * (10 + i % 37)


def test_flushed_bytes_are_readable_while_recording(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, PORTS)
    rec.start(T0)
    for i in range(50):
        rec.write("dvl", T0 + i, chunk(i))
    rec.flush()
    seg = rec.current
    assert seg is not None
    # another process (replay, or what survives a kill -9) sees every flushed chunk
    got = read_chunks(seg / "dvl.navcap")
    assert [c.data for c in got] == [chunk(i) for i in range(50)]
    assert [c.t_rx_ns for c in got] == [T0 + i for i in range(50)]
    assert read_chunks(seg / "gps.navcap") == []
    m = read_manifest(seg)
    assert m.ports["gps"].options == {"latency_s": 0.1} and m.extra["segment"] == 0
    rec.close()
    assert rec.state == "closed"


def test_rotation_by_size(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, PORTS, rotate_bytes=1000)
    rec.start(T0)
    written = []
    for i in range(200):
        port = "dvl" if i % 3 else "gps"
        rec.write(port, T0 + i * 1000, chunk(i))
        written.append((port, T0 + i * 1000, chunk(i)))
    rec.close()
    assert len(rec.segments) > 5
    assert sorted(rec.segments) == rec.segments  # names sort in time order
    got = []
    for i, seg in enumerate(rec.segments):
        m = read_manifest(seg)
        assert m.extra["segment"] == i
        assert m.extra.get("previous") == (rec.segments[i - 1].name if i else None)
        got.extend((p, c.t_rx_ns, c.data) for p, c in iter_merged(seg))
    assert got == written  # nothing lost or duplicated across segments
    assert rec.bytes_dropped == 0


def test_rotation_by_time(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, PORTS, rotate_interval_s=10.0)
    rec.start(T0)
    for s in range(35):
        rec.write("dvl", T0 + s * 1_000_000_000, b"x")
    rec.close()
    assert [len(read_chunks(seg / "dvl.navcap")) for seg in rec.segments] == [10, 10, 10, 5]
    assert rec.segments[1].name == segment_name(T0 + 10 * 1_000_000_000, 1)


def test_segment_names_never_collide(tmp_path: Path) -> None:
    a = Recorder(tmp_path, PORTS)
    b = Recorder(tmp_path, PORTS)  # e.g. a restart within the same second
    a.start(T0)
    b.start(T0)
    assert a.segments[0] != b.segments[0]
    a.close()
    b.close()


def test_disk_full_stops_capture_not_the_caller(tmp_path: Path) -> None:
    """Port files on /dev/full: the kernel answers ENOSPC, exactly as a full disk does."""
    opened: list[object] = []

    def on_dev_full(path: Path) -> CaptureWriter:
        f = open("/dev/full", "wb", buffering=256)  # noqa: SIM115 - the recorder closes it
        opened.append(f)
        return CaptureWriter(f)

    rec = Recorder(tmp_path, PORTS, writer_factory=on_dev_full)
    with structlog.testing.capture_logs() as logs:
        rec.start(T0)
        for i in range(100):
            rec.write("dvl", T0 + i, chunk(i))  # never raises
            rec.flush()
        rec.close()
    assert rec.state == "failed"
    assert rec.errno == errno.ENOSPC and "ENOSPC" in (rec.error or "")
    assert rec.chunks_dropped > 90
    failed = [e for e in logs if e["event"] == "capture_failed"]
    assert len(failed) == 1 and failed[0]["log_level"] == "error"  # loud, once
    assert rec.status()["state"] == "failed"


RLIMIT_SCRIPT = textwrap.dedent("""
    import json, resource, signal, sys
    from navd.capture import PortInfo
    from navd.recorder import Recorder
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # write() then fails with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))
    rec = Recorder(sys.argv[1], {"dvl": PortInfo("rdi_pd0", "")})
    rec.start(1_700_000_000_000_000_000)
    n_ok = 0
    for i in range(2000):
        rec.write("dvl", 1_700_000_000_000_000_000 + i, bytes([i % 251]) * 100)
        rec.flush()
        if rec.state != "recording":
            break
        n_ok = rec.chunks_written
    print(json.dumps({"n_ok": n_ok, **rec.status(), "errno": rec.errno}))
""")


def test_file_size_limit_is_the_same_failure_path(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-c", RLIMIT_SCRIPT, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    st = json.loads(r.stdout.strip().splitlines()[-1])
    assert st["state"] == "failed" and st["errno"] == errno.EFBIG
    # the file holds every chunk flushed before the failure, readable
    seg = Path(st["directory"])
    reader = CaptureReader(seg / "dvl.navcap", quiet=True)  # a truncated last record is allowed
    got = list(reader)
    reader.close()
    assert len(got) >= st["n_ok"] > 100
    assert [c.data for c in got[: st["n_ok"]]] == [
        bytes([i % 251]) * 100 for i in range(st["n_ok"])
    ]


def test_every_segment_carries_the_navigation_config(tmp_path: Path) -> None:
    """The configuration that shapes navigation (mountings, latency, vehicle, filter)
    is in every rotated segment's manifest, so each replays alone without -c."""
    from navd.config import parse_config
    from navd.recorder import manifest_ports, navigation_block

    cfg = parse_config(
        "vehicle: {usbl_beacon_id: 4, geoid_sep_m: 40.0}\n"
        "filter: {usbl_gate_chi2: 9.21}\n"
        "ports:\n"
        "  dvl: {url: /dev/ttyDVL, driver: rdi_pd0, latency_s: 0.03, timeout_s: 1.5,\n"
        "        mounting: {lever_arm_m: [0.6, 0.1, 0.5], rotation_deg: [180, 0, 135]}}\n"
        "  gps: {url: /dev/ttyGPS, driver: nmea}\n", "navd.yaml")
    rec = Recorder(tmp_path, manifest_ports(cfg), rotate_bytes=300,
                   navigation=navigation_block(cfg))
    rec.start(T0)
    for i in range(40):
        rec.write("dvl", T0 + i * 1000, chunk(i))
    rec.close()
    assert len(rec.segments) > 2
    for seg in rec.segments:
        m = read_manifest(seg)
        assert m.ports["dvl"].options == {"latency_s": 0.03}
        assert m.ports["dvl"].mounting == {"lever_arm_m": [0.6, 0.1, 0.5],
                                           "rotation_deg": [180.0, 0.0, 135.0]}
        assert m.ports["dvl"].timeout_s == 1.5 and m.ports["gps"].mounting is None
        assert m.navigation is not None
        assert m.navigation["vehicle"]["usbl_beacon_id"] == 4
        assert m.navigation["filter"]["usbl_gate_chi2"] == 9.21
