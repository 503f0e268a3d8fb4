"""The spatial amplitude transform: how far each joint group swings from its period's chord.

For category i and a basic period with time normalised to t ∈ [0, 1], the chord is the straight
line θ(0)(1 − t) + θ(1)t between the period's start and end pose, and

    d = max_t ‖θ(t) − chord(t)‖        (method.md, eq. 5; Euclidean over the category's joints)

Applying a ratio r = d_E/d_N to a new motion: θ_gen = chord + r·(θ − chord) (eq. 6), with the
chord through the *new* motion's own period endpoints, so every period keeps its start and end
pose and the styled motion stays continuous. Blends and intensity multiply ratios as powers:
r = Π_e r_e^w_e (intensity 0 gives 1, never a negative ratio).

One decision beyond the paper: straight chords meet at a corner at every period boundary, so
chord + r·(θ − chord) jumps in velocity there by (1 − r) times the change of chord slope (a
kink the servos feel as a torque spike). The chord used here is the monotone cubic (PCHIP)
through the period endpoints: the straight chord itself for a single period, the same
endpoints always, and smooth across boundaries. At the motion's first and last pose the chord
starts and ends at rest, as a gesture (and a capture's idle start) does, instead of PCHIP's
extrapolated end slope: otherwise the motion, still at rest while the chord has already set
off, deviates backwards, and a ratio above 1 throws the limb the wrong way at the start (into
the body). The chord depends on the period endpoints only, so scaling is exact. Learning
measures d from the same curve.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy import sparse

from styler.robot.arm import CATEGORIES, CATEGORY_INDEX, JOINTS

MIN_AMPLITUDE = 1e-3
"""Chord deviation (rad) below which a category counts as still: its ratio is 1."""

RATIO_CAP = 4.0
"""Largest amplitude ratio (and inverse) learned: beyond it a capture pair says more about a
still neutral take than about the emotion."""


MEMBERS = np.array([[j in idx for idx in CATEGORY_INDEX.values()] for j in range(len(JOINTS))],
                   dtype=float)
"""(joints, categories): 1 where the joint is in the category (sums squares per category)."""


def chords(times: np.ndarray, positions: np.ndarray, bounds: np.ndarray,
           basis: sparse.csr_matrix | None = None) -> np.ndarray:
    """Per frame, the chord of its basic period through the period endpoints (see above);
    `basis`, if given, is `hermite_basis(times[bounds], times)` (the chord depends on the
    positions at the bounds only: kept, it serves any positions on the same frames)."""
    if len(bounds) == 2:
        t = (times - times[0]) / (times[-1] - times[0])
        return positions[0] * (1 - t)[:, None] + positions[-1] * t[:, None]
    knots, values = times[bounds], positions[bounds]
    return hermite(knots, values, pchip_slopes(knots, values), times, basis)


def pchip_slopes(knots: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The monotone (Fritsch–Carlson, as scipy's PchipInterpolator) slopes at the interior
    knots, 0 at the first and last (the chord starts and ends at rest)."""
    h = np.diff(knots)[:, None]
    m = np.diff(values, axis=0) / h
    slopes = np.zeros_like(values, dtype=float)
    if len(knots) < 3:
        return slopes
    w1, w2 = 2 * h[1:] + h[:-1], h[1:] + 2 * h[:-1]
    flat = (np.sign(m[1:]) != np.sign(m[:-1])) | (m[1:] == 0) | (m[:-1] == 0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        mean = (w1 / m[:-1] + w2 / m[1:]) / (w1 + w2)
        slopes[1:-1] = np.where(flat, 0.0, 1.0 / mean)
    return slopes


def hermite_basis(knots: np.ndarray, times: np.ndarray) -> sparse.csr_matrix:
    """The cubic Hermite curve on `knots` at `times` as a linear map: (times, 2·knots), applied
    to the knot values stacked over the knot slopes. It depends on no values (kept per
    motion); each row holds the weights of its interval's two ends, value before slope."""
    k = np.clip(np.searchsorted(knots, times, side="right") - 1, 0, len(knots) - 2)
    h = (knots[k + 1] - knots[k])[:, None]
    u = (times - knots[k])[:, None] / h
    u2, u3 = u * u, u * u * u
    weights = np.hstack([2 * u3 - 3 * u2 + 1, (u3 - 2 * u2 + u) * h, 3 * u2 - 2 * u3,
                         (u3 - u2) * h])
    k = k.astype(np.int32)  # sparse's own index type: no conversion on construction
    columns = np.stack([k, len(knots) + k, k + 1, len(knots) + k + 1], axis=1)
    rows = np.arange(0, weights.size + 1, 4, dtype=np.int32)
    return sparse.csr_matrix((weights.ravel(), columns.ravel(), rows),
                             shape=(len(times), 2 * len(knots)))


def hermite(knots: np.ndarray, values: np.ndarray, slopes: np.ndarray,
            times: np.ndarray, basis: sparse.csr_matrix | None = None) -> np.ndarray:
    """The cubic Hermite curve through (knots, values) with `slopes` there, at `times`
    (as scipy's CubicHermiteSpline, evaluated in one vectorised pass); `basis`, if given, is
    `hermite_basis(knots, times)`."""
    b = hermite_basis(knots, times) if basis is None else basis
    return b @ np.concatenate([values, slopes])


def deviations(times: np.ndarray, positions: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """d per (period, category): the largest distance from the period's chord (rad)."""
    return largest(positions - chords(times, positions, bounds), bounds[:-1])


def largest(off: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Per (period, category), the largest norm of the offsets `off` (frames, joints) over the
    category's joints, the periods beginning at rows `starts` (strictly increasing)."""
    return np.maximum.reduceat(np.sqrt((off * off) @ MEMBERS), starts, axis=0)


def ratios(d_neutral: Mapping[str, float], d_emotional: Mapping[str, float]) -> dict[str, float]:
    """d_E/d_N per category, within [1/RATIO_CAP, RATIO_CAP]; 1 where the neutral category does
    not move (d_N ≈ 0)."""
    return {
        c: (float(np.clip(d_emotional[c] / d_neutral[c], 1 / RATIO_CAP, RATIO_CAP))
            if d_neutral[c] > MIN_AMPLITUDE else 1.0)
        for c in CATEGORIES
    }


def blend_ratios(terms: Sequence[tuple[Mapping[str, float], float]]) -> dict[str, float]:
    """Combine weighted ratio sets as Π r^w per category."""
    return {
        c: float(np.exp(sum(w * np.log(max(r[c], 1e-9)) for r, w in terms))) for c in CATEGORIES
    }


def scale(
    times: np.ndarray,
    positions: np.ndarray,
    bounds: np.ndarray,
    category_ratio: Mapping[str, float],
    chord: np.ndarray | None = None,
) -> np.ndarray:
    """Positions with each category's deviation from its period chord scaled by its ratio
    (`chord`, if given, is `chords(times, positions, bounds)`).

    Angles beyond ±π, far outside every joint's range, are clipped there so the result stays a
    valid trajectory; the physics check reports them as limit violations.
    """
    if chord is None:
        chord = chords(times, positions, bounds)
    gain = np.ones(positions.shape[1])
    for c, idx in CATEGORY_INDEX.items():
        gain[idx] = category_ratio.get(c, 1.0)
    return np.clip(chord + (positions - chord) * gain, -np.pi, np.pi)


class Swing:
    """How far each joint group swings, as the amplitude transform measures it: per category,
    the mean over basic periods of the largest distance from the period's chord (`deviations`),
    on fixed frames and periods (`bounds`, frame indices; the first and last frame are added).
    The chords' weights on the frames are computed once."""

    def __init__(self, times: np.ndarray, bounds: np.ndarray) -> None:
        self.times = times
        self.bounds = np.unique(np.concatenate(([0], np.clip(bounds, 0, len(times) - 1),
                                                [len(times) - 1])))
        self.basis = (hermite_basis(times[self.bounds], times) if len(self.bounds) > 2
                      else None)

    def of(self, positions: np.ndarray, chord: np.ndarray | None = None) -> np.ndarray:
        """The swing per category (len(CATEGORIES),), rad; `chord`: the chords of
        `positions`, if known."""
        if chord is None:
            chord = chords(self.times, positions, self.bounds, self.basis)
        return largest(positions - chord, self.bounds[:-1]).mean(axis=0)

    def capped(self, before: np.ndarray, after: np.ndarray) -> np.ndarray:
        """`after` (changed in place) with the deviation from its chords of each category that
        now swings farther than in `before` scaled back to that swing (the others as they are):
        what shapes a motion's detail must not make it swing farther."""
        joints = before.shape[1]
        both = chords(self.times, np.hstack([before, after]), self.bounds, self.basis)
        own, chord = both[:, :joints], both[:, joints:]  # the chords of both in one pass
        own -= before
        was = largest(own, self.bounds[:-1]).mean(axis=0)  # |before − chord|, sign aside
        off = np.subtract(after, chord, out=own)
        now = largest(off, self.bounds[:-1]).mean(axis=0)
        ratio = np.where(now > np.maximum(was, MIN_AMPLITUDE), was / np.maximum(now, 1e-300), 1.0)
        off *= MEMBERS @ ratio
        np.add(off, chord, out=after)
        return after
