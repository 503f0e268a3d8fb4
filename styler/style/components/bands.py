"""Band gains: an emotion's change of motion energy in the 1–8 Hz bands, per joint group, keeping
the gesture's slow shape (after Yumer & Mitra 2016, spectral style transfer between independent
actions, restricted to the bands whose change carries over between actions).

Each take's joint angles are split by zero-phase Butterworth band-passes into BANDS (Hz); the
part below the lowest band, the gesture's shape, is never touched (across actions its E/N change
does not correlate, research notes §4). A pair gives, per category and band, the gain
g = RMS_E/RMS_N of the band-passed angles (within [1/GAIN_CAP, GAIN_CAP]; 1 where the neutral
band is empty). Applied to the re-timed motion: θ' = θ + Σ_b (G_b − 1)·θ_b, G_b = Π g^w per
category (w gated per category). Bands above 0.45× the motion's frame rate are skipped.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.signal import butter, sosfiltfilt

from styler.robot.arm import CATEGORIES, CATEGORY_INDEX, JOINTS
from styler.style.components.base import Component, Pair, Stage, Styling, Term, numbers
from styler.style.pooling import Shrinkage, log_pool

BANDS: tuple[tuple[float, float], ...] = ((1.0, 2.0), (2.0, 4.0), (4.0, 8.0))
"""Hz: the bands whose gains are learned; below the first, the motion is kept as it is."""

GAIN_CAP = 3.0
"""Largest band gain (and inverse)."""

ORDER = 2
"""Butterworth order of each band-pass (zero phase: applied forward and backward)."""

EMPTY = 1e-6
"""rad: a neutral band with less RMS than this gives gain 1."""


def _names() -> tuple[str, ...]:
    return tuple(f"{c}_{lo:g}-{hi:g}Hz" for c in CATEGORIES for lo, hi in BANDS)


NAMES = _names()
CATEGORY_NAMES = tuple(CATEGORIES)
"""The gains' keys in a transform file: category_lo-hiHz."""


def split(times: np.ndarray, positions: np.ndarray) -> list[np.ndarray | None]:
    """The band-passed positions per BANDS entry (None for a band the rate or the length
    cannot resolve)."""
    step = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    out: list[np.ndarray | None] = []
    for lo, hi in BANDS:
        if not step > 0 or hi > 0.45 / step:
            out.append(None)
            continue
        sos = butter(ORDER, (lo, hi), btype="bandpass", fs=1.0 / step, output="sos")
        pad = 3 * (2 * len(sos) + 1)
        out.append(sosfiltfilt(sos, positions, axis=0) if len(times) > pad + 1 else None)
    return out


def band_rms(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """RMS of each band per category, (categories, bands); NaN for an unresolved band."""
    parts = split(times, positions)
    out = np.full((len(CATEGORIES), len(BANDS)), np.nan)
    for b, part in enumerate(parts):
        if part is None:
            continue
        for k, idx in enumerate(CATEGORY_INDEX.values()):
            out[k, b] = float(np.sqrt(np.mean(part[:, idx] ** 2)))
    return out


@dataclass(frozen=True, eq=False)
class BandParams:
    """The gain per category and band, (categories, bands)."""

    gain: np.ndarray


class Bands(Component[BandParams]):
    """Scales each joint group's 1–8 Hz bands of the re-timed motion; before texture."""

    name = "bands"
    stage = Stage.FINISH
    rank = -1

    def learn(self, pair: Pair) -> BandParams:
        """RMS_E/RMS_N per category and band."""
        n = band_rms(pair.neutral.times, pair.neutral.positions)
        e = band_rms(pair.emotional.times, pair.emotional.positions)
        with np.errstate(invalid="ignore", divide="ignore"):
            g = np.where((n > EMPTY) & np.isfinite(e), e / n, 1.0)
        return BandParams(np.clip(np.nan_to_num(g, nan=1.0), 1 / GAIN_CAP, GAIN_CAP))

    def pool(self, params: Sequence[BandParams], shrinkage: Shrinkage) -> BandParams:
        """Each gain pooled in log space (family "speed")."""
        return BandParams(log_pool([p.gain for p in params], shrinkage.rho("speed"),
                                   shrinkage.agreement))

    def apply(self, value: np.ndarray, terms: Sequence[Term[BandParams]],
              at: Styling) -> np.ndarray:
        """θ + Σ_b (G_b − 1)·θ_b, G per joint from its category's blended gain."""
        cats = list(CATEGORY_INDEX.values())
        log_g = np.zeros((len(JOINTS), len(BANDS)))
        for t in terms:
            for k, idx in enumerate(cats):
                log_g[idx] += t.weight * t.gate[CATEGORY_NAMES[k]] * np.log(t.params.gain[k])
        gain = np.exp(log_g)
        if np.all(gain == 1.0):
            return value
        out = value.copy()
        for b, part in enumerate(split(at.times, value)):
            if part is not None:
                out += (gain[:, b] - 1.0)[None, :] * part
        return out

    def unchanged(self) -> BandParams:
        """Every gain 1 (files from before band gains)."""
        return BandParams(np.ones((len(CATEGORIES), len(BANDS))))

    def to_json(self, params: BandParams) -> dict[str, Any]:
        """{"gain": {category_lo-hiHz: gain}}."""
        return {"gain": {k: round(float(v), 9) for k, v in zip(NAMES, params.gain.ravel(),
                                                                strict=True)}}

    def from_json(self, doc: Any, source: str) -> BandParams:
        """A positive gain per category and band."""
        part = doc.get("gain") if isinstance(doc, dict) else None
        g = numbers(part, NAMES, source, f"{self.field}.gain", positive=True)
        return BandParams(g.reshape(len(CATEGORIES), len(BANDS)))

