"""Faults (issue 7), short versions: the daemon as a subprocess on real ptys, with ports
unplugged, sensors silenced, its wall clock stepped (libfaketime), SIGKILL during a
capture and a real full filesystem. The scenarios are the functions of ``bench/faults.py``
(loaded by path; the bench runs the long versions and prints the figures); what each
assertion means by "the truth" is written down in docs/faults.md.

Skips: the clock test without libfaketime (``apt-get install faketime``) unless
``NAVD_REQUIRE_FAKETIME=1``; the disk-full tests where ``mount -t tmpfs`` is refused (not
root, no CAP_SYS_ADMIN) unless ``NAVD_REQUIRE_MOUNT=1``.
"""

from __future__ import annotations

import itertools
import os
import sys
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import faults

from tests.e2e.rig import PORT_TIMEOUT_S, RATES_HZ, STATUS_INTERVAL_S, write_config

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(60)]

#: the fusion filter's DVL-absence threshold used by the silence tests, and the ports'
#: timeout_s of rig.write_config (health goes stale after these)
DVL_ABSENT_S = 1.0
FUSED_COASTING_S = 5.0  # FusionConfig.fused_coasting_s
TIMEOUT_S = PORT_TIMEOUT_S
#: status period (rig.write_config) plus scheduling slack
STATUS_LAG_S = STATUS_INTERVAL_S + 0.4
EVERY: frozenset[str] = frozenset()


def _with_filter(rig: Any, extra: str = "") -> None:
    links = {name: rig.ports[name].link for name in RATES_HZ}
    rig.config = write_config(
        rig.tmp, links, rig.nmea.port, rig.json.port, rig.capture_dir,
        f"filter:\n  kind: fusion\n  dvl_absent_s: {DVL_ABSENT_S}\n{extra}",
    )


def _states(status_doc: dict[str, Any]) -> dict[str, str]:
    return {n: s["state"] for n, s in status_doc["sensors"].items()}


def _non_decreasing(xs: list[float]) -> bool:
    return all(b >= a for a, b in itertools.pairwise(xs))


# --------------------------------------------------------------------------- 1. unplug


@pytest.mark.alone  # a pty unplugged under its reader: no other test beside it
def test_unplug_replug_resumes_without_leaks(rig) -> None:  # type: ignore[no-untyped-def]
    r = faults.unplug(rig, 5)
    assert r["not_resumed"] == 0 and r["resumed"] == 5, r
    assert r["resume_max_s"] < 2.0, r
    fds0, fds1 = r["fds"]
    assert fds1 == fds0, f"fd leak: {r['fds']}"
    t0, t1 = r["tasks"]
    assert t0 is not None and t1 == t0, f"task leak: {r['tasks']}"
    # threads: the main one plus asyncio's default executor (bounded, min(32, cpus + 4))
    assert r["threads"][1] <= 1 + min(32, (os.cpu_count() or 1) + 4), r
    assert (r["opens"], r["losses"], r["port_lost_logged"]) == (6, 5, 5), r
    assert r["failed"] == [] and r["exit"] == 0


@pytest.mark.alone  # a pty unplugged under its reader: no other test beside it
def test_unplug_polled_port_resumes_without_leaks(rig) -> None:  # type: ignore[no-untyped-def]
    """The IMU read on the poll tick (``poll: true``, navd.sources.Poller): unplugged and
    replugged 5 times, it is lost and found each time (a hang-up seen by ``poll``), with no
    fd, task or poll-registration leak (the resumed fused solutions need its data)."""
    import yaml

    doc = yaml.safe_load(rig.config.read_text())
    doc["daemon"] = {"poll_interval_s": 0.05}
    doc["ports"]["imu"].update(poll=True, options={"clock": "sample_time_fine"})
    rig.config.write_text(yaml.safe_dump(doc))
    r = faults.unplug(rig, 5, port="imu")
    assert r["not_resumed"] == 0 and r["resumed"] == 5 and r["resume_max_s"] < 2.0, r
    assert r["fds"][0] == r["fds"][1] and r["tasks"][0] == r["tasks"][1], r
    assert (r["opens"], r["losses"], r["port_lost_logged"]) == (6, 5, 5), r
    assert r["failed"] == [] and r["exit"] == 0


