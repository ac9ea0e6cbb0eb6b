"""Issue 15 defect 1: with perfect sensors the filter must not be worse than the paper's
dead reckoning (<= 1e-5 of the distance), on a simulated AUV transit at 70 N
(``navd simulate --perfect``: every noise source and bias off, exact fixes).

Before: a filter told the sensors' true noise (0: exact fixes, an exact gauge) divided by
zero on the first depth (``ZeroDivisionError`` in the height update); with a zero fix
sigma its position variance collapsed onto fixes quantised to 1.85 cm ($PTSAG's last
digit), from which three fixes 8 s apart "estimated" the scale and heading bias to 1e-4 of
the distance."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from bench.accuracy import decode, tracker_config
from bench.perfect_transit import end_error, exact_config
from navd.config import FusionConfig
from navd.fusion.filter import FusionTracker
from navd.simulate import scenario as sim
from navd.tracker import DeadReckoningTracker

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def perfect_transit(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """20 minutes of the transit at 70 N, bottom lock from the start, three fixes."""
    doc = yaml.safe_load((ROOT / "config" / "scenarios" / "transit-70N.yaml").read_text())
    doc["vehicle"].update(depth_m=50.0, speed_mps=1.5)
    doc["legs"] = [
        {"duration_s": 600, "depth_m": 200.0, "speed_mps": 1.5, "heading_deg": 10.0},
        {"duration_s": 600, "heading_deg": 45.0},
    ]
    doc["sensors"]["dvl"]["max_altitude_m"] = 300.0
    doc["sensors"]["usbl"]["active_until_s"] = 10.0
    scn = sim.perfect(sim.parse_scenario(yaml.safe_dump(doc), "transit-perfect.yaml"))
    out = tmp_path_factory.mktemp("perfect")
    sim.run_scenario(scn, out)
    return out


def end_error_fraction(cap: Path, tracker: object, msgs: list[object]) -> float:
    err, dist = end_error(cap, tracker, msgs)
    return err / dist


def test_perfect_sensors_the_filter_matches_dead_reckoning(perfect_transit: Path) -> None:
    cap = perfect_transit
    info = yaml.safe_load((cap / "sim-info.yaml").read_text())
    assert info["perfect"] is True
    tcfg = tracker_config(info)
    msgs = decode(cap)  # the capture's messages (frozen), decoded once for the three
    assert end_error_fraction(cap, DeadReckoningTracker(tcfg), msgs) <= 1e-5
    exact = exact_config(cap, info)  # told the truth
    assert exact.usbl_sigma_floor_m == 0.0 and exact.depth_sigma_m == 0.0
    assert end_error_fraction(cap, FusionTracker(tcfg, exact), msgs) <= 1e-5
    # the shipped tuning: three 1 m fixes cannot move a 1 % scale prior
    assert end_error_fraction(cap, FusionTracker(tcfg, FusionConfig()), msgs) <= 1e-5
