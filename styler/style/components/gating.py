"""Transfer gating: a transform acts fully on a gesture like the one it was learned on, and only
partly on a very different one.

The source's neutral take is summarised per joint by its time-averaged pose and its spread
(standard deviation over time): eighteen numbers, no trajectory. A new motion's distance from it
in a category is the RMS over the category's joints of both differences (rad), and its gate is
F + (1 − F)·exp(−(d/GATE_SCALE)²), F = GATE_FLOOR: 1 for the same gesture, F + 0.37·(1 − F) at
one GATE_SCALE away, never below F. The timing
components use the gate of the whole arm (all nine joints).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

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

GATE_SCALE = 0.3
"""rad: the pose/spread distance at which the gate has fallen by exp(−1) toward its floor."""

GATE_FLOOR = 0.25
"""The least share of its strength a transform keeps on a gesture however different: the
library's gestures are all far from the dataset's contents (arm gate 0.03-0.4 without a floor),
where an unfloored gate leaves them almost neutral; on the leave-one-content-out experiment a
floor of 0.25 costs 0.02 on duration and DTW and gains on speed (docs/validation.md)."""


@dataclass(frozen=True, eq=False)
class Descriptor:
    """Per joint, the time-averaged pose and the standard deviation over time (rad)."""

    mean: np.ndarray  # (9,)
    spread: np.ndarray  # (9,)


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
    """floor + (1 − floor)·exp(−(d/scale)²) per category and for the whole arm ("arm")."""
    scale = GATE_SCALE if scale is None else scale
    floor = GATE_FLOOR if floor is None else floor
    return {k: float(floor + (1 - floor) * np.exp(-((d / scale) ** 2)))
            for k, d in distances(a, b).items()}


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
        here = describe(at.motion.times, at.motion.positions)
        found = [gates(t.params, here) for t in terms]
        return value * np.array([[g[k] for k in GATES] for g in found])

    def to_json(self, params: Descriptor) -> dict[str, Any]:
        """{"mean", "spread"}, a number per joint each."""
        return {"mean": rounded(params.mean), "spread": rounded(params.spread)}

    def from_json(self, doc: Any, source: str) -> Descriptor:
        """Both numbers per joint."""
        part = doc if isinstance(doc, dict) else {}
        return Descriptor(*(numbers(part.get(k), JOINTS, source, f"{self.field}.{k}")
                            for k in ("mean", "spread")))
