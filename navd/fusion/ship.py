"""The support ship as the filter sees it: its GNSS positions and heading over the last
minute, interpolated to a fix's time of validity, and the relative USBL fixes ($PTSAX:
the beacon in the acoustic array's axes) turned into absolute ones with them.

Angles interpolate along the shorter arc: the heading between 359 and 1 degrees is 0, not
180, and a longitude across the antimeridian stays on the ship's side of it (results in
[-pi, pi) and [0, 2 pi) for the longitude and the heading).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque

from drivers.messages import UsblFix, UsblNorthEast, UsblRelative
from navd import geodesy as g

Vec3 = tuple[float, float, float]
_TWO_PI = 2.0 * math.pi
_R2D = 180.0 / math.pi


def wrap_pi(a: float) -> float:
    """``a`` in [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


def interp_angle(a: float, b: float, u: float) -> float:
    """The angle a fraction ``u`` of the way from ``a`` to ``b`` along the shorter arc."""
    return a + u * wrap_pi(b - a)


class TimeSeries:
    """A bounded, time-ordered series of samples ``(t, v0, v1, ...)``; ``angles`` names the
    components that are angles (radians), interpolated along the shorter arc."""

    def __init__(self, span_s: float, angles: tuple[int, ...] = ()) -> None:
        self.span_s = span_s
        self.angles = frozenset(angles)
        self._t: deque[float] = deque()
        self._v: deque[tuple[float, ...]] = deque()

    def __len__(self) -> int:
        return len(self._t)

    def push(self, t: float, *values: float) -> None:
        """Add a sample; one older than the newest is dropped (the series stays ordered)."""
        if self._t and t <= self._t[-1]:
            return
        self._t.append(t)
        self._v.append(values)
        while self._t and t - self._t[0] > self.span_s:
            self._t.popleft()
            self._v.popleft()

    def samples(self) -> tuple[deque[float], deque[tuple[float, ...]]]:
        """The times and values, oldest first (read-only views)."""
        return self._t, self._v

    def at(self, t: float, max_gap_s: float = 5.0) -> tuple[float, ...] | None:
        """The values at ``t`` (linear between samples; the nearest end within
        ``max_gap_s`` outside them), or None."""
        ts = self._t
        if not ts:
            return None
        i = bisect_right(ts, t)
        if i == 0:
            return self._v[0] if ts[0] - t <= max_gap_s else None
        if i == len(ts):
            return self._v[-1] if t - ts[-1] <= max_gap_s else None
        t0, t1 = ts[i - 1], ts[i]
        if t1 - t0 > 2.0 * max_gap_s:
            return None
        a, b = self._v[i - 1], self._v[i]
        u = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
        return tuple(
            interp_angle(a[k], b[k], u) if k in self.angles else a[k] + u * (b[k] - a[k])
            for k in range(len(a))
        )


class ShipHistory:
    """The ship's antenna positions (lat, lon rad, ellipsoidal height m) and heading (rad)."""

    def __init__(self, span_s: float) -> None:
        self.positions = TimeSeries(span_s, angles=(1,))
        self.headings = TimeSeries(span_s, angles=(0,))

    def add_position(self, t: float, lat_rad: float, lon_rad: float, h_m: float) -> None:
        self.positions.push(t, lat_rad, lon_rad, h_m)

    def add_heading(self, t: float, heading_rad: float) -> None:
        self.headings.push(t, heading_rad)

    def position(self, t: float, max_gap_s: float = 5.0) -> Vec3 | None:
        """(lat, lon in [-pi, pi), h) at ``t``."""
        p = self.positions.at(t, max_gap_s)
        return None if p is None else (p[0], wrap_pi(p[1]), p[2])

    def heading(self, t: float) -> float | None:
        """Heading (rad, [0, 2 pi)) at ``t``."""
        h = self.headings.at(t)
        return None if h is None else h[0] % _TWO_PI

    def ecef(self, t: float) -> Vec3 | None:
        p = self.position(t)
        return None if p is None else g.geodetic_to_ecef_f(*p)

    def to_absolute(self, m: UsblRelative | UsblNorthEast, array_lever_m: Vec3) -> UsblFix | None:
        """A fix relative to the ship + the ship's position (and heading) at ``t_valid`` ->
        an absolute fix. ``UsblRelative`` ($PTSAX, Kongsberg ``C,H``) is in ship axes,
        rotated by the heading; ``UsblNorthEast`` ($PTSAY, Kongsberg ``C,N``) is already
        north/east. From the acoustic array (GAPS) the array's lever arm from the antenna
        (ship fwd, stbd, down) is added, rotated by the heading; from the vessel's reference
        point (Kongsberg APOS, offsets applied) nothing: the antenna is taken as that point.
        The fix's own error ellipse comes along (a ship-axes orientation turned to north)."""
        ship = self.position(m.t_valid)
        if ship is None:
            return None
        from_array = m.relative_to == "acoustic_array"
        needs_heading = isinstance(m, UsblRelative) or from_array
        hdg = self.heading(m.t_valid)
        if needs_heading and hdg is None:
            return None
        c, s = (math.cos(hdg), math.sin(hdg)) if hdg is not None else (1.0, 0.0)
        lx, ly, _lz = array_lever_m if from_array else (0.0, 0.0, 0.0)
        north, east = c * lx - s * ly, s * lx + c * ly
        ori = m.ellipse_orientation_deg
        if isinstance(m, UsblRelative):
            north += c * m.x_fwd_m - s * m.y_stbd_m
            east += s * m.x_fwd_m + c * m.y_stbd_m
            if ori is not None and hdg is not None:
                ori = (ori + hdg * _R2D) % 360.0  # from the bow -> from north
            flags = m.validity_flags
        else:
            north += m.north_m
            east += m.east_m
            flags = m.validity_flags if m.validity_flags is not None else 0xF
        lat, lon, _h = g.ned_to_geodetic(north, east, 0.0, ship[0], ship[1], ship[2])
        return UsblFix(
            t_rx=m.t_rx,
            t_valid=m.t_valid,
            frame_number=m.frame_number or 0,
            beacon_id=m.beacon_id,
            lat_deg=lat * _R2D,
            lon_deg=wrap_pi(lon) * _R2D,
            hydrophone_flags=flags,
            depth_m=m.depth_m,
            depth_validity=m.depth_validity or 0,
            sensor_depth_m=m.sensor_depth_m,
            sigma_major_m=m.sigma_major_m,
            sigma_minor_m=m.sigma_minor_m,
            ellipse_orientation_deg=ori,
            sigma_depth_m=m.sigma_depth_m,
        )
