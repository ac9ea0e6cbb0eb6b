"""The simulator's DVL as a Nortek DVL1000 (``driver: nortek``) and a Water Linked A50
(``driver: waterlinked``): every frame decodes through the real driver, the velocities are
the truth in the driver's frame with the noise the FOM says, the time of validity comes
back from the datagrams' own delays, and a dive navigates as well as with the RDI."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from bench import accuracy
from drivers.messages import DvlEnsemble, DvlVelocity
from drivers.nortek import f32
from navd.capture import read_manifest
from navd.errors import ConfigError
from navd.fusion.filter import FusionTracker
from navd.simulate import sensors as S
from navd.simulate.scenario import load_scenario, parse_scenario, run_scenario
from navd.simulate.truth import dcm_to_euler
from tests.test_simulate import _decode_port

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "config" / "scenarios"
DEMO = SCENARIOS / "demo.yaml"
LOCK_LOSS = [60.0, 75.0]


def _variant(**dvl: Any) -> str:
    doc = yaml.safe_load(DEMO.read_text())
    doc["sensors"]["dvl"].update(dvl)
    return yaml.safe_dump(doc)


@pytest.fixture(scope="module", params=["rdi_pd0", "nortek", "waterlinked"])
def dive(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Any:
    driver = request.param
    scn = parse_scenario(_variant(driver=driver, noise_mps=0.004, lock_loss=[LOCK_LOSS]),
                         f"demo-{driver}.yaml")  # fmt: skip
    out = tmp_path_factory.mktemp(f"sim-{driver}") / "cap"
    res = run_scenario(scn, out)
    return driver, out, res, scn


def _decode(d: Path, port: str = "dvl") -> tuple[list[Any], Any, Any]:
    """The port's messages, its decoder's stats and its manifest entry."""
    msgs, stats = _decode_port(d, port)
    return msgs, stats, read_manifest(d).ports[port]


def test_every_frame_decodes(dive: Any) -> None:
    driver, d, res, _scn = dive
    _msgs, stats, port = _decode(d)
    assert port.driver == driver
    assert stats.frames == res.ports["dvl"]["frames"] == 1201  # 240 s at 5 Hz
    assert stats.checksum_errors == stats.parse_errors == stats.discarded_bytes == 0
    assert not any("internal" in k for k in stats.reasons)
    if driver != "rdi_pd0":  # the sensor latency is in the datagrams: only the transport
        assert not any(k.endswith("invalid") for k in stats.reasons), stats.reasons
        assert port.options["latency_s"] == pytest.approx(10 / 115200 + 0.002, abs=1e-6)


def test_velocities_are_the_truth_in_the_drivers_frame(dive: Any) -> None:
    driver, d, res, scn = dive
    cfg = scn.sensors["dvl"]
    tr = res.truth
    msgs, _stats, _p = _decode(d)
    bts = [m for m in msgs if isinstance(m, DvlVelocity)]
    idx = np.arange(0, len(tr), 20)
    t = tr.t[idx]
    lever = np.array(cfg.lever_arm_m)
    alt_dvl = tr.seabed_depth[idx] - tr.depth[idx] - (tr.rot_nb(idx) @ lever)[:, 2]
    lost = np.array([b.vel_mps is None for b in bts])
    in_range = (alt_dvl >= cfg.min_altitude_m) & (alt_dvl <= cfg.max_altitude_m)
    assert np.array_equal(lost, ~in_range | ((t >= LOCK_LOSS[0]) & (t <= LOCK_LOSS[1])))
    assert lost.sum() > 100 and (~lost).sum() > 500
    assert all(b.sigma_mps is None and b.altitude_m is None for b in np.array(bts)[lost])
    v_b = tr.vel_b[idx] + np.cross(tr.rate_b[idx], lever)
    r = S.dvl_body_from_instrument(cfg.mount_rpy_deg, driver)
    v_i = v_b @ r  # instrument (PD0, Nortek) or the A50's vehicle frame (fwd, right, down)
    if driver == "waterlinked":
        v_i = np.stack((v_i[:, 1], v_i[:, 0], -v_i[:, 2]), axis=-1)  # ship: stbd, fwd, up
        assert all(b.vel_frame == "ship" for b in bts)
    else:
        assert all(b.vel_frame == "instrument" for b in bts)
    ok = ~lost
    meas = np.array([b.vel_mps for b in np.array(bts)[ok]])
    resid = meas - cfg.scale_factor * v_i[ok]
    assert abs(float(np.mean(resid))) < 5e-4
    assert float(np.std(resid)) == pytest.approx(0.004, rel=0.1)
    sig = np.array([b.sigma_mps for b in np.array(bts)[ok]])
    if driver == "nortek":  # the FOM is the noise the simulation adds (float32)
        assert np.all(sig == f32(0.004))
    elif driver == "waterlinked":  # sqrt of the covariance's largest eigenvalue (%g)
        assert np.allclose(sig, 0.004, rtol=1e-5)
    # time of validity: Nortek DT2 / Water Linked tot - tov / PD0 RTC, unbiased
    tv = np.array([b.t_valid for b in bts])
    assert abs(float(np.mean(tv - tr.t_unix[idx]))) < 0.003
    assert float(np.max(np.abs(tv - tr.t_unix[idx]))) < 0.01
    alt = np.array([b.altitude_m for b in np.array(bts)[ok]])
    assert np.allclose(alt, alt_dvl[ok], atol=0.1)


def test_nortek_ensemble_carries_the_conditions(dive: Any) -> None:
    driver, d, _res, scn = dive
    if driver != "nortek":
        pytest.skip("Nortek only")
    msgs, _s, _p = _decode(d)
    ens = [m for m in msgs if isinstance(m, DvlEnsemble)]
    cfg = scn.sensors["dvl"]
    assert len(ens) == 1201
    assert all(e.sound_speed_mps == f32(cfg.sound_speed_mps) for e in ens)
    assert all(e.temperature_c == f32(cfg.temperature_c) for e in ens)
    assert all(e.pressure_dbar is not None and e.pressure_dbar > 0 for e in ens[-10:])


def test_a_dive_navigates_as_well_as_with_the_rdi(tmp_path: Path) -> None:
    """The demo dive fused (USBL + AHRS + depth + this DVL): same truth, same noise; the
    Nortek's and the A50's error within 1.1x (+5 cm) of the RDI's."""
    rms = {}
    for driver in ("rdi_pd0", "nortek", "waterlinked"):
        scn = parse_scenario(_variant(driver=driver), f"demo-{driver}.yaml")
        cap = tmp_path / driver
        run_scenario(scn, cap)
        info = yaml.safe_load((cap / "sim-info.yaml").read_text())
        tr = FusionTracker(accuracy.tracker_config(info), accuracy.fusion_config(info))
        sols = accuracy.run_tracker(tr, accuracy.decode(cap))
        err = accuracy.Truth(cap / "truth.csv").errors_ne(sols)
        rms[driver] = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    assert rms["nortek"] <= 1.1 * rms["rdi_pd0"] + 0.05, rms
    assert rms["waterlinked"] <= 1.1 * rms["rdi_pd0"] + 0.05, rms


