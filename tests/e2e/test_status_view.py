"""``navd status`` end to end: the live view in a real pseudo-terminal (its screen read
through a VT100 emulator, pyte), fed by the datagrams of the e2e rig's real daemon; and
``--once`` / ``--json`` against the same daemon. Plus the status datagrams' size with
many sensors: none over 1,400 bytes (docs/json-output.md).

Every wait is bounded; the view and the daemon are killed in ``finally``.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import pty
import re
import select
import signal
import socket
import struct
import subprocess
import termios
import time
from collections.abc import Callable
from pathlib import Path

import pyte
import pytest

from navd.config import TcpServerOutputConfig, load_config
from navd.outputs.json import merge_parts, status_reports
from tests.e2e.rig import MAX_DATAGRAM_BYTES, PYTHON, ROOT, Rig, make_rig
from tests.e2e.test_daemon import json_docs

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]

COLS, ROWS = 110, 34


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def view_target(port: int) -> str:
    return (f"- {{name: view, format: json, transport: udp, host: 127.0.0.1, port: {port}, "
            "status: true, max_rate_hz: 2.0}")


class Terminal:
    """A program on a real pty of ``COLS`` x ``ROWS``; what it draws goes through pyte."""

    def __init__(self, argv: list[str]) -> None:
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", ROWS, COLS, 0, 0))
        env = {**os.environ, "TERM": "xterm-256color", "PYTHONUNBUFFERED": "1"}
        env.pop("NOTIFY_SOCKET", None)
        self.proc = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave, cwd=ROOT,
                                     env=env, start_new_session=True)
        os.close(slave)
        self.master = master
        self.screen = pyte.Screen(COLS, ROWS)
        self.stream = pyte.ByteStream(self.screen)

    def pump(self, timeout_s: float = 0.0) -> None:
        while select.select([self.master], [], [], timeout_s)[0]:
            try:
                data = os.read(self.master, 65536)
            except OSError:  # EIO: the program closed the terminal
                return
            if not data:
                return
            self.stream.feed(data)
            timeout_s = 0.0

    def text(self) -> str:
        return "\n".join(self.screen.display)

    def row_of(self, pattern: str) -> int | None:
        for i, line in enumerate(self.screen.display):
            if re.search(pattern, line):
                return i
        return None

    def wait_for(self, pattern: str, timeout_s: float,
                 between: Callable[[], None] | None = None) -> str:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if between is not None:
                between()
            self.pump(0.05)
            if re.search(pattern, self.text()):
                return self.text()
            assert self.proc.poll() is None, f"the view exited: {self.proc.returncode}\n" + \
                self.text()
        raise AssertionError(f"{pattern!r} not on the screen in {timeout_s} s:\n{self.text()}")

    def close(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=5)
        os.close(self.master)


def status_cmd(port: int, *more: str) -> list[str]:
    return [PYTHON, "-m", "navd", "status", "--listen", f"127.0.0.1:{port}", *more]


def test_live_view_in_a_pty(tmp_path: Path) -> None:
    """No daemon: the view says so and waits. Then the rig's daemon: mode, position,
    sigmas, the USBL fix and every sensor appear and refresh every second; a silent GPS
    turns STALE and an unplugged USBL DOWN, both drawn in reverse video; q quits."""
    port = free_udp_port()
    term = Terminal(status_cmd(port))
    try:
        term.wait_for(rf"No datagram from navd on 127\.0\.0\.1:{port} yet: waiting", 15)
        term.wait_for(r"systemctl status navd", 5)  # the rest of that screen, however split
        with make_rig(tmp_path, targets=view_target(port)) as rig:
            rig.start()
            rig.wait_notify("READY=1", timeout_s=10)

            def feed(skip: frozenset[str] = frozenset()) -> Callable[[], None]:
                return lambda: rig.feed(0.2, skip=skip)

            screen = term.wait_for(r"mode +FUSED", 20, feed())
            term.wait_for(r"USBL fix .*ACCEPTED", 10, feed())
            term.wait_for(r"imu +ok +(4\d|50)\.\d", 10, feed())
            # the mode is the status datagram's, the position the newest solution's: the
            # view target sends those at most twice a second (max_rate_hz 2), so the first
            # with a position may come up to half a second after the status said FUSED
            screen = term.wait_for(r"position +43°00\.\d{4}' N +006°00\.\d{4}' E", 5, feed())
            assert re.search(r"depth +\d+\.\d\d m +heading 90\.0°", screen), screen
            assert re.search(r"sigma +N \d+\.\d\d m +E \d+\.\d\d m +D \d+\.\d\d m", screen)
            for name in ("dvl", "gps", "imu", "usbl"):
                assert re.search(rf"^{name} +ok ", screen, re.M), screen
            assert re.search(r"capture +recording +segment 0", screen), screen
            # refreshed at least once a second: the header's time moves on
            t1 = term.screen.display[0]
            time.sleep(0.1)
            term.wait_for(r"^(?!" + re.escape(t1) + r"$)navd status", 1.5, feed())
            # the ship's GPS falls silent (timeout_s 3): STALE, in reverse video
            term.wait_for(r"gps +STALE", 10, feed(frozenset({"gps"})))
            row = term.row_of(r"^gps +STALE")
            assert row is not None and term.screen.buffer[row][0].reverse
            imu_row = term.row_of(r"^imu +ok")
            assert imu_row is not None and not term.screen.buffer[imu_row][0].reverse
            # the USBL's port disappears: DOWN, with the reason on the next line
            rig.ports["usbl"].close()
            screen = term.wait_for(r"usbl +DOWN", 10, feed(frozenset({"gps", "usbl"})))
            row = term.row_of(r"^usbl +DOWN")
            assert row is not None and re.search(  # EOF when it vanished, then ENOENT
                r"^ {10}(end of file|open failed: ENOENT)", term.screen.display[row + 1])
            os.write(term.master, b"q")
            assert term.proc.wait(timeout=5) == 0
            rig.stop()
    finally:
        term.close()


def test_once_and_json_against_the_live_daemon(tmp_path: Path) -> None:
    port = free_udp_port()
    with make_rig(tmp_path, targets=view_target(port)) as rig:
        rig.start()
        rig.wait_notify("READY=1", timeout_s=10)

        def fused() -> bool:  # the filter started (on the second USBL fix, 2 s in)
            return any(d.get("mode") == "fused" for _t, d in json_docs(rig.json.got, "solution"))

        rig.feed(5.0, until=fused)  # 5 s at most
        outs = []
        for flag in ("--once", "--json"):
            p = subprocess.Popen(status_cmd(port, flag), cwd=ROOT, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
            end = time.monotonic() + 15
            while p.poll() is None and time.monotonic() < end:
                rig.feed(0.2)
            out, err = p.communicate(timeout=5)
            assert p.returncode == 0, err
            outs.append(out)
        rig.stop()
    text, snap = outs[0], json.loads(outs[1])
    assert re.search(r"^mode +FUSED +solution \d\d:\d\d:\d\d\.\d \(\d\.\d s ago\)$", text, re.M)
    assert re.search(r"^USBL fix +\d\d:\d\d:\d\d\.\d \(\d+\.\d s ago\) +ACCEPTED", text, re.M)
    for name in ("dvl", "gps", "imu", "usbl"):
        assert re.search(rf"^{name} +ok +\d+\.\d +\d\.\d\d +\d+ ", text, re.M), text
    assert "\x1b" not in text  # plain text, no escape codes
    assert snap["status"]["type"] == "status" and snap["solution"]["mode"] == "fused"
    assert set(snap["status"]["sensors"]) == {"dvl", "gps", "imu", "usbl"}
    assert snap["status"]["last_fix"]["accepted"] is True
    assert snap["status_age_s"] < 2.0 and snap["status_parts"] >= 1


def test_once_without_a_daemon_says_so_and_gives_up(tmp_path: Path) -> None:
    port = free_udp_port()
    p = subprocess.run(status_cmd(port, "--once", "--timeout", "1.5"), cwd=ROOT,
                       capture_output=True, text=True, timeout=30)
    assert p.returncode == 1 and p.stdout == ""
    assert f"no whole status report from navd on 127.0.0.1:{port}" in p.stderr


def test_status_view_port_in_use_is_one_clear_message() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        p = subprocess.run(status_cmd(port, "--once"), cwd=ROOT, capture_output=True,
                           text=True, timeout=30)
    assert p.returncode == 1
    assert f"cannot listen on 127.0.0.1:{port}" in p.stderr and "Traceback" not in p.stderr
    assert "json tcp_server target" in p.stderr  # how several views work


def test_status_view_address_not_here_says_so() -> None:
    """EADDRNOTAVAIL (a topside address given on the vehicle): the hint names the address,
    not another navd status."""
    p = subprocess.run([PYTHON, "-m", "navd", "status", "--listen", "192.0.2.1:10111",
                        "--once"], cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert p.returncode == 1 and "Traceback" not in p.stderr
    assert "192.0.2.1 is not an address of this computer" in p.stderr, p.stderr
    assert "another" not in p.stderr


def shipped_local_target(port: int) -> str:
    """config/navd.yaml's ``local`` target (what navd status reads on the vehicle), as it
    ships, on ``port``."""
    [t] = [t for t in load_config(ROOT / "config" / "navd.yaml").outputs.targets
           if t.name == "local"]
    where = (f"transport: tcp_server, bind: {t.bind}" if isinstance(t, TcpServerOutputConfig)
             else f"transport: udp, host: {t.host}")
    return (f"- {{name: local, format: json, {where}, port: {port}, status: true, "
            "max_rate_hz: 2.0}")


def test_several_views_at_once_on_one_host(tmp_path: Path) -> None:
    """The full-screen view open, and ``--once`` and ``--json`` at the same time, all from
    the shipped ``local`` target found in the daemon's config (-c). Before: the second
    view failed "Address already in use" (a UDP port gives each datagram to one socket)."""
    port = free_udp_port()
    with make_rig(tmp_path, targets=shipped_local_target(port)) as rig:
        rig.start()
        rig.wait_notify("READY=1", timeout_s=10)
        cmd = [PYTHON, "-m", "navd", "status", "-c", str(rig.config)]
        term = Terminal(cmd)
        try:
            term.wait_for(r"mode +FUSED", 20, lambda: rig.feed(0.2))
            procs = [subprocess.Popen([*cmd, flag], cwd=ROOT, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True)
                     for flag in ("--once", "--json", "--once")]
            end = time.monotonic() + 15
            while any(p.poll() is None for p in procs) and time.monotonic() < end:
                rig.feed(0.2)
                term.pump()
            outs = [p.communicate(timeout=5) for p in procs]
            for p, (_out, err) in zip(procs, outs, strict=True):
                assert p.returncode == 0, err
            assert re.search(r"^mode +FUSED", outs[0][0], re.M)
            assert "tcp://127.0.0.1" in outs[0][0]
            snap = json.loads(outs[1][0])
            assert snap["connection"] == "connected" and snap["solution"]["mode"] == "fused"
            screen = term.wait_for(r"mode +FUSED", 5, lambda: rig.feed(0.2))
            assert "NOT CONNECTED" not in screen and term.proc.poll() is None
            os.write(term.master, b"q")
            assert term.proc.wait(timeout=5) == 0
        finally:
            term.close()
        rig.stop()


def with_more_ports(rig: Rig, names: list[str]) -> None:
    """Ports that never open (their long reasons in every status) added to the config."""
    text = rig.config.read_text()
    more = "".join(
        f"  {n}:\n    url: /dev/serial/by-id/usb-FTDI_FT232R_USB_UART_{n.upper()}-if00-port0\n"
        f"    driver: paroscientific\n    timeout_s: 3.0\n" for n in names)
    rig.config.write_text(text.replace("ports:\n", "ports:\n" + more, 1))


def test_no_status_datagram_over_1400_bytes_with_many_sensors(rig: Rig) -> None:
    """Eight sensors, four of them down with the open error in their health: every
    datagram fits (the rig checks every run), the report needs several, and they put
    together into the whole report."""
    with_more_ports(rig, ["depth", "depth2", "altimeter", "ctd"])
    rig.start()
    rig.wait_notify("READY=1", timeout_s=10)

    def enough() -> bool:  # four whole reports, the last with the ctd's open error
        reports = json_docs(rig.json.got, "status")
        return len(reports) >= 4 and "No such file" in (
            reports[-1][1]["sensors"].get("ctd", {}).get("port_reason") or "")

    rig.feed(4.0, until=enough)  # 4 s at most (a report every 0.5 s)
    rig.json.poll()
    sizes = [len(d) for _t, d in rig.json.got]
    assert max(sizes) <= MAX_DATAGRAM_BYTES
    docs = [(t, json.loads(d)) for t, d in rig.json.got]
    parts = [d for _t, d in docs if d["type"] == "status"]
    assert max(d["parts"] for d in parts) >= 3
    reports = status_reports(docs)
    assert len(reports) >= 4
    last = reports[-1][1]
    assert len(last["sensors"]) == 8
    assert last["sensors"]["ctd"]["state"] == "down"
    assert "No such file" in last["sensors"]["ctd"]["port_reason"]
    whole = len(json.dumps(last, separators=(",", ":")))
    assert whole > 2 * MAX_DATAGRAM_BYTES  # what one datagram would have been
    assert merge_parts([d for d in parts if d["t_valid"] == last["t_valid"]]) == last
    rig.stop()
