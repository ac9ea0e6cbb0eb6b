"""What the trackers produce: the navigation solution the outputs format, and the decision
on each absolute fix (what ``navd replay --fixes`` writes and the plot draws)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.messages import Vec3


@dataclass(frozen=True, slots=True)
class Solution:
    """A navigation solution, what the outputs format.

    ``mode``: "init", "dead_reckoning", "fused", "coasting", "no_fix".
    """

    t_valid: float
    lat_deg: float | None
    lon_deg: float | None
    depth_m: float | None
    height_ellipsoid_m: float | None
    sigma_north_m: float | None = None
    sigma_east_m: float | None = None
    sigma_down_m: float | None = None
    roll_deg: float | None = None
    pitch_deg: float | None = None
    heading_deg: float | None = None
    vel_ned_mps: Vec3 | None = None
    geoid_sep_m: float | None = None
    mode: str = "no_fix"
    #: 1-sigma of the horizontal velocity (m/s, the DRMS of north and east), where the
    #: tracker knows it (the fusion filter's covariance); MAVLink's ``speed_accuracy``
    sigma_speed_mps: float | None = None
    #: the tracker's position resets so far (the fusion filter's re-acquisitions): MAVLink's
    #: vision ``reset_counter`` follows it
    resets: int = 0


@dataclass(frozen=True, slots=True)
class ShipPose:
    """The support ship at a time, as the tracker knows it (:meth:`navd.tracker.Tracker.ship_pose`):
    its GNSS antenna's position (the reference point a relative USBL fix is taken from,
    navd/fusion/ship.py), ellipsoidal height, and true heading (None: no heading source).
    What the target outputs need to place the vehicle relative to the ship (TTM,
    $PSIMSSB ``C,N``)."""

    t: float
    lat_deg: float
    lon_deg: float
    height_m: float
    heading_deg: float | None = None


@dataclass(slots=True)
class FixRecord:
    """The decision on one absolute fix, USBL or the vehicle's own GNSS (``source``): what
    ``navd replay --fixes`` writes. ``reason``: "" (fused), "init", "reacquired" (accepted),
    "not_fused" (inside the gate but ``absolute_fixes: start_only``), or why it was refused:
    "gate", "too_old", "clock", "unconfirmed", "submerged", "no_sigma". ``resid_*``: the fix
    minus the estimate at its time of validity, before it was applied (m)."""

    t_valid: float
    t_rx: float
    beacon_id: int
    lat_deg: float
    lon_deg: float
    sigma_m: float
    slant_range_m: float
    nis: float | None = None
    accepted: bool | None = None
    reason: str = ""
    source: str = "usbl"
    resid_north_m: float = math.nan
    resid_east_m: float = math.nan
