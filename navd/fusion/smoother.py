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

A dive's steps are many (24 h at 5 Hz: 432,000, each two states with their 10 x 10
covariances and the transition): :class:`SmootherSteps` keeps them in a temporary file, in
compressed chunks, and runs the backward pass from it chunk by chunk, so what a replay
holds in memory does not grow with the dive; the states come back bit for bit (pickle),
so the smoothed track is the same to the last byte as the one made in memory.
"""

from __future__ import annotations

import pickle
import tempfile
import zlib
from collections.abc import Callable, Iterator, Sequence
from typing import IO, Any, Generic, TypeVar

import numpy as np

from navd import geodesy
from navd.fusion.ekf import IDX_B, IDX_S, N_STATE, FilterState, apply_correction, replace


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


def rts_step(xf: FilterState, xp1: FilterState, xs1: FilterState) -> FilterState:
    """One backward step: the smoothed state at k from its posterior ``xf``, the prior of
    step k+1 ``xp1`` (``xp1.F`` the transition from k to k+1) and the smoothed k+1."""
    F = xp1.F if xp1.F is not None else np.eye(N_STATE)
    Pp = xp1.P
    try:  # C = P_k|k F' P_k+1|k^-1, from P_k+1|k C' = F P_k|k (symmetric)
        C = np.linalg.solve(Pp, F @ xf.P).T
    except np.linalg.LinAlgError:  # a state configured as exact: no gain for it
        C = xf.P @ F.T @ np.linalg.pinv(Pp, hermitian=True)
    dx = C @ state_difference(xs1, xp1)
    P = xf.P + C @ (xs1.P - Pp) @ C.T
    return unbled(apply_correction(xf, dx, P))


def unbled(s: FilterState) -> FilterState:
    """The smoothed track shows every correction where it belongs: nothing bled in."""
    return s if s.bleed_ned_m == _NO_BLEED else replace(s, bleed_ned_m=_NO_BLEED)


_NO_BLEED = (0.0, 0.0, 0.0)


def rts_smooth(
    priors: Sequence[FilterState], posteriors: Sequence[FilterState]
) -> list[FilterState]:
    """Smoothed states, one per step. ``priors[k].F`` is the transition from k-1 to k."""
    n = len(posteriors)
    if n == 0:
        return []
    out: list[FilterState] = [unbled(posteriors[-1])] * n
    for k in range(n - 2, -1, -1):
        out[k] = rts_step(posteriors[k], priors[k + 1], out[k + 1])
    return out


T = TypeVar("T")
#: steps per chunk of the temporary file (what is held in memory while filling it)
CHUNK_STEPS = 256
#: one final step: the prior (after propagation, with its transition F), the posterior
#: (after the step's measurements) and the step's propagation input (the filter's own)
FinalStep = tuple[FilterState, FilterState, Any]


class _Spool:
    """Chunks of pickled objects in an unnamed temporary file (zlib level 1): written in
    order, read back by index."""

    def __init__(self, directory: str | None) -> None:
        self._dir = directory
        self._f: IO[bytes] | None = None
        self.index: list[tuple[int, int, int]] = []  # (offset, length, items) per chunk
        self.bytes = 0

    def write(self, items: list[Any]) -> None:
        blob = zlib.compress(pickle.dumps(items, protocol=pickle.HIGHEST_PROTOCOL), 1)
        if self._f is None:
            self._f = tempfile.TemporaryFile(  # noqa: SIM115 - closed in close()
                prefix="navd-smoother-", dir=self._dir)
        self._f.seek(self.bytes)
        self._f.write(blob)
        self.index.append((self.bytes, len(blob), len(items)))
        self.bytes += len(blob)

    def read(self, i: int) -> list[Any]:
        off, length, _n = self.index[i]
        assert self._f is not None
        self._f.seek(off)
        items: list[Any] = pickle.loads(zlib.decompress(self._f.read(length)))
        return items

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
        self.index = []
        self.bytes = 0


class SmootherSteps(Generic[T]):
    """The filter's final steps, as the RTS pass needs them, held in a temporary file
    (module doc): :meth:`append` one step at a time in order; iterating gives them back
    (prior, posterior, input) in order; :meth:`smoothed` runs the backward pass from the
    file and yields ``convert(smoothed state, input)`` per step, in time order. What stays
    in memory: one chunk of ``chunk_steps`` steps being filled (or read), the chunks'
    offsets, and while smoothing one chunk of converted results; the file is removed when
    the object is closed or collected. ``directory``: where the file goes (default
    ``$TMPDIR``)."""

    def __init__(self, chunk_steps: int | None = None, directory: str | None = None) -> None:
        self.chunk_steps = CHUNK_STEPS if chunk_steps is None else chunk_steps
        self._dir = directory
        self._steps = _Spool(directory)
        self._buf: list[FinalStep] = []

    def append(self, prior: FilterState, posterior: FilterState, dvl: Any) -> None:
        self._buf.append((prior, posterior, dvl))
        if len(self._buf) >= self.chunk_steps:
            self._steps.write(self._buf)
            self._buf = []

    def __len__(self) -> int:
        return sum(n for _o, _l, n in self._steps.index) + len(self._buf)

    def __bool__(self) -> bool:
        return bool(self._buf) or bool(self._steps.index)

    def _chunk(self, i: int) -> list[FinalStep]:
        return self._buf if i == len(self._steps.index) else self._steps.read(i)

    def __iter__(self) -> Iterator[FinalStep]:
        for i in range(len(self._steps.index) + 1):
            yield from self._chunk(i)

    @property
    def spilled_bytes(self) -> int:
        """Size of the temporary file (compressed steps)."""
        return self._steps.bytes

    def smoothed(self, convert: Callable[[FilterState, Any], T]) -> Iterator[T]:
        """The RTS pass over every step appended (:func:`rts_step`, the same arithmetic as
        :func:`rts_smooth`): ``convert(state, input)`` of each smoothed step, in time
        order. The backward pass runs from the last chunk to the first, each chunk's
        results spilled to a second temporary file, which is then read forward."""
        out = _Spool(self._dir)
        try:
            nxt: tuple[FilterState, FilterState] | None = None  # prior, smoothed of k+1
            for i in range(len(self._steps.index), -1, -1):
                steps = self._chunk(i)
                res: list[T] = []
                for prior, post, dvl in reversed(steps):
                    s = unbled(post) if nxt is None else rts_step(post, nxt[0], nxt[1])
                    res.append(convert(s, dvl))
                    nxt = (prior, s)
                if res:
                    res.reverse()
                    out.write(res)
            for j in range(len(out.index) - 1, -1, -1):
                yield from out.read(j)
        finally:
            out.close()

    def close(self) -> None:
        """Drop every step (and the file)."""
        self._steps.close()
        self._buf = []


__all__ = ["IDX_B", "IDX_S", "SmootherSteps", "rts_smooth", "rts_step", "state_difference"]