@pytest.mark.alone  # a pty unplugged under its reader: no other test beside it
def test_unplug_with_vanishing_link_resumes(rig) -> None:  # type: ignore[no-untyped-def]
    """The by-id symlink disappears while unplugged: opens fail (ENOENT), the backoff grows
    to its 1 s cap, and the port still comes back within 2 s of the replug."""
    r = faults.unplug(rig, 2, down_s=2.0, remove_link=True)
    assert r["resumed"] == 2 and r["resume_max_s"] < 2.0, r
    assert r["fds"][0] == r["fds"][1] and r["tasks"][0] == r["tasks"][1], r
    events = faults.log_events(rig.log_text())
    assert any(
        e["event"] == "port_open_failed" and "ENOENT" in (e.get("reason") or "") for e in events
    ), "the vanished link should be reported as ENOENT"


# --------------------------------------------------------------------------- 2. silence


def test_dvl_silent_then_back(rig) -> None:  # type: ignore[no-untyped-def]
    _with_filter(rig)
    r = faults.silence(rig, [
        ("before_fix", 2.0, frozenset({"usbl"})),
        ("all", 3.0, EVERY),
        ("dvl_silent", 6.0, frozenset({"dvl"})),
        ("dvl_back", 3.0, EVERY),
    ])
    assert r["exit"] == 0
    # before the first USBL fix: init, and no position, no sigma
    init = faults.in_phase(r, "before_fix")
    assert init and {d["mode"] for d in init} == {"init"}, [d["mode"] for d in init]
    assert all(d["lat_deg"] is None and d["sigma_north_m"] is None for d in init)
    # DVL silent while the USBL fixes every 2 s: coasting on the IMU's clock, with a
    # position and a sigma, and the fixes hold it: fused (within fused_coasting_s of each
    # fix, docs/modes.md); the DVL's own state says it is silent
    coast = faults.in_phase(r, "dvl_silent", skip_s=DVL_ABSENT_S + 0.3)
    assert len(coast) >= 3, (len(coast), r["wall_clock_stepped"])
    assert {d["mode"] for d in coast} == {"fused"}, [d["mode"] for d in coast]
    assert all(d["lat_deg"] is not None and faults.sigma_h(d) is not None for d in coast)
    assert {d["sensors"]["dvl"]["state"] for d in coast} == {"stale"}
    # health: the DVL stale (port open, silent), everything else ok
    st = faults.in_phase(r, "dvl_silent", "status", skip_s=TIMEOUT_S["dvl"] + STATUS_LAG_S)
    assert st
    for d in st:
        assert _states(d) == {"imu": "ok", "dvl": "stale", "gps": "ok", "usbl": "ok"}, d
        assert d["sensors"]["dvl"]["port_state"] == "open"
        assert d["mode"] == "fused"
    assert any("dvl=stale" in m for m in r["notify"]), r["notify"][-5:]
    # DVL back: fused again within a DVL period or two, health ok
    back = faults.in_phase(r, "dvl_back", skip_s=0.5)
    assert back and {d["mode"] for d in back} == {"fused"}, [d["mode"] for d in back]
    st = faults.in_phase(r, "dvl_back", "status", skip_s=STATUS_LAG_S)
    assert st and all(_states(d)["dvl"] == "ok" for d in st)


def test_dead_reckoning_alone_sigma_grows(rig) -> None:  # type: ignore[no-untyped-def]
    """DVL and USBL silent (IMU and GPS on): pure coasting, sigma never shrinks; fused
    only while the last fix still holds the position (``fused_coasting_s`` after it, the
    last fix up to a USBL period before the phase)."""
    _with_filter(rig)
    r = faults.silence(rig, [
        ("all", 3.0, EVERY),
        ("no_dvl_no_usbl", 8.0, frozenset({"dvl", "usbl"})),
    ])
    coast = faults.in_phase(r, "no_dvl_no_usbl", skip_s=DVL_ABSENT_S + 0.3)
    assert len(coast) >= 5 and {d["mode"] for d in coast} <= {"fused", "coasting"}
    late = faults.in_phase(r, "no_dvl_no_usbl", skip_s=FUSED_COASTING_S + 1 / RATES_HZ["usbl"])
    assert len(late) >= 3 and {d["mode"] for d in late} == {"coasting"}, late  # 5 Hz, ~1 s
    sn = [d["sigma_north_m"] for d in coast]
    se = [d["sigma_east_m"] for d in coast]
    assert _non_decreasing(sn) and _non_decreasing(se), (sn, se)
    assert sn[-1] > sn[0] and se[-1] > se[0], (sn, se)
    st = faults.in_phase(r, "no_dvl_no_usbl", "status", skip_s=TIMEOUT_S["usbl"] + STATUS_LAG_S)
    assert st and all(_states(d) == {"imu": "ok", "dvl": "stale", "gps": "ok", "usbl": "stale"}
                      for d in st)


