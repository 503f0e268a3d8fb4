"""The speed transform: how time is spent along the wrist's path, per basic period.

For one basic period of duration T, with arc length f(t) along the wrist path and normalised arc
length ŝ = f(t)/f(T), the frame distribution ρ(ŝ) = n·dt/dŝ (n frames per second) says how many
frames the motion spends per unit of path; ∫ρ dŝ = n·T (method.md, eqs. 1-4). A template is ρ
on `BINS` equal bins of ŝ, taken from the longest basic period of a capture.

Applying neutral→emotional templates (ρ_N, ρ_E) to a period of a new motion with its own ρ_o:
  * "ratio" (default): ρ_new ∝ ρ_o · ρ_E/ρ_N, the new motion keeps its own timing profile;
  * "replace": ρ_new ∝ ρ_E, the period takes the template's timing shape;
and in both the period's duration is scaled by T_E/T_N. The result is a correspondence table:
output frame k ↔ fractional input time x_k, at which every joint is interpolated.

Numerically each input frame interval [t_i, t_i+1] is stretched by a factor F_i (the density
ratio at its arc-length midpoint), then the period is rescaled to its new duration: so the warp is
monotone, and exactly the identity when F ≡ 1 and the durations agree. Intensity and blends enter
as exponents: F = Π_e (ρ_E,e/ρ_N,e)^w_e and duration factor Π_e (T_E,e/T_N,e)^w_e.

Degenerate cases (finite, never NaN): a template period without path length has no timing
shape (density ratio 1) and a duration ratio of 1; a new period without path length (a still
pose) is only rescaled in time by the duration factor. Density ratios are clipped to
[1/RATIO_CAP, RATIO_CAP] and duration ratios to [1/TEMPO_CAP, TEMPO_CAP].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.ndimage import gaussian_filter1d

from styler.motion.trajectory import frame_count

BINS = 100
"""Bins of normalised arc length in a template."""

RATIO_CAP = 20.0
"""Largest density ratio (and inverse) applied to one stretch of path."""

TEMPO_CAP = 4.0
"""Largest duration ratio T_E/T_N (and inverse) taken from a template pair; the components cap
the time and speed ratios they learn with it too (tempo, holds, texture)."""

MIN_PATH = 1e-4
"""Arc length (m) below which a period counts as still."""

TEMPLATE_SMOOTHING = 2.0
"""Gaussian sigma, in bins, applied to a template's log-density (capture noise)."""

TAPER = 0.15
"""Share of the path at each end of a period over which the density ratio is faded in.

A template's density near ŝ = 0 and 1 depends mostly on where the capture's speed minimum
happened to fall; applied there it makes a period start or stop with a jerk. Fading the ratio
in keeps the new motion's own timing at both ends of each period (as the amplitude transform
keeps its endpoints) and the emotional timing in between."""

SpeedMode = Literal["ratio", "replace"]


@dataclass(frozen=True, eq=False)
class SpeedTemplate:
    """Frame distribution ρ(ŝ) of one basic period: frames per unit normalised arc length."""

    rho: np.ndarray  # (BINS,) frames per unit ŝ on equal bins of ŝ in [0, 1]
    rate: float  # n: the frames per second ρ counts in
    path_length: float  # f(T), metres; 0 for a still period

    @property
    def duration(self) -> float:
        """T = ∫ρ dŝ / n, seconds."""
        return float(np.mean(self.rho) / self.rate)

    @property
    def moving(self) -> bool:
        """Whether the period has a path to distribute time along."""
        return self.path_length > MIN_PATH

    def density(self, s: np.ndarray) -> np.ndarray:
        """Normalised distribution ρ̂ = ρ/(nT) (integrates to 1 over ŝ), evaluated at ŝ."""
        centres = (np.arange(BINS) + 0.5) / BINS
        return np.interp(s, centres, self.rho / np.mean(self.rho))


def arc_length(path: np.ndarray) -> np.ndarray:
    """Cumulative length along a (frames, 3) path, starting at 0."""
    return np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))))


