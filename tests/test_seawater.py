"""UNESCO 1983 pressure <-> depth (drivers/seawater.py) against the paper's check value and
TEOS-10 (gsw, a test-only oracle).

Tolerance vs TEOS-10 ``-gsw.z_from_p(p, lat)``: the two standards agree to < 1 mm up to
1000 dbar (measured max 0.29 mm, at the equator and the poles); they drift apart with
depth, 3.4 mm at 2000 dbar, **0.204 m at 6000 dbar** and 1.08 m at 10000 dbar (UNESCO
shallower), because EOS-80's standard ocean and TEOS-10's (SA = 35.16504 g/kg, CT = 0)
differ. navd keeps UNESCO (no runtime dependency; the depth sensors' own firmware
commonly uses it); the figures are printed by ``bench/seawater_vs_gsw.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.seawater import depth_from_pressure, pressure_from_depth, sound_speed_mps

gsw = pytest.importorskip("gsw")


def teos10_depth(p: float | np.ndarray, lat: float | np.ndarray) -> np.ndarray:
    return -np.asarray(gsw.z_from_p(p, lat))


def test_unesco_check_value() -> None:
    """Fofonoff & Millard (1983) p. 28: 10000 dbar at 30° -> 9712.653 m."""
    assert depth_from_pressure(10000.0, 30.0) == pytest.approx(9712.653, abs=5e-4)


def test_agrees_with_teos10_below_1mm_to_1000_dbar() -> None:
    p = np.linspace(0.0, 1000.0, 201)
    for lat in (-90.0, -60.0, -30.0, 0.0, 12.5, 45.0, 78.0, 90.0):
        diff = depth_from_pressure(p, lat) - teos10_depth(p, lat)
        assert np.max(np.abs(diff)) < 1e-3, lat


def test_difference_to_teos10_at_depth_is_the_documented_one() -> None:
    lats = np.linspace(-90.0, 90.0, 19)
    d6000 = depth_from_pressure(np.full_like(lats, 6000.0), lats) - teos10_depth(6000.0, lats)
    assert np.all((d6000 > -0.21) & (d6000 < -0.19))  # UNESCO 0.20 m shallower at 6000 dbar
    d2000 = depth_from_pressure(np.full_like(lats, 2000.0), lats) - teos10_depth(2000.0, lats)
    assert np.max(np.abs(d2000)) < 5e-3


def test_scalars_give_floats_arrays_broadcast() -> None:
    assert isinstance(depth_from_pressure(100.0, 45.0), float)
    assert isinstance(pressure_from_depth(100.0, 45.0), float)
    p = np.array([[0.0, 10.0, 100.0]])
    lat = np.array([[0.0], [45.0], [90.0]])
    d = depth_from_pressure(p, lat)
    assert d.shape == (3, 3)
    assert d[1, 2] == depth_from_pressure(100.0, 45.0)
    assert np.allclose(pressure_from_depth(d, lat), np.broadcast_to(p, (3, 3)), atol=1e-9)


def test_gravity_varies_with_latitude() -> None:
    # stronger gravity at the poles: the same pressure is a shallower depth there
    assert depth_from_pressure(1000.0, 90.0) < depth_from_pressure(1000.0, 45.0)
    assert depth_from_pressure(1000.0, 45.0) < depth_from_pressure(1000.0, 0.0)
    assert depth_from_pressure(1000.0, -30.0) == depth_from_pressure(1000.0, 30.0)
    assert depth_from_pressure(0.0, 45.0) == 0.0


@settings(max_examples=200, deadline=None)
@given(st.floats(-10.0, 12000.0, allow_nan=False), st.floats(-90.0, 90.0, allow_nan=False))
def test_inverse(p: float, lat: float) -> None:
    d = depth_from_pressure(p, lat)
    assert pressure_from_depth(d, lat) == pytest.approx(p, abs=1e-9)
    assert depth_from_pressure(pressure_from_depth(d, lat), lat) == pytest.approx(d, abs=1e-9)


def test_sound_speed_mackenzie_check_value_and_teos10() -> None:
    # Mackenzie (1981), the paper's check value: 1550.744 m/s at 25 degC, 35 ppt, 1000 m
    assert sound_speed_mps(25.0, 35.0, 1000.0) == pytest.approx(1550.744, abs=0.001)
    cases = [(2.0, 35.0, 0.0), (27.21, 35.0, 0.0), (10.0, 30.0, 500.0), (4.0, 34.7, 3000.0)]
    for t, s, d in cases:  # within 0.6 m/s of TEOS-10 (gsw) over the range navd uses
        p = pressure_from_depth(d, 45.0)
        sa = float(gsw.SA_from_SP(s, p, 0.0, 45.0))
        ct = float(gsw.CT_from_t(sa, t, p))
        assert sound_speed_mps(t, s, d) == pytest.approx(float(gsw.sound_speed(sa, ct, p)), abs=0.6)
    assert sound_speed_mps(10.0, 35.0, 100.0) > sound_speed_mps(10.0, 35.0, 0.0)
