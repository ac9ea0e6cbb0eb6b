"""Rauch-Tung-Striebel fixed-interval smoother over the filter's final steps.

For replays: a forward pass (the filter) records, for every step k, the prior (after
propagation, with the transition F_k from step k-1) and the posterior (after the step's
measurements). The backward pass::

    C_k   = P_k|k F_{k+1}^T P_{k+1|k}^-1
    x_k|N = x_k|k (+) C_k (x_{k+1|N} (-) x_{k+1|k})
    P_k|N = P_k|k + C_k (P_{k+1|N} - P_{k+1|k}) C_k^T

where (+)/(-) add/subtract an error-state vector (NED position at the step, scale, bias,
drift, held velocity, current) to/from a nominal state. The pseudo-inverse stands in for
the inverse when the prior covariance is singular (a state configured as exact).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from navd import geodesy
from navd.fusion.ekf import IDX_B, IDX_S, N_STATE, FilterState, apply_correction


def state_difference(a: FilterState, b: FilterState) -> np.ndarray:
    """``a (-) b`` as an error-state vector in the NED frame at ``b``."""
    r = geodesy.ned_to_ecef_matrix_t(b.lat_rad, b.lon_rad)
    d = (a.p_ecef[0] - b.p_ecef[0], a.p_ecef[1] - b.p_ecef[1], a.p_ecef[2] - b.p_ecef[2])
    # R^T d: ECEF -> NED
    dn = r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2]
    de = r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2]
    dd = r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2]
    va = a.vel_ned_mps or (0.0, 0.0, 0.0)
    vb = b.vel_ned_mps or (0.0, 0.0, 0.0)
    ca, cb = a.current_ned_mps, b.current_ned_mps
    return np.array(
        [
            dn,
            de,
            dd,
            a.scale - b.scale,
            a.heading_bias_rad - b.heading_bias_rad,
            a.heading_drift_radps - b.heading_drift_radps,
            va[0] - vb[0],
            va[1] - vb[1],
            ca[0] - cb[0],
            ca[1] - cb[1],
        ],
        dtype=float,
    )


def rts_smooth(
    priors: Sequence[FilterState], posteriors: Sequence[FilterState]
) -> list[FilterState]:
    """Smoothed states, one per step. ``priors[k].F`` is the transition from k-1 to k."""
    n = len(posteriors)
    if n == 0:
        return []
    out: list[FilterState] = [posteriors[-1]] * n
    eye = np.eye(N_STATE)
    for k in range(n - 2, -1, -1):
        xf, xp1, xs1 = posteriors[k], priors[k + 1], out[k + 1]
        F = xp1.F if xp1.F is not None else eye
        Pp = xp1.P
        try:  # C = P_k|k F' P_k+1|k^-1, from P_k+1|k C' = F P_k|k (symmetric)
            C = np.linalg.solve(Pp, F @ xf.P).T
        except np.linalg.LinAlgError:  # a state configured as exact: no gain for it
            C = xf.P @ F.T @ np.linalg.pinv(Pp, hermitian=True)
        dx = C @ state_difference(xs1, xp1)
        P = xf.P + C @ (xs1.P - Pp) @ C.T
        out[k] = apply_correction(xf, dx, P)
    return out


__all__ = ["IDX_B", "IDX_S", "rts_smooth", "state_difference"]
