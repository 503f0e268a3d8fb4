"""Speed texture: reach the learned speed ratio by sharpening or smoothing the motion's detail.

A pair gives the ratio of mean joint speed, emotional over neutral. Re-timing and the spatial
parts change the speed too; what they leave undone is made up by scaling the motion's detail,
its difference from a Gaussian low-pass of width τc (the motion's characteristic time):
θ' = low + G·(θ − low), with the G in [1/GAIN_CAP, GAIN_CAP] whose mean joint speed comes
closest to the target (a sharper, jerkier motion for G > 1, a smoother one for G < 1).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter1d

from styler.style.components.base import Component, Pair, Stage, Styling, Term, product, read_ratio
from styler.style.speed import TEMPO_CAP

GAIN_CAP = 2.0
"""Largest detail gain (and inverse)."""

COARSE = 17
"""Gains tried first (log-spaced over the whole range); as many again refine the best."""


def mean_speed(times: np.ndarray, positions: np.ndarray) -> float:
    """Mean absolute joint speed over time and joints, rad/s."""
    return float(np.mean(np.abs(np.gradient(positions, times, axis=0))))


def sharpen(times: np.ndarray, positions: np.ndarray, target: float,
            sigma: float) -> tuple[np.ndarray, float]:
    """Positions whose mean joint speed is as close to `target` (rad/s) as a detail gain allows,
    and that gain; `sigma` (s) is the low-pass width separating detail from the motion."""
    step = float(np.median(np.diff(times)))
    if sigma <= 0 or len(times) < 5:
        return positions, 1.0
    low = gaussian_filter1d(positions, sigma / step, axis=0, mode="nearest")
    detail = positions - low
    v_low, v_detail = (np.gradient(x, times, axis=0).ravel() for x in (low, detail))

    def best(gains: np.ndarray) -> int:
        speeds = np.abs(v_low[None] + gains[:, None] * v_detail[None]).mean(axis=1)
        miss = np.abs(speeds - target) + 1e-9 * np.abs(np.log(gains))  # ties: the gentler
        return int(np.argmin(miss))

    coarse = np.geomspace(1 / GAIN_CAP, GAIN_CAP, COARSE)
    k = best(coarse)
    fine = np.geomspace(coarse[max(k - 1, 0)], coarse[min(k + 1, COARSE - 1)], COARSE)
    gain = float(fine[best(fine)])
    return low + gain * detail, gain


@dataclass(frozen=True)
class TextureParams:
    """Mean joint speed E/N."""

    speed_ratio: float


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
        ratio = float(product((t.params.speed_ratio for t in terms), (t.arm for t in terms)))
        target = ratio * mean_speed(at.motion.times, at.motion.positions)
        sigma = at.tau_c * at.duration / at.motion.duration
        return sharpen(at.times, value, target, sigma)[0]

    def to_json(self, params: TextureParams) -> dict[str, Any]:
        """{"speed_ratio"}."""
        return {"speed_ratio": round(params.speed_ratio, 9)}

    def from_json(self, doc: Any, source: str) -> TextureParams:
        """A positive speed ratio."""
        return TextureParams(read_ratio(doc, "speed_ratio", source, self.field))
