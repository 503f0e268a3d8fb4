"""Cubic splines through a motion's frames, with the linear system factorised once per time base.

`Trajectory.at` builds a scipy CubicSpline (not-a-knot) for every call; styling interpolates
many different poses on the same input times, so `FrameSpline` factorises the spline's
tridiagonal system once for those times (a sparse LU, SuperLU) and then gives the values of
`Trajectory(times, values).at(t)`: the same equations, equal to rounding (the factorisation
differs from LAPACK's gtsv, which scipy calls, and the cubic is summed by Horner's rule).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.interpolate import CubicSpline
from scipy.sparse.linalg import splu


class FrameSpline:
    """Not-a-knot cubic splines through values on fixed, strictly increasing frame times."""

    def __init__(self, times: np.ndarray) -> None:
        x = np.asarray(times, dtype=float)
        self.times = x
        self.dx = np.diff(x)[:, None]
        self._lu = None
        if len(x) > 3:  # scipy treats 2 and 3 points apart; those go to scipy itself
            dx = self.dx[:, 0]
            lower, upper = np.empty(len(x) - 1), np.empty(len(x) - 1)
            diag = np.empty(len(x))
            diag[1:-1] = 2 * (dx[:-1] + dx[1:])
            upper[1:], lower[:-1] = dx[:-1], dx[1:]
            diag[0], upper[0] = dx[1], x[2] - x[0]
            diag[-1], lower[-1] = dx[-2], x[-1] - x[-3]
            self._lu = splu(sparse.diags([lower, diag, upper], [-1, 0, 1], format="csc"))

    def _slopes(self, values: np.ndarray, chords: np.ndarray) -> np.ndarray:
        """The spline's first derivative at every frame (frames, columns), as scipy solves for
        it; `chords` are the slopes between consecutive frames."""
        x, dxr, slope = self.times, self.dx, chords
        b = np.empty(values.shape, order="F")  # column-major, as SuperLU solves (faster)
        b[1:-1] = 3 * (dxr[1:] * slope[:-1] + dxr[:-1] * slope[1:])
        d = x[2] - x[0]
        b[0] = ((dxr[0] + 2 * d) * dxr[1] * slope[0] + dxr[0] ** 2 * slope[1]) / d
        d = x[-1] - x[-3]
        b[-1] = (dxr[-1] ** 2 * slope[-2] + (2 * d + dxr[-1]) * dxr[-2] * slope[-1]) / d
        return np.ascontiguousarray(self._lu.solve(b))  # back to C order for what follows

    def __call__(self, values: np.ndarray, at: np.ndarray) -> np.ndarray:
        """The spline through `values` (frames, columns) evaluated at times `at`, clipped to the
        frames' span (as Trajectory.at)."""
        x = self.times
        t = np.clip(np.asarray(at, dtype=float), x[0], x[-1])
        if self._lu is None:
            return CubicSpline(x, values, axis=0)(t)
        y = np.asarray(values, dtype=float)
        dxr = self.dx
        slope = np.diff(y, axis=0) / dxr
        s = self._slopes(y, slope)
        cubic = (s[:-1] + s[1:] - 2 * slope) / dxr  # scipy's CubicHermiteSpline coefficients
        c0, c1 = cubic / dxr, (slope - s[:-1]) / dxr - cubic
        k = np.clip(np.searchsorted(x, t, side="right") - 1, 0, len(x) - 2)
        u = (t - x[k])[:, None]
        out = np.take(c0, k, axis=0)  # Horner's rule, in place
        for coefficient in (c1, s, y):
            out *= u
            out += np.take(coefficient, k, axis=0)
        return out
