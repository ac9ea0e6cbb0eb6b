"""What the pilot's display sees when things go wrong, pinned with gpsd as the display.

The e2e rig's daemon sends NMEA (GGA, RMC, GST) to a real gpsd on two UDP sources, one
with the default HDOP (DRMS in metres) and one scaled for gpsd (``hdop_scale_m: 9.5``,
two HDOP decimals), and the same sentences to a tap this test reads. The dive goes
through every mode a display meets (docs/nmea-output.md, "What a display sees"):

1. before the first USBL fix: no solution, so the no-fix sentences once per status period;
2. fused: quality 6, the position, HDOP from the sigmas, GST = the sigmas;
3. the USBL's port gone (a sensor down): still quality 6 (fused, then dead reckoning once
   ``fused_timeout_s`` has passed) with the error growing;
4. the DVL silent too: coasting, quality 6, the error growing faster;
5. every sensor silent: no solution, the no-fix sentences again.

Every sentence is checked against the JSON solution of the same ``t_valid``; gpsd's TPV
must follow: ``eph`` = 19.0 x HDOP (gpsd 3.22's 95 % error without DGPS), so with the
scaled source ``eph`` is twice navd's horizontal DRMS. Needs gpsd and gpspipe (skipped
without them unless NAVD_REQUIRE_GPSD=1).
"""

from __future__ import annotations

import itertools
import json
import math
import re
import socket
import subprocess
import time
from datetime import datetime
from pathlib import Path

import pytest

from navd.receivers import UdpReceiver
from tests.e2e.rig import make_rig
from tests.e2e.test_gpsd import _free_port, _stop, _tools, _wait_tcp

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(150)]

#: gpsd 3.22: eph = HDOP x P95_UERE_NO_DGPS (its libgpsd_core error model)
GPSD_UERE_P95_M = 19.0
SENTENCES = "[GGA, RMC, GST]"
NO_FIX = re.compile(r"^\$INGGA,\d{6}\.\d\d,,,,,0,,,,,,,,\*[0-9A-F]{2}$")
FIX = re.compile(r"^\$INGGA,(\d{6}\.\d\d),(\d{4}\.\d{5}),N,(\d{5}\.\d{5}),E,6,,"
                 r"(\d+\.\d),(-?\d+\.\d\d),M,(-?\d+\.\d\d),M,,\*[0-9A-F]{2}$")


def cs(t_unix: float) -> int:
    """Centiseconds of the day: how NMEA names a solution."""
    return round(t_unix * 100) % 8_640_000


def hms_cs(hms: str) -> int:
    return (int(hms[0:2]) * 3600 + int(hms[2:4]) * 60 + int(hms[4:6])) * 100 + int(hms[7:9])


def sentences(datagrams: list[tuple[float, bytes]]) -> list[str]:
    return [ln for _t, d in datagrams for ln in d.decode("ascii").split("\r\n") if ln]


