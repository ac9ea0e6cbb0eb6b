"""The posterior Cramér-Rao bound of a simulated dive: the filter's Kalman covariance run
along the TRUE trajectory, with the simulator's TRUE noise, the fixes' real delays and the
filter's own priors (issue 15).

The covariance recursion is the filter's own (``navd.fusion.ekf.transition`` for F and Q,
the same measurement models), linearised at the truth instead of the estimate, and fed the
messages the capture holds, in the order they arrived, through the filter's own rollback
history (``navd.fusion.history.History`` of covariance matrices): so "with real delays" is
exactly what a causal filter can know at each DVL step, and "zero delay" (each fix
applied when it was valid) is the same run with every fix moved to its time of validity.
The smoothed bound is the RTS covariance recursion over the zero-delay steps. Outliers
carry no information here (as if known): the bound is of an estimator that rejects them
all and keeps every good fix.

The bound is horizontal: ``sqrt(P_NN + P_EE)`` at each DVL step, the RMS error an unbiased
estimator cannot beat on average there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.messages import Depth, DvlVelocity, UsblFix
from navd.config import FusionConfig
from navd.fusion import ekf
from navd.fusion.filter import process_noise
from navd.fusion.history import History, Measurement

_D2R = math.pi / 180.0


@dataclass(frozen=True)
class TruthPath:
    """The truth at the DVL steps: time, NED velocity of the reference point."""

    t: np.ndarray
    vel_ned: np.ndarray  # (n, 3)



@dataclass(frozen=True)
class Fix:
    t_valid: float
    t_rx: float
    slant_m: float
    outlier: bool
    sigma_m: float  # the true sigma per axis (the simulator's, the noise schedule included)


@dataclass(frozen=True)
class Bound:
    """Per DVL step: time, horizontal bound with real delays, with zero delay, smoothed."""

    t: np.ndarray
    delayed: np.ndarray
    zero_delay: np.ndarray
    smoothed: np.ndarray

    def rms(self, which: str, t_from: float = -math.inf) -> float:
        v: np.ndarray = getattr(self, which)
        keep = self.t >= t_from
        return float(np.sqrt(np.mean(v[keep] ** 2))) if keep.any() else math.nan

    def at(self, which: str, t: np.ndarray) -> np.ndarray:
        """The bound at the solution times ``t`` (nearest step)."""
        v: np.ndarray = getattr(self, which)
        i = np.clip(np.searchsorted(self.t, t - 1e-6), 0, len(self.t) - 1)
        return v[i]


@dataclass(frozen=True)
class _Step:
    mode: str
    v: tuple[float, float, float]  # corrected velocity the position integrates
    vz_gauge: bool
    heading_sigma_rad: float | None


def _steps_of(
    msgs: Sequence[Any], truth: TruthPath, current: tuple[float, float], water: bool
) -> list[tuple[float, float, _Step, bool]]:
    """(t_rx, t_valid, step, current measured) per bottom-track DVL message."""
    pings = []
    last_water: tuple[float, bool] | None = None
    for m in msgs:
        if not isinstance(m, DvlVelocity):
            continue
        if m.kind == "water":
            last_water = (m.t_valid, m.vel_mps is not None)
        elif m.kind == "bottom":
            w_ok = (water and last_water is not None and last_water[1]
                    and abs(last_water[0] - m.t_valid) <= 0.5)
            pings.append((m.t_rx, m.t_valid, m.vel_mps is not None, w_ok))
    tv = np.array([p[1] for p in pings])
    vel = np.stack([np.interp(tv, truth.t, truth.vel_ned[:, k]) for k in range(3)], axis=1)
    out = []
    for (t_rx, t_valid, bottom, w_ok), v3 in zip(pings, vel.tolist(), strict=True):
        v = (v3[0], v3[1], v3[2])
        if bottom:
            out.append((t_rx, t_valid, _Step("bottom", v, False, None), w_ok))
        elif w_ok:
            vw = (v[0] - current[0], v[1] - current[1], v[2])
            out.append((t_rx, t_valid, _Step("water", vw, True, None), False))
        else:
            out.append((t_rx, t_valid, _Step("coast", v, True, None), False))
    return out


def _update(cov: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The Kalman covariance update, ``P - P H' S^-1 H P``."""
    pht = cov @ H.T
    S = H @ pht + R + ekf.MIN_VARIANCE * np.eye(len(R))
    out: np.ndarray = cov - pht @ np.linalg.solve(S, pht.T)
    return 0.5 * (out + out.T)


