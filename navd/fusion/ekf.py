"""The error-state Kalman filter core: state, propagation, updates, gating.

Nominal state: position in ECEF (integrated like the paper's dead reckoning), the DVL
scale factor ``s`` and the heading bias ``b`` (rad, AHRS heading = true heading + b). The
error state, 7 components, is expressed in the local NED frame at the current position::

    dx = [dN_m, dE_m, dD_m, ds, db_rad, dvN_mps, dvE_mps]       (truth - estimate)

The two velocity errors matter only while coasting (no valid bottom-track sample). With a
water-track velocity (the DVL's water-mass layer) the filter coasts on it plus an
estimated current, ``v = s * Rz(-b) * u_water + c``, and the two errors are those of the
current ``c``, a slow random walk the fixes correct. With neither, it runs a
constant-velocity model whose velocity the fixes correct. While the bottom track is valid
they are held uncorrelated at the DVL's own velocity variance, the error the held velocity
would start coasting with.

The vehicle velocity used for propagation is ``v = s * Rz(-b) * u`` where ``u`` is the
mechanised NED velocity of the reference point (DVL, attitude, mounting, lever arm), so

    d v / d s = Rz(-b) u = v / s,      d v / d b = (v_E, -v_N, 0).

Positions are integrated with the trapezoidal rule between successive velocity samples
and the NED->ECEF rotation at the mid-point (second order). All functions are pure:
``propagate``/``update_*`` return a new :class:`FilterState`, which is what makes rollback
to a measurement's time of validity a matter of keeping old states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from navd import geodesy

Vec3 = tuple[float, float, float]
N_STATE = 7
IDX_S = 3
IDX_B = 4
IDX_VN = 5
IDX_VE = 6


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
    coast_accel_mps2: float = 0.02
    """While coasting (no valid DVL): random-walk acceleration of the true velocity."""
    coast_vz_mps: float = 0.05
    """While coasting: white noise of the vertical velocity (depth rate) used instead."""
    water_vel_mps: float = 0.01
    """White noise of the DVL water-track velocity, per axis (m/s)."""
    current_rw_mps_per_sqrt_s: float = 0.002
    """While coasting on the water track: random walk of the current (m/s/sqrt(s))."""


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
    P: np.ndarray  # 5x5 covariance of the error state
    vel_ned_mps: Vec3 | None = None  # corrected velocity at t (None before the first sample)
    vel_ecef_mps: Vec3 | None = None  # the same in ECEF (the trapezoid's start)
    coasting_since: float | None = None  # t of the last valid DVL sample when coasting
    current_ned_mps: tuple[float, float] | None = None  # estimated current (water track)
    F: np.ndarray | None = None  # error-state transition from the previous step (smoother)
    rejected: tuple[tuple[float, float, float], ...] = ()  # recent rejected fixes (t, dN, dE)
    depth_rejects: int = 0  # consecutive rejected depth measurements
    t_last_fix: float | None = None  # t_valid of the last accepted absolute fix


def make_state(
    t: float,
    lat_rad: float,
    lon_rad: float,
    h_m: float,
    sigma_h_m: float,
    sigma_v_m: float,
    sigma_scale: float,
    sigma_bias_rad: float,
    scale: float = 1.0,
    heading_bias_rad: float = 0.0,
    sigma_vel_mps: float = 0.5,
) -> FilterState:
    P = np.diag(
        [
            sigma_h_m**2,
            sigma_h_m**2,
            sigma_v_m**2,
            sigma_scale**2,
            sigma_bias_rad**2,
            sigma_vel_mps**2,
            sigma_vel_mps**2,
        ]
    )
    return FilterState(
        t=t,
        p_ecef=geodesy.geodetic_to_ecef_f(lat_rad, lon_rad, h_m),
        lat_rad=lat_rad,
        lon_rad=lon_rad,
        h_m=h_m,
        scale=scale,
        heading_bias_rad=heading_bias_rad,
        P=P,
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


def propagate(
    state: FilterState,
    t: float,
    u_ned: Vec3 | None,
    q: ProcessNoise,
    vz_mps: float | None = None,
    u_water: Vec3 | None = None,
    current0: tuple[float, float] | None = None,
    current_sigma_mps: float = 0.5,
) -> FilterState:
    """Move ``state`` to time ``t`` with the mechanised velocity ``u_ned`` valid at ``t``.

    ``vz_mps`` (down, m/s), when given, is the vertical velocity to coast on (the depth
    gauge's rate): the held DVL velocity has no vertical part worth keeping.

    ``u_ned`` None means no valid bottom-track velocity (bottom lock lost, or no DVL).
    With ``u_water`` (the mechanised water-track velocity) the filter coasts on it plus
    the current: the state's, or on entering this mode ``current0`` (the current last
    measured as bottom minus water track) with ``current_sigma_mps``; the current then
    walks by ``q.current_rw_mps_per_sqrt_s``. Without it, at constant velocity, its
    velocity error a random walk of ``q.coast_accel_mps2`` (the position variance grows
    ~ a² t³ / 3). Either way the absolute fixes correct it.
    """
    dt = t - state.t
    if dt <= 0.0:
        if u_ned is None:
            return state
        v = correct_velocity(u_ned, state.scale, state.heading_bias_rad)
        return replace(
            state, vel_ned_mps=v, vel_ecef_mps=None, coasting_since=None, current_ned_mps=None
        )
    F = np.eye(N_STATE)
    current: tuple[float, float] | None = None
    coasting_since: float | None = None
    P0 = state.P
    if u_ned is not None:
        v = correct_velocity(u_ned, state.scale, state.heading_bias_rad)
        s = state.scale if state.scale != 0.0 else 1.0
        F[0, IDX_S] = dt * v[0] / s
        F[1, IDX_S] = dt * v[1] / s
        F[2, IDX_S] = dt * v[2] / s
        F[0, IDX_B] = dt * v[1]
        F[1, IDX_B] = -dt * v[0]
        q_pos = (q.vel_mps * dt) ** 2
        q_head = (v[0] * v[0] + v[1] * v[1]) * (q.heading_rad * dt) ** 2
        Q = np.diag(
            [
                q_pos + q_head,
                q_pos + q_head,
                q_pos,
                q.scale_per_sqrt_s**2 * dt,
                q.bias_rad_per_sqrt_s**2 * dt,
                0.0,
                0.0,
            ]
        )
        # the velocity errors: what coasting would start from (the DVL's own noise)
        P0 = P0.copy()
        P0[IDX_VN:, :] = 0.0
        P0[:, IDX_VN:] = 0.0
        P0[IDX_VN, IDX_VN] = P0[IDX_VE, IDX_VE] = q.vel_mps**2
        vel_ned: Vec3 = v
        # that reset is part of the transition: the velocity errors after the step do not
        # depend on those before it, which the smoother's gain must know
        F_step = F.copy()
        F_step[IDX_VN, IDX_VN] = F_step[IDX_VE, IDX_VE] = 0.0
    elif u_water is not None:
        coasting_since = state.coasting_since if state.coasting_since is not None else state.t
        current = state.current_ned_mps
        F_step = F
        if current is None:  # entering: the velocity errors become the current's
            current = current0 if current0 is not None else (0.0, 0.0)
            P0 = P0.copy()
            P0[IDX_VN:, :] = 0.0
            P0[:, IDX_VN:] = 0.0
            P0[IDX_VN, IDX_VN] = P0[IDX_VE, IDX_VE] = current_sigma_mps**2
            F_step = F.copy()
            F_step[IDX_VN, IDX_VN] = F_step[IDX_VE, IDX_VE] = 0.0
        vw = correct_velocity(u_water, state.scale, state.heading_bias_rad)
        s = state.scale if state.scale != 0.0 else 1.0
        for M in (F, F_step) if F_step is not F else (F,):
            M[0, IDX_S] = dt * vw[0] / s
            M[1, IDX_S] = dt * vw[1] / s
            M[0, IDX_B] = dt * vw[1]
            M[1, IDX_B] = -dt * vw[0]
            M[0, IDX_VN] = dt
            M[1, IDX_VE] = dt
        qc = q.current_rw_mps_per_sqrt_s**2
        q_pos = (q.water_vel_mps * dt) ** 2 + (vw[0] ** 2 + vw[1] ** 2) * (q.heading_rad * dt) ** 2
        Q = np.diag(
            [
                q_pos + qc * dt**3 / 3.0,
                q_pos + qc * dt**3 / 3.0,
                (q.coast_vz_mps * dt) ** 2 if vz_mps is not None else (q.water_vel_mps * dt) ** 2,
                q.scale_per_sqrt_s**2 * dt,
                q.bias_rad_per_sqrt_s**2 * dt,
                qc * dt,
                qc * dt,
            ]
        )
        Q[0, IDX_VN] = Q[IDX_VN, 0] = Q[1, IDX_VE] = Q[IDX_VE, 1] = qc * dt * dt / 2.0
        vel_ned = (
            vw[0] + current[0],
            vw[1] + current[1],
            vz_mps if vz_mps is not None else vw[2],
        )
    else:
        coasting_since = state.coasting_since if state.coasting_since is not None else state.t
        held = state.vel_ned_mps if state.vel_ned_mps is not None else (0.0, 0.0, 0.0)
        F[0, IDX_VN] = dt
        F[1, IDX_VE] = dt
        qa = q.coast_accel_mps2**2
        qz = (q.coast_vz_mps * dt) ** 2
        Q = np.diag(
            [
                qa * dt**3 / 3.0,
                qa * dt**3 / 3.0,
                qz,
                q.scale_per_sqrt_s**2 * dt,
                q.bias_rad_per_sqrt_s**2 * dt,
                qa * dt,
                qa * dt,
            ]
        )
        Q[0, IDX_VN] = Q[IDX_VN, 0] = Q[1, IDX_VE] = Q[IDX_VE, 1] = qa * dt * dt / 2.0
        vel_ned = (held[0], held[1], vz_mps if vz_mps is not None else 0.0)
        F_step = F
    P = F @ P0 @ F.T + Q
    p1, (lat, lon, h), v1e = _integrate(state, dt, vel_ned)
    return replace(
        state,
        t=t,
        p_ecef=p1,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        P=P,
        vel_ned_mps=vel_ned,
        vel_ecef_mps=v1e,
        coasting_since=coasting_since,
        current_ned_mps=current,
        F=F_step,
    )


def apply_correction(state: FilterState, dx: np.ndarray, P: np.ndarray) -> FilterState:
    """Fold an error-state estimate ``dx`` into the nominal state; reset the error."""
    p, lat, lon, h = _move(state, (float(dx[0]), float(dx[1]), float(dx[2])))
    P = 0.5 * (P + P.T)
    vel = state.vel_ned_mps
    vel_e = state.vel_ecef_mps
    dvn, dve = float(dx[IDX_VN]), float(dx[IDX_VE])
    current = state.current_ned_mps
    if vel is not None and state.coasting_since is not None and (dvn or dve):
        vel = (vel[0] + dvn, vel[1] + dve, vel[2])
        vel_e = geodesy.mat_vec(geodesy.ned_to_ecef_matrix_t(lat, lon), vel)
        if current is not None:  # water track: the velocity error is the current's
            current = (current[0] + dvn, current[1] + dve)
    return replace(
        state,
        p_ecef=p,
        lat_rad=lat,
        lon_rad=lon,
        h_m=h,
        scale=state.scale + float(dx[IDX_S]),
        heading_bias_rad=state.heading_bias_rad + float(dx[IDX_B]),
        P=P,
        vel_ned_mps=vel,
        vel_ecef_mps=vel_e,
        current_ned_mps=current,
    )


@dataclass(frozen=True)
class UpdateResult:
    state: FilterState
    nis: float  # normalised innovation squared
    accepted: bool
    innovation: tuple[float, ...]


def kalman_update(
    state: FilterState,
    y: np.ndarray,
    H: np.ndarray,
    R: np.ndarray,
    gate: float | None,
    force: bool = False,
    huber_k: float | None = None,
) -> UpdateResult:
    """A linear update of the error state with innovation ``y`` (measured - predicted).

    Rejected (state unchanged) when the normalised innovation squared exceeds ``gate``
    unless ``force``; down-weighted beyond ``huber_k`` sigma. Joseph form for the
    covariance.
    """
    P = state.P
    S = H @ P @ H.T + R
    try:
        Sinv = np.linalg.inv(S)
    except np.linalg.LinAlgError:
        return UpdateResult(state, math.inf, False, tuple(float(v) for v in y))
    nis = float(y @ Sinv @ y)
    if not math.isfinite(nis):
        return UpdateResult(state, math.inf, False, tuple(float(v) for v in y))
    if gate is not None and nis > gate and not force:
        return UpdateResult(state, nis, False, tuple(float(v) for v in y))
    d = math.sqrt(nis)
    if huber_k is not None and d > huber_k and not force:
        # Huber: beyond k sigma the measurement's weight falls as k/d (R inflated by d/k),
        # so a mid-size outlier the gate cannot tell from noise pulls less
        R = R * (d / huber_k)
        Sinv = np.linalg.inv(H @ P @ H.T + R)
    K = P @ H.T @ Sinv
    dx = K @ y
    IKH = np.eye(N_STATE) - K @ H
    P_new = IKH @ P @ IKH.T + K @ R @ K.T
    return UpdateResult(apply_correction(state, dx, P_new), nis, True, tuple(float(v) for v in y))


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
    S = float(P[2, 2]) + sigma_m * sigma_m
    nis = y * y / S
    if not math.isfinite(nis) or (gate is not None and nis > gate):
        return UpdateResult(state, nis if math.isfinite(nis) else math.inf, False, (y,))
    K = pht / S
    KP = np.outer(K, pht)
    P_new = P - KP - KP.T + S * np.outer(K, K)  # (I - K H) P (I - K H)^T + K R K^T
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
    sigma_m: float,
    gate: float | None,
    force: bool = False,
    huber_k: float | None = None,
) -> UpdateResult:
    """An absolute horizontal fix (USBL) of the reference point."""
    y = horizontal_innovation(state, lat_rad, lon_rad)
    R = np.diag([sigma_m**2, sigma_m**2])
    return kalman_update(state, y, H_HORIZ, R, gate, force=force, huber_k=huber_k)


def reset_position(
    state: FilterState,
    lat_rad: float,
    lon_rad: float,
    sigma_m: float,
    vel_error_ne: tuple[float, float] | None = None,
    sigma_vel_mps: float = 0.5,
) -> FilterState:
    """Re-acquire: put the position on a fix and its variance to the fix's, keeping the
    other states; cross-covariances with position are dropped (they are no longer
    meaningful). While coasting, ``vel_error_ne`` (the drift of the rejected innovations)
    corrects the held velocity, whose variance is reset to ``sigma_vel_mps``²."""
    y = horizontal_innovation(state, lat_rad, lon_rad)
    P = state.P.copy()
    P[0:2, :] = 0.0
    P[:, 0:2] = 0.0
    P[0, 0] = P[1, 1] = sigma_m**2
    dx = np.zeros(N_STATE)
    dx[0], dx[1] = y[0], y[1]
    if vel_error_ne is not None:
        P[IDX_VN:, :] = 0.0
        P[:, IDX_VN:] = 0.0
        P[IDX_VN, IDX_VN] = P[IDX_VE, IDX_VE] = sigma_vel_mps**2
        dx[IDX_VN], dx[IDX_VE] = vel_error_ne
    return apply_correction(state, dx, P)


def reset_height(state: FilterState, h_meas_m: float, sigma_m: float) -> FilterState:
    """Re-acquire the vertical on the depth gauge (its variance, no cross-covariance)."""
    P = state.P.copy()
    P[2, :] = 0.0
    P[:, 2] = 0.0
    P[2, 2] = sigma_m**2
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
