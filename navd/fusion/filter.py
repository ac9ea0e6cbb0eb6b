"""The fusion tracker: the paper's ECEF dead reckoning inside an error-state Kalman filter
that applies every measurement at its time of validity.

What it does beyond the paper (its "future work"):

- **State**: position (ECEF nominal, NED error), DVL scale factor, heading (alignment)
  bias and its linear drift, the held velocity and the water current — see
  :mod:`navd.fusion.ekf`.
- **Time of validity**: DVL samples form the propagation grid; depth, the current, USBL
  and GNSS fixes are inserted at their ``t_valid`` into a bounded history
  (:mod:`navd.fusion.history`); a fix that arrives seconds late rolls the filter back and
  re-propagates the buffered inputs. Output continues at the DVL rate while a fix is in
  flight. Counters are taken once per message, when its step leaves the history.
- **Absolute fixes** (:mod:`navd.fusion.fixes`): USBL fixes (``$PTSAG`` of the vehicle's
  beacon, or ``$PTSAX`` + the ship's DGPS position and heading + the array's lever arm:
  :mod:`navd.fusion.ship`), weighed with their own error ellipse when the USBL reports one
  (a quality message that follows its fix re-applies it), else ``hypot(a, b R)``; the
  vehicle's own GNSS (an ``antenna: vehicle`` NMEA port) near the surface. Other beacons
  are tracked as USBL-only targets (:attr:`FusionTracker.targets`).
- **Depth** updates the ellipsoidal height (geoid separation - depth, errata 7).
- **Outliers**: a chi-square gate on each fix's normalised innovation squared (NIS), and
  inside it a heavy-tailed likelihood (good fix or outlier, ``usbl_likelihood``). A run of
  rejected fixes that agree with each other (the estimate is wrong, not the fixes, e.g.
  after a long dropout) re-acquires: the position is reset to the latest fix.
- **Bottom-lock loss**: an invalid bottom-track sample coasts on the DVL's water track
  (its water-mass layer, when the DVL gives one) plus the current, a state measured as
  bottom minus water track on every ping with both; without water track, on the last
  corrected velocity with a covariance that grows as a random walk in acceleration. No
  position step at loss or re-acquisition (the trapezoid starts from the held velocity).
- **Attitude**: the IMU/AHRS/INS port (an INS's own heading sigma when it reports one,
  never while it aligns); without one, or stale, the DVL's own heading, pitch and roll
  with a compass's sigma (``counters()["attitude"]`` says which).
- **Uncertainty out**: sigma north/east/down in every :class:`~navd.solution.Solution`;
  each sensor's mean NIS against its expected value in :meth:`FusionTracker.counters`.
- **Smoother**: with ``FusionConfig.record_for_smoother`` the final steps are kept and
  :meth:`FusionTracker.smoothed` runs a Rauch-Tung-Striebel pass (replays only).

Same interface as the dead-reckoning tracker: ``on_message(msg) -> list[Solution]``.
Deterministic: no clock inside; the same messages give the same output.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections import deque
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from drivers.messages import (
    Depth,
    DvlEnsemble,
    DvlVelocity,
    GnssErrorStats,
    GnssFix,
    Heading,
    ImuSample,
    MagneticHeading,
    UsblFix,
    UsblNoFix,
    UsblNorthEast,
    UsblQuality,
    UsblRelative,
    UsblShipHeading,
)
from drivers.seawater import depth_from_pressure
from navd import geodesy as g
from navd import magnetic
from navd.config import FusionConfig
from navd.fusion import ekf, noise
from navd.fusion.ekf import replace
from navd.fusion.fixes import FixNoise, FixUncertainty, gnss_noise, reported, transducer_ecef
from navd.fusion.fixes import usbl_noise as _usbl_noise
from navd.fusion.history import History, Measurement, Step
from navd.fusion.ship import ShipHistory, TimeSeries
from navd.fusion.smoother import SmootherSteps
from navd.solution import FixRecord, Solution
from navd.tracker import TrackerConfig, _Attitude, _TrackerBase

Vec3 = tuple[float, float, float]
_D2R = math.pi / 180.0
_R2D = 180.0 / math.pi
_ZERO: Vec3 = (0.0, 0.0, 0.0)

def _rz(a: float) -> g.Mat3:
    """The rotation by ``a`` (rad) about down, NED: a heading plus ``a``."""
    c, s = math.cos(a), math.sin(a)
    return ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0))


def _rotated(v: Vec3 | None, a: float) -> Vec3 | None:
    """A NED vector turned by ``a`` (rad) about down."""
    if v is None:
        return None
    c, s = math.cos(a), math.sin(a)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


def _with_declination(d: _Dvl, a: float) -> _Dvl:
    """A step mechanised on a magnetic heading before the declination ``a`` (rad) was
    known: its velocities and heading turned by it (a heading plus ``a`` turns the NED
    velocity it gives by ``a`` about down, exactly)."""
    m = d.motion
    motion = ekf.Motion(_rotated(m.u_ned, a), _rotated(m.u_water, a), m.vz_mps,
                        m.heading_sigma_rad, m.vel_sigma_mps)
    hd = None if d.heading_deg is None else (d.heading_deg + a * _R2D) % 360.0
    return _Dvl(motion, d.roll_deg, d.pitch_deg, hd, d.attitude, False)


def process_noise(f: FusionConfig) -> ekf.ProcessNoise:
    """The filter's process noise from its tuning."""
    return ekf.ProcessNoise(
        vel_mps=f.dvl_sigma_mps,
        heading_rad=f.heading_sigma_deg * _D2R,
        scale_per_sqrt_s=f.scale_rw_per_sqrt_s,
        bias_rad_per_sqrt_s=f.heading_bias_rw_deg_per_sqrt_s * _D2R,
        drift_rad_per_s_per_sqrt_s=f.heading_drift_rw_deg_per_h_per_sqrt_s * _D2R / 3600.0,
        coast_accel_mps2=f.coast_accel_mps2,
        coast_vz_mps=f.coast_vz_mps,
        water_vel_mps=f.water_sigma_mps,
        current_rw_mps_per_sqrt_s=f.current_rw_mps_per_sqrt_s,
        vertical_mps=f.dvl_vertical_sigma_mps,
        vertical_scale=f.dvl_vertical_scale,
        bleed_s=f.current_bleed_s,
    )


def likelihood(f: FusionConfig) -> ekf.Likelihood:
    """The fixes' likelihood from the tuning."""
    kind = f.usbl_likelihood
    if kind == "huber" and f.usbl_huber_k <= 0.0:
        kind = "gaussian"
    return ekf.Likelihood(kind, f.usbl_huber_k, f.usbl_outlier_prob, f.usbl_outlier_sigma_m)


@dataclass(frozen=True, slots=True)
class _Dvl:
    """A step: the propagation input and the attitude it was mechanised with."""

    motion: ekf.Motion
    roll_deg: float | None
    pitch_deg: float | None
    heading_deg: float | None
    attitude: str = ""  # "imu", "dvl" or "" (none)
    #: mechanised on a magnetic heading before the declination was known (no position
    #: yet): rotated by it when the filter starts (:meth:`FusionTracker._initialise`)
    decl_pending: bool = False

    @property
    def valid(self) -> bool:
        return self.motion.u_ned is not None


@dataclass(slots=True)
class _Fix:
    """An absolute fix waiting in (or applied from) the history."""

    kind: str  # "usbl" or "gnss"
    lat_rad: float
    lon_rad: float
    record: FixRecord
    t_msg: float  # the message's own t_valid (what a quality message refers to)
    ship: Vec3 | None = None  # USBL: the ship's transducer (ECEF) at t_valid, slant range
    own: FixUncertainty | None = None  # USBL: the fix's own uncertainty, when reported
    noise: FixNoise | None = None  # GNSS: fixed at decoding
    #: GNSS with no depth gauge: the reference point's ellipsoidal height when the antenna
    #: is at the surface (the fix's depth observation, ``wave_sigma_m``)
    surface_h: float | None = None


@dataclass(frozen=True, slots=True)
class _Candidate:
    """A fix before the start, waiting for a later one to confirm it."""

    t: float
    fix: _Fix
    depth: float | None
    sigma_depth: float | None


