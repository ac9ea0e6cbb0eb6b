"""The absolute fixes' noise models: how uncertain a USBL fix or a vehicle GNSS fix is.

- **USBL**, from the fix itself when it reports its uncertainty (``UsblFix.sigma_major_m``
  / ``sigma_minor_m`` / ``ellipse_orientation_deg``: iXblue ``$PTSAQ``, Kongsberg
  ``$PSIMSSB`` expected accuracy, Sonardyne ``$PSONLLD`` ellipse) and
  ``FusionConfig.usbl_sigma_source`` is ``"fix"``; else the model, per horizontal axis
  ``hypot(a, b R)`` (``usbl_sigma_model: hypot``, independent errors: the array's floor and
  the angle error growing with range) or ``a + b R`` (``linear``), ``R`` the slant range
  from the ship's transducer (the GNSS antenna moved by the array's lever arm, rotated
  with the ship's heading) to the estimate. Never below ``usbl_sigma_min_m``: no telegram
  resolves a position better than its last digit ($PTSAG: 1e-5 minute, 1.85 cm north).
- **Vehicle GNSS** (``GnssFix.antenna == "vehicle"``): the GST's latitude and longitude
  sigmas when a GST of the same epoch came with it, else HDOP x ``gnss_uere_m`` (RTK
  fixed and float, GGA quality 4 and 5: their own UERE).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from drivers.messages import GnssErrorStats, GnssFix
from navd import geodesy as g
from navd.config import FusionConfig
from navd.fusion.ekf import ellipse_covariance

Vec3 = tuple[float, float, float]


class FixUncertainty(Protocol):
    """What a USBL reports of a fix's own uncertainty: ``UsblFix`` itself, or the quality
    message that follows it ($PTSAQ)."""

    @property
    def sigma_major_m(self) -> float | None: ...
    @property
    def sigma_minor_m(self) -> float | None: ...
    @property
    def ellipse_orientation_deg(self) -> float | None: ...
    @property
    def sigma_depth_m(self) -> float | None: ...


@dataclass(frozen=True, slots=True)
class FixNoise:
    """A fix's horizontal covariance (north, east; m²), its scalar sigma (the semi-major
    axis: what the fix log shows) and where it came from ("fix" or "model")."""

    cov: np.ndarray
    sigma_m: float
    source: str


def reported(u: FixUncertainty) -> bool:
    """Does ``u`` carry a usable horizontal uncertainty?"""
    a = u.sigma_major_m
    return a is not None and math.isfinite(a) and a > 0.0


def usbl_noise(f: FusionConfig, slant_m: float, own: FixUncertainty | None) -> FixNoise:
    """The covariance of a USBL fix at slant range ``slant_m`` (module docstring)."""
    floor = f.usbl_sigma_min_m
    if own is not None and f.usbl_sigma_source == "fix" and reported(own):
        major = max(float(own.sigma_major_m), floor)  # type: ignore[arg-type]
        minor = own.sigma_minor_m
        minor_m = major if minor is None or not math.isfinite(minor) else max(minor, floor)
        ori = own.ellipse_orientation_deg
        if ori is not None and not math.isfinite(ori):
            ori = None
        cov = ellipse_covariance(major, minor_m, ori if minor is not None else None)
        return FixNoise(cov, major, "fix")
    a, b = f.usbl_sigma_floor_m, f.usbl_sigma_slant_frac * slant_m
    sigma = math.hypot(a, b) if f.usbl_sigma_model == "hypot" else a + b
    sigma = max(sigma, floor)
    return FixNoise(np.eye(2) * sigma * sigma, sigma, "model")


def transducer_ecef(
    antenna_llh: Vec3, heading_rad: float | None, lever_m: Vec3
) -> Vec3:
    """The ship's USBL transducer: its GNSS antenna moved by the array's lever arm (ship
    fwd, stbd, down), rotated with the ship's heading (the vertical part alone without)."""
    lx, ly, lz = lever_m
    if heading_rad is None:
        lx = ly = 0.0
        c = s = 0.0
    else:
        c, s = math.cos(heading_rad), math.sin(heading_rad)
    north, east = c * lx - s * ly, s * lx + c * ly
    lat, lon, h = antenna_llh
    lat1, lon1, h1 = g.ned_to_geodetic(north, east, lz, lat, lon, h)
    return g.geodetic_to_ecef_f(lat1, lon1, h1)


#: GGA fix quality (NMEA 0183) -> the FusionConfig key of its UERE; any other quality
#: (1 GPS, 2 DGPS, ...) takes ``gnss_uere_m``
_UERE_BY_QUALITY = {4: "gnss_uere_rtk_fixed_m", 5: "gnss_uere_rtk_float_m"}


def gnss_noise(f: FusionConfig, m: GnssFix, gst: GnssErrorStats | None) -> FixNoise | None:
    """The covariance of a vehicle GNSS fix, or None when neither a GST nor an HDOP
    gives one."""
    floor = f.usbl_sigma_min_m
    if gst is not None and gst.sigma_lat_m is not None and gst.sigma_lon_m is not None:
        sn, se = max(gst.sigma_lat_m, floor), max(gst.sigma_lon_m, floor)
        if math.isfinite(sn) and math.isfinite(se):
            return FixNoise(np.diag([sn * sn, se * se]), max(sn, se), "gst")
    if m.hdop is not None and math.isfinite(m.hdop) and m.hdop > 0.0:
        uere = _UERE_BY_QUALITY.get(m.quality or 0)
        sigma = max(m.hdop * (getattr(f, uere) if uere else f.gnss_uere_m), floor)
        return FixNoise(np.eye(2) * sigma * sigma, sigma, "hdop")
    return None
