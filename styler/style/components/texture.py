"""Speed texture: reach the learned speed ratio by sharpening or smoothing the motion's detail.

A pair gives the ratio of mean joint speed, emotional over neutral. Re-timing and the spatial
parts change the speed too; what they leave undone is made up by scaling the motion's detail,
its difference from a Gaussian low-pass of width τc (the motion's characteristic time):
θ' = low + G·(θ − low), with the G in [1/GAIN_CAP, GAIN_CAP] whose mean joint speed comes
closest to the target (a sharper, jerkier motion for G > 1, a smoother one for G < 1). The
detail's straight line from its first to its last value counts as motion, not detail, so the
motion starts and ends exactly where it did.

Sharpening also swings farther: the detail's overshoot adds to every period's chord deviation,
which is the amplitude transform's to set. So after G > 1 each joint group's deviation from its
period chords (the amplitude transform's own, styler.style.amplitude) is scaled back to the
swing it had (`Swing.capped`); the speed that costs is left (aiming G again at it won 0.003 of
mean joint speed and needed more slow-downs in docs/library.md). Smoothing never swings
farther. On the leave-one-content-out experiment this took the pooled amplitude error from
0.80 to 0.77 (the paper's 0.75), and from 0.89 to 0.85 on actions not learned from (the
paper's 0.87), for mean joint speed 0.77 to 0.79 and 0.916 to 0.922. Scaling a smoothed motion's
swing back *up* as well moved the knock's contacts off the elbow's turning points (up to 33 ms,
against 13), for nested scores that are a draw (0.918 and 0.866, one pair and pooled, against
0.916 and 0.870).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from scipy import fft
from scipy.ndimage import gaussian_filter1d

from styler.style.amplitude import Swing
from styler.style.components.base import Component, Pair, Stage, Styling, Term, product, read_ratio
from styler.style.pooling import Shrinkage, log_pool
from styler.style.speed import TEMPO_CAP

GAIN_CAP = 2.0
"""Largest detail gain (and inverse)."""

COARSE = 17
"""Gains tried first (log-spaced over the whole range); as many again refine the best."""

SEARCH_FRAMES = 250
"""About how many frames the gain search averages the speed over (every k-th frame of a
longer motion: the mean speed is estimated, not changed, and styling stays fast)."""


COARSE_GAINS = np.geomspace(1 / GAIN_CAP, GAIN_CAP, COARSE)
COARSE_GAINS.setflags(write=False)


@lru_cache(maxsize=COARSE)
def fine_gains(k: int) -> np.ndarray:
    """The gains refining coarse gain k: COARSE of them between its two neighbours."""
    fine = np.geomspace(COARSE_GAINS[max(k - 1, 0)], COARSE_GAINS[min(k + 1, COARSE - 1)], COARSE)
    fine.setflags(write=False)
    return fine


def velocity(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Joint velocity at every frame (frames, joints), as np.gradient along time: central
    differences inside (in a cheaper form for evenly spaced frames), one-sided at the ends."""
    h = np.diff(times)
    step = (times[-1] - times[0]) / (len(times) - 1)
    v = np.empty_like(positions, dtype=float)
    if np.all(np.abs(h - step) <= 1e-12 * step):  # evenly spaced (to rounding)
        v[1:-1] = (positions[2:] - positions[:-2]) / (2 * step)
    else:
        v[1:-1] = velocity_at(times, positions, np.arange(1, len(times) - 1))
    v[0], v[-1] = (positions[1] - positions[0]) / h[0], (positions[-1] - positions[-2]) / h[-1]
    return v


def mean_speed(times: np.ndarray, positions: np.ndarray) -> float:
    """Mean absolute joint speed over time and joints, rad/s."""
    return float(np.mean(np.abs(velocity(times, positions))))