@dataclass(slots=True)
class _Scalar:
    """A depth (height) or current measurement and the decision on it."""

    value: Any  # height (m) or the bottom - water difference (mechanised NED, m/s)
    accepted: bool = True
    reason: str = ""
    nis: float | None = None
    sigma: float | None = None  # this measurement's own sigma (None: the configured one)


@dataclass(slots=True)
class FusionStats:
    """Counters; each message counted once (when its step becomes final)."""

    fixes: int = 0
    fixes_accepted: int = 0
    fixes_rejected: int = 0
    reacquisitions: int = 0
    fixes_too_old: int = 0
    fixes_clock: int = 0
    fixes_unconfirmed: int = 0
    fixes_no_ship: int = 0  # relative fixes without the ship's position (or heading) yet
    usbl_no_fix: int = 0  # pings the USBL reported without a position
    fix_sigma_reported: int = 0
    qualities_attached: int = 0
    qualities_unmatched: int = 0
    depth_rejected: int = 0
    depth_reacquisitions: int = 0
    current_updates: int = 0
    current_rejected: int = 0
    gnss_fixes: int = 0
    gnss_accepted: int = 0
    gnss_rejected: int = 0
    gnss_submerged: int = 0
    dvl_invalid: int = 0
    dvl_absent_steps: int = 0
    dvl_attitude_steps: int = 0
    water_track_steps: int = 0
    surface_steps: int = 0  # a surface vehicle's steps (its depth observed at the surface)
    implausible: dict[str, int] = field(default_factory=dict)
    targets: dict[int, int] = field(default_factory=dict)
    #: per absolute source ("usbl", "gnss"): every fix received, and how each ended
    #: (:func:`new_source_count`); the flat counters above are kept for USBL and GNSS
    sources: dict[str, dict[str, Any]] = field(default_factory=dict)


def new_source_count() -> dict[str, Any]:
    """One absolute source's fixes: ``received``; ``accepted`` (``reacquired`` among them);
    ``not_fused`` (inside the gate, ``absolute_fixes: start_only``); ``rejected`` by
    reason (gate, too_old, clock, unconfirmed, submerged, no_ship, no_sigma, ...)."""
    return {"received": 0, "accepted": 0, "reacquired": 0, "not_fused": 0, "rejected": {}}


#: the flat counters of the fix outcomes, per source (kept beside ``sources``)
_FLAT_ACCEPTED = {"usbl": "fixes_accepted", "gnss": "gnss_accepted"}
_FLAT_REJECTED = {
    ("usbl", "gate"): "fixes_rejected",
    ("usbl", "too_old"): "fixes_too_old",
    ("usbl", "clock"): "fixes_clock",
    ("usbl", "unconfirmed"): "fixes_unconfirmed",
    ("usbl", "no_ship"): "fixes_no_ship",
    ("gnss", "gate"): "gnss_rejected",
    ("gnss", "submerged"): "gnss_submerged",
}


#: the DVL scale, the heading bias and its drift: what the fixes calibrate (consider
#: states of a fix until the fixes span ``calibration_baseline_m``)
_CALIBRATION = (ekf.IDX_S, ekf.IDX_B, ekf.IDX_D)

#: NIS degrees of freedom per measurement kind
_DOF = {"usbl": 2, "gnss": 2, "depth": 1, "current": 2}