@pytest.mark.parametrize("dvl_attitude", [True, False], ids=["dvl_attitude", "no_dvl_attitude"])
def test_dvl_alone(rig, dvl_attitude: bool) -> None:  # type: ignore[no-untyped-def]
    """The DVL alone (the IMU silent, no fix). The PD0 ensembles carry the DVL's own
    heading, pitch and roll: the filter dead-reckons on them (issue 14 item 8; the mode
    stays fused for ``fused_timeout_s`` after the last fix) and the status says the
    attitude is the DVL's. With ``dvl_attitude: false`` the velocity cannot be put in the
    earth frame, so the filter coasts. Either way sigma grows and every other sensor
    goes stale."""
    # without an attitude: coasting once the last fix no longer holds the position
    _with_filter(rig, "" if dvl_attitude else "  dvl_attitude: false\n  fused_coasting_s: 1.0\n")
    r = faults.silence(rig, [
        ("all", 3.0, EVERY),
        ("dvl_alone", 7.0, frozenset({"imu", "usbl", "gps"})),
    ])
    skip = 0.5 if dvl_attitude else 1.0 + 1 / RATES_HZ["usbl"] + 0.3
    sols = faults.in_phase(r, "dvl_alone", skip_s=skip)
    want = "fused" if dvl_attitude else "coasting"
    assert len(sols) >= 15 and {d["mode"] for d in sols} == {want}, {d["mode"] for d in sols}
    sn = [d["sigma_north_m"] for d in sols]
    assert _non_decreasing(sn) and sn[-1] > sn[0], sn
    st = faults.in_phase(r, "dvl_alone", "status", skip_s=TIMEOUT_S["usbl"] + STATUS_LAG_S)
    assert st and all(_states(d) == {"imu": "stale", "dvl": "ok", "gps": "stale",
                                     "usbl": "stale"} for d in st), [_states(d) for d in st]
    assert all(d["mode"] == want for d in st)
    src = {d["counters"]["tracker"]["attitude"]["source"] for d in st}
    assert src == ({"dvl"} if dvl_attitude else {"imu"}), src


def test_usbl_alone_gives_its_fixes_and_all_silent_claims_no_solution(rig) -> None:  # type: ignore[no-untyped-def]
    """Without DVL and IMU each accepted fix still gives a solution (fused, at the fix's
    time: a glider's surfacing fixes with its DVL off, issue 19); with every sensor silent
    none may be sent, and the status datagram must stop reporting the last solution's
    mode (``no_fix``) once the last solution is older than the solution timeout
    (docs/faults.md, bug F1)."""
    _with_filter(rig)
    r = faults.silence(rig, [
        ("all", 3.0, EVERY),
        ("usbl_alone", 4.0, frozenset({"imu", "dvl", "gps"})),
        ("all2", 3.0, EVERY),
        ("all_silent", 6.0, frozenset(RATES_HZ)),
    ])
    assert r["exit"] == 0
    # 1 s: the last IMU frames before the phase may be read late by a stalled VM
    alone = faults.in_phase(r, "usbl_alone", skip_s=1.0)
    assert alone and {d["mode"] for d in alone} == {"fused"}, (alone, r["wall_clock_stepped"])
    assert len(alone) <= 4 * RATES_HZ["usbl"]  # one per fix (a fix every 2 s), no more
    assert faults.in_phase(r, "all_silent", skip_s=1.0) == [], r["wall_clock_stepped"]
    st = faults.in_phase(r, "usbl_alone", "status", skip_s=2.5)
    assert st and all(_states(d)["imu"] == "stale" and _states(d)["dvl"] == "stale"
                      and _states(d)["usbl"] == "ok" for d in st)
    st_silent = faults.in_phase(r, "all_silent", "status", skip_s=5.0)
    assert st_silent and all(set(_states(d).values()) == {"stale"} for d in st_silent), [
        _states(d) for d in st_silent
    ]
    modes = [d["mode"] for d in st_silent]
    assert set(modes) == {"no_fix"}, f"status datagram claims {set(modes)} with no solution"


# --------------------------------------------------------------------------- 3. clock


