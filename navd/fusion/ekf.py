"""The error-state Kalman filter core: state, propagation, updates, gating.

Nominal state: position in ECEF (integrated like the paper's dead reckoning), the DVL
scale factor ``s``, the heading bias ``b`` (rad, AHRS heading = true heading + b) and its
linear drift ``d`` (rad/s), the velocity held while coasting and the water current ``c``
(north, east, m/s). The error state, 10 components, is expressed in the local NED frame
at the current position::

    dx = [dN, dE, dD, ds, db, dd, dvN, dvE, dcN, dcE]            (truth - estimate)

Three propagation modes, by what the step's input holds (:class:`Motion`):

- ``bottom``: the bottom-track velocity ``v = s * Rz(-b) * u`` (``u`` the mechanised NED
  velocity of the reference point: DVL, attitude, mounting, lever arm), so
  ``dv/ds = v / s`` and ``dv/db = (v_E, -v_N, 0)``. The velocity errors are reset to
  what coasting would start from (the DVL's own noise): part of the transition (zero rows
  of F), which the smoother's gain must know.
- ``water``: the water-track velocity plus the current, ``v = s * Rz(-b) * u_w + c``: the
  position error now integrates the current's error.
- ``coast``: neither: constant velocity, its error a random walk in acceleration.

The current is a state in every mode, a slow random walk: the filter measures it as bottom
minus water track on every ping with both (:func:`update_current`), the fixes correct it
while coasting on the water track, and the smoother carries it back into the descent.

Positions are integrated with the trapezoidal rule between successive velocity samples
and the NED->ECEF rotation at the mid-point (second order). All functions are pure:
``propagate``/``update_*`` return a new :class:`FilterState`, which is what makes rollback
to a measurement's time of validity a matter of keeping old states. :func:`transition`
is the linearised model alone, which the accuracy bench runs along the true trajectory
for the Cramér-Rao bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from navd import geodesy

Vec3 = tuple[float, float, float]
N_STATE = 10
IDX_S = 3
IDX_B = 4
IDX_D = 5
IDX_VN = 6
IDX_VE = 7
IDX_CN = 8
IDX_CE = 9

#: the smallest variance a measurement is given (m^2, (m/s)^2): a sensor configured as
#: exact (noise 0, e.g. ``navd simulate --perfect`` with its true noise) keeps the update
#: well defined; the wire formats quantise far coarser than this
MIN_VARIANCE = 1e-10


@dataclass(frozen=True)
class ProcessNoise:
    """Propagation noise (1 sigma) and the coasting model."""

    vel_mps: float = 0.01
    """White noise of the DVL velocity, per axis (m/s)."""
    heading_rad: float = math.radians(0.1)
    """White noise of the AHRS heading (rad): moves the velocity across track."""
    scale_per_sqrt_s: float = 1e-5
    """Random walk of the DVL scale factor (1/sqrt(s))."""
    bias_rad_per_sqrt_s: float = math.radians(2e-3)
    """Random walk of the heading bias (rad/sqrt(s))."""
    drift_rad_per_s_per_sqrt_s: float = 0.0
    """Random walk of the heading drift rate (rad/s/sqrt(s))."""
    coast_accel_mps2: float = 0.02
    """While coasting (no valid DVL): random-walk acceleration of the true velocity."""
    coast_vz_mps: float = 0.05
    """While coasting: white noise of the vertical velocity (depth rate) used instead."""
    water_vel_mps: float = 0.01
    """White noise of the DVL water-track velocity, per axis (m/s)."""
    current_rw_mps_per_sqrt_s: float = 0.002
    """Random walk of the current (m/s/sqrt(s))."""
    vertical_mps: float = 0.0
    """White noise of the DVL's vertical velocity beyond ``vel_mps`` (m/s): its
    misalignment times the speed, the vehicle's heave."""
    bleed_s: float = 60.0
    """Time constant (s) with which a position correction the output does not show at once
    (:attr:`FilterState.bleed_ned_m`) is bled into the solutions."""
    vertical_scale: bool = False
    """The DVL's vertical velocity carries its scale factor (a depth gauge then teaches
    the scale): true of the sound speed, but a residual misalignment puts the forward
    speed into the vertical far more (``FusionConfig.dvl_vertical_scale``)."""