class FusionTracker(_TrackerBase):
    """Error-state Kalman filter tracker (module docstring)."""

    def __init__(
        self, config: TrackerConfig | None = None, fusion: FusionConfig | None = None
    ) -> None:
        super().__init__(config)
        self.fusion = f = fusion if fusion is not None else FusionConfig()
        self._q = process_noise(f)
        self._lk = likelihood(f)
        self.fstats = FusionStats()
        self._hist: History[ekf.FilterState] | None = None
        self._pending_dvl: deque[tuple[float, _Dvl]] = deque()
        self.ship = ShipHistory(max(f.history_s, 60.0))
        self._final: SmootherSteps[Solution] = SmootherSteps()  # in a temporary file
        self.fix_log: deque[FixRecord] | list[FixRecord] = (
            [] if f.record_for_smoother else deque(maxlen=f.max_fix_records)
        )
        #: reference-point depths over the history (initialisation at a fix's t_valid, the
        #: depth rate while coasting)
        self._depths = TimeSeries(f.history_s + 10.0)
        self._t_dvl = -math.inf  # t_valid of the newest DVL sample (absent-DVL coasting)
        self._water: tuple[float, Vec3] | None = None  # newest valid water track (t, NED)
        self._dvl_euler: tuple[float, float, float, float] | None = None  # t, r, p, h (deg)
        self._gst: GnssErrorStats | None = None  # the vehicle GNSS's newest GST
        self._t_gnss = -math.inf  # t_valid of the last vehicle GNSS fix fused
        self._candidates: list[_Candidate] = []  # fixes before the start, unconfirmed
        self._nis: dict[str, list[float]] = {k: [0, 0.0] for k in _DOF}
        self._attitude_source = ""
        #: the declination added to magnetic headings (None until a position says where)
        self._declination: magnetic.Declination | None = None
        if f.magnetic_declination_deg is not None:
            self._declination = magnetic.Declination(f.magnetic_declination_deg, "config")
        self._decl_pending = False  # the last mechanisation needed it before it was known
        self._magnetic_used = False  # a magnetic heading was corrected by it
        self._dvl_magnetic = f.dvl_heading_reference != "true_north"  # the DVL's newest heading
        self._dvl_eb: float | None = None  # a PD0's own heading bias (EB), when not 0
        self._bias_sigma0_deg = f.heading_bias_sigma0_deg  # the start's (compass or not)
        self._gauge_sigma_m: float | None = None  # a depth gauge's own, from its full scale
        #: the gauge against the other depths the dive carries (the USBL's of its fixes, the
        #: DVL's own pressure): n, sum and sum of squares of gauge - other, sum of ratios
        self._depth_checks: dict[str, list[float]] = {}
        self.targets: dict[int, FixRecord] = {}
        """Last fix of every other beacon (USBL-only targets, e.g. a TMS)."""

    # ------------------------------------------------------------------ dispatch

    def on_message(self, msg: object) -> list[Solution]:
        if type(msg) is ImuSample:  # the 100 Hz stream: its own short path, same checks
            reason = self._implausible_imu(msg)
            if reason is None:
                self._on_imu(msg)
                return self._dvl_absent(msg.t_valid)
        else:
            reason = self._implausible(msg)
        if reason is not None:
            self.fstats.implausible[reason] = self.fstats.implausible.get(reason, 0) + 1
            return []
        if isinstance(msg, ImuSample):
            self._on_imu(msg)
            return self._dvl_absent(msg.t_valid)
        if isinstance(msg, DvlVelocity):
            return self._fusion_dvl(msg)
        if isinstance(msg, DvlEnsemble):
            self._on_ensemble(msg)
            return []
        if isinstance(msg, Depth):
            self._fusion_depth(msg)
            return []
        if isinstance(msg, GnssFix):
            return self._on_gnss(msg)
        if isinstance(msg, GnssErrorStats):
            if msg.antenna == "vehicle":
                self._gst = msg
            return []
        if isinstance(msg, UsblFix):
            return self._fusion_usbl(msg)
        if isinstance(msg, (UsblRelative, UsblNorthEast)):
            fix = self.ship.to_absolute(msg, self.fusion.usbl_transducer_lever_m)
            if fix is None:
                if msg.beacon_id == self.config.usbl_beacon_id:
                    self._received("usbl")
                    self._count_refusal("usbl", "no_ship")
                return []
            return self._fusion_usbl(fix)
        if isinstance(msg, UsblQuality):
            self.on_quality(msg)
            return []
        if isinstance(msg, UsblNoFix):
            if msg.beacon_id == self.config.usbl_beacon_id:
                self.fstats.usbl_no_fix += 1
            return []
        if isinstance(msg, MagneticHeading):  # the ship's compass (HDG)
            msg = self._true_heading(msg)
        if (
            isinstance(msg, (Heading, UsblShipHeading))
            and msg.heading_deg is not None
            and math.isfinite(msg.heading_deg)
        ):
            self.ship.add_heading(msg.t_valid, msg.heading_deg * _D2R)
        return []

    def _true_heading(self, m: MagneticHeading) -> Heading | None:
        """An HDG as a true heading: its own variation when it sends one, else the World
        Magnetic Model's declination (once a position says where)."""
        if m.heading_deg is not None:
            return Heading(m.t_rx, m.t_valid, m.heading_deg, m.talker, m.sentence)
        h = m.heading_magnetic_deg
        if h is None or self._declination is None or not math.isfinite(h):
            return None
        self._magnetic_used = True
        true = (h + (m.deviation_deg or 0.0) + self._declination.deg) % 360.0
        return Heading(m.t_rx, m.t_valid, true, m.talker, m.sentence)

    def _implausible_imu(self, m: ImuSample) -> str | None:
        """:meth:`_implausible` for an ImuSample."""
        if m.aligning:
            return "ImuSample.aligning"  # an INS still aligning: its attitude is not yet true
        t_valid = m.t_valid
        if not math.isfinite(t_valid):
            return None
        if abs(t_valid - m.t_rx) > self.fusion.max_time_skew_s:
            return "ImuSample.time"
        v = m.roll_deg
        if v is not None and not -180.0 <= v <= 180.0:
            return "ImuSample.roll_deg"
        v = m.pitch_deg
        if v is not None and not -90.0 <= v <= 90.0:
            return "ImuSample.pitch_deg"
        v = m.heading_deg
        if v is not None and not -360.0 <= v <= 360.0:
            return "ImuSample.heading_deg"
        return None

    def _implausible(self, msg: object) -> str | None:
        """Why a well-formed message is physically absurd (None if it is not): such a
        message is counted under that reason and never reaches the filter."""
        if isinstance(msg, ImuSample):
            return self._implausible_imu(msg)
        f = self.fusion
        t_valid = getattr(msg, "t_valid", None)
        t_rx = getattr(msg, "t_rx", None)
        if t_valid is None or t_rx is None or not math.isfinite(t_valid):
            return None
        if abs(t_valid - t_rx) > f.max_time_skew_s:
            return f"{type(msg).__name__}.time"  # e.g. a sensor clock in 1980
        if isinstance(msg, DvlVelocity):
            v = msg.vel_mps
            if v is not None and not math.hypot(*v) <= f.dvl_max_speed_mps:
                return "DvlVelocity.speed"
        elif isinstance(msg, Depth):
            d = msg.depth_m
            if d is not None and not (f.depth_min_m <= d <= f.depth_max_m):
                return "Depth.depth_m"
        elif isinstance(msg, UsblFix) and msg.beacon_id == self.config.usbl_beacon_id:
            ship = self.ship.position(msg.t_valid, max_gap_s=30.0)
            if ship is not None and math.isfinite(msg.lat_deg) and math.isfinite(msg.lon_deg):
                dn, de, _ = g.geodetic_to_ned(
                    msg.lat_deg * _D2R, msg.lon_deg * _D2R, ship[2], ship[0], ship[1], ship[2]
                )
                if math.hypot(dn, de) > f.usbl_max_range_m:
                    return "UsblFix.range"  # further from the ship than sound can carry it
        return None

    def counters(self) -> dict[str, Any]:
        """Everything counted, for the daemon's status and stats lines and the replay
        summary: ``nis`` holds each sensor's mean NIS over its accepted measurements with
        the value a well-tuned filter gives (its degrees of freedom) and the 95 % interval
        of that mean."""
        return {
            "filter": asdict(self.fstats),
            "tracker": asdict(self.stats),
            "rollbacks": self.rollbacks,
            "history_steps": len(self._hist.steps) if self._hist is not None else 0,
            "nis": self.nis_summary(),
            "sanity": self.sanity(),
            #: what the last step moved on: "bottom" (bottom track), "water" (water track
            #: and the current), "coast" (the velocity held): the DVL's lock, besides the mode
            "motion": self._hist.state.mode or None if self._hist is not None else None,
            #: each sensor's sigma as a multiple of the configured one, estimated online
            #: (navd.fusion.noise); 1 where it never measured
            "noise": {k: round(math.sqrt(noise.scale(
                self._hist.state.noise if self._hist is not None else noise.UNIT, k)), 3)
                for k in noise.KINDS},
            "attitude": {
                "source": self._attitude_source or None,
                "dvl_steps": self.fstats.dvl_attitude_steps,
                **self._magnetic_counters(),
            },
        }

    def _magnetic_counters(self) -> dict[str, Any]:
        """What was done about magnetic north: the declination added (and its model) once
        a magnetic heading used it; a DVL that corrected its heading itself (EB)."""
        out: dict[str, Any] = {}
        d = self._declination
        if self._magnetic_used and d is not None:
            out["declination_deg"] = d.deg
            out["declination_model"] = d.model
            if d.caution:
                out["declination_caution"] = True
        if self._dvl_eb:
            out["dvl_heading_bias_deg"] = self._dvl_eb
        return out

    def nis_summary(self) -> dict[str, dict[str, Any]]:
        """Per sensor: ``n``, ``mean``, ``expected`` and ``ci95`` of the mean NIS."""
        out: dict[str, dict[str, Any]] = {}
        for kind, (n, total) in self._nis.items():
            if not n:
                continue
            dof = _DOF[kind]
            out[kind] = {
                "n": int(n),
                "mean": total / n,
                "expected": float(dof),
                "ci95": chi2_mean_interval(dof, n),
            }
        return out

    @property
    def rollbacks(self) -> int:
        """How many times a late measurement rolled the filter back."""
        return self._hist.rollbacks if self._hist is not None else 0

    @property
    def state(self) -> ekf.FilterState | None:
        return self._hist.state if self._hist is not None else None

    # ------------------------------------------------------------------ ship, GNSS

    def _on_gnss(self, m: GnssFix) -> list[Solution]:
        if m.geoid_sep_m is not None and math.isfinite(m.geoid_sep_m):
            self._geoid_sep = m.geoid_sep_m
        if m.lat_deg is None or m.lon_deg is None or not m.quality:
            return []
        if m.antenna == "vehicle":
            return self._fusion_gnss(m) if self.fusion.vehicle_gnss else []
        h = self.geoid_sep_m + (m.alt_msl_m if m.alt_msl_m is not None else 0.0)
        self.ship.add_position(m.t_valid, m.lat_deg * _D2R, m.lon_deg * _D2R, h)
        self._locate(m.lat_deg, m.lon_deg, m.t_valid)
        return []

    def _fusion_gnss(self, m: GnssFix) -> list[Solution]:
        """The vehicle's own GNSS: an absolute fix, and proof that its antenna is at the
        surface. Refused as submerged only when a depth gauge says so: a depth integrated
        from the DVL's vertical velocity drifts, and a valid fix is itself the evidence;
        with no gauge the fix also observes the depth (antenna at the surface, its lever
        arm, ``wave_sigma_m``)."""
        f = self.fusion
        assert m.lat_deg is not None and m.lon_deg is not None
        if not (math.isfinite(m.lat_deg) and math.isfinite(m.lon_deg)) or abs(m.lat_deg) > 90:
            return []
        if abs(m.t_valid - self._t_gnss) < 0.05:
            return []  # the same epoch's other sentence (GGA + RMC): one fix
        self._t_gnss = m.t_valid
        self._locate(m.lat_deg, m.lon_deg, m.t_valid)
        t_fix = m.t_valid if f.time_of_validity else m.t_rx
        self.fstats.gnss_fixes += 1
        self._received("gnss")
        record = FixRecord(t_fix, m.t_rx, -1, m.lat_deg, m.lon_deg, math.nan, math.nan,
                           source="gnss")
        gauge = self._depth_at(t_fix)
        if gauge is not None and gauge > f.gnss_max_depth_m:
            return self._refuse(record, "submerged")
        if self._clock_off(m.t_rx, t_fix):
            return self._refuse(record, "clock")
        gst = self._gst
        if gst is not None and abs(gst.t_valid - m.t_valid) > 0.5:
            gst = None
        gnss_sigma = gnss_noise(f, m, gst)
        if gnss_sigma is None:
            return self._refuse(record, "no_sigma")
        record.sigma_m = gnss_sigma.sigma_m
        arm = self.config.vehicle_gnss.lever_arm_m
        lat, lon = self._remove_lever(t_fix, m.lat_deg * _D2R, m.lon_deg * _D2R, arm)
        fix = _Fix("gnss", lat, lon, record, m.t_valid, noise=gnss_sigma)
        if gauge is None:
            fix.surface_h = self.geoid_sep_m - self._surface_depth(t_fix, arm)
        if self._hist is None:
            depth = self.geoid_sep_m - fix.surface_h if fix.surface_h is not None else gauge
            return self._initialise(t_fix, fix, depth, f.wave_sigma_m)
        return self._add_fix(t_fix, fix)

    def _check_depth(self, other: str, t: float, depth_m: float) -> None:
        """A depth the dive carries besides the gauge's (the USBL's of a fix, the DVL's own
        pressure): against the gauge at the same time, for :meth:`sanity` (a gauge in the
        wrong unit, or its zero, shows against it)."""
        gauge = self._depth_at(t)
        if gauge is None or depth_m <= 0.5:
            return
        acc = self._depth_checks.setdefault(other, [0.0, 0.0, 0.0, 0.0, 0.0])
        d = gauge - depth_m
        acc[0] += 1
        acc[1] += d
        acc[2] += d * d
        acc[3] += gauge / depth_m
        acc[4] += depth_m

    def sanity(self) -> dict[str, Any]:
        """What the dive says against its configuration (:func:`navd.diagnosis.sanity_lines`
        turns it into lines): the heading bias and the DVL scale the fixes taught, with
        their sigmas and how far the fixes spanned; the gauge against the other depths."""
        out: dict[str, Any] = {}
        h = self._hist
        if h is not None:
            st = h.state
            P = st.P
            out["heading_bias_deg"] = st.heading_bias_rad * _R2D
            out["heading_bias_sigma_deg"] = math.sqrt(max(float(P[ekf.IDX_B, ekf.IDX_B]),
                                                          0.0)) * _R2D
            out["scale"] = st.scale
            out["scale_sigma"] = math.sqrt(max(float(P[ekf.IDX_S, ekf.IDX_S]), 0.0))
            out["fixes"] = st.fixes_since_start
            out["attitude"] = self._attitude_source or None
            d = self._declination
            out["declination_deg"] = d.deg if d is not None and self._magnetic_used else None
        for other, (n, sd, s2, sr, so) in self._depth_checks.items():
            mean = sd / n
            out[f"depth_vs_{other}"] = {
                "n": int(n), "mean_m": mean, "sd_m": math.sqrt(max(s2 / n - mean * mean, 0.0)),
                "ratio": sr / n, "depth_m": so / n,
            }
        return out

    def _surface_depth(self, t: float, arm: Vec3) -> float:
        """The reference point's depth when an antenna at ``arm`` (body axes) is at the
        surface."""
        att = self.attitude_at(t)
        if att is None:
            att = self._dvl_attitude(t)
        if att is None:
            return -arm[2]
        return -g.mat_vec(att[0], arm)[2]

    def _add_fix(self, t_fix: float, fix: _Fix) -> list[Solution]:
        """Into the history at its time of validity (its outcome is counted when its step
        becomes final); with no DVL sample after it, a step of its own, so an accepted fix
        still gives a solution (a glider's surfacing fixes, its DVL off)."""
        h = self._hist
        assert h is not None
        self.fix_log.append(fix.record)
        t0, t1 = h.span(t_fix)
        if t1 is not None and t1 - t0 > self.config.dvl_max_gap_s and t0 < t_fix < t1:
            # inside a gap no DVL sample spans (before the DVL's first ping, a silence):
            # a coasting step of its own, so fixes there are not all applied at one instant
            h.add_step(t_fix, self._coast_input(t_fix))
        if not h.add_measurement(t_fix, fix.kind, fix):
            self._refuse(fix.record, "too_old", logged=True)
            return []
        return self._dvl_absent(t_fix, min_step_s=0.0)

    def _refuse(self, record: FixRecord, reason: str, logged: bool = False) -> list[Solution]:
        """A fix refused before the filter weighed it: logged and counted at once."""
        record.accepted, record.reason = False, reason
        if not logged:
            self.fix_log.append(record)
        self._count_fix(record)
        return []

    def _clock_off(self, t_rx: float, t_fix: float) -> bool:
        """The fix's own time and navd's clock disagree: stamped ahead of its arrival by
        more than ``max_fix_lead_s``, or older than the history (e.g. the host clock
        stepped by chrony after navd took its offset): never start or steer on it."""
        lag = t_rx - t_fix
        return lag < -self.fusion.max_fix_lead_s or lag > self.fusion.history_s

    def _received(self, source: str) -> None:
        src = self.fstats.sources.get(source)
        if src is None:
            src = self.fstats.sources[source] = new_source_count()
        src["received"] += 1

    def _count_fix(self, rec: FixRecord) -> None:
        """A fix's outcome is final: count it once, under its source and reason."""
        st = self.fstats
        src = st.sources.get(rec.source)
        if src is None:
            src = st.sources[rec.source] = new_source_count()
        if rec.accepted:
            src["accepted"] += 1
            name = _FLAT_ACCEPTED.get(rec.source)
            if name is not None:
                setattr(st, name, getattr(st, name) + 1)
            if rec.reason == "reacquired":
                src["reacquired"] += 1
                if rec.source == "usbl":
                    st.reacquisitions += 1
            return
        if rec.reason == "not_fused":
            src["not_fused"] += 1
            return
        self._count_refusal(rec.source, rec.reason)

    def _count_refusal(self, source: str, reason: str) -> None:
        st = self.fstats
        src = st.sources.get(source)
        if src is None:
            src = st.sources[source] = new_source_count()
        rejected = src["rejected"]
        rejected[reason] = rejected.get(reason, 0) + 1
        name = _FLAT_REJECTED.get((source, reason))
        if name is not None:
            setattr(st, name, getattr(st, name) + 1)

    def _remove_lever(self, t: float, lat: float, lon: float, arm: Vec3) -> tuple[float, float]:
        """An antenna's (transponder's) position -> the reference point's, horizontally."""
        if arm == _ZERO:
            return lat, lon
        att = self.attitude_at(t)
        if att is None:
            return lat, lon
        dn, de, _dd = g.mat_vec(att[0], arm)
        lat1, lon1, _h = g.ned_to_geodetic(-dn, -de, 0.0, lat, lon, 0.0)
        return lat1, lon1

    # ------------------------------------------------------------------ DVL

    def _on_ensemble(self, m: DvlEnsemble) -> None:
        p = m.pressure_dbar
        if p is not None and math.isfinite(p) and p > 1.0:  # a pressure sensor under water
            self._check_depth("dvl", m.t_valid, depth_from_pressure(p))
        if m.heading_deg is None or m.pitch_deg is None or m.roll_deg is None:
            return
        if not math.isfinite(m.heading_deg + m.pitch_deg + m.roll_deg):
            return
        ref = self.fusion.dvl_heading_reference
        if ref == "auto":
            # a PD0's EB is added to its heading by the DVL itself (usually the
            # declination): then it is no longer magnetic; nor is a heading that is not the
            # DVL's own sensor's (EZ)
            eb = m.heading_bias_deg
            self._dvl_eb = eb if eb else self._dvl_eb
            magnetic = not eb and m.heading_from_sensor is not False
        else:
            magnetic = ref == "magnetic"
        self._dvl_magnetic = magnetic
        self._dvl_euler = (m.t_valid, m.roll_deg, m.pitch_deg, m.heading_deg)

    def _dvl_attitude(self, t: float) -> _Attitude | None:
        """The DVL's own attitude of the same ping (PD0 variable leader), as the vehicle's:
        its heading plus ``dvl_attitude_heading_offset_deg`` and, magnetic, the declination
        (once known; :attr:`_decl_pending` says when it was not)."""
        e = self._dvl_euler
        if e is None or abs(t - e[0]) > 0.5:
            return None
        h = e[3] + self.fusion.dvl_attitude_heading_offset_deg
        if self._dvl_magnetic:
            h += self._declination_deg()
        return (g.euler_to_dcm_t(e[1] * _D2R, e[2] * _D2R, h * _D2R), _ZERO)

    def _declination_deg(self) -> float:
        """The declination for a magnetic heading now; 0 (and pending) before the first
        position says where."""
        d = self._declination
        if d is None:
            self._decl_pending = True
            return 0.0
        self._magnetic_used = True
        return d.deg

    def _locate(self, lat_deg: float, lon_deg: float, t: float) -> None:
        """The first position and time seen (a fix, the ship's GNSS): where the magnetic
        declination is taken (the World Magnetic Model, unless the config gives it)."""
        if self._declination is not None or not math.isfinite(lat_deg + lon_deg + t):
            return
        self._declination = magnetic.declination(lat_deg, lon_deg, t)

    def _attitude(self, t: float) -> tuple[_Attitude | None, str, float | None]:
        """Attitude at ``t``, its source and its heading sigma (rad; None = configured)."""
        att = self.attitude_at(t)
        if att is not None:
            hs = self._heading_sigma
            sigma = hs[1] * _D2R if hs is not None and abs(t - hs[0]) <= 2.0 else None
            if self.fusion.imu_heading_reference == "magnetic":
                att = (g.mat_mul(_rz(self._declination_deg() * _D2R), att[0]), att[1])
            return att, "imu", sigma
        if self.fusion.dvl_attitude:
            att = self._dvl_attitude(t)
            if att is not None:
                return att, "dvl", self.fusion.dvl_attitude_heading_sigma_deg * _D2R
        return None, "", None

    def _mechanise(self, m: DvlVelocity, att: _Attitude) -> Vec3 | None:
        v = m.vel_mps
        if v is not None and math.isfinite(v[0] + v[1] + v[2]) and v != _ZERO:
            u = self._dvl_ned(m, v, att)
            if m.vel_frame == "earth" and self._dvl_magnetic:
                # the DVL turned it to north with its own compass: magnetic north
                u = _rotated(u, self._declination_deg() * _D2R)
            return u
        return None

    def _fusion_dvl(self, m: DvlVelocity) -> list[Solution]:
        f = self.fusion
        if m.kind == "water" and f.water_track and self.config.dvl_kind == "bottom":
            att_w = self._attitude(m.t_valid)[0]
            uw = self._mechanise(m, att_w) if att_w is not None else None
            if uw is not None:
                self._water = (m.t_valid, uw)
            return []
        if m.kind != self.config.dvl_kind:
            self.stats.dvl_other_kind += 1
            return []
        t = m.t_valid
        self._decl_pending = False
        att, src, hs = self._attitude(t)
        water = self._water if self._water is not None and abs(t - self._water[0]) <= 0.5 else None
        u: Vec3 | None = None
        if att is None:
            self.stats.dvl_no_attitude += 1
            if self._hist is None:
                return [self._empty(t, "init")]
            d = _Dvl(ekf.Motion(vz_mps=self.depth_rate(t)), None, None, None)
        else:
            r, p, hd = self._euler_deg(att)
            u = self._mechanise(m, att)
            vs = m.sigma_mps if m.sigma_mps is not None and math.isfinite(m.sigma_mps) else None
            motion = ekf.Motion(u_ned=u, heading_sigma_rad=hs, vel_sigma_mps=vs)
            if u is None:
                uw = water[1] if water is not None and f.water_track else None
                motion = ekf.Motion(u_water=uw, vz_mps=self.depth_rate(t), heading_sigma_rad=hs)
                if uw is not None:
                    self.fstats.water_track_steps += 1
            d = _Dvl(motion, r, p, hd, src, self._decl_pending)
            self._attitude_source = src
            if src == "dvl":
                self.fstats.dvl_attitude_steps += 1
        if u is None:
            self.fstats.dvl_invalid += 1
            self.stats.dvl_invalid += 1
        if self._hist is None:
            self._pending_dvl.append((t, d))
            while self._pending_dvl and t - self._pending_dvl[0][0] > self.config.init_buffer_s:
                self._pending_dvl.popleft()
            return [self._empty(t, "init", att)]
        if t <= self._hist.steps[0].t:
            return []
        self._hist.add_step(t, d)
        self._surface_step(t)
        if u is not None and water is not None and f.water_track:
            # bottom minus water track of the same ping: the current
            diff = (u[0] - water[1][0], u[1] - water[1][1], 0.0)
            self._hist.add_measurement(t, "current", _Scalar(diff))
        self._t_dvl = max(self._t_dvl, t)
        self.stats.dvl_used += 1
        return [self._solution_of(self._hist.state, d)]

    def _surface_step(self, t: float) -> None:
        """A surface vehicle (``vehicle.kind: surface``): its reference point is at the
        surface at every step, within the waves. Any vehicle with no gauge: never above
        the surface (the DVL's vertical velocity integrated drifts)."""
        h = self._hist
        assert h is not None
        if self._depth_at(t) is not None:
            return
        wave = self.fusion.wave_sigma_m
        if self.config.vehicle_kind != "surface" and h.state.h_m - self.geoid_sep_m <= wave:
            return
        h.add_measurement(t, "surface", _Scalar(self.geoid_sep_m, sigma=wave))
        self.fstats.surface_steps += 1

    def _dvl_absent(self, t: float, min_step_s: float = 0.2) -> list[Solution]:
        """No DVL sample for ``dvl_absent_s``: coast on the IMU's clock (and at each fix),
        so the outputs go on and the covariance grows."""
        h = self._hist
        if h is None or t - self._t_dvl < self.fusion.dvl_absent_s or t - h.t < min_step_s:
            return []
        if t <= h.t:
            return []
        d = self._coast_input(t)
        h.add_step(t, d)
        self.fstats.dvl_absent_steps += 1
        return [self._solution_of(h.state, d)]

    def _coast_input(self, t: float) -> _Dvl:
        """A step with no DVL velocity: the attitude port's attitude, the gauge's rate."""
        att = self.attitude_at(t)
        r = p = hd = None
        if att is not None:
            r, p, hd = self._euler_deg(att)
        return _Dvl(ekf.Motion(vz_mps=self.depth_rate(t)), r, p, hd, "imu" if att else "")

    def _propagate(self, s: ekf.FilterState, t: float, d: _Dvl | None) -> ekf.FilterState:
        m = d.motion if d is not None else None
        # the first sample since the start may be dead-reckoned back to the fix the filter
        # started on (the paper's USBL start) over a short wait for the first ping
        gap = self.fusion.dvl_start_gap_s if s.mode == "" else self.config.dvl_max_gap_s
        if (
            m is not None
            and (m.u_ned is not None or m.u_water is not None)
            and s.mode in ("", "coast")
            and t - (s.t if s.coasting_since is None else s.coasting_since) > gap
        ):
            # the first sample after a silence (or the first of all, long after the fix the
            # filter started on): no DVL says how the vehicle moved meanwhile, so the gap
            # is coasted (on what the fixes taught of the velocity, the covariance growing),
            # and this sample's velocity only starts the next trapezoid: it is never
            # applied backwards over the gap
            s = ekf.propagate(s, t, ekf.Motion(vz_mps=m.vz_mps), self._q)
        return ekf.propagate(s, t, m, self._q)

    # ------------------------------------------------------------------ depth

    def _fusion_depth(self, m: Depth) -> None:
        if m.depth_m is None or not math.isfinite(m.depth_m):
            return
        ref = self._ref_depth(m.t_valid, m.depth_m)
        if m.sigma_m is not None and math.isfinite(m.sigma_m) and m.sigma_m > 0.0:
            self._gauge_sigma_m = m.sigma_m  # the gauge's datasheet (full scale given)
        self._depth = (m.t_valid, ref)
        self._depths.push(m.t_valid, ref)
        if self._hist is not None:
            self._add_depth(m.t_valid, ref)

    def _add_depth(self, t: float, ref_depth_m: float) -> None:
        assert self._hist is not None
        self._hist.add_measurement(t, "depth", _Scalar(self.geoid_sep_m - ref_depth_m,
                                                       sigma=self._gauge_sigma_m))
        self.stats.depth_used += 1

    def _depth_at(self, t: float) -> float | None:
        """The reference point's depth at ``t``, interpolated in the gauge's history."""
        v = self._depths.at(t, max_gap_s=min(2.0, self.config.depth_max_age_s))
        return None if v is None else v[0]

    def depth_rate(self, t: float) -> float | None:
        """Depth rate (m/s, + down) from the depth gauge: least squares over the last
        ``depth_rate_window_s``, if the newest sample is recent."""
        ts, vs = self._depths.samples()
        if len(ts) < 3 or t - ts[-1] > 2.0:
            return None
        i = bisect_left(ts, ts[-1] - self.fusion.depth_rate_window_s)
        n = len(ts) - i
        if n < 3 or ts[-1] - ts[i] < 0.5:
            return None
        t0 = ts[i]
        st = sd = stt = std = 0.0
        for k in range(i, len(ts)):
            x, y = ts[k] - t0, vs[k][0]
            st += x
            sd += y
            stt += x * x
            std += x * y
        den = n * stt - st * st
        return (n * std - st * sd) / den if den > 0 else None

    # ------------------------------------------------------------------ USBL

    def _fusion_usbl(self, m: UsblFix) -> list[Solution]:
        c = self.config
        if not (math.isfinite(m.lat_deg) and math.isfinite(m.lon_deg) and abs(m.lat_deg) <= 90):
            self.stats.usbl_rejected += 1
            return []
        if m.beacon_id != c.usbl_beacon_id:
            if m.beacon_id != 0:
                self.targets[m.beacon_id] = FixRecord(
                    m.t_valid, m.t_rx, m.beacon_id, m.lat_deg, m.lon_deg, math.nan, math.nan
                )
                self.fstats.targets[m.beacon_id] = self.fstats.targets.get(m.beacon_id, 0) + 1
            return []
        if bin(m.hydrophone_flags & 0xF).count("1") < c.usbl_min_hydrophones:
            self.stats.usbl_rejected += 1
            return []
        t_fix = m.t_valid if self.fusion.time_of_validity else m.t_rx
        self._locate(m.lat_deg, m.lon_deg, m.t_valid)
        self._received("usbl")
        if m.depth_m is not None and math.isfinite(m.depth_m):
            self._check_depth("usbl", m.t_valid, m.depth_m)
        record = FixRecord(t_fix, m.t_rx, m.beacon_id, m.lat_deg, m.lon_deg, math.nan, math.nan)
        if self._clock_off(m.t_rx, t_fix):
            return self._refuse(record, "clock")
        lat, lon = self._remove_lever(t_fix, m.lat_deg * _D2R, m.lon_deg * _D2R,
                                      c.usbl.lever_arm_m)
        self.fstats.fixes += 1
        own = m if reported(m) else None
        if own is not None:
            self.fstats.fix_sigma_reported += 1
        fix = _Fix("usbl", lat, lon, record, m.t_valid, self._transducer(t_fix), own)
        if self._hist is None:
            depth = m.depth_m if m.depth_m is not None and math.isfinite(m.depth_m) else None
            if not self.fusion.init_confirm:
                return self._initialise(t_fix, fix, depth, m.sigma_depth_m)
            return self._candidate(_Candidate(t_fix, fix, depth, m.sigma_depth_m))
        return self._add_fix(t_fix, fix)

    def _candidate(self, new: _Candidate) -> list[Solution]:
        """Before the start: the filter starts on the earliest recent fix a later one agrees
        with (given the DVL's motion between them); then applies the later ones."""
        keep = self.config.init_buffer_s - 1.0
        cands = []
        for c in self._candidates:
            if new.t - c.t <= keep:
                cands.append(c)
            else:
                self._unconfirmed(c)
        for i, c in enumerate(cands):
            if not self._agree(c, new):
                continue
            out = self._initialise(c.t, c.fix, c.depth, c.sigma_depth)
            if self._hist is None:  # waiting for a depth: keep waiting with both
                break
            for old in cands[:i]:
                self._unconfirmed(old)
            self._candidates = []
            for later in (*cands[i + 1 :], new):
                out = self._add_fix(later.t, later.fix) or out
            return out
        kept = [*cands, new]
        for old in kept[:-3]:
            self._unconfirmed(old)
        self._candidates = kept[-3:]
        return []

    def _unconfirmed(self, c: _Candidate) -> None:
        self._refuse(c.fix.record, "unconfirmed")

    def _agree(self, a: _Candidate, b: _Candidate) -> bool:
        """Does fix ``b`` agree with the earlier ``a``: their offset against the motion the
        buffered DVL samples give between them, within the fixes' gate."""
        f = self.fusion
        dn, de, _ = g.geodetic_to_ned(
            b.fix.lat_rad, b.fix.lon_rad, 0.0, a.fix.lat_rad, a.fix.lon_rad, 0.0
        )
        pn = pe = var = 0.0
        t = a.t
        steps = [(ts, d) for ts, d in self._pending_dvl if a.t < ts <= b.t]
        for ts, d in steps:
            u = d.motion.u_ned or d.motion.u_water
            dt = ts - t
            if u is None:
                var += (f.coast_vel_sigma0_mps * dt) ** 2
            else:
                pn, pe = pn + u[0] * dt, pe + u[1] * dt
                if d.motion.u_ned is None:  # water track: the current is not known yet
                    var += (f.current_sigma0_mps * dt) ** 2
            t = ts
        if b.t > t:
            var += (f.coast_vel_sigma0_mps * (b.t - t)) ** 2
        # the DVL's scale factor and the heading's bias are not known yet either
        span2 = pn * pn + pe * pe
        var += span2 * (f.scale_sigma0**2 + (f.heading_bias_sigma0_deg * _D2R) ** 2)
        h = self.geoid_sep_m - (a.depth if a.depth is not None else 0.0)
        ca = self._fix_noise(a.fix, g.geodetic_to_ecef_f(a.fix.lat_rad, a.fix.lon_rad, h))
        cb = self._fix_noise(b.fix, g.geodetic_to_ecef_f(b.fix.lat_rad, b.fix.lon_rad, h))
        S = ca.cov + cb.cov + np.eye(2) * (var + ekf.MIN_VARIANCE)
        y = np.array([dn - pn, de - pe])
        return float(y @ np.linalg.solve(S, y)) <= f.usbl_gate_chi2

    def _transducer(self, t: float) -> Vec3 | None:
        """The ship's USBL transducer (ECEF) at ``t``: the slant range's other end."""
        p = self.ship.position(t)
        if p is None:
            return None
        return transducer_ecef(p, self.ship.heading(t), self.fusion.usbl_transducer_lever_m)

    def on_quality(self, q: UsblQuality | Any) -> bool:
        """A fix's quality that follows it ($PTSAQ: ``t_valid``, ``beacon_id`` and
        :class:`~navd.fusion.fixes.FixUncertainty`): attach it to its fix and, if the
        fix is already applied, re-apply it (and everything after) with that covariance.
        False (counted) when no fix of that beacon and time is in the history."""
        hist = self._hist
        if q.beacon_id != self.config.usbl_beacon_id:
            return False
        if not reported(q):
            return False
        if hist is not None:
            def match(m: Measurement) -> bool:
                p = m.payload
                return m.kind == "usbl" and abs(p.t_msg - q.t_valid) < 1e-3

            def attach(m: Measurement) -> None:
                m.payload.own = q

            if hist.amend(match, attach):
                self.fstats.qualities_attached += 1
                return True
        self.fstats.qualities_unmatched += 1
        return False

    def _initialise(
        self, t_fix: float, fix: _Fix, fallback_depth: float | None, sigma_depth: float | None
    ) -> list[Solution]:
        """Start the filter on the first absolute fix, at its time of validity, with the
        gauge's depth at that time (interpolated) or the fix's own (``fallback_depth``);
        the DVL samples and depths after it, which arrived before it, are applied at once."""
        f = self.fusion
        depth = self._depth_at(t_fix)
        sigma_v = max(3.0 * f.depth_sigma_m, 0.01)
        if depth is None and fallback_depth is not None:
            depth = fallback_depth
            if sigma_depth is not None and math.isfinite(sigma_depth) and sigma_depth > 0:
                sigma_v = sigma_depth
            elif fix.kind == "usbl":
                sigma_v = max(sigma_v, 0.01 * depth)
        if depth is None:
            self.stats.init_waiting_depth += 1
            return []
        h = self.geoid_sep_m - depth
        fix_noise = self._fix_noise(fix, g.geodetic_to_ecef_f(fix.lat_rad, fix.lon_rad, h))
        # a compass (the DVL's own) is off by its deviation and mounting, often by degrees
        compass = self._attitude_source == "dvl" or (
            not self._attitude_source and self._dvl_euler is not None and not self._att_t
        )
        bias_sigma0 = f.dvl_attitude_heading_bias_sigma0_deg if compass else (
            f.heading_bias_sigma0_deg)
        self._bias_sigma0_deg = bias_sigma0
        s0 = ekf.make_state(
            t_fix,
            fix.lat_rad,
            fix.lon_rad,
            h,
            sigma_h_m=fix_noise.cov,
            sigma_v_m=sigma_v,
            sigma_scale=f.scale_sigma0,
            sigma_bias_rad=bias_sigma0 * _D2R,
            scale=f.dvl_scale0,
            heading_bias_rad=f.heading_bias0_deg * _D2R,
            sigma_vel_mps=f.coast_vel_sigma0_mps,
            sigma_drift_radps=f.heading_drift_sigma0_deg_per_h * _D2R / 3600.0,
            sigma_current_mps=f.current_sigma0_mps,
        )
        s0 = replace(s0, fix_origin=(fix.lat_rad, fix.lon_rad))
        fix.record.accepted, fix.record.reason, fix.record.sigma_m = (
            True, "init", fix_noise.sigma_m)
        self.fix_log.append(fix.record)
        self._count_fix(fix.record)
        self._hist = History(
            s0, t_fix, self._propagate, self._apply, f.history_s, on_final=self._on_final
        )
        self._initialised = True
        out: list[Solution] = []
        later = [(t, v[0]) for t, v in zip(*self._depths.samples(), strict=True) if t > t_fix]
        k = 0
        decl = self._declination.deg * _D2R if self._declination is not None else 0.0
        if self._water is not None and self._decl_pending and decl:
            self._water = (self._water[0], _rotated(self._water[1], decl) or _ZERO)
        for t, d in self._pending_dvl:
            if t > t_fix:
                while k < len(later) and later[k][0] < t:
                    self._add_depth(*later[k])
                    k += 1
                if d.decl_pending and decl:
                    d = _with_declination(d, decl)
                    self._magnetic_used = True
                self._hist.add_step(t, d)
                self._surface_step(t)
                self._t_dvl = max(self._t_dvl, t)
                out = [self._solution_of(self._hist.state, d)]
        for item in later[k:]:
            self._add_depth(*item)
        self._pending_dvl.clear()
        return out

    def _fix_noise(self, fix: _Fix, est_ecef: Vec3) -> FixNoise:
        if fix.noise is not None:
            return fix.noise
        if fix.ship is not None:
            slant = math.dist(fix.ship, est_ecef)
        else:  # no ship position: the depth is a lower bound of the slant range
            slant = max(self.geoid_sep_m - g.ecef_to_geodetic_f(*est_ecef)[2], 0.0)
        fix.record.slant_range_m = slant
        return _usbl_noise(self.fusion, slant, fix.own)

    # ------------------------------------------------------------------ measurement update

    def _apply(self, s: ekf.FilterState, m: Measurement) -> ekf.FilterState:
        """Apply one measurement at its t_valid to the step state ``s`` (``s.t <= t``)."""
        if m.kind == "depth" or m.kind == "surface":
            return self._apply_depth(s, m)
        if m.kind == "current":
            return self._apply_current(s, m.payload)
        return self._apply_fix(s, m)

    def _apply_depth(self, s: ekf.FilterState, m: Measurement) -> ekf.FilterState:
        f = self.fusion
        rec: _Scalar = m.payload
        v = s.vel_ned_mps or _ZERO
        # compare with the position extrapolated to the measurement's own time
        h_meas = float(rec.value) + v[2] * (m.t_valid - s.t)
        sigma = f.depth_sigma_m if rec.sigma is None else rec.sigma
        if m.kind == "surface":  # a surface vehicle: always at the surface, never gated
            res = ekf.update_height(s, h_meas, sigma, None)
            rec.nis = res.nis
            return res.state
        sigma_a = sigma * math.sqrt(self._scale(s, "depth"))
        res = ekf.update_height(s, h_meas, sigma_a, f.depth_gate_chi2)
        rec.nis = res.nis
        if res.accepted:
            rec.accepted, rec.reason = True, ""
            state = self._adapt(res.state, s, "depth", res.innovation[0] ** 2,
                                float(s.P[2, 2]), sigma * sigma)
            return replace(state, depth_rejects=0) if s.depth_rejects else state
        rec.accepted = False
        if s.depth_rejects + 1 >= f.depth_reacquire_after:
            # the gauge has disagreed for too long: the estimate is wrong, not the gauge
            rec.reason = "reacquired"
            return ekf.reset_height(s, h_meas, sigma_a)
        rec.reason = "gate"
        return replace(s, depth_rejects=s.depth_rejects + 1)

    def _apply_current(self, s: ekf.FilterState, rec: _Scalar) -> ekf.FilterState:
        f = self.fusion
        z = ekf.correct_velocity(rec.value, s.scale, s.heading_bias_rad)
        sigma = math.hypot(f.dvl_sigma_mps, f.water_sigma_mps)
        a = self._scale(s, "current")
        res = ekf.update_current(s, (z[0], z[1]), sigma * math.sqrt(a), f.current_gate_chi2)
        rec.nis, rec.accepted = res.nis, res.accepted
        if not res.accepted or not f.noise_adapt:
            return res.state
        H = ekf.current_jacobian(s.current_ned_mps, s.scale)
        hph = float(np.trace(H @ s.P @ H.T))
        y = res.innovation
        return self._adapt(res.state, s, "current", y[0] ** 2 + y[1] ** 2, hph,
                           2.0 * sigma * sigma)

    def _scale(self, s: ekf.FilterState, kind: str) -> float:
        """The variance scale the online noise estimate gives ``kind`` (1: not adapted)."""
        return noise.scale(s.noise, kind) if self.fusion.noise_adapt else 1.0

    def _adapt(self, new: ekf.FilterState, prior: ekf.FilterState, kind: str, y2: float,
               hph: float, r: float) -> ekf.FilterState:
        """``new`` with ``kind``'s noise scale updated by one accepted innovation
        (:func:`navd.fusion.noise.updated`; ``prior``'s covariance, unscaled ``r``)."""
        f = self.fusion
        if not f.noise_adapt:
            return new
        return replace(new, noise=noise.updated(prior.noise, kind, y2, hph, r,
                                                f.noise_scale_min, f.noise_scale_max))

    def _apply_fix(self, s: ekf.FilterState, m: Measurement) -> ekf.FilterState:
        """An absolute fix, USBL or GNSS, by one rule: gated, weighed, and a run of rejected
        fixes that agree with each other re-acquires. ``absolute_fixes: start_only``: a fix
        inside the gate is logged with its residual and not applied."""
        f = self.fusion
        fix: _Fix = m.payload
        rec = fix.record
        dt = m.t_valid - s.t
        v = s.vel_ned_mps or _ZERO
        lat, lon, _h = g.ned_to_geodetic(
            -v[0] * dt, -v[1] * dt, 0.0, fix.lat_rad, fix.lon_rad, s.h_m
        )
        fix_noise = self._fix_noise(fix, s.p_ecef)
        rec.sigma_m = fix_noise.sigma_m
        gate = f.usbl_gate_chi2 if fix.kind == "usbl" else f.gnss_gate_chi2
        origin = s.fix_origin if s.fix_origin is not None else (lat, lon)
        consider = () if self._baseline_m(origin, lat, lon) >= f.calibration_baseline_m else (
            _CALIBRATION)
        cov = fix_noise.cov * self._scale(s, fix.kind)
        res = ekf.update_position(s, lat, lon, cov, gate, likelihood=self._lk,
                                  consider=consider)
        rec.nis = res.nis
        rec.resid_north_m, rec.resid_east_m = res.innovation[0], res.innovation[1]
        if res.accepted:
            if f.absolute_fixes == "start_only":
                rec.accepted, rec.reason = False, "not_fused"
                return replace(s, rejected=())
            rec.accepted, rec.reason = True, ""
            state = res.state
            if res.outlier_prob < 0.5:  # the mixture took it as good: it tells the noise
                y = res.innovation
                state = self._adapt(state, s, fix.kind, y[0] ** 2 + y[1] ** 2,
                                    float(s.P[0, 0] + s.P[1, 1]), float(np.trace(fix_noise.cov)))
            if fix.surface_h is not None:
                state = self._surface_height(state, fix.surface_h, m.t_valid)
            return replace(state, rejected=(), t_last_fix=m.t_valid,
                           fixes_since_start=s.fixes_since_start + 1, fix_origin=origin)
        rec.accepted, rec.reason = False, "gate"
        # rejected: remember it; a run of mutually consistent rejections re-acquires. Before
        # any fix agreed with the one the filter began on, that one may be the outlier: two
        # rejected fixes that agree with each other are enough
        dn, de = res.innovation[0], res.innovation[1]
        need = f.reacquire_after if s.fixes_since_start else min(2, f.reacquire_after)
        recent = tuple(r for r in s.rejected if m.t_valid - r[0] <= f.reacquire_window_s)
        recent = (*recent, (m.t_valid, dn, de))[-f.reacquire_after :]
        drift = _consistent(recent[-need:], fix_noise.sigma_m) if len(recent) >= need else None
        if drift is not None:
            rec.accepted, rec.reason = True, "reacquired"
            coasting = s.coasting_since is not None
            state = ekf.reset_position(
                s, lat, lon, fix_noise.cov * self._scale(s, fix.kind),
                drift if coasting and len(recent) > 2 else None,
                f.coast_vel_sigma0_mps,
            )
            # the fixes disagreed for a while: what the filter had learnt of the DVL's scale
            # and the heading's bias is suspect too, so they are opened to their priors
            state = ekf.reopen(state, {ekf.IDX_S: f.scale_sigma0,
                                       ekf.IDX_B: self._bias_sigma0_deg * _D2R})
            if fix.surface_h is not None:
                state = self._surface_height(state, fix.surface_h, m.t_valid)
            return replace(state, rejected=(), t_last_fix=m.t_valid, fixes_since_start=1,
                           fix_origin=(lat, lon), resets=s.resets + 1)
        return replace(s, rejected=recent)

    @staticmethod
    def _baseline_m(origin: tuple[float, float], lat: float, lon: float) -> float:
        """The horizontal distance (m) from the first fix to this one."""
        dn, de, _ = g.geodetic_to_ned(lat, lon, 0.0, origin[0], origin[1], 0.0)
        return math.hypot(dn, de)

    def _surface_height(self, s: ekf.FilterState, h: float, t: float) -> ekf.FilterState:
        """A vehicle GNSS fix with no depth gauge: its antenna is at the surface, so the
        reference point is at height ``h`` (within the waves)."""
        v = s.vel_ned_mps or _ZERO
        res = ekf.update_height(s, h + v[2] * (t - s.t), self.fusion.wave_sigma_m, None)
        return res.state

    # ------------------------------------------------------------------ outputs

    def _on_final(self, step: Step[ekf.FilterState]) -> None:
        """A step leaves the history: every decision in it is final, count it once."""
        st = self.fstats
        for m in step.measurements:
            kind = m.kind
            if kind in ("usbl", "gnss"):
                rec = m.payload.record
                self._count_fix(rec)
                if rec.accepted and rec.reason == "" and rec.nis is not None:
                    self._count_nis(kind, rec.nis)
            elif kind == "depth":
                p: _Scalar = m.payload
                if not p.accepted:
                    st.depth_rejected += 1
                    if p.reason == "reacquired":
                        st.depth_reacquisitions += 1
                elif p.nis is not None:
                    self._count_nis(kind, p.nis)
            elif kind == "current":
                p = m.payload
                st.current_updates += 1
                if not p.accepted:
                    st.current_rejected += 1
                elif p.nis is not None:
                    self._count_nis(kind, p.nis)
        if self.fusion.record_for_smoother:
            self._final.append(step.prior, step.state, step.dvl)

    def _count_nis(self, kind: str, nis: float) -> None:
        acc = self._nis[kind]
        acc[0] += 1
        acc[1] += nis

    def _mode(self, s: ekf.FilterState, d: _Dvl | None) -> str:
        """``fused``: an absolute fix accepted within ``fused_timeout_s`` on the bottom
        track, within ``fused_coasting_s`` without it (the fixes hold the position: a
        descent out of bottom-track range under a USBL is fused, not coasting); else
        ``dead_reckoning`` on the bottom track, or ``coasting`` without it (the water
        track, or the last velocity held). docs/modes.md."""
        valid = d is None or d.valid
        f = self.fusion
        if s.t_last_fix is not None and s.t - s.t_last_fix <= (
            f.fused_timeout_s if valid else f.fused_coasting_s
        ):
            return "fused"
        return "dead_reckoning" if valid else "coasting"

    def _solution_of(self, s: ekf.FilterState, d: _Dvl | None, mode: str | None = None) -> Solution:
        sn, se, sd = ekf.sigmas_ned(s)
        gs = self.geoid_sep_m
        heading = None
        if d is not None and d.heading_deg is not None:
            heading = (d.heading_deg - s.heading_bias_rad * _R2D) % 360.0
        lat, lon, h = s.lat_rad, s.lon_rad, s.h_m
        bn, be, bd = s.bleed_ned_m
        if bn or be or bd:  # a correction not shown yet: where the track was, sigma covering it
            lat, lon, h = g.ned_to_geodetic(bn, be, bd, lat, lon, h)
            sn, se, sd = math.hypot(sn, bn), math.hypot(se, be), math.hypot(sd, bd)
        return Solution(
            t_valid=s.t,
            lat_deg=lat * _R2D,
            lon_deg=lon * _R2D,
            depth_m=gs - h,
            height_ellipsoid_m=h,
            sigma_north_m=sn,
            sigma_east_m=se,
            sigma_down_m=sd,
            roll_deg=d.roll_deg if d is not None else None,
            pitch_deg=d.pitch_deg if d is not None else None,
            heading_deg=heading,
            vel_ned_mps=s.vel_ned_mps,
            geoid_sep_m=gs,
            mode=mode or self._mode(s, d),
            sigma_speed_mps=ekf.sigma_speed(s),
            resets=s.resets,
        )

    def finish(self) -> None:
        """End of input (a replay): every step becomes final, and fixes still waiting for
        a later one to confirm them never will (counters complete)."""
        if self._hist is not None:
            self._hist.flush()
        for c in self._candidates:
            self._unconfirmed(c)
        self._candidates = []

    def undecided(self) -> set[int]:
        """``id()`` of each fix record whose decision may still change (its fix is in the
        history: a late measurement re-applies it); every other record in
        :attr:`fix_log` is final (what a replay writes as it goes)."""
        if self._hist is None:
            return set()
        return {id(m.payload.record) for st in self._hist.steps for m in st.measurements
                if m.kind in ("usbl", "gnss")}

    def final_states(self) -> list[ekf.FilterState]:
        """The filter's posterior at every final step, each after every measurement of its
        time arrived (``record_for_smoother``): what rollback re-applies exactly."""
        return [s for _p, s, _d in self._final]

    def smoothed(self) -> list[Solution]:
        """The forward-backward (RTS) track, one solution per DVL step. Needs
        ``record_for_smoother``; call after the last message (it calls :meth:`finish`)."""
        return list(self.iter_smoothed())

    def iter_smoothed(self) -> Iterator[Solution]:
        """:meth:`smoothed` one solution at a time, the steps read back from their
        temporary file (:class:`~navd.fusion.smoother.SmootherSteps`): memory that does not
        grow with the dive."""
        self.finish()
        return self._final.smoothed(lambda s, d: self._solution_of(s, d, "smoothed"))


