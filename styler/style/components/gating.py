"""Transfer gating: a transform acts fully on a gesture like the one it was learned on, and only
partly on a very different one.

The source's neutral take is summarised per joint by its time-averaged pose and its spread
(standard deviation over time): eighteen numbers, no trajectory. A new motion's distance from it
in a category is the RMS over the category's joints of both differences (rad), and its gate is
F + (1 − F)·exp(−(d/GATE_SCALE)²), F = GATE_FLOOR: 1 for the same gesture, F + 0.37·(1 − F) at
one GATE_SCALE away, never below F. The timing
components use the gate of the whole arm (all nine joints). A transform pooled from several
pairs keeps one descriptor per source and gates by the nearest (the largest gate per category).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from styler.errors import InputError
from styler.robot.arm import CATEGORY_INDEX, JOINTS
from styler.style.components.base import (
    GATES,
    Component,
    Pair,
    Stage,
    Styling,
    Term,
    numbers,
    rounded,
)
from styler.style.pooling import Shrinkage

GATE_SCALE = 0.3
"""rad: the pose/spread distance at which the gate has fallen by exp(−1) toward its floor."""

GATE_FLOOR = 0.25
"""The least share of its strength a transform keeps on a gesture however different: the
library's gestures are all far from the dataset's contents (arm gate 0.03-0.4 without a floor),
where an unfloored gate leaves them almost neutral; on the leave-one-content-out experiment a
floor of 0.25 costs 0.02 on duration and DTW and gains on speed (docs/validation.md)."""


@dataclass(frozen=True, eq=False)
class Descriptor:
    """Per joint, the time-averaged pose and the standard deviation over time (rad); (9,) for
    one source take, (sources, 9) for a pooled transform."""

    mean: np.ndarray  # (9,) or (sources, 9)
    spread: np.ndarray  # (9,) or (sources, 9)

    def sources(self) -> list[Descriptor]:
        """One descriptor per source take."""
        if self.mean.ndim == 1:
            return [self]
        return [Descriptor(m, s) for m, s in zip(self.mean, self.spread, strict=True)]


def describe(times: np.ndarray, positions: np.ndarray) -> Descriptor:
    """The descriptor of a motion (time-weighted, so independent of the frame rate)."""
    w = np.gradient(times)
    w = w / w.sum()
    mean = (positions * w[:, None]).sum(axis=0)
    spread = np.sqrt(((positions - mean) ** 2 * w[:, None]).sum(axis=0))
    return Descriptor(mean, spread)


def distances(a: Descriptor, b: Descriptor) -> dict[str, float]:
    """Per category and for the whole arm ("arm"), the RMS pose and spread difference (rad)."""
    sq = (a.mean - b.mean) ** 2 + (a.spread - b.spread) ** 2
    out = {c: float(np.sqrt(sq[idx].mean())) for c, idx in CATEGORY_INDEX.items()}
    out["arm"] = float(np.sqrt(sq.mean()))
    return out


def gates(a: Descriptor, b: Descriptor, scale: float | None = None,
          floor: float | None = None) -> dict[str, float]:
    """floor + (1 − floor)·exp(−(d/scale)²) per category and for the whole arm ("arm"); for a
    pooled `a`, the largest over its sources."""
    scale = GATE_SCALE if scale is None else scale
    floor = GATE_FLOOR if floor is None else floor
    found = [distances(src, b) for src in a.sources()]
    return {k: float(floor + (1 - floor) * np.exp(-((min(d[k] for d in found) / scale) ** 2)))
            for k in found[0]}


class Gating(Component[Descriptor]):
    """Scales every term's weight by the input's similarity to the term's source take; first,
    since every other part reads the gates."""

    name = "gating"
    stage = Stage.GATING

    def learn(self, pair: Pair) -> Descriptor:
        """The neutral take's descriptor."""
        return describe(pair.neutral.times, pair.neutral.positions)

    def apply(self, value: np.ndarray, terms: Sequence[Term[Descriptor]],
              at: Styling) -> np.ndarray:
        """Each term's gates times its gates against the input."""
        here = at.input_fact("descriptor", lambda: describe(at.motion.times,
                                                            at.motion.positions))
        found = [self.against(t.params, here, at) for t in terms]
        return value * np.array([[g[k] for k in GATES] for g in found])

    @staticmethod
    def against(source: Descriptor, here: Descriptor, at: Styling) -> dict[str, float]:
        """`gates(source, here)`, kept with the input's analysis: keyed by the source's
        identity, which the kept entry holds on to (so the id is never reused meanwhile)."""
        kept = at.input_fact(f"gates {id(source)}", lambda: (source, gates(source, here)))
        return kept[1]

    def pool(self, params: Sequence[Descriptor], shrinkage: Shrinkage) -> Descriptor:
        """Every source's descriptor, kept (nothing to shrink: the gate takes the nearest)."""
        found = [d for p in params for d in p.sources()]
        if len(found) == 1:
            return found[0]
        return Descriptor(np.stack([d.mean for d in found]), np.stack([d.spread for d in found]))

    def to_json(self, params: Descriptor) -> dict[str, Any]:
        """{"mean", "spread"}, a number per joint each (a list of such mappings, one per
        source, for a pooled transform)."""
        if params.mean.ndim == 1:
            return {"mean": rounded(params.mean), "spread": rounded(params.spread)}
        return {k: [rounded(row) for row in getattr(params, k)] for k in ("mean", "spread")}

    def from_json(self, doc: Any, source: str) -> Descriptor:
        """Both numbers per joint (or lists of them, one per source, of the same length)."""
        part = doc if isinstance(doc, dict) else {}
        if isinstance(part.get("mean"), list) and isinstance(part.get("spread"), list):
            rows = {k: part[k] for k in ("mean", "spread")}
            if not rows["mean"] or len(rows["mean"]) != len(rows["spread"]):
                raise InputError("mean and spread must list as many sources", source=source,
                                 field=self.field)
            return Descriptor(*(np.stack([numbers(r, JOINTS, source, f"{self.field}.{k}")
                                          for r in rows[k]]) for k in ("mean", "spread")))
        return Descriptor(*(numbers(part.get(k), JOINTS, source, f"{self.field}.{k}")
                            for k in ("mean", "spread")))