@dataclass(frozen=True, slots=True)
class Motion:
    """A step's propagation input: the mechanised NED velocities (None: invalid)."""

    u_ned: Vec3 | None = None  # bottom track
    u_water: Vec3 | None = None  # water track (coasting on it when u_ned is None)
    vz_mps: float | None = None  # depth rate (down), the vertical while coasting
    heading_sigma_rad: float | None = None  # the attitude source's own heading sigma
    vel_sigma_mps: float | None = None  # the DVL's own sigma of this sample (per axis)


@dataclass(frozen=True)
class FilterState:
    """One filter state at time ``t`` (UNIX s, the time of validity it describes)."""

    t: float
    p_ecef: Vec3
    lat_rad: float
    lon_rad: float
    h_m: float
    scale: float
    heading_bias_rad: float
    P: np.ndarray  # N_STATE x N_STATE covariance of the error state
    heading_drift_radps: float = 0.0
    current_ned_mps: tuple[float, float] = (0.0, 0.0)
    mode: str = ""  # "bottom", "water", "coast" ("" before the first step)
    vel_ned_mps: Vec3 | None = None  # corrected velocity at t (None before the first sample)
    vel_ecef_mps: Vec3 | None = None  # the same in ECEF (the trapezoid's start)
    coasting_since: float | None = None  # t of the last valid DVL sample when coasting
    F: np.ndarray | None = None  # error-state transition from the previous step (smoother)
    rejected: tuple[tuple[float, float, float], ...] = ()  # recent rejected fixes (t, dN, dE)
    depth_rejects: int = 0  # consecutive rejected depth measurements
    t_last_fix: float | None = None  # t_valid of the last accepted absolute fix
    fixes_since_start: int = 0  # absolute fixes accepted after the one the filter began on
    #: (lat, lon) of the first fix since the start or the last re-acquisition: how long a
    #: baseline the fixes have spanned (the DVL scale and heading bias are observable)
    fix_origin: tuple[float, float] | None = None
    #: the variance scale of each sensor's configured noise, estimated online, then how
    #: many measurements each scale has seen (:mod:`navd.fusion.noise`: depth, usbl, gnss,
    #: current)
    noise: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    #: (north, east, down, m) of position correction the state holds but its solutions do
    #: not show yet: what a current measured at the bottom taught of the water-track
    #: phase, bled into the output (decaying with ``ProcessNoise.bleed_s``), so the track
    #: does not step at the first bottom-track ping while the state (its gating, the
    #: smoother) has the information
    bleed_ned_m: Vec3 = (0.0, 0.0, 0.0)
    #: re-acquisitions so far (the position reset on a run of consistent fixes)
    resets: int = 0


def replace(state: FilterState, **changes: Any) -> FilterState:
    """``dataclasses.replace`` for a :class:`FilterState` without re-running its
    ``__init__`` (the filter makes one per measurement, and again in every rollback: the
    generic one cost a tenth of the filter's time)."""
    new = object.__new__(FilterState)
    d = dict(state.__dict__)
    d.update(changes)
    object.__setattr__(new, "__dict__", d)
    return new


def make_state(
    t: float,
    lat_rad: float,
    lon_rad: float,
    h_m: float,
    sigma_h_m: float | np.ndarray,
    sigma_v_m: float,
    sigma_scale: float,
    sigma_bias_rad: float,
    scale: float = 1.0,
    heading_bias_rad: float = 0.0,
    sigma_vel_mps: float = 0.5,
    sigma_drift_radps: float = 0.0,
    current_ned_mps: tuple[float, float] = (0.0, 0.0),
    sigma_current_mps: float = 0.15,
) -> FilterState:
    """The initial state; ``sigma_h_m`` a horizontal sigma or a 2x2 covariance (N, E)."""
    P = np.diag(
        [
            0.0,
            0.0,
            sigma_v_m**2,
            sigma_scale**2,
            sigma_bias_rad**2,
            sigma_drift_radps**2,
            sigma_vel_mps**2,
            sigma_vel_mps**2,
            sigma_current_mps**2,
            sigma_current_mps**2,
        ]
    )
    if isinstance(sigma_h_m, np.ndarray):
        P[0:2, 0:2] = sigma_h_m
    else:
        P[0, 0] = P[1, 1] = sigma_h_m**2
    return FilterState(
        t=t,
        p_ecef=geodesy.geodetic_to_ecef_f(lat_rad, lon_rad, h_m),
        lat_rad=lat_rad,
        lon_rad=lon_rad,
        h_m=h_m,
        scale=scale,
        heading_bias_rad=heading_bias_rad,
        P=P,
        current_ned_mps=current_ned_mps,
        t_last_fix=t,
    )