def test_display_in_every_mode(tmp_path: Path) -> None:
    gpsd_exe, gpspipe_exe = _tools()
    gport = _free_port(socket.SOCK_STREAM)
    u_plain, u_scaled = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_DGRAM)
    tap = UdpReceiver()
    targets = "\n".join([
        f"- {{name: display, format: nmea, transport: udp, host: 127.0.0.1, port: {u_plain}, "
        f"sentences: {SENTENCES}}}",
        f"- {{name: scaled, format: nmea, transport: udp, host: 127.0.0.1, port: {u_scaled}, "
        f"sentences: {SENTENCES}, hdop_scale_m: 9.5, hdop_decimals: 2}}",
        f"- {{name: tap, format: nmea, transport: udp, host: 127.0.0.1, port: {tap.port}, "
        f"sentences: {SENTENCES}}}",
    ])
    # dead reckoning 3 s after the last fix (the USBL's period is 2 s: fused until then)
    extra = "filter: {fused_timeout_s: 3.0}\n"
    gpsd = pipe = None
    out_path = tmp_path / "gpspipe.json"
    try:
        with make_rig(tmp_path, extra=extra, targets=targets) as rig, \
                out_path.open("wb") as out:
            gpsd = subprocess.Popen(
                [gpsd_exe, "-N", "-n", "-b", "-S", str(gport), "-F", str(tmp_path / "ctl.sock"),
                 "-P", str(tmp_path / "gpsd.pid"), f"udp://127.0.0.1:{u_plain}",
                 f"udp://127.0.0.1:{u_scaled}"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            _wait_tcp(gport, gpsd, timeout=10)
            pipe = subprocess.Popen([gpspipe_exe, "-w", f"127.0.0.1:{gport}"], stdout=out,
                                    stderr=subprocess.DEVNULL)
            rig.start()
            rig.wait_notify("READY=1", timeout_s=10)
            phases: list[tuple[str, float, float]] = []

            def phase(label: str, seconds: float, skip: frozenset[str]) -> None:
                w0 = rig.now()
                rig.feed(seconds, skip=skip, on_tick=lambda _t: tap.poll())
                phases.append((label, w0, rig.now()))

            phase("init", 3.0, frozenset({"usbl"}))
            phase("fused", 5.0, frozenset())  # fused from the second fix, 2 s in
            rig.ports["usbl"].close()
            # the last fix 1 s before (4 s into "fused"): dead reckoning from 2 s in
            phase("usbl_down", 6.0, frozenset({"usbl"}))
            phase("coasting", 4.0, frozenset({"usbl", "dvl"}))
            phase("silent", 4.5, frozenset({"usbl", "dvl", "imu", "gps"}))
            time.sleep(0.5)
            tap.poll()
            rig.json.poll()
            rig.stop()
            solutions = [json.loads(d) for _t, d in rig.json.got]
    finally:
        _stop(pipe)
        _stop(gpsd)
        tap.close()
    sols = {cs(d["t_valid_unix"]): d for d in solutions if d["type"] == "solution"}
    reports = [json.loads(ln) for ln in out_path.read_text().splitlines() if ln.startswith("{")]
    tpvs = [r for r in reports if r.get("class") == "TPV" and "time" in r]
    lines = sentences(tap.got)
    ggas = [ln for ln in lines if ln.startswith("$INGGA")]
    gsts = {hms_cs(ln.split(",")[1]): ln for ln in lines if ln.startswith("$INGST")}
    rmcs = {hms_cs(ln.split(",")[1]): ln for ln in lines if ln.startswith("$INRMC")}
    t0 = phases[0][1]
    day0 = t0 - (t0 % 86400)

    def in_phase(label: str, t_cs: int, skip_s: float = 0.0) -> bool:
        t = day0 + t_cs / 100
        return any(lab == label and w0 + skip_s <= t < w1 for lab, w0, w1 in phases)

    # ---- no solution: the no-fix sentences, once per status period (0.5 s in the rig)
    for label, skip_s, min_n in (("init", 1.0, 3), ("silent", 2.6, 2)):
        nofix = [g for g in ggas if in_phase(label, hms_cs(g.split(",")[1]), skip_s)]
        assert len(nofix) >= min_n, (label, ggas)
        for g in nofix:
            assert NO_FIX.match(g), g  # quality 0, every position field empty, never 0 N 0 E
            t = hms_cs(g.split(",")[1])
            assert rmcs[t].split(",")[2] == "V" and rmcs[t].split("*")[0].endswith(",N")
            assert re.match(r"^\$INGST,\d{6}\.\d\d,,,,,,,\*", gsts[t]), gsts[t]
    # ---- every sentence with a position is a solution's, field by field
    by_mode: dict[str, list[tuple[int, float, float]]] = {}
    for g in ggas:
        m = FIX.match(g)
        if m is None:
            assert NO_FIX.match(g), g
            continue
        t = hms_cs(m.group(1))
        sol = sols[t]
        drms = math.hypot(sol["sigma_north_m"], sol["sigma_east_m"])
        # the JSON's sigmas are rounded to 0.1 mm (navd.outputs.json.DEC_M): within that
        # of a rounding edge (x.x5) the HDOP may be either neighbour
        hdops = {max(0.1, min(99.9, round(drms + d, 1))) for d in (-1e-4, 0.0, 1e-4)}
        assert float(m.group(4)) in hdops, (g, sol)
        assert float(m.group(5)) == pytest.approx(-sol["depth_m"], abs=0.006)
        lat = int(m.group(2)[:2]) + float(m.group(2)[2:]) / 60
        assert lat == pytest.approx(sol["lat_deg"], abs=2e-7)
        gst = gsts[t].split("*")[0].split(",")
        assert float(gst[6]) == pytest.approx(sol["sigma_north_m"], abs=6e-4)
        assert float(gst[7]) == pytest.approx(sol["sigma_east_m"], abs=6e-4)
        assert float(gst[8]) == pytest.approx(sol["sigma_down_m"], abs=6e-4)
        assert rmcs[t].split(",")[2] == "A"
        by_mode.setdefault(sol["mode"], []).append((t, drms, float(m.group(4))))
    assert {"fused", "dead_reckoning", "coasting"} <= set(by_mode), set(by_mode)
    # a sensor down: the error grows, and grows faster once the DVL is gone too
    dr = [d for _t, d, _h in sorted(by_mode["dead_reckoning"])]
    coast = [d for _t, d, _h in sorted(by_mode["coasting"])]
    assert dr[-1] > dr[0] and coast[-1] > dr[-1]
    assert all(b >= a - 1e-9 for a, b in itertools.pairwise(coast))
    assert not any(in_phase("init", t) for mode in by_mode for t, _d, _h in by_mode[mode])

    # ---- gpsd, the display: its fix and its error follow navd's
    hdop_of = {t: h for mode in by_mode for t, _d, h in by_mode[mode]}
    drms_of = {t: d for mode in by_mode for t, d, _h in by_mode[mode]}
    checked: dict[str, int] = {"plain": 0, "scaled": 0, "nofix": 0, "gga_only": 0}
    for tpv in tpvs:
        t = cs(datetime.fromisoformat(tpv["time"].replace("Z", "+00:00")).timestamp())
        scaled = tpv.get("device", "").endswith(f":{u_scaled}")
        if t in hdop_of and "lat" not in tpv:
            # gpsd 3.22 once it has seen a no-fix cycle: GGA (the only sentence of those
            # cycles with a time it uses) is learnt as a cycle ender, so each cycle is also
            # reported after GGA alone, whose quality 6 sets no mode (docs/nmea-output.md)
            assert tpv["mode"] == 1 and tpv["status"] == 5, tpv
            checked["gga_only"] += 1
        elif t in hdop_of:
            assert tpv["mode"] == 3 and tpv["status"] == 5, tpv  # 3D, dead reckoning
            if scaled:  # eph = 19 x DRMS / 9.5 = 2 DRMS, to the 0.01 HDOP step
                assert tpv["eph"] == pytest.approx(2 * drms_of[t], abs=0.2), tpv
                checked["scaled"] += 1
            else:
                assert tpv["eph"] == pytest.approx(GPSD_UERE_P95_M * hdop_of[t], abs=0.06)
                checked["plain"] += 1
        elif in_phase("silent", t, 2.6) or in_phase("init", t, 1.0):
            assert "lat" not in tpv and tpv.get("mode", 0) <= 1, tpv  # no fix, no 0 N 0 E
            checked["nofix"] += 1
    assert checked["plain"] >= 20 and checked["scaled"] >= 20 and checked["nofix"] >= 2, checked