def lowpass(positions: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian low-pass of width `sigma` frames along time, edges held ("nearest"): as
    scipy.ndimage.gaussian_filter1d, by FFT convolution once the kernel is long."""
    radius = int(4.0 * sigma + 0.5)
    if radius <= 24:
        return gaussian_filter1d(positions, sigma, axis=0, mode="nearest")
    n = len(positions)
    padded = np.empty((positions.shape[1], n + 2 * radius))  # a row per joint: FFTs run along rows
    padded[:, :radius], padded[:, radius + n :] = positions[:1].T, positions[-1:].T  # edges held
    padded[:, radius : radius + n] = positions.T
    # a circular convolution as long as the padded rows is exact on the frames kept: what wraps
    # round lands only on the padding
    size = fft.next_fast_len(padded.shape[1], real=True)
    full = fft.irfft(fft.rfft(padded, size) * kernel_spectrum(sigma, radius, size), size)
    return full[:, 2 * radius : 2 * radius + n].T


@lru_cache(maxsize=8)
def kernel_spectrum(sigma: float, radius: int, size: int) -> np.ndarray:
    """The rfft, at `size`, of the normalised Gaussian of width `sigma` cut at `radius` frames
    (kept: a gesture styled again has the same width)."""
    x = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (x / sigma) ** 2)
    kernel /= kernel.sum()
    spectrum = fft.rfft(kernel, size)
    spectrum.setflags(write=False)
    return spectrum


def velocity_at(times: np.ndarray, positions: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Central-difference velocity of `positions` (frames, joints) at interior frames `idx`, as
    np.gradient there."""
    h0, h1 = (times[idx] - times[idx - 1])[:, None], (times[idx + 1] - times[idx])[:, None]
    h0s, h1s = h0**2, h1**2
    return (h0s * positions[idx + 1] - h1s * positions[idx - 1]
            + (h1s - h0s) * positions[idx]) / (h0 * h1 * (h0 + h1))


def sharpen(times: np.ndarray, positions: np.ndarray, target: float, sigma: float,
            bounds: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Positions whose mean joint speed is as close to `target` (rad/s) as a detail gain allows,
    and that gain; `sigma` (s) is the low-pass width separating detail from the motion. With
    `bounds` (basic periods, as frame indices), a sharpened motion (gain above 1) swings no
    farther than it did (`Swing.capped`), slower by what the swing gave."""
    if sigma <= 0 or len(times) < 5:
        return positions, 1.0
    positions = np.asarray(positions, dtype=float)
    span = times[-1] - times[0]
    low = lowpass(positions, sigma * (len(times) - 1) / span)  # sigma in mean frame steps
    first, last = positions[0] - low[0], positions[-1] - low[-1]
    ends = np.multiply.outer((times - times[0]) / span, last - first)
    ends += first
    low += ends  # no detail at the ends: they stay put
    detail = positions - low
    v = velocity(times, positions)
    exact = float(np.abs(v).mean())
    stride = max(1, len(times) // SEARCH_FRAMES)  # the gain search on every stride-th frame
    idx = np.arange(1, len(times) - 1, stride)
    v_low = velocity_at(times, low, idx)
    v_detail = (v[idx] - v_low).ravel()  # velocity is linear: detail's = positions' - low's
    v_low = v_low.ravel()
    estimate = float(np.abs(v[idx]).mean())  # the sampled mean speed at gain 1
    if exact > 0:
        target = target * estimate / exact  # in the sampled estimate's own units

    buffer = np.empty((COARSE, len(v_detail)))  # one for both searches (a large allocation)

    def best(gains: np.ndarray) -> int:
        speeds = np.multiply.outer(gains, v_detail, out=buffer)
        speeds += v_low
        speeds = np.abs(speeds, out=speeds).mean(axis=1)
        miss = np.abs(speeds - target) + 1e-9 * np.abs(np.log(gains))  # ties: the gentler
        return int(np.argmin(miss))

    gains = fine_gains(best(COARSE_GAINS))
    gain = float(gains[best(gains)])
    detail *= gain
    detail += low
    if bounds is None or gain <= 1.0:  # smoothing (or as it was) swings no farther
        return detail, gain
    return Swing(times, bounds).capped(positions, detail), gain


@dataclass(frozen=True)
class TextureParams:
    """Mean joint speed E/N, and a pace factor set by hand (at the blend weight, not gated)."""

    speed_ratio: float
    tuned: float = 1.0


class Texture(Component[TextureParams]):
    """Sharpens or smooths the re-timed motion toward the blended speed, before the anchors."""

    name = "texture"
    stage = Stage.FINISH

    def learn(self, pair: Pair) -> TextureParams:
        """The takes' mean joint speed ratio, within [1/TEMPO_CAP, TEMPO_CAP] (1 if N is still)."""
        v_n, v_e = (mean_speed(t.times, t.positions) for t in (pair.neutral, pair.emotional))
        return TextureParams(float(np.clip(v_e / v_n, 1 / TEMPO_CAP, TEMPO_CAP))
                             if v_n > 0 else 1.0)

    def apply(self, value: np.ndarray, terms: Sequence[Term[TextureParams]],
              at: Styling) -> np.ndarray:
        """Poses whose mean speed comes closest to Π ratio^w times the input's, the detail
        split off at the input's τc re-timed."""
        ratio = float(product((t.params.speed_ratio for t in terms), (t.arm for t in terms))
                      * product((t.params.tuned for t in terms), (t.weight for t in terms)))
        target = ratio * at.input_fact("mean_speed", lambda: mean_speed(at.motion.times,
                                                                        at.motion.positions))
        sigma = at.tau_c * at.duration / at.motion.duration
        return sharpen(at.times, value, target, sigma, at.frame_bounds())[0]

    def pool(self, params: Sequence[TextureParams], shrinkage: Shrinkage) -> TextureParams:
        """The speed ratio pooled in log space (family "speed")."""
        return TextureParams(float(log_pool([p.speed_ratio for p in params],
                                            shrinkage.rho("speed"), shrinkage.agreement)),
                             float(np.prod([p.tuned for p in params])))

    def to_json(self, params: TextureParams) -> dict[str, Any]:
        """{"speed_ratio"}, and "tuned" when tuned."""
        tuned = {"tuned": round(params.tuned, 9)} if params.tuned != 1 else {}
        return {"speed_ratio": round(params.speed_ratio, 9), **tuned}

    def from_json(self, doc: Any, source: str) -> TextureParams:
        """A positive speed ratio."""
        tuned = read_ratio(doc, "tuned", source, self.field) if "tuned" in doc else 1.0
        return TextureParams(read_ratio(doc, "speed_ratio", source, self.field), tuned)