def _update_depth(cov: np.ndarray, r: float) -> np.ndarray:
    pht = -cov[:, 2]
    out: np.ndarray = cov - np.outer(pht, pht) / (cov[2, 2] + r + ekf.MIN_VARIANCE)
    return out


def compute(
    msgs: Sequence[Any],
    truth: TruthPath,
    fixes: Sequence[Fix],
    f: FusionConfig,
    scale_true: float,
    current_true: tuple[float, float],
    geoid_sep_m: float = 0.0,
) -> Bound:
    """The bound of one capture (module docstring). ``msgs``: its decoded messages in
    arrival order (the DVL and depth messages give the steps and the depth updates);
    ``fixes``: the vehicle's fixes with their true slant range, sigma and outlier flag;
    ``f``: the filter's tuning, holding the true noise and the filter's priors."""
    q = process_noise(f)
    steps = _steps_of(msgs, truth, current_true, f.water_track)
    depth_t = [(m.t_rx, m.t_valid) for m in msgs if isinstance(m, Depth) and m.depth_m is not None]
    good = [x for x in fixes if not x.outlier]
    if not good or not steps:
        raise ValueError("no fixes or no DVL steps: nothing to bound")
    first = min(good, key=lambda x: x.t_rx)  # the filter starts on a good fix (confirmed)
    sh = max(first.sigma_m, f.usbl_sigma_min_m)
    P0 = ekf.make_state(
        first.t_valid, 0.0, 0.0, 0.0, sh, max(3.0 * f.depth_sigma_m, 0.01),
        f.scale_sigma0, f.heading_bias_sigma0_deg * _D2R,
        sigma_vel_mps=f.coast_vel_sigma0_mps,
        sigma_drift_radps=f.heading_drift_sigma0_deg_per_h * _D2R / 3600.0,
        sigma_current_mps=f.current_sigma0_mps,
    ).P
    r_depth = f.depth_sigma_m**2
    r_cur = np.eye(2) * (f.dvl_sigma_mps**2 + f.water_sigma_mps**2)
    h_cur = ekf.current_jacobian(current_true, scale_true)

    def transition(dt: float, st: _Step) -> tuple[np.ndarray, np.ndarray]:
        return ekf.transition(dt, st.mode, st.v, scale_true, q, st.heading_sigma_rad,
                              st.vz_gauge)

    def apply(cov: np.ndarray, kind: str, payload: Any) -> np.ndarray:
        if kind == "depth":
            return _update_depth(cov, r_depth)
        if kind == "current":
            return _update(cov, h_cur, r_cur)
        s = max(payload, f.usbl_sigma_min_m)
        return _update(cov, ekf.H_HORIZ, np.eye(2) * s * s)

    later = [x for x in good if x is not first]
    # --- zero delay: every measurement at its time of validity, in time order
    events: list[tuple[float, int, str, Any]] = []
    for _t_rx, tv, st, cur in steps:
        events.append((tv, 0, "step", (st, cur)))
    events += [(tv, 1, "depth", None) for _t, tv in depth_t]
    events += [(x.t_valid, 1, "fix", x.sigma_m) for x in later]
    events.sort(key=lambda e: (e[0], e[1]))
    cov, t_prev = P0, first.t_valid
    zt: list[float] = []
    zb: list[float] = []
    priors: list[tuple[np.ndarray, np.ndarray]] = []  # (P_k|k-1, F_k)
    posts: list[np.ndarray] = []
    for tv, _o, kind, payload in events:
        if tv <= first.t_valid:
            continue
        if kind == "step":
            st, cur = payload
            if zt:
                posts.append(cov)
                zb.append(math.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)))
            F, Q = transition(tv - t_prev, st)
            cov = F @ cov @ F.T + Q
            priors.append((cov, F))
            t_prev = tv
            zt.append(tv)
            if cur:
                cov = apply(cov, "current", None)
        elif zt:
            cov = apply(cov, kind, payload)
    posts.append(cov)
    zb.append(math.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)))
    zero = dict(zip(zt, zb, strict=True))

    # --- real delays: in arrival order through the filter's rollback history, until the
    # last fix has arrived (after it, both runs hold the same measurements)
    t_end = max(x.t_rx for x in good) + 1.0

    hist_events: list[tuple[float, int, str, float, Any]] = []
    for t_rx, tv, st, cur in steps:
        if t_rx <= t_end:
            hist_events.append((t_rx, 1, "step", tv, (st, cur)))
    hist_events += [(t_rx, 0, "depth", tv, None) for t_rx, tv in depth_t if t_rx <= t_end]
    hist_events += [(x.t_rx, 0, "fix", x.t_valid, x.sigma_m) for x in later]
    hist_events.sort(key=lambda e: (e[0], e[1]))

    def h_prop(state: tuple[float, np.ndarray], t: float, st: _Step | None) -> tuple:
        dt = t - state[0]
        if st is None or dt <= 0:
            return (t, state[1])
        F, Q = transition(dt, st)
        return (t, F @ state[1] @ F.T + Q)

    def h_apply(state: tuple[float, np.ndarray], m: Measurement) -> tuple:
        return (state[0], apply(state[1], m.kind, m.payload))

    hist: History[Any] = History((first.t_valid, P0), first.t_valid, h_prop, h_apply,
                                 f.history_s + 30.0)
    delayed: dict[float, float] = {}
    for t_arr, _o, kind, tv, payload in hist_events:
        if tv <= first.t_valid:
            continue  # before the start (what arrived before it is buffered, not lost)
        if kind == "step":
            st, cur = payload
            hist.add_step(tv, st)
            if cur:
                hist.add_measurement(tv, "current", None)
            if t_arr >= first.t_rx:  # a solution the filter gives
                c = hist.state[1]
                delayed[tv] = math.sqrt(max(c[0, 0] + c[1, 1], 0.0))
        else:
            hist.add_measurement(tv, kind, payload)
    t_first_sol = min(delayed) if delayed else first.t_rx
    t = np.array([x for x in zt if x >= t_first_sol])
    sm = dict(zip(zt, _smoothed(priors, posts), strict=True))
    return Bound(
        t=t,
        delayed=np.array([delayed.get(x, zero[x]) for x in t.tolist()]),
        zero_delay=np.array([zero[x] for x in t.tolist()]),
        smoothed=np.array([sm[x] for x in t.tolist()]),
    )


