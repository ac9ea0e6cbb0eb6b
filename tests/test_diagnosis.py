"""navd.diagnosis: the reasons, with their figures, from a real pipeline fed real bytes
(the demo capture, shifted or cut the ways a trial broke it), and when the daemon logs
them (:class:`ReasonLog`)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from navd.diagnosis import ReasonLog, diagnose, snapshot
from navd.pipeline import Pipeline
from navd.replay.input import build_config, open_input

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "fixtures" / "sim" / "demo"
#: the demo dive (2024-06-01) against a host clock in December 2026
OLD_S = 80_288_357.0


def fed(chunks: Iterator[tuple[str, bytes, float]], config=None) -> Pipeline:  # type: ignore[no-untyped-def]
    p = Pipeline(config or build_config(open_input(DEMO), None))
    for port, data, t in chunks:
        p.feed(port, data, t)
    return p


def demo(t_shift: float = 0.0, until: float = 1e18, skip: frozenset[str] = frozenset(),
         shift_ports: frozenset[str] | None = None) -> Iterator[tuple[str, bytes, float]]:
    for port, data, t in open_input(DEMO).chunks():
        if port in skip or t > until:
            continue
        shifted = shift_ports is None or port in shift_ports
        yield port, data, t + (t_shift if shifted else 0.0)


def test_a_navigating_replay_has_nothing_to_say() -> None:
    p = fed(demo())
    snap = snapshot(p, p.now)  # type: ignore[arg-type]
    assert snap.navigating and diagnose(snap) == []


def test_an_old_recording_played_live() -> None:
    """Every chunk received now, every sensor clock two and a half years old: one offset
    shared by the clocks that carry their time, and the count refused with the figure."""
    p = fed(demo(OLD_S, until=1717243200 + 60))
    reasons = diagnose(snapshot(p, p.now))  # type: ignore[arg-type]
    assert reasons[0].startswith("dvl, usbl: one clock offset, 80,288,357 s behind the host")
    assert "--replay-clock" in reasons[0]
    dvl = next(r for r in reasons if r.startswith("dvl: "))
    assert dvl == "dvl: 300 ensembles refused: sensor clock 80,288,357 s behind the host"
    assert any(r.startswith("usbl: 15 fixes refused: sensor clock 80,288,35") for r in reasons)


def test_waiting_for_the_first_fix() -> None:
    p = fed(demo(until=1717243200 + 30, skip=frozenset({"usbl"})))
    reasons = diagnose(snapshot(p, p.now))  # type: ignore[arg-type]
    assert reasons == ["no position: waiting for the first USBL fix (usbl down)"]


def test_usbl_fixes_ahead_of_their_arrival() -> None:
    """$PTSAG 5 s ahead (the USBL's clock ahead; a fix arrives 0.5 s after its time, so
    its time is 4.5 s after its arrival): refused (clock), with the figure."""
    p = fed(demo(-5.0, until=1717243200 + 60, shift_ports=frozenset({"usbl"})))
    reasons = diagnose(snapshot(p, p.now))  # type: ignore[arg-type]
    assert "usbl: 15 fixes refused (clock): fix times 4.5 s ahead of their arrival" in reasons
    assert not any(r.startswith("no position: waiting") for r in reasons)


def test_fixes_of_another_beacon() -> None:
    import dataclasses

    cfg = build_config(open_input(DEMO), None)
    cfg = dataclasses.replace(cfg, vehicle=dataclasses.replace(cfg.vehicle, usbl_beacon_id=3))
    p = fed(demo(until=1717243200 + 60), cfg)
    (why,) = [r for r in diagnose(snapshot(p, p.now)) if r.startswith("no position")]  # type: ignore[arg-type]
    assert why == ("no position: USBL fixes only of beacon 1 (x15); this vehicle is beacon 3 "
                   "(vehicle.usbl_beacon_id)")


def test_solutions_that_stopped() -> None:
    """The DVL and the AHRS go quiet after 100 s; the GPS talks on for 20 s more."""
    t_stop = 1717243200 + 100
    chunks = [c for c in demo(until=t_stop + 20)
              if c[2] <= t_stop or c[0] in ("gps", "depth")]
    p = fed(iter(chunks))
    snap = snapshot(p, p.now)  # type: ignore[arg-type]
    assert not snap.navigating
    (why,) = [r for r in diagnose(snap) if r.startswith("no solution")]
    assert why == "no solution for 20.1 s: dvl silent for 20.1 s, ahrs silent for 19.9 s"


def test_reason_log_within_the_grace_then_rate_limited() -> None:
    log = ReasonLog(grace_s=4.0, repeat_s=60.0)
    why = ["usbl: 14 fixes refused (clock)"]
    assert log.update(0.0, False, why) is None
    assert log.update(3.9, False, why) is None
    assert log.update(4.0, False, why) == ("no_solution", why)
    assert log.update(5.0, False, ["usbl: 15 fixes refused (clock)"]) is None  # figures only
    assert log.update(6.0, False, ["no position: waiting for the first USBL fix"]) == (
        "no_solution", ["no position: waiting for the first USBL fix"])  # a new reason
    assert log.update(30.0, False, ["no position: waiting for the first USBL fix"]) is None
    assert log.update(66.0, False, ["no position: waiting for the first USBL fix"]) is not None
    assert log.update(70.0, True, []) == ("solutions_resumed", [])
    assert log.update(71.0, True, []) is None
    assert log.update(72.0, False, []) is None  # a new spell: its own grace
    assert log.update(76.0, False, [])[1] == ["no solution (no reason found)"]  # type: ignore[index]


@pytest.mark.parametrize("skew,text", [(80_288_357.0, "80,288,357 s ahead of the host"),
                                       (-12.34, "12.3 s behind the host")])
def test_figures(skew: float, text: str) -> None:
    from navd.diagnosis import _skew

    assert _skew(skew) == text
