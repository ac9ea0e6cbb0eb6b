"""navd's solution as MAVLink for an autopilot (ArduSub): GPS_INPUT, or the external
navigation path (GLOBAL_VISION_POSITION_ESTIMATE, ODOMETRY), with a HEARTBEAT and the
origin (SET_GPS_GLOBAL_ORIGIN); every frame packed by pymavlink.

Timing: the autopilot wants a steady stream (ArduPilot's MAVLink GPS at >= 4 Hz), also
while navd has no solution, so this formatter is driven by the daemon's clock, not by
solutions: :meth:`MavlinkFormatter.tick` ``(now, latest solution)`` -> the frames to
send, called ``rate_hz`` times a second by the daemon. It is a pure function of the
sequence of (time, solution) it is given: the daemon owns the clock.

What each frame carries (docs/ardusub.md has the autopilot's side):

- **GPS_INPUT** (common.xml #232): ``time_usec`` the solution's ``t_valid`` (UNIX µs),
  GPS week and ms of week from it (UTC + :data:`GPS_LEAP_S`), ``fix_type`` per mode
  (default 3 while ``fused``, ``dead_reckoning`` or ``coasting``; 0 with no solution, or
  one older than ``max_age_s``: still sent, with every field but the time flagged
  ignored), lat/lon (degE7), ``alt`` = -depth (m above the sea surface), ``vn ve vd`` (m/s),
  ``horiz_accuracy`` = hypot(sigma north, sigma east) (the horizontal DRMS, m),
  ``vert_accuracy`` = sigma down, ``speed_accuracy`` = navd's velocity sigma (the fusion
  filter's; the configured figure where the tracker has none), ``hdop``/``vdop`` = those
  over ``hdop_scale_m``,
  ``satellites_visible`` the configured count while fixed, ``yaw`` the heading in cdeg with
  0 sent as 36000 (0 means "no yaw"), configurable ``gps_id``.
- **GLOBAL_VISION_POSITION_ESTIMATE** (#101) / **ODOMETRY** (#331): the position north,
  east, down of the origin (m), roll, pitch, yaw (rad), the pose covariance's diagonal
  from the sigmas, ``reset_counter`` bumped on each re-acquisition (the filter's, a
  position jump, or ``fused`` again after a loss); ODOMETRY in MAV_FRAME_LOCAL_FRD with
  the body-frame velocity in MAV_FRAME_BODY_FRD and a quaternion.
- **SET_GPS_GLOBAL_ORIGIN** (#48): once, at the first fused position (altitude 0: the
  sea surface), the origin of the vision path's local frame.
- **HEARTBEAT** (#0) once a second: MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID,
  MAV_STATE_ACTIVE, from navd's own ``system_id`` / ``component_id``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mav2

from navd import geodesy
from navd.config import MavlinkOutputConfig, OutputConfig
from navd.solution import ShipPose, Solution

#: GPS time - UTC (s): leap seconds since 1980-01-06, 18 since 2017-01-01 (IERS Bulletin C)
GPS_LEAP_S = 18
#: UNIX time of the GPS epoch, 1980-01-06T00:00:00Z
GPS_EPOCH_UNIX = 315_964_800
WEEK_S = 604_800
#: GPS_INPUT fix type per mode by default (GPS_FIX_TYPE: 3 = 3D fix); other modes: 0
DEFAULT_FIX_TYPE: Mapping[str, int] = {"fused": 3, "dead_reckoning": 3, "coasting": 3}
#: every GPS_INPUT field flagged ignored (a no-fix message: only the time and fix type)
IGNORE_ALL = (
    mav2.GPS_INPUT_IGNORE_FLAG_ALT | mav2.GPS_INPUT_IGNORE_FLAG_HDOP
    | mav2.GPS_INPUT_IGNORE_FLAG_VDOP | mav2.GPS_INPUT_IGNORE_FLAG_VEL_HORIZ
    | mav2.GPS_INPUT_IGNORE_FLAG_VEL_VERT | mav2.GPS_INPUT_IGNORE_FLAG_SPEED_ACCURACY
    | mav2.GPS_INPUT_IGNORE_FLAG_HORIZONTAL_ACCURACY
    | mav2.GPS_INPUT_IGNORE_FLAG_VERTICAL_ACCURACY
)  # fmt: skip
#: a position this far (m, and this many sigmas) from where the last one and its velocity
#: predict is a re-acquisition (the vision path's reset_counter)
JUMP_M, JUMP_SIGMAS = 1.0, 5.0
_NAN21 = [math.nan] * 21


def gps_week(t_unix: float) -> tuple[int, int]:
    """(GPS week, milliseconds of the week) of a UNIX (UTC) time."""
    ms = round((t_unix - GPS_EPOCH_UNIX + GPS_LEAP_S) * 1000.0)
    week, ms_of_week = divmod(ms, WEEK_S * 1000)
    return int(week), int(ms_of_week)


def _f(x: float | None) -> float | None:
    return x if x is not None and math.isfinite(x) else None


def _ok(sol: Solution | None) -> bool:
    if sol is None:
        return False
    lat, lon = _f(sol.lat_deg), _f(sol.lon_deg)
    return lat is not None and lon is not None and abs(lat) <= 90.0


class MavlinkFormatter:
    """Solutions -> MAVLink frames for an autopilot (module docstring). ``ticked``: the
    daemon calls :meth:`tick` at ``rate_hz``; :meth:`solution` is the position message of
    one solution alone."""

    wants_sensors: ClassVar[bool] = False
    status_opt_in: ClassVar[bool] = True
    #: driven by the daemon's clock (:meth:`tick`), not by each solution
    ticked: ClassVar[bool] = True

    def __init__(
        self,
        position: str = "gps_input",
        rate_hz: float = 5.0,
        gps_id: int = 0,
        system_id: int = 1,
        component_id: int = 194,
        satellites: int = 10,
        speed_accuracy_mps: float = 0.05,
        hdop_scale_m: float = 1.0,
        send_yaw: bool = True,
        max_age_s: float = 2.0,
        fix_type: Mapping[str, int] | None = None,
        mavlink1: bool = False,
    ) -> None:
        if position not in ("gps_input", "vision_position", "odometry"):
            raise ValueError(f"unknown position message {position!r}")
        if not rate_hz >= 4.0:
            raise ValueError(f"rate_hz must be >= 4 (ArduPilot's MAVLink GPS), got {rate_hz!r}")
        self.position = position
        self.rate_hz = float(rate_hz)
        self.gps_id = int(gps_id)
        self.satellites = int(satellites)
        self.speed_accuracy_mps = float(speed_accuracy_mps)
        self.hdop_scale_m = float(hdop_scale_m)
        self.send_yaw = bool(send_yaw)
        self.max_age_s = float(max_age_s)
        self.fix_types = {**DEFAULT_FIX_TYPE, **(fix_type or {})}
        self.mavlink1 = bool(mavlink1)
        self.mav = mav2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.origin: tuple[float, float] | None = None  # lat, lon (deg) once sent
        self.reset_counter = 0
        self._last_second: int | None = None
        self._prev: Solution | None = None  # the last solution sent (vision path)
        self._prev_fixed = False
        self.sent: dict[str, int] = {}

    @classmethod
    def from_config(cls, target: OutputConfig, source: str | None = None) -> MavlinkFormatter:
        if not isinstance(target, MavlinkOutputConfig):
            raise TypeError("a mavlink formatter needs a mavlink output target")
        return cls(
            position=target.position, rate_hz=target.rate_hz, gps_id=target.gps_id,
            system_id=target.system_id, component_id=target.component_id,
            satellites=target.satellites, speed_accuracy_mps=target.speed_accuracy_mps,
            hdop_scale_m=target.hdop_scale_m, send_yaw=target.send_yaw,
            max_age_s=target.max_age_s, fix_type=target.fix_type, mavlink1=target.mavlink1,
        )  # fmt: skip

    # ------------------------------------------------------------------ frames

    def _pack(self, msg: Any) -> bytes:
        data: bytes = msg.pack(self.mav, force_mavlink1=self.mavlink1)
        self.mav.seq = (self.mav.seq + 1) % 256
        name = msg.get_type()
        self.sent[name] = self.sent.get(name, 0) + 1
        return data

    def fix_type(self, sol: Solution | None, now: float | None = None) -> int:
        """The GPS_INPUT fix type: the mode's, 0 without a position or when stale."""
        if sol is None or not _ok(sol):
            return 0
        if now is not None and now - sol.t_valid > self.max_age_s:
            return 0
        return self.fix_types.get(sol.mode, 0)

    def gps_input(self, sol: Solution | None, now: float) -> Any:
        """The GPS_INPUT message (a pymavlink object) for ``sol`` at ``now``."""
        fix = self.fix_type(sol, now)
        if fix == 0 or sol is None:
            week, ms = gps_week(now)
            return self.mav.gps_input_encode(
                round(now * 1e6), self.gps_id, IGNORE_ALL, ms, week, 0, 0, 0, 0.0, 0.0, 0.0,
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0,
            )  # fmt: skip
        ignore = 0
        sn, se, sd = _f(sol.sigma_north_m), _f(sol.sigma_east_m), _f(sol.sigma_down_m)
        hacc = math.hypot(sn, se) if sn is not None and se is not None else None
        if hacc is None:
            ignore |= mav2.GPS_INPUT_IGNORE_FLAG_HORIZONTAL_ACCURACY
            ignore |= mav2.GPS_INPUT_IGNORE_FLAG_HDOP
        if sd is None:
            ignore |= mav2.GPS_INPUT_IGNORE_FLAG_VERTICAL_ACCURACY
            ignore |= mav2.GPS_INPUT_IGNORE_FLAG_VDOP
        alt = self._alt(sol)
        if alt is None:
            ignore |= mav2.GPS_INPUT_IGNORE_FLAG_ALT
        vel = sol.vel_ned_mps
        vn = ve = vd = 0.0
        if vel is None or not all(math.isfinite(v) for v in vel):
            ignore |= (mav2.GPS_INPUT_IGNORE_FLAG_VEL_HORIZ | mav2.GPS_INPUT_IGNORE_FLAG_VEL_VERT
                       | mav2.GPS_INPUT_IGNORE_FLAG_SPEED_ACCURACY)  # fmt: skip
        else:
            vn, ve, vd = vel
        yaw = 0
        hdg = _f(sol.heading_deg)
        if self.send_yaw and hdg is not None:
            yaw = round((hdg % 360.0) * 100.0) % 36000 or 36000  # 0 means "no yaw"
        week, ms = gps_week(sol.t_valid)
        return self.mav.gps_input_encode(
            round(sol.t_valid * 1e6), self.gps_id, ignore, ms, week, fix,
            round(sol.lat_deg * 1e7), round(_wrap180(sol.lon_deg) * 1e7),  # type: ignore[operator]
            alt or 0.0, (hacc or 0.0) / self.hdop_scale_m, (sd or 0.0) / self.hdop_scale_m,
            vn, ve, vd, self._speed_accuracy(sol), hacc or 0.0, sd or 0.0, self.satellites, yaw,
        )  # fmt: skip

    def _speed_accuracy(self, sol: Solution) -> float:
        """navd's velocity sigma (m/s), or the configured figure where the solution has
        none (the dead-reckoning tracker)."""
        sigma = _f(sol.sigma_speed_mps)
        return sigma if sigma is not None else self.speed_accuracy_mps

    @staticmethod
    def _alt(sol: Solution) -> float | None:
        d = _f(sol.depth_m)
        if d is not None:
            return -d
        h, n = _f(sol.height_ellipsoid_m), _f(sol.geoid_sep_m)
        return None if h is None else h - (n or 0.0)

    def _local(self, sol: Solution) -> tuple[float, float, float]:
        """North, east, down (m) from the origin at the sea surface (the local tangent
        plane); down is the depth."""
        assert self.origin is not None and sol.lat_deg is not None and sol.lon_deg is not None
        lat0, lon0 = (math.radians(x) for x in self.origin)
        n, e, _ = geodesy.geodetic_to_ned(math.radians(sol.lat_deg), math.radians(sol.lon_deg),
                                          0.0, lat0, lon0, 0.0)  # fmt: skip
        return n, e, -(self._alt(sol) or 0.0)

    def _reacquired(self, sol: Solution, fixed: bool) -> bool:
        prev = self._prev
        if prev is None or not fixed:
            return False
        if not self._prev_fixed or sol.resets != prev.resets:  # the filter re-acquired
            return True
        dt = sol.t_valid - prev.t_valid
        v = prev.vel_ned_mps if prev.vel_ned_mps is not None else (0.0, 0.0, 0.0)
        pn, pe, _ = self._local(prev)
        n, e, _ = self._local(sol)
        jump = math.hypot(n - (pn + v[0] * dt), e - (pe + v[1] * dt))
        sigma = math.hypot(_f(sol.sigma_north_m) or 0.0, _f(sol.sigma_east_m) or 0.0)
        return jump > max(JUMP_M, JUMP_SIGMAS * sigma)

    def vision(self, sol: Solution | None, now: float) -> Any | None:
        """GLOBAL_VISION_POSITION_ESTIMATE or ODOMETRY for ``sol`` (None without a fix or
        before the origin)."""
        fixed = self.fix_type(sol, now) > 0
        if sol is None or not fixed or self.origin is None:
            self._prev_fixed = False
            return None
        if self._reacquired(sol, fixed):
            self.reset_counter = (self.reset_counter + 1) % 256
        self._prev, self._prev_fixed = sol, True
        n, e, d = self._local(sol)
        roll = math.radians(_f(sol.roll_deg) or 0.0)
        pitch = math.radians(_f(sol.pitch_deg) or 0.0)
        yaw = math.radians(_wrap180(_f(sol.heading_deg) or 0.0))
        sn, se, sd = (_f(x) or 0.0 for x in (sol.sigma_north_m, sol.sigma_east_m,
                                             sol.sigma_down_m))  # fmt: skip
        cov = [math.nan] * 21  # the upper triangle of the 6x6 pose covariance, row-major
        cov[0], cov[6], cov[11] = sn * sn, se * se, sd * sd
        t_us = round(sol.t_valid * 1e6)
        if self.position == "vision_position":
            return self.mav.global_vision_position_estimate_encode(
                t_us, n, e, d, roll, pitch, yaw, cov, self.reset_counter)
        q = list(geodesy.euler_to_quat(roll, pitch, yaw))
        v = sol.vel_ned_mps
        v_body: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        if v is not None and all(math.isfinite(x) for x in v):
            v_body = geodesy.mat_t_vec(geodesy.euler_to_dcm_t(roll, pitch, yaw), v)
        return self.mav.odometry_encode(
            t_us, mav2.MAV_FRAME_LOCAL_FRD, mav2.MAV_FRAME_BODY_FRD, n, e, d, q, *v_body,
            math.nan, math.nan, math.nan, cov, _NAN21, self.reset_counter,
            mav2.MAV_ESTIMATOR_TYPE_GPS_INS, 100,
        )  # fmt: skip

    # ------------------------------------------------------------------ the output

    def tick(self, now: float, sol: Solution | None) -> list[bytes]:
        """The frames to send at ``now`` with the latest solution ``sol`` (None: none yet):
        a HEARTBEAT when a new second began, the origin once, the position message."""
        out: list[bytes] = []
        second = math.floor(now)
        if second != self._last_second:
            self._last_second = second
            out.append(self._pack(self.mav.heartbeat_encode(
                mav2.MAV_TYPE_ONBOARD_CONTROLLER, mav2.MAV_AUTOPILOT_INVALID, 0, 0,
                mav2.MAV_STATE_ACTIVE)))  # fmt: skip
        if self.origin is None and sol is not None and self.fix_type(sol, now) > 0:
            self.origin = (float(sol.lat_deg or 0.0), _wrap180(sol.lon_deg))
            out.append(self._pack(self.mav.set_gps_global_origin_encode(
                0, round(self.origin[0] * 1e7), round(self.origin[1] * 1e7), 0,
                round(sol.t_valid * 1e6))))  # fmt: skip
        if self.position == "gps_input":
            out.append(self._pack(self.gps_input(sol, now)))
        else:
            msg = self.vision(sol, now)
            if msg is not None:
                out.append(self._pack(msg))
        return out

    def solution(self, sol: Solution, sensors: Mapping[str, Any] | None = None,
                 ship: ShipPose | None = None) -> bytes:
        """The position message of ``sol`` at its own time (GPS_INPUT: also with no fix)."""
        if self.position == "gps_input":
            return self._pack(self.gps_input(sol, sol.t_valid))
        msg = self.vision(sol, sol.t_valid)
        return b"" if msg is None else self._pack(msg)

    def status(self, t_unix: float, mode: str | None = None,
               sensors: Mapping[str, Any] | None = None,
               counters: Mapping[str, Any] | None = None, **sections: Any) -> list[bytes]:
        """Nothing: the heartbeat goes with :meth:`tick`."""
        return []


def _wrap180(x: float | None) -> float:
    assert x is not None
    return (x + 180.0) % 360.0 - 180.0