def _smoothed(priors: list[tuple[np.ndarray, np.ndarray]], posts: list[np.ndarray]) -> list[float]:
    """RTS covariance recursion: horizontal bound per step."""
    n = len(posts)
    Ps = posts[-1]
    out = [0.0] * n
    out[-1] = math.sqrt(Ps[0, 0] + Ps[1, 1])
    for k in range(n - 2, -1, -1):
        Pf = posts[k]
        Pp, F = priors[k + 1]
        try:  # C = Pf F' Pp^-1, from Pp C' = F Pf (Pp symmetric)
            C = np.linalg.solve(Pp, F @ Pf).T
        except np.linalg.LinAlgError:
            C = Pf @ F.T @ np.linalg.pinv(Pp, hermitian=True)
        Ps = Pf + C @ (Ps - Pp) @ C.T
        out[k] = math.sqrt(max(Ps[0, 0] + Ps[1, 1], 0.0))
    return out


def fixes_of(msgs: Sequence[Any], usbl_rows: Sequence[dict[str, str]], beacon: int) -> list[Fix]:
    """The vehicle's decoded fixes joined (by time of validity) with the simulator's truth
    rows: slant range, sigma, outlier flag."""
    rows = {round(float(r["t_valid_unix"]), 3): r for r in usbl_rows}
    out = []
    for m in msgs:
        if isinstance(m, UsblFix) and m.beacon_id == beacon:
            r = rows.get(round(m.t_valid, 3))
            if r is None:
                continue
            out.append(Fix(m.t_valid, m.t_rx, float(r["slant_range_m"]), r["outlier"] == "True",
                           float(r["sigma_h_m"])))
    return out
