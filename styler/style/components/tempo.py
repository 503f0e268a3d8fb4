"""Robust tempo: the emotional/neutral time ratio of a take pair, from every period.

The paper takes the duration ratio of one (the longest) basic period, which is often a different
phase of the action in the two takes. Estimates that use every period (`TempoSource`):
  take     the whole takes' ratio T_E/T_N: counts repetitions too (an excited take that waves
           five times more is "slower"), which a transform of a fixed gesture cannot copy;
  periods  the ratio of the mean basic-period durations (T_E/n_E)/(T_N/n_N): free of the
           repetition count, but only as good as the two segmentations;
  both     (default) their geometric mean: the two fail in unrelated ways, and on the
           leave-one-content-out experiment it beat either alone on speed and amplitude
           (duration error 0.96 vs 0.93 for take alone, docs/validation.md);
  matched  the neutral take's moving span against the emotional span DTW matches to it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from styler.motion.trajectory import Trajectory
from styler.style.alignment import align, map_time
from styler.style.components.base import Component, Pair, Stage, Styling, Term, product, read_ratio
from styler.style.components.holds import held
from styler.style.speed import TEMPO_CAP  # the largest time ratio (and inverse) learned

TempoSource = Literal["both", "take", "periods", "matched"]


def take_ratio(neutral: Trajectory, emotional: Trajectory) -> float:
    """T_E/T_N of the whole takes, within [1/TEMPO_CAP, TEMPO_CAP]."""
    return float(np.clip(emotional.duration / neutral.duration, 1 / TEMPO_CAP, TEMPO_CAP))


def ratio(neutral: Trajectory, emotional: Trajectory, periods: tuple[int, int],
          source: TempoSource = "both") -> float:
    """The tempo by `source` ("take", "periods" or "both"; see above), within the caps;
    `periods` are the numbers of basic periods of the neutral and the emotional take."""
    take = take_ratio(neutral, emotional)
    if source == "take":
        return take
    per = float(np.clip(take * max(periods[0], 1) / max(periods[1], 1), 1 / TEMPO_CAP,
                        TEMPO_CAP))
    return per if source == "periods" else float(np.sqrt(take * per))


def matched_ratio(neutral: Trajectory, emotional: Trajectory, moving: np.ndarray) -> float:
    """Time ratio of the neutral take's moving span (first to last moving frame, `moving` a
    boolean mask over its frames) and the emotional span DTW matches to it."""
    idx = np.flatnonzero(moving)
    if len(idx) < 2:
        return take_ratio(neutral, emotional)
    alignment, t_n, t_e = align(neutral, emotional)
    a, b = float(neutral.times[idx[0]]), float(neutral.times[idx[-1]])
    span = map_time(alignment, t_n, t_e, b) - map_time(alignment, t_n, t_e, a)
    if not b - a > 0 or not span > 0:
        return take_ratio(neutral, emotional)
    return float(np.clip(span / (b - a), 1 / TEMPO_CAP, TEMPO_CAP))


@dataclass(frozen=True)
class TempoParams:
    """T_E/T_N, and the estimate it was learned by (`TempoSource`)."""

    ratio: float
    source: TempoSource = "both"


class Tempo(Component[TempoParams]):
    """Stretches the motion's time to the blended tempo, keeping the shape of any time stretch
    before it (holds): its rank puts it after them."""

    name = "tempo"
    stage = Stage.TIMING
    rank = 1

    def learn(self, pair: Pair) -> TempoParams:
        """The ratio by the pair's tempo source (see the module)."""
        if pair.tempo_source == "matched":
            moving = ~held(pair.speeds[0], pair.neutral.times)
            value = matched_ratio(pair.neutral, pair.emotional, moving)
        else:
            value = ratio(pair.neutral, pair.emotional, pair.periods, pair.tempo_source)
        return TempoParams(value, pair.tempo_source)

    def apply(self, value: np.ndarray, terms: Sequence[Term[TempoParams]],
              at: Styling) -> np.ndarray:
        """The gain per interval scaled so that the whole motion lasts Π ratio^w times longer."""
        dt = np.diff(at.times)
        total = float(product((t.params.ratio for t in terms), (t.arm for t in terms)))
        return value * (total * dt.sum() / (value * dt).sum())

    def to_json(self, params: TempoParams) -> dict[str, Any]:
        """{"ratio", "source"}."""
        return {"ratio": round(params.ratio, 9), "source": params.source}

    def from_json(self, doc: Any, source: str) -> TempoParams:
        """The source defaults to "both"; LearnSettings validates it."""
        return TempoParams(read_ratio(doc, "ratio", source, self.field), doc.get("source", "both"))