def normalized_arc(times: np.ndarray, path: np.ndarray) -> tuple[np.ndarray, float]:
    """ŝ per frame of a period (strictly increasing from 0 to 1) and its path length f(T).

    A hold has no arc length; a vanishing share of elapsed time keeps ŝ strictly increasing
    so its inverse is defined (ŝ does not move measurably).
    """
    s = arc_length(path)
    total = float(s[-1])
    tau = (times - times[0]) / (times[-1] - times[0])
    eps = 1e-6
    s_hat = (s / total if total > MIN_PATH else tau) * (1 - eps) + eps * tau
    return s_hat, total


def template(times: np.ndarray, path: np.ndarray, rate: float) -> SpeedTemplate:
    """The frame distribution of one basic period from its frame times and wrist path."""
    s_hat, total = normalized_arc(times, path)
    duration = float(times[-1] - times[0])
    if total <= MIN_PATH:
        return SpeedTemplate(np.full(BINS, rate * duration), rate, 0.0)
    edges = np.linspace(0.0, 1.0, BINS + 1)
    tau = np.interp(edges, s_hat, (times - times[0]) / duration)
    density = np.maximum(np.diff(tau) * BINS, 1e-9)
    log_d = gaussian_filter1d(np.log(density), TEMPLATE_SMOOTHING, mode="nearest")
    density = np.exp(log_d)
    density /= density.mean()
    return SpeedTemplate(rate * duration * density, rate, total)


@dataclass(frozen=True, eq=False)
class SpeedTerm:
    """One emotion's speed part with its weight (intensity) in a blend."""

    neutral: SpeedTemplate
    emotional: SpeedTemplate
    weight: float


def duration_factor(terms: Sequence[SpeedTerm]) -> float:
    """Π (T_E/T_N)^w over the blend: how much longer each basic period becomes."""
    log_sum = sum(
        t.weight * np.log(np.clip(t.emotional.duration / t.neutral.duration,
                                  1 / TEMPO_CAP, TEMPO_CAP))
        for t in terms
        if t.neutral.moving and t.emotional.moving
    )
    return float(np.exp(log_sum))


def stretch(
    s_mid: np.ndarray,
    own_density: np.ndarray,
    terms: Sequence[SpeedTerm],
    mode: SpeedMode = "ratio",
) -> np.ndarray:
    """Stretch factor F per input frame interval, at normalised arc length `s_mid`.

    `own_density` is the new motion's ρ̂_o on the same intervals (used by "replace").
    """
    log_f = np.zeros_like(s_mid)
    edge = np.clip(np.minimum(s_mid, 1.0 - s_mid) / TAPER, 0.0, 1.0)
    fade = edge**2 * (3 - 2 * edge)
    for t in terms:
        if not (t.neutral.moving and t.emotional.moving):
            continue
        target = t.emotional.density(s_mid)
        base = t.neutral.density(s_mid) if mode == "ratio" else own_density
        ratio = np.clip(target / np.maximum(base, 1e-12), 1 / RATIO_CAP, RATIO_CAP)
        log_f += t.weight * np.log(ratio)
    return np.exp(log_f * fade)


def warp_period(
    times: np.ndarray,
    path: np.ndarray,
    terms: Sequence[SpeedTerm],
    mode: SpeedMode = "ratio",
) -> np.ndarray:
    """New local time (from 0) of each input frame of one period: monotone, ends at T·factor."""
    return retime(times, path, np.array([0, len(times) - 1]), terms, mode)


@dataclass(frozen=True, eq=False)
class Intervals:
    """A motion's frame intervals as `retime` reads them: they depend on the motion, its wrist
    path and its basic periods only (kept per motion while styling it again)."""

    dt: np.ndarray  # length of each frame interval (s)
    period: np.ndarray  # the basic period each interval belongs to
    starts: np.ndarray  # first frame of each period
    span: np.ndarray  # duration of each period (s)
    still: np.ndarray  # whether the interval's period has no path to distribute time along
    s_mid: np.ndarray  # normalised arc length at each interval's midpoint
    own: np.ndarray  # the motion's own normalised frame density there (for "replace")
    step: float  # the median frame interval (s)


