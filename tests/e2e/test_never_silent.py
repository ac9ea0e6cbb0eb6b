"""``navd run`` never goes silent: when solutions never start or stop, the daemon says why
within 10 s, with the figure, in its log and in the status datagram
(``counters.diagnosis``); and an output it cannot start is one line, exit 2.

Real subprocess, real ptys, real UDP (the e2e rig); frames from the drivers' encoders.
"""

from __future__ import annotations

import json
import socket
import subprocess
import time
from pathlib import Path

import pytest

from tests.e2e import rig as rigmod
from tests.e2e.test_daemon import json_docs, log_events

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]


def no_solution_events(rig) -> list[dict]:  # type: ignore[no-untyped-def]
    return [e for e in log_events(rig.log_text()) if e["event"] == "no_solution"]


def test_no_usbl_fix_said_within_10_s(rig) -> None:  # type: ignore[no-untyped-def]
    rig.start()
    rig.wait_notify("READY=1", timeout_s=10)
    t_ready = time.monotonic()
    said: list[float] = []

    def tick(_now: float) -> None:
        if not said and no_solution_events(rig):
            said.append(time.monotonic())

    # until it is said and the port is past its timeout_s by two status periods (the
    # reason's detail changes then: not news), 9 s at most
    past_timeout_s = rigmod.PORT_TIMEOUT_S["usbl"] + 2 * rigmod.STATUS_INTERVAL_S
    rig.feed(9.0, skip=frozenset({"usbl"}), on_tick=tick,
             until=lambda: bool(said) and time.monotonic() - t_ready >= past_timeout_s)
    assert said, rig.log_text()
    assert said[0] - t_ready < 10.0
    (first, *_) = no_solution_events(rig)
    assert first["level"] == "warning"
    # the issue's words; once the port is past its timeout_s, with how long it was silent
    assert first["reasons"] == ["no position: waiting for the first USBL fix"]
    status = [d for _t, d in json_docs(rig.json.got, "status")]
    assert status[-1]["counters"]["diagnosis"][0].startswith(
        "no position: waiting for the first USBL fix")
    # rate-limited: one line for the spell so far, not one per status period
    assert len(no_solution_events(rig)) == 1


def test_usbl_fixes_refused_for_their_clock(rig) -> None:  # type: ignore[no-untyped-def]
    """The USBL's clock 5 s ahead of the host: every fix refused; the daemon says how many
    and by how much."""
    rig.start()
    rig.wait_notify("READY=1", timeout_s=10)
    t_wall0 = rig.now()
    k = 0

    def tick(now: float) -> None:
        nonlocal k
        while k * 0.5 <= now:  # a fix every 0.5 s, stamped 5 s ahead
            rig.ports["usbl"].write_all(rigmod.usbl_frame(rig.now() + 5.0, k, t_wall0 + 5.0))
            k += 1

    def refused() -> list[str]:
        """The last no_solution event's line for the USBL's clock, if it names it."""
        events = no_solution_events(rig)
        reasons = events[-1]["reasons"] if events else []
        return [r for r in reasons if r.startswith("usbl: ")]

    def said_enough() -> bool:  # the asserts below, met: no need to feed the 8 s
        clock = refused()
        return bool(clock) and " fixes refused (clock): fix times 5." in clock[0] \
            and clock[0].endswith(" s ahead of their arrival") and int(clock[0].split()[1]) >= 6

    rig.feed(8.0, skip=frozenset({"usbl"}), on_tick=tick, until=said_enough)
    events = no_solution_events(rig)
    assert events, rig.log_text()
    reasons = events[-1]["reasons"]
    clock = [r for r in reasons if r.startswith("usbl: ")]
    assert clock and " fixes refused (clock): fix times 5." in clock[0], reasons
    assert clock[0].endswith(" s ahead of their arrival")
    n = int(clock[0].split()[1])
    assert n >= 6


def test_solutions_stop_and_the_daemon_says_why(rig) -> None:  # type: ignore[no-untyped-def]
    rig.start()
    rig.wait_notify("READY=1", timeout_s=10)
    rig.feed(3.0)
    assert json_docs(rig.json.got, "solution"), rig.log_text()
    assert not no_solution_events(rig)
    t_stop = time.monotonic()
    said: list[float] = []

    def tick(_now: float) -> None:
        if not said and no_solution_events(rig):
            said.append(time.monotonic())

    # the GPS goes on (the USBL's fixes alone would still give solutions, one a fix);
    # until it is said, 9 s at most
    rig.feed(9.0, skip=frozenset({"imu", "dvl", "usbl"}), on_tick=tick,
             until=lambda: bool(said))
    assert said and said[0] - t_stop < 10.0, rig.log_text()
    (why,) = [r for r in no_solution_events(rig)[0]["reasons"] if r.startswith("no solution")]
    assert "imu silent for" in why and "dvl silent for" in why

    def resumed() -> bool:
        return "solutions_resumed" in [e["event"] for e in log_events(rig.log_text())]

    rig.feed(2.0, until=resumed)  # the motion sensors are back: until it is said, 2 s at most
    events = [e["event"] for e in log_events(rig.log_text())]
    assert "solutions_resumed" in events


def test_output_port_in_use_is_one_line_exit_2(tmp_path: Path) -> None:
    holder = socket.socket()
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    holder.bind(("127.0.0.1", 0))
    holder.listen()
    port = holder.getsockname()[1]
    try:
        with rigmod.make_rig(tmp_path, extra="") as r:
            text = r.config.read_text().replace(
                "  targets:\n",
                f"  targets:\n    - {{name: pilot, format: nmea, transport: tcp_server, "
                f"bind: 127.0.0.1, port: {port}}}\n")
            r.config.write_text(text)
            r.start()
            assert r.proc is not None
            rc = r.proc.wait(timeout=20)
            events = log_events(r.log_text())
    finally:
        holder.close()
    assert rc == 2
    errors = [e for e in events if e["level"] in ("error", "critical")]
    assert len(errors) == 1 and errors[0]["event"] == "output_failed", events
    e = errors[0]
    assert (e["target"], e["transport"], e["address"]) == ("pilot", "tcp_server",
                                                           f"127.0.0.1:{port}")
    assert e["error"].endswith("address already in use (another program holds the port)")
    assert "Traceback" not in r.log_text() and "exception" not in json.dumps(events)
    assert not (tmp_path / "captures").exists()  # nothing left behind


def test_demo_config_check_still_passes() -> None:
    r = subprocess.run([rigmod.PYTHON, "-m", "navd", "check-config",
                        str(rigmod.ROOT / "config" / "navd.yaml")], capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