def chi2_mean_interval(dof: int, n: float) -> tuple[float, float]:
    """95 % interval of the mean of ``n`` chi-square(``dof``) samples (Wilson-Hilferty)."""
    k = dof * n
    if k <= 0:
        return (math.nan, math.nan)

    def q(z: float) -> float:
        return k * (1 - 2 / (9 * k) + z * math.sqrt(2 / (9 * k))) ** 3 / n

    return (q(-1.959964), q(1.959964))


def _consistent(
    recent: tuple[tuple[float, float, float], ...], sigma_m: float
) -> tuple[float, float] | None:
    """Do the rejected innovations agree with each other (the estimate is wrong) rather
    than scatter (outliers)? Each innovation is taken against the estimate at its own
    time; if the estimate's velocity is wrong too (coasting), they drift linearly. So fit
    a line through them in time: consistent when every residual is within 3 sigma and the
    latest innovation is far from zero. Returns the fitted drift (north, east m/s), the
    velocity error, or None when inconsistent."""
    arr = np.array(recent)
    t = arr[:, 0] - arr[:, 0].mean()
    y = arr[:, 1:3]
    tt = float(t @ t)
    # two points fit any line: with two, they must agree on a constant offset
    slope = (t @ (y - y.mean(axis=0))) / tt if tt > 0.0 and len(arr) > 2 else np.zeros(2)
    fit = y.mean(axis=0) + np.outer(t, slope)
    worst = float(np.sqrt(((y - fit) ** 2).sum(axis=1).max()))
    if worst <= 3.0 * sigma_m * math.sqrt(2.0) and float(np.hypot(*y[-1])) > 3.0 * sigma_m:
        return float(slope[0]), float(slope[1])
    return None