def test_wall_clock_step_changes_nothing(rig) -> None:  # type: ignore[no-untyped-def]
    lib = faults.faketime_lib()
    if lib is None:
        if os.environ.get("NAVD_REQUIRE_FAKETIME") == "1":
            pytest.fail("libfaketime not installed (apt-get install faketime)")
        pytest.skip("libfaketime not installed (apt-get install faketime)")
    # the method first: the child's time.time() steps, its monotonic clock does not
    p = faults.faketime_probe(lib, rig.tmp)
    assert p["rc"] == 0 and p["lines"] == 20, p
    assert abs(p["offset_start_s"]) < 0.5, p
    assert abs(p["offset_mid_s"] - 3600) < 0.5 and abs(p["offset_end_s"] + 3600) < 0.5, p
    assert p["mono_drift_max_s"] < 0.5, p

    r = faults.clock_step(rig, lib, steps=("+3600", "-3600"), phase_s=3.0)
    assert r["exit"] == 0 and r["failed"] == []
    # the step reached the daemon: its log timestamps (wall clock) moved by +-1 h ...
    assert faults.log_step_seen(r, 3600) and faults.log_step_seen(r, -3600), r["log_offsets"]
    # ... but not its stamps: every solution's t_valid is within 0.5 s of the real time
    # at arrival, consecutive t_valid advance by a DVL period, never by an hour
    assert r["solutions"] >= 30
    # (arrivals are stamped by the feed loop's polling: each bound is the behaviour's own
    # plus how late that loop woke up during the run, the control measured beside it;
    # a step that leaked into the stamps would show as 3600 s)
    late = rig.poll_gap_max()
    assert r["latency_min_s"] >= 0.0 and r["latency_max_s"] < 0.5 + late, (r, late)
    assert r["t_valid_min_jump_s"] > 0.0 and r["t_valid_max_jump_s"] < 0.5 + late, (r, late)
    lo, hi = r["status_latency_range_s"]
    assert lo > -0.1 and hi < 0.6 + late, (r["status_latency_range_s"], late)
    assert r["modes_after_step"] == ["fused"], r["modes_after_step"]
    assert r["sigma_h_after_step_max"] < 3.0
    # the capture: one segment (rotation is on t_rx), stamps without a jump
    assert r["segments"] == 1 and r["capture_gap_max_s"] < 0.5 + late, (r, late)
    assert r["watchdog_gap_max_s"] is not None and r["watchdog_gap_max_s"] < 1.0 + late, r
    # ... and the step is reported: logged once, the skew in the status counters
    assert len(r["wall_clock_stepped"]) == 1 and abs(r["wall_clock_stepped"][0] - 3600) < 2, r
    assert abs(r["status_skew_last_s"] + 3600) < 2, r["status_skew_last_s"]


# --------------------------------------------------------------------------- 4. kill -9


def test_kill9_capture_is_exact_prefix(rig) -> None:  # type: ignore[no-untyped-def]
    r = faults.kill9(rig, 3, seed=11)
    for run in r["runs"]:
        assert run["rc"] == -9, run
        for name, pp in run["ports"].items():
            assert pp["written"] > 0, (name, run)
            assert pp["prefix_ok"], (name, pp)
            assert pp["captured"] >= pp["required"], (name, pp, run["t_kill_s"])
    # the first byte missing was written at most one flush interval (+ the 0.2 s slack
    # kill9 allows) before the kill, as stamped by the feed loop: plus its lateness
    late = rig.poll_gap_max()
    assert r["lag_max_s"] <= faults.FLUSH_S + 0.2 + late, (r["lag_max_s"], late)


# --------------------------------------------------------------------------- 5. disk full


@pytest.mark.parametrize("prefilled", [False, True], ids=["fills_up", "full_at_start"])
def test_disk_full_navigation_goes_on(rig, prefilled: bool) -> None:  # type: ignore[no-untyped-def]
    try:
        r = faults.disk_full(rig, prefilled=prefilled)
    except faults.MountRefused as exc:
        if os.environ.get("NAVD_REQUIRE_MOUNT") == "1":
            pytest.fail(f"mount -t tmpfs refused: {exc}")
        pytest.skip(f"mount -t tmpfs refused here: {exc}")
    cf = r["capture_failed_logged"]
    assert len(cf) == 1 and cf[0]["errno"] == "ENOSPC", cf
    assert r["solutions_after_failure"] >= 10, r
    # full at start, the failure comes before the filter's start (it waits for a second
    # USBL fix that agrees with the first): its init solutions are after it
    assert r["modes_after_failure"] == (["fused", "init"] if prefilled else ["fused"]), r
    cap = r["status_capture_last"]
    assert cap["state"] == "failed" and "ENOSPC" in cap["error"], cap
    assert cap["bytes_dropped"] > 0
    assert r["notify_failed"] and "capture=FAILED(ENOSPC" in r["notify_failed"][-1]
    assert all(r["captured_prefix_ok"].values()), r["captured_prefix_ok"]
    if not prefilled:
        assert sum(r["captured_bytes"].values()) > 0
    gap = r["watchdog_gap_after_failure_s"]
    assert gap is not None and gap < 1.0, gap
    assert r["daemon_failed"] == [] and r["exit"] == 0