def correct_velocity(u: Vec3, scale: float, bias_rad: float) -> Vec3:
    """``s * Rz(-b) * u``: the mechanised NED velocity corrected for scale and heading bias."""
    c, sn = math.cos(bias_rad), math.sin(bias_rad)
    # rotating a NED vector by -b about down: N' = c N + s E, E' = -s N + c E
    return (
        scale * (c * u[0] + sn * u[1]),
        scale * (-sn * u[0] + c * u[1]),
        scale * u[2],
    )


def _move(state: FilterState, d_ned: Vec3) -> tuple[Vec3, float, float, float]:
    """Add a (small) NED displacement at the state's position: new ECEF and geodetic."""
    dx, dy, dz = geodesy.mat_vec(geodesy.ned_to_ecef_matrix_t(state.lat_rad, state.lon_rad), d_ned)
    p = (state.p_ecef[0] + dx, state.p_ecef[1] + dy, state.p_ecef[2] + dz)
    lat, lon, h = geodesy.ecef_to_geodetic_f(*p)
    return p, lat, lon, h


def _integrate(state: FilterState, dt: float, v1n: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """Heun (trapezoid) in ECEF from the state to ``dt`` later, ending at NED velocity
    ``v1n`` (the tracker's scheme): returns (p1 ECEF, (lat, lon, h), v1 ECEF)."""
    x, y, z = state.p_ecef
    v0e = state.vel_ecef_mps
    if v0e is None:
        v0e = geodesy.mat_vec(geodesy.ned_to_ecef_matrix_t(state.lat_rad, state.lon_rad), v1n)
    xp, yp, zp = x + dt * v0e[0], y + dt * v0e[1], z + dt * v0e[2]
    v1e = geodesy.mat_vec(geodesy.ned_to_ecef_matrix_at_ecef(xp, yp, zp), v1n)
    hdt = 0.5 * dt
    p1 = (x + hdt * (v0e[0] + v1e[0]), y + hdt * (v0e[1] + v1e[1]), z + hdt * (v0e[2] + v1e[2]))
    llh, r1 = geodesy.ecef_to_geodetic_trig(*p1)
    return p1, llh, geodesy.mat_vec(r1, v1n)


def transition(
    dt: float,
    mode: str,
    v: Vec3,
    scale: float,
    q: ProcessNoise,
    heading_sigma_rad: float | None = None,
    vz_from_gauge: bool = False,
    vel_sigma_mps: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The error-state transition F and process noise Q of one step of ``dt`` seconds.

    ``v``: the corrected velocity the position integrates, bottom or water track (the
    current excluded) by ``mode``; unused when coasting. ``heading_sigma_rad`` replaces
    ``q.heading_rad`` (an INS's own heading sigma, or the DVL's compass), ``vel_sigma_mps``
    ``q.vel_mps`` (a DVL's own figure of merit, bottom track)."""
    F = np.eye(N_STATE)
    Q = np.zeros((N_STATE, N_STATE))
    sh = q.heading_rad if heading_sigma_rad is None else heading_sigma_rad
    F[IDX_B, IDX_D] = dt
    Q[IDX_S, IDX_S] = q.scale_per_sqrt_s**2 * dt
    Q[IDX_B, IDX_B] = q.bias_rad_per_sqrt_s**2 * dt
    Q[IDX_D, IDX_D] = q.drift_rad_per_s_per_sqrt_s**2 * dt
    qc = q.current_rw_mps_per_sqrt_s**2
    Q[IDX_CN, IDX_CN] = Q[IDX_CE, IDX_CE] = qc * dt
    if mode in ("bottom", "water"):
        s = scale if scale != 0.0 else 1.0
        F[0, IDX_S] = dt * v[0] / s
        F[1, IDX_S] = dt * v[1] / s
        F[0, IDX_B] = dt * v[1]
        F[1, IDX_B] = -dt * v[0]
        F[0, IDX_D] = 0.5 * dt * dt * v[1]
        F[1, IDX_D] = -0.5 * dt * dt * v[0]
        sv = q.vel_mps if mode == "bottom" else q.water_vel_mps
        if mode == "bottom" and vel_sigma_mps is not None:
            sv = vel_sigma_mps
        q_pos = (sv * dt) ** 2
        q_head = (v[0] * v[0] + v[1] * v[1]) * (sh * dt) ** 2
        Q[0, 0] = Q[1, 1] = q_pos + q_head
        # the held velocity a later coast would start from: this sample's own error
        F[IDX_VN, :] = 0.0
        F[IDX_VE, :] = 0.0
        Q[IDX_VN, IDX_VN] = Q[IDX_VE, IDX_VE] = sv * sv + (v[0] * v[0] + v[1] * v[1]) * sh * sh
        if mode == "bottom":
            # by default the vertical is not tied to the scale factor: a DVL's vertical
            # velocity is off by its misalignment (pitch, roll) times the speed far more
            # than by its scale (1 deg at 1 m/s: 17 mm/s; 0.4 % of a 0.5 m/s descent:
            # 2 mm/s), so a depth, or the surface a GNSS fix proves, would teach the scale
            # the misalignment (docs/modes.md, bench/vertical_scale.py)
            if q.vertical_scale:
                F[2, IDX_S] = dt * v[2] / s
            Q[2, 2] = q_pos + (q.vertical_mps * dt) ** 2
        else:
            F[IDX_VN, IDX_CN] = F[IDX_VE, IDX_CE] = 1.0  # the held velocity holds the current
            F[0, IDX_CN] = F[1, IDX_CE] = dt
            Q[0, 0] += qc * dt**3 / 3.0
            Q[1, 1] += qc * dt**3 / 3.0
            Q[0, IDX_CN] = Q[IDX_CN, 0] = Q[1, IDX_CE] = Q[IDX_CE, 1] = qc * dt * dt / 2.0
            Q[2, 2] = (q.coast_vz_mps * dt) ** 2 if vz_from_gauge else q_pos
    else:
        F[0, IDX_VN] = F[1, IDX_VE] = dt
        qa = q.coast_accel_mps2**2
        Q[0, 0] = Q[1, 1] = qa * dt**3 / 3.0
        Q[2, 2] = (q.coast_vz_mps * dt) ** 2
        Q[IDX_VN, IDX_VN] = Q[IDX_VE, IDX_VE] = qa * dt
        Q[0, IDX_VN] = Q[IDX_VN, 0] = Q[1, IDX_VE] = Q[IDX_VE, 1] = qa * dt * dt / 2.0
    return F, Q


def propagate(state: FilterState, t: float, m: Motion | None, q: ProcessNoise) -> FilterState:
    """Move ``state`` to time ``t`` with the step input ``m`` valid at ``t`` (module
    docstring: the mode follows from which velocities ``m`` holds).

    ``m.vz_mps`` (down, m/s), when given, is the vertical velocity to coast on (the depth
    gauge's rate): a held or water-track velocity has no vertical part worth keeping.
    Coasting at constant velocity, the position variance grows ~ a² t³ / 3; either way the
    absolute fixes correct it.
    """
    m = m if m is not None else Motion()
    dt = t - state.t
    bias = state.heading_bias_rad
    if m.u_ned is not None:
        mode = "bottom"
        v = correct_velocity(m.u_ned, state.scale, bias)
        vel_ned: Vec3 = v
    elif m.u_water is not None:
        mode = "water"
        v = correct_velocity(m.u_water, state.scale, bias)
        c = state.current_ned_mps
        vel_ned = (v[0] + c[0], v[1] + c[1], m.vz_mps if m.vz_mps is not None else v[2])
    else:
        mode = "coast"
        v = (0.0, 0.0, 0.0)
        held = state.vel_ned_mps if state.vel_ned_mps is not None else (0.0, 0.0, 0.0)
        vel_ned = (held[0], held[1], m.vz_mps if m.vz_mps is not None else 0.0)
    coasting_since = None
    if mode != "bottom":
        coasting_since = state.coasting_since if state.coasting_since is not None else state.t
    if dt <= 0.0:
        if mode == "coast":
            return state
        # a sample at the state's own time (the first after a gap): it starts the next
        # trapezoid, it moves nothing
        vel_e = geodesy.mat_vec(geodesy.ned_to_ecef_matrix_t(state.lat_rad, state.lon_rad),
                                vel_ned)
        return replace(state, vel_ned_mps=vel_ned, vel_ecef_mps=vel_e, mode=mode,
                       coasting_since=coasting_since)
    F, Q = transition(dt, mode, v, state.scale, q, m.heading_sigma_rad, m.vz_mps is not None,
                      m.vel_sigma_mps)
    P = F @ state.P @ F.T + Q
    p1, (lat, lon, h), v1e = _integrate(state, dt, vel_ned)
    bleed = state.bleed_ned_m
    if bleed != (0.0, 0.0, 0.0):
        k = math.exp(-dt / q.bleed_s) if q.bleed_s > 0.0 else 0.0
        bleed = (bleed[0] * k, bleed[1] * k, bleed[2] * k)
        if abs(bleed[0]) + abs(bleed[1]) + abs(bleed[2]) < 1e-4:
            bleed = (0.0, 0.0, 0.0)
    return replace(
        state,
        t=t,
        bleed_ned_m=bleed,
        p_ecef=p1,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        P=P,
        heading_bias_rad=bias + state.heading_drift_radps * dt,
        mode=mode,
        vel_ned_mps=vel_ned,
        vel_ecef_mps=v1e,
        coasting_since=coasting_since,
        F=F,
    )


def apply_correction(state: FilterState, dx: np.ndarray, P: np.ndarray) -> FilterState:
    """Fold an error-state estimate ``dx`` into the nominal state; reset the error."""
    p, lat, lon, h = _move(state, (float(dx[0]), float(dx[1]), float(dx[2])))
    P = 0.5 * (P + P.T)
    vel = state.vel_ned_mps
    vel_e = state.vel_ecef_mps
    c = state.current_ned_mps
    dcn, dce = float(dx[IDX_CN]), float(dx[IDX_CE])
    # the velocity the next trapezoid starts from, where the state drives it
    if state.mode == "coast":
        dvn, dve = float(dx[IDX_VN]), float(dx[IDX_VE])
    elif state.mode == "water":
        dvn, dve = dcn, dce
    else:
        dvn = dve = 0.0
    if vel is not None and (dvn or dve):
        vel = (vel[0] + dvn, vel[1] + dve, vel[2])
        vel_e = geodesy.mat_vec(geodesy.ned_to_ecef_matrix_t(lat, lon), vel)
    return replace(
        state,
        p_ecef=p,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        scale=state.scale + float(dx[IDX_S]),
        heading_bias_rad=state.heading_bias_rad + float(dx[IDX_B]),
        heading_drift_radps=state.heading_drift_radps + float(dx[IDX_D]),
        current_ned_mps=(c[0] + dcn, c[1] + dce),
        P=P,
        vel_ned_mps=vel,
        vel_ecef_mps=vel_e,
    )


@dataclass(frozen=True)
class UpdateResult:
    state: FilterState
    nis: float  # normalised innovation squared (against the Gaussian likelihood)
    accepted: bool
    innovation: tuple[float, ...]
    outlier_prob: float = 0.0  # the mixture's posterior probability of an outlier


@dataclass(frozen=True)
class Likelihood:
    """How a fix inside the gate is weighed.

    ``gaussian``: the plain Kalman update. ``huber``: beyond ``huber_k`` sigma the weight
    falls as k/d. ``mixture``: the fix is good with probability ``1 - outlier_prob`` or an
    outlier spread ``outlier_sigma_m`` per axis; the update is the Gaussian-sum posterior
    collapsed to its mean and covariance, so a 1-4 sigma outlier pulls by its chance of
    being good."""

    kind: str = "gaussian"
    huber_k: float = 2.5
    outlier_prob: float = 0.05
    outlier_sigma_m: float = 50.0


GAUSSIAN = Likelihood()


def kalman_update(
    state: FilterState,
    y: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
    gate: float | None,
    force: bool = False,
    likelihood: Likelihood = GAUSSIAN,
    consider: tuple[int, ...] = (),
) -> UpdateResult:
    """A linear update of the error state with innovation ``y`` (measured - predicted).

    Rejected (state unchanged) when the normalised innovation squared exceeds ``gate``
    unless ``force``; weighed by ``likelihood`` otherwise. Joseph form for the covariance,
    which stays exact for the suboptimal gain of ``consider`` states: their rows of K are
    zero (Schmidt), the update leaves them as they are but keeps their uncertainty."""
    R = R + MIN_VARIANCE * np.eye(len(y))
    P = state.P
    S = H @ P @ H.T + R
    inn = tuple(float(v) for v in y)
    try:
        Sinv = np.linalg.inv(S)
    except np.linalg.LinAlgError:
        return UpdateResult(state, math.inf, False, inn)
    nis = float(y @ Sinv @ y)
    if not math.isfinite(nis):
        return UpdateResult(state, math.inf, False, inn)
    if gate is not None and nis > gate and not force:
        return UpdateResult(state, nis, False, inn)
    d = math.sqrt(nis)
    p_out = 0.0
    if not force and likelihood.kind == "huber" and d > likelihood.huber_k:
        # Huber: beyond k sigma the measurement's weight falls as k/d (R inflated by d/k)
        R = R * (d / likelihood.huber_k)
        Sinv = np.linalg.inv(H @ P @ H.T + R)
    K = P @ H.T @ Sinv
    if consider:
        K[list(consider), :] = 0.0
    dx = K @ y
    IKH = np.eye(N_STATE) - K @ H
    P_new = IKH @ P @ IKH.T + K @ R @ K.T
    if not force and likelihood.kind == "mixture":
        p_out = _outlier_probability(y, S, nis, likelihood)
        # moments of (1 - p) N(x + dx, P_new) + p N(x, P)
        P_new = (1.0 - p_out) * P_new + p_out * P + p_out * (1.0 - p_out) * np.outer(dx, dx)
        dx = (1.0 - p_out) * dx
    return UpdateResult(apply_correction(state, dx, P_new), nis, True, inn, p_out)


def _outlier_probability(y: np.ndarray, S: np.ndarray, nis: float, lk: Likelihood) -> float:
    """Posterior probability that innovation ``y`` (covariance ``S`` if good) is an outlier
    of spread ``lk.outlier_sigma_m`` per axis, prior ``lk.outlier_prob``."""
    if lk.outlier_prob <= 0.0:
        return 0.0
    So = S + lk.outlier_sigma_m**2 * np.eye(len(y))
    nis_o = float(y @ np.linalg.solve(So, y))
    # log of the likelihood ratio outlier / good
    lr = -0.5 * (nis_o - nis) - 0.5 * math.log(float(np.linalg.det(So) / np.linalg.det(S)))
    lo = math.log(lk.outlier_prob / (1.0 - lk.outlier_prob)) + lr
    return 1.0 / (1.0 + math.exp(-lo)) if lo < 50 else 1.0


H_HEIGHT = np.zeros((1, N_STATE))
H_HEIGHT[0, 2] = -1.0
H_HORIZ = np.zeros((2, N_STATE))
H_HORIZ[0, 0] = H_HORIZ[1, 1] = 1.0


def update_height(
    state: FilterState, h_meas_m: float, sigma_m: float, gate: float | None
) -> UpdateResult:
    """Depth gauge: ellipsoidal height of the reference point (geoid sep - depth - lever).

    A 1-D measurement with H = -e_D: the scalar form of :func:`kalman_update` (same Joseph
    covariance, no matrix inverse), since it runs 10 times a second and again in every
    rollback."""
    y = h_meas_m - state.h_m
    P = state.P
    pht = -P[:, 2]  # P H^T
    S = float(P[2, 2]) + sigma_m * sigma_m + MIN_VARIANCE
    nis = y * y / S
    if not math.isfinite(nis) or (gate is not None and nis > gate):
        return UpdateResult(state, nis if math.isfinite(nis) else math.inf, False, (y,))
    K = pht / S
    # (I - K H) P (I - K H)^T + K R K^T with the optimal gain = P - P H^T H P / S
    P_new = P - pht[:, None] * K[None, :]
    return UpdateResult(apply_correction(state, K * y, P_new), nis, True, (y,))


def horizontal_innovation(state: FilterState, lat_rad: float, lon_rad: float) -> np.ndarray:
    """NED north/east offset (m) of a measured position from the estimate."""
    dn, de, _ = geodesy.geodetic_to_ned(
        lat_rad, lon_rad, state.h_m, state.lat_rad, state.lon_rad, state.h_m
    )
    return np.array([float(dn), float(de)])


def update_position(
    state: FilterState,
    lat_rad: float,
    lon_rad: float,
    R: np.ndarray,
    gate: float | None,
    force: bool = False,
    likelihood: Likelihood = GAUSSIAN,
    consider: tuple[int, ...] = (),
) -> UpdateResult:
    """An absolute horizontal fix (USBL, the vehicle's GNSS) of the reference point, with
    its 2x2 covariance ``R`` (north, east; m²)."""
    y = horizontal_innovation(state, lat_rad, lon_rad)
    return kalman_update(state, y, H_HORIZ, R, gate, force=force, likelihood=likelihood,
                         consider=consider)


def current_jacobian(c: tuple[float, float], scale: float) -> np.ndarray:
    """H of the current measured as bottom minus water track ``z`` (corrected with the
    estimated scale and bias): ``z = c - ds c/s - db (c_E, -c_N) + noise``, linearised at
    the estimated current ``c``. (At the measured ``z`` instead, the gain would correlate
    with the measurement's own noise, and the first ping's innovation, the whole current,
    would leak into the scale factor: 1.5 % on a 0.36 m/s current, 6 sigma.)"""
    H = np.zeros((2, N_STATE))
    s = scale if scale != 0.0 else 1.0
    H[0, IDX_CN] = H[1, IDX_CE] = 1.0
    H[0, IDX_S], H[1, IDX_S] = -c[0] / s, -c[1] / s
    H[0, IDX_B], H[1, IDX_B] = -c[1], c[0]
    return H


def update_current(
    state: FilterState, z: tuple[float, float], sigma_mps: float, gate: float | None
) -> UpdateResult:
    """The current measured on one ping: bottom minus water track, both corrected."""
    c = state.current_ned_mps
    H = current_jacobian(c, state.scale)
    y = (z[0] - c[0], z[1] - c[1])
    # the 2-D update in closed form (it runs on every ping, and again in every rollback)
    P = state.P
    pht = P @ H.T  # 10 x 2
    S = H @ pht
    r = sigma_mps * sigma_mps + MIN_VARIANCE
    a, b, d = float(S[0, 0]) + r, float(S[0, 1]), float(S[1, 1]) + r
    det = a * d - b * b
    if not det > 0.0:
        return UpdateResult(state, math.inf, False, y)
    i00, i01, i11 = d / det, -b / det, a / det
    nis = y[0] * (i00 * y[0] + i01 * y[1]) + y[1] * (i01 * y[0] + i11 * y[1])
    if gate is not None and nis > gate:
        return UpdateResult(state, nis, False, y)
    K = pht @ np.array([[i00, i01], [i01, i11]])
    IKH = np.eye(N_STATE) - K @ H
    P_new = IKH @ P @ IKH.T + r * (K @ K.T)
    dx = K @ np.array(y)
    # the position it corrects (integrated on the water track with the current then
    # believed) moves in the state at once, but the solutions show it bled in
    # (bleed_ned_m): no step at the first bottom-track ping, and the smoother, the gates
    # and every later step have the information (a consider update had the smoother lose
    # it: the glider's smoothed track 11.2 m RMS, 3.1 m with it)
    held = state.bleed_ned_m
    new = apply_correction(state, dx, P_new)
    new = replace(new, bleed_ned_m=(held[0] - float(dx[0]), held[1] - float(dx[1]),
                                    held[2] - float(dx[2])))
    return UpdateResult(new, nis, True, y)


def reset_position(
    state: FilterState,
    lat_rad: float,
    lon_rad: float,
    R: np.ndarray,
    vel_error_ne: tuple[float, float] | None = None,
    sigma_vel_mps: float = 0.5,
) -> FilterState:
    """Re-acquire: put the position on a fix and its covariance to the fix's ``R``, keeping
    the other states; cross-covariances with position are dropped (they are no longer
    meaningful). While coasting, ``vel_error_ne`` (the drift of the rejected innovations)
    corrects the held velocity (the current, coasting on the water track), whose variance
    is reset to ``sigma_vel_mps``²."""
    y = horizontal_innovation(state, lat_rad, lon_rad)
    P = state.P.copy()
    P[0:2, :] = 0.0
    P[:, 0:2] = 0.0
    P[0:2, 0:2] = R
    dx = np.zeros(N_STATE)
    dx[0], dx[1] = y[0], y[1]
    if vel_error_ne is not None:
        i, j = (IDX_CN, IDX_CE) if state.mode == "water" else (IDX_VN, IDX_VE)
        for k in (i, j):
            P[k, :] = 0.0
            P[:, k] = 0.0
            P[k, k] = sigma_vel_mps**2
        dx[i], dx[j] = vel_error_ne
    return apply_correction(state, dx, P)


def reopen(state: FilterState, sigmas: dict[int, float]) -> FilterState:
    """Widen error-state components (index -> sigma) to at least that sigma, their
    cross-covariances dropped where widened: what was learnt of them is no longer
    trusted (after a re-acquisition)."""
    P = state.P.copy()
    for i, sigma in sigmas.items():
        if P[i, i] < sigma * sigma:
            P[i, :] = 0.0
            P[:, i] = 0.0
            P[i, i] = sigma * sigma
    return replace(state, P=P)


def reset_height(state: FilterState, h_meas_m: float, sigma_m: float) -> FilterState:
    """Re-acquire the vertical on the depth gauge (its variance, no cross-covariance)."""
    P = state.P.copy()
    P[2, :] = 0.0
    P[:, 2] = 0.0
    P[2, 2] = sigma_m**2 + MIN_VARIANCE
    dx = np.zeros(N_STATE)
    dx[2] = state.h_m - h_meas_m  # dD = -dh
    return replace(apply_correction(state, dx, P), depth_rejects=0)


def sigmas_ned(state: FilterState) -> Vec3:
    P = state.P
    return (
        math.sqrt(max(float(P[0, 0]), 0.0)),
        math.sqrt(max(float(P[1, 1]), 0.0)),
        math.sqrt(max(float(P[2, 2]), 0.0)),
    )


def sigma_speed(state: FilterState) -> float | None:
    """1-sigma (DRMS) of the horizontal velocity the state reports: the held velocity's
    error (coasting: all of it; on the DVL: that sample's noise), and on the DVL the scale's
    and the heading bias's share of ``s Rz(-b) u`` (the current's too on the water track).
    None without a velocity."""
    v = state.vel_ned_mps
    if v is None:
        return None
    P = state.P
    var = float(P[IDX_VN, IDX_VN] + P[IDX_VE, IDX_VE])
    if state.mode in ("bottom", "water"):
        s = state.scale if state.scale != 0.0 else 1.0
        var += (v[0] * v[0] + v[1] * v[1]) * (float(P[IDX_S, IDX_S]) / (s * s)
                                              + float(P[IDX_B, IDX_B]))
        if state.mode == "water":
            var += float(P[IDX_CN, IDX_CN] + P[IDX_CE, IDX_CE])
    return math.sqrt(max(var, 0.0))


def ellipse_covariance(
    sigma_major_m: float, sigma_minor_m: float, orientation_deg: float | None
) -> np.ndarray:
    """The 2x2 (north, east) covariance of a 1-sigma error ellipse, major axis at
    ``orientation_deg`` from true north clockwise (None: a circle of the major)."""
    if orientation_deg is None:
        return np.eye(2) * sigma_major_m**2
    a = math.radians(orientation_deg)
    u = np.array([math.cos(a), math.sin(a)])
    w = np.array([-math.sin(a), math.cos(a)])
    return sigma_major_m**2 * np.outer(u, u) + sigma_minor_m**2 * np.outer(w, w)
