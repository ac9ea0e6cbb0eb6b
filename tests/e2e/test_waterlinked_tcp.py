"""The Water Linked DVL's TCP JSON protocol end to end: a real TCP server (standing in
for the DVL's port 16171) sends the JSON dive; a real ``navd run`` reads it through its
``socket://`` port with the ``waterlinked_json`` driver; its log reports every message
decoded, its capture holds every byte sent, and ``navd decode`` of that capture gives
what the driver gives on the bytes themselves."""

from __future__ import annotations

import json
import socket
import subprocess
import threading
import time
from pathlib import Path

from drivers.messages import DvlEnsemble, DvlVelocity
from drivers.waterlinked import WaterLinkedJsonDecoder
from navd.capture import recording_bytes
from tests.e2e.rig import PYTHON, ROOT
from tests.e2e.test_daemon import log_events

DIVE = ROOT / "fixtures" / "waterlinked" / "waterlinked-json-dive.jsonl"


class DvlServer:
    """A TCP server that sends ``lines`` to the first client, ``per_s`` lines a second,
    then keeps the connection open until closed. It waits ``settle_s`` after accepting:
    pyserial's ``socket://`` open() discards what has already arrived
    (``reset_input_buffer``), as it does for a live DVL's first partial report."""

    def __init__(self, lines: list[bytes], per_s: float = 100.0, settle_s: float = 0.5) -> None:
        self.lines = lines
        self.settle_s = settle_s
        self.per_s = per_s
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.sent = 0
        self.done = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        self.sock.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _addr = self.sock.accept()
            except TimeoutError:
                continue
            with conn:
                if self._stop.wait(self.settle_s):
                    return
                for line in self.lines:
                    if self._stop.is_set():
                        return
                    conn.sendall(line)
                    self.sent += 1
                    time.sleep(1.0 / self.per_s)
                self.done.set()
                self._stop.wait()
            return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sock.close()


def write_config(tmp: Path, port: int) -> Path:
    path = tmp / "navd.yaml"
    path.write_text(f"""\
vehicle:
  name: wl-e2e
ports:
  dvl:
    url: socket://127.0.0.1:{port}
    driver: waterlinked_json
    options: {{clock: rx}}
    timeout_s: 2.0
    mounting:
      lever_arm_m: [0.2, 0.0, 0.3]
capture:
  directory: {tmp / "captures"}
  flush_interval_s: 0.05
  fsync_interval_s: 0
logging:
  level: info
  json: true
  stats_interval_s: 0.3
""")
    return path


def test_navd_reads_the_dvl_json_over_tcp(tmp_path: Path) -> None:
    data = DIVE.read_bytes()
    lines = data.splitlines(keepends=True)
    server = DvlServer(lines)
    log_path = tmp_path / "daemon.log"
    cfg = write_config(tmp_path, server.port)
    check = subprocess.run([PYTHON, "-m", "navd", "check-config", str(cfg)], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)  # fmt: skip
    assert check.returncode == 0, check.stderr
    with open(log_path, "wb") as log:
        proc = subprocess.Popen([PYTHON, "-m", "navd", "run", "-c", str(cfg)], cwd=ROOT,
                                stdout=log, stderr=subprocess.STDOUT)  # fmt: skip
    try:
        assert server.done.wait(timeout=60), log_path.read_text()
        want = WaterLinkedJsonDecoder().feed(data, 0.0)
        end = time.monotonic() + 20
        stats: dict = {}
        while time.monotonic() < end:
            events = [e for e in log_events(log_path.read_text(errors="replace"))
                      if e.get("event") == "sensor_stats" and e.get("port") == "dvl"]  # fmt: skip
            if events and events[-1]["messages"] == len(want):
                stats = events[-1]
                break
            assert proc.poll() is None, log_path.read_text()
            time.sleep(0.1)
        assert stats, log_path.read_text()
        assert stats["frames"] == len(lines) and not any(stats["errors"].values())
        assert stats["state"] == "ok" and stats["port_state"] == "open"
    finally:
        proc.terminate()
        rc = proc.wait(timeout=20)
        server.close()
    assert rc == 0, log_path.read_text()
    # the capture holds exactly the bytes the "DVL" sent ...
    got = recording_bytes(tmp_path / "captures")
    assert got["dvl"] == data
    # ... and navd decode of it gives the driver's messages (arrival times aside)
    seg = sorted(p for p in (tmp_path / "captures").iterdir() if p.is_dir())[0]
    dec = subprocess.run([PYTHON, "-m", "navd", "decode", str(seg), "--port", "dvl"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert dec.returncode == 0, dec.stderr
    *docs, summary = [json.loads(x) for x in dec.stdout.splitlines()]
    want = WaterLinkedJsonDecoder().feed(data, 0.0)
    assert len(docs) == len(want) == 100
    assert summary["type"] == "stats" and summary["driver"] == "waterlinked_json"
    assert summary["frames"] == 101 and summary["reasons"]["wl.type:response"] == 1
    kinds = [d.get("type") for d in docs]
    assert kinds == [type(m).__name__ for m in want]
    for d, m in zip(docs, want, strict=True):
        if isinstance(m, DvlVelocity):
            assert d["vel_mps"] == (list(m.vel_mps) if m.vel_mps is not None else None)
            assert d["sigma_mps"] == m.sigma_mps and d["vel_frame"] == "ship"
            # clock rx: the report's own delay (tot - tov) is taken off its arrival time
            assert d["t_rx"] - d["t_valid"] > 0.149
        else:
            assert isinstance(m, DvlEnsemble)
            assert d["roll_deg"] == m.roll_deg and d["heading_deg"] is None
