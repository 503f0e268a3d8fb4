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
  matched  the neutral take's moving span against the emotional span DTW matches to it;
  stroke   the time per matched stroke: each neutral basic period against the emotional span
           DTW matches to it, divided by the emotional periods inside that span (so an
           emotional take that repeats a wave twice per neutral wave is not counted as twice
           as slow), log-averaged with weights the neutral periods' wrist path lengths (so
           holds count little). Falls back to "both" when no period gives a ratio.
           On the dataset (pooled, docs/validation.md) it has the best time-per-stroke error
           (0.71 against 0.83 for "both") but the worst whole-take duration error (1.11
           against 0.91): the emotional takes there repeat their waves more often, which a
           repetition-free tempo does not copy. Selection on all contents keeps "both" as the
           default by a hair (mean ratio 0.844 against 0.848); the nested selection chose
           "stroke" for four of five held-out contents.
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
from styler.style.pooling import Shrinkage, log_pool
from styler.style.speed import TEMPO_CAP  # the largest time ratio (and inverse) learned

TempoSource = Literal["both", "take", "periods", "matched", "stroke"]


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


def stroke_ratio(neutral: Trajectory, emotional: Trajectory, bounds: tuple[np.ndarray, np.ndarray],
                 speed: np.ndarray) -> float | None:
    """Time per DTW-matched stroke, emotional over neutral (see the module); `bounds` are both
    takes' basic periods (frame indices), `speed` the neutral take's wrist speed per frame.
    None when no neutral period with a path has a matched span."""
    alignment, t_n, t_e = align(neutral, emotional)
    edges = emotional.times[bounds[1]]
    mids = 0.5 * (edges[1:] + edges[:-1])
    logs, weights = [], []
    times = neutral.times
    for a, b in zip(bounds[0][:-1], bounds[0][1:], strict=True):
        length = float(np.trapezoid(speed[a : b + 1], times[a : b + 1]))
        span_n = float(times[b] - times[a])
        start = map_time(alignment, t_n, t_e, float(times[a]))
        end = map_time(alignment, t_n, t_e, float(times[b]))
        if not (length > 0 and span_n > 0 and end > start):
            continue
        strokes = max(1, int(np.count_nonzero((mids >= start) & (mids <= end))))
        logs.append(np.log((end - start) / strokes / span_n))
        weights.append(length)
    if not weights:
        return None
    value = float(np.exp(np.average(logs, weights=weights)))
    return float(np.clip(value, 1 / TEMPO_CAP, TEMPO_CAP))


@dataclass(frozen=True)
class TempoParams:
    """T_E/T_N, the estimate it was learned by (`TempoSource`), and a pace factor set by hand
    (`styler tune`: applied at the blend weight, not gated, since it is the designer's intent
    for every gesture)."""

    ratio: float
    source: TempoSource = "both"
    tuned: float = 1.0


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
        elif pair.tempo_source == "stroke" and pair.bounds is not None:
            found = stroke_ratio(pair.neutral, pair.emotional, pair.bounds, pair.speeds[0])
            value = (found if found is not None
                     else ratio(pair.neutral, pair.emotional, pair.periods, "both"))
        else:
            value = ratio(pair.neutral, pair.emotional, pair.periods, pair.tempo_source)
        return TempoParams(value, pair.tempo_source)

    def apply(self, value: np.ndarray, terms: Sequence[Term[TempoParams]],
              at: Styling) -> np.ndarray:
        """The gain per interval scaled so that the whole motion lasts Π ratio^w times longer."""
        dt = np.diff(at.times)
        total = float(product((t.params.ratio for t in terms), (t.arm for t in terms))
                      / product((t.params.tuned for t in terms), (t.weight for t in terms)))
        return value * (total * dt.sum() / (value * dt).sum())

    def pool(self, params: Sequence[TempoParams], shrinkage: Shrinkage) -> TempoParams:
        """The ratio pooled in log space (family "tempo"); the first pair's source."""
        value = log_pool([p.ratio for p in params], shrinkage.rho("tempo"), shrinkage.agreement)
        return TempoParams(float(value), params[0].source,
                           float(np.prod([p.tuned for p in params])))

    def to_json(self, params: TempoParams) -> dict[str, Any]:
        """{"ratio", "source"}, and "tuned" when tuned."""
        tuned = {"tuned": round(params.tuned, 9)} if params.tuned != 1 else {}
        return {"ratio": round(params.ratio, 9), "source": params.source, **tuned}

    def from_json(self, doc: Any, source: str) -> TempoParams:
        """The source defaults to "both"; LearnSettings validates it."""
        tuned = read_ratio(doc, "tuned", source, self.field) if "tuned" in doc else 1.0
        return TempoParams(read_ratio(doc, "ratio", source, self.field), doc.get("source", "both"),
                           tuned)