def intervals(times: np.ndarray, path: np.ndarray, bounds: np.ndarray) -> Intervals:
    """The frame intervals of a motion with wrist `path` and basic periods `bounds`."""
    dt = np.diff(times)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    starts = bounds[:-1]
    period = np.searchsorted(bounds, np.arange(len(dt)), side="right") - 1
    span = times[bounds[1:]] - times[starts]
    total = np.add.reduceat(seg, starts)
    cum = np.cumsum(seg) - seg  # arc length before each interval
    s_before = (cum - cum[starts][period]) / np.maximum(total, MIN_PATH)[period]
    tau_before = (times[:-1] - times[starts][period]) / span[period]
    eps = 1e-6  # as in normalized_arc: keeps ŝ strictly increasing through holds
    ds = (seg / np.maximum(total, MIN_PATH)[period]) * (1 - eps) + eps * dt / span[period]
    s_mid = s_before * (1 - eps) + eps * tau_before + 0.5 * ds
    own = (dt / span[period]) / ds
    return Intervals(dt, period, starts, span, total[period] <= MIN_PATH, s_mid, own,
                     float(np.median(dt)))


def retime(
    times: np.ndarray,
    path: np.ndarray,
    bounds: np.ndarray,
    terms: Sequence[SpeedTerm],
    mode: SpeedMode = "ratio",
    smoothing: float = 0.0,
    duration: float | None = None,
    gain: np.ndarray | None = None,
    frames: Intervals | None = None,
) -> np.ndarray:
    """New time (from 0) of every input frame, all basic periods at once (vectorised).

    `duration` replaces the templates' duration factor Π (T_E/T_N)^w of every period (the
    robust tempo passes 1 and re-times with `gain`); `gain`, one factor per frame interval,
    stretches time on top of the templates' timing shape (tempo and hold-aware timing);
    `frames`, if given, is `intervals(times, path, bounds)`.

    `smoothing` (s) low-passes the log of the local stretch across the whole motion, period
    boundaries included, then rescales to the intended total duration: each period warped on
    its own stretches time differently on either side of a boundary, which jerks the motion
    (unbounded acceleration where the two stretches differ). Smoothing keeps the warp monotone.
    """
    f = intervals(times, path, bounds) if frames is None else frames
    dt, period = f.dt, f.period
    factor = stretch(f.s_mid, f.own, terms, mode)
    factor[f.still] = 1.0
    stretched = dt * factor
    factor_t = duration_factor(terms) if duration is None else duration
    scale = f.span * factor_t / np.add.reduceat(stretched, f.starts)
    new_dt = stretched * scale[period]
    if gain is not None:
        new_dt = new_dt * gain
    if smoothing > 0 and len(dt) > 2:
        sigma = smoothing / f.step
        gain = np.exp(gaussian_filter1d(np.log(new_dt / dt), sigma, mode="nearest"))
        new_dt = dt * gain * (new_dt.sum() / (dt * gain).sum())
    return np.concatenate(([0.0], np.cumsum(new_dt)))


def correspondence(
    times: np.ndarray,
    path: np.ndarray,
    bounds: np.ndarray,
    terms: Sequence[SpeedTerm],
    mode: SpeedMode = "ratio",
    rate: float | None = None,
    smoothing: float = 0.0,
    duration: float | None = None,
    gain: np.ndarray | None = None,
    frames: Intervals | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The correspondence table of a whole motion.

    Returns (output times from 0 at `rate` Hz, the input time each output frame reads from,
    the new time of every input frame). Period boundaries map onto each other (exactly when
    `smoothing` is 0, approximately otherwise; see `retime`, also for `duration`, `gain` and
    `frames`).
    """
    rate = rate or float(1.0 / np.median(np.diff(times)))
    new_times = retime(times, path, bounds, terms, mode, smoothing, duration, gain, frames)
    n_out = frame_count(new_times[-1], rate, "the styled motion")
    out_times = np.linspace(0.0, new_times[-1], n_out)
    source = np.interp(out_times, new_times, times)
    return out_times, source, new_times