@pytest.mark.parametrize(
    ("dvl", "key"),
    [
        ({"driver": "rowe"}, "sensors.dvl.driver"),
        ({"driver": "nortek", "frame": "ship"}, "sensors.dvl.frame"),
        ({"driver": "waterlinked", "frame": "instrument"}, "sensors.dvl.frame"),
        ({"driver": "nortek", "water_track": True}, "sensors.dvl.water_track"),
        ({"frame": "beam"}, "sensors.dvl.frame"),
    ],
)
def test_scenario_errors_name_the_key(dvl: dict[str, Any], key: str) -> None:
    with pytest.raises(ConfigError, match=r"demo\.yaml: sensors\.dvl\.") as ei:
        parse_scenario(_variant(**dvl), "demo.yaml")
    assert f"demo.yaml: {key}:" in str(ei.value)


def test_survey_nortek_is_survey_1000m_with_a_nortek() -> None:
    a = load_scenario(SCENARIOS / "survey-1000m.yaml")
    b = load_scenario(SCENARIOS / "survey-nortek.yaml")
    assert b.sensors["dvl"].driver == "nortek" and a.sensors["dvl"].driver == "rdi_pd0"
    assert b.seed == a.seed and b.legs == a.legs and b.duration_s == a.duration_s
    for name in ("ahrs", "depth", "gps", "usbl"):
        assert b.sensors[name] == a.sensors[name]
    da, db = vars(a.sensors["dvl"]).copy(), vars(b.sensors["dvl"]).copy()
    da.pop("driver"), db.pop("driver")
    assert da == db
    assert math.isclose(b.sensors["dvl"].noise_mps, 0.004)


def test_a_residual_misalignment_the_config_is_not_told(tmp_path: Path) -> None:
    """``misalignment_rpy_deg``: the DVL measures in axes turned from the ones the
    configuration (``mount_rpy_deg``) says: 1 deg of pitch puts 1.7 % of the forward speed
    into the vertical, which is what keeps the filter's vertical off the DVL scale."""
    scn = parse_scenario(_variant(noise_mps=0.0005, misalignment_rpy_deg=[0.0, 1.0, 0.0]),
                         "demo-misaligned.yaml")
    res = run_scenario(scn, tmp_path / "cap")
    cfg = scn.sensors["dvl"]
    told_deg = read_manifest(tmp_path / "cap").ports["dvl"].mounting["rotation_deg"]
    r = S.dvl_body_from_instrument(cfg.mount_rpy_deg, "rdi_pd0")  # the mounting alone
    assert np.allclose(dcm_to_euler(r), np.radians(told_deg), atol=1e-9)
    tr = res.truth
    bts = [m for m in _decode(tmp_path / "cap")[0] if isinstance(m, DvlVelocity)]
    idx = np.arange(0, len(tr), 20)
    ok = np.array([b.vel_mps is not None for b in bts])
    meas = np.array([b.vel_mps for b in np.array(bts)[ok]])
    v_b = (tr.vel_b[idx] + np.cross(tr.rate_b[idx], np.array(cfg.lever_arm_m)))[ok]
    told = cfg.scale_factor * (v_b @ r)  # what the configuration expects
    true = cfg.scale_factor * ((v_b @ S._mount([0.0, 1.0, 0.0])) @ r)
    assert float(np.max(np.abs(meas - true))) < 0.003
    fwd = np.abs(v_b[:, 0]) > 0.3
    assert float(np.median(np.abs((meas - told)[fwd, 2]) / np.abs(v_b[fwd, 0]))) == (
        pytest.approx(math.sin(math.radians(1.0)), rel=0.15))
