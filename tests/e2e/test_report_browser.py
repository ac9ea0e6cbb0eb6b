"""navd report, opened in a real headless Chromium (Debian's chromium + chromium-driver,
tests/browser.py): the page renders with every figure decoded; a dive without a solution
still renders and says why; the exports are written through navd.tracks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests import browser

pytestmark = [pytest.mark.e2e, pytest.mark.untimed]  # a browser on a page: untimed

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "fixtures" / "sim" / "demo"
SECTIONS = ["summary", "track", "fixes", "uncertainty", "bottom-lock", "sensors", "replay",
            "calibration"]

#: one minute of a DVL, an AHRS and a depth gauge: no USBL, so no position
NO_FIX = """
name: no-fix
seed: 3
start_utc: "2024-06-01T10:00:00Z"
origin: {lat_deg: 43.05, lon_deg: 6.12}
seabed: {depth_m: 80.0}
vehicle: {depth_m: 60.0, heading_deg: 0.0, speed_mps: 0.5}
legs:
  - {duration_s: 60, heading_deg: 90}
sensors:
  ahrs: {rate_hz: 25.0}
  dvl: {}
  depth: {}
"""


@pytest.fixture(scope="module")
def chromium() -> browser.Browser:
    why = browser.available()
    if why:
        if os.environ.get("NAVD_REQUIRE_CHROMIUM"):
            pytest.fail(why)
        pytest.skip(why)
    b = browser.Browser(1280, 900)
    yield b
    b.close()


def report(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "navd", "report", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)


def test_the_report_renders_with_every_figure(chromium: browser.Browser,
                                              tmp_path: Path) -> None:
    out, exp = tmp_path / "demo.html", tmp_path / "exports"
    r = report(DEMO, "-o", out, "--export", exp)
    assert r.returncode == 0, r.stderr
    chromium.open(out)
    facts = chromium.run(browser.PAGE_FACTS)
    assert facts["title"] == f"navd dive report: {DEMO / 'manifest.yaml'}"
    assert facts["sections"] == [*SECTIONS, "exports"]
    figures = {i["id"]: i for i in facts["images"]}
    assert sorted(figures) == sorted(["fig-track", "fig-innovations", "fig-sigma",
                                      "fig-bottom-lock", "fig-sensors", "fig-calibration"])
    for fid, img in figures.items():
        assert img["complete"] and img["width"] > 400 and img["height"] > 100, (fid, img)
    assert facts["noSolution"] is None
    text = facts["text"]
    for phrase in ("accepted", "NIS per sensor", "Fisher information condition number",
                   "not observable on this dive".capitalize(), "dead reckoning"):
        assert phrase.lower() in text.lower(), phrase
    # self-contained: nothing but data: URIs and in-page anchors
    html = out.read_text(encoding="utf-8")
    assert "http://" not in html and "https://" not in html and "<script" not in html
    # the exports
    names = sorted(p.name for p in exp.iterdir())
    assert names == ["fixes.csv", "track-smoothed.csv", "track-smoothed.geojson",
                     "track-smoothed.kml"]
    head = (exp / "fixes.csv").read_text(encoding="utf-8").splitlines()
    assert head[0].endswith("source,residual_north_m,residual_east_m,residual_m,"
                            "residual_sigmas") and len(head) > 20
    doc = json.loads((exp / "track-smoothed.geojson").read_text(encoding="utf-8"))
    assert doc["type"] == "FeatureCollection" and doc["features"]


def test_a_dive_without_a_solution_still_renders_and_says_why(chromium: browser.Browser,
                                                              tmp_path: Path) -> None:
    from navd.simulate.scenario import parse_scenario, run_scenario

    cap = tmp_path / "cap"
    run_scenario(parse_scenario(NO_FIX, "no-fix.yaml"), cap)
    out = tmp_path / "none.html"
    r = report(cap, "-o", out)
    assert r.returncode == 0, r.stderr
    # the reason is navd replay's own (navd.diagnosis), whatever its words
    from navd.replay.inprocess import replay_in_process
    from navd.replay.input import build_config, open_input

    inp = open_input(cap)
    why = "; ".join(replay_in_process(build_config(inp, None), inp.chunks()).diagnosis)
    assert "no USBL port" in why
    assert f"(no position solution: {why})" in r.stderr
    chromium.open(out)
    facts = chromium.run(browser.PAGE_FACTS)
    assert facts["sections"] == SECTIONS
    assert facts["noSolution"] == f"No position solution. Why: {why}"
    figures = {i["id"]: i for i in facts["images"]}
    assert sorted(figures) == sorted(["fig-innovations", "fig-sigma", "fig-bottom-lock",
                                      "fig-sensors"])
    assert all(i["complete"] and i["width"] > 400 for i in figures.values())
    assert "nothing to draw on a map" in facts["text"]
    assert "Nothing estimated: 0 absolute fixes" in facts["text"]
