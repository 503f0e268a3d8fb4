"""Holds: stretches where the wrist is nearly still, timed on their own.

A hold has no arc length, so an arc-length warp cannot tell a short pause from a long one. A
frame is held when the wrist speed stays below `HOLD_FRACTION` of the take's fast speed (its
95th percentile) for at least `HOLD_MIN` seconds. A pair gives two ratios: moving time M_E/M_N
and held time H_E/H_N (the moving ratio where either take holds for less than `HOLD_MIN`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from styler.style.components.base import Component, Pair, Stage, Styling, Term, product, read_ratio
from styler.style.pooling import Shrinkage, log_pool
from styler.style.speed import TEMPO_CAP

HOLD_FRACTION = 0.1
"""Wrist speed, as a fraction of the take's 95th-percentile speed, below which it holds."""

HOLD_MIN = 0.2
"""Shortest hold, seconds."""


@dataclass(frozen=True)
class HoldTiming:
    """Held and moving time (s) of one take."""

    held: float
    moving: float


def held(speed: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Per frame, whether the wrist is in a hold (runs of slow frames lasting HOLD_MIN)."""
    fast = float(np.percentile(speed, 95))
    slow = speed < HOLD_FRACTION * fast if fast > 0 else np.ones(len(speed), dtype=bool)
    edges = np.diff(np.concatenate(([0], slow.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    keep = times[ends] - times[starts] >= HOLD_MIN
    run = np.cumsum(edges[:-1] == 1) - 1  # index of the slow run each frame belongs to
    return slow & keep[np.maximum(run, 0)] if len(starts) else slow


def timing(speed: np.ndarray, times: np.ndarray) -> HoldTiming:
    """Held and moving time of a take (frame intervals whose both ends are held count held)."""
    mask = held(speed, times)
    dt = np.diff(times)
    hold = float(np.sum(dt[mask[:-1] & mask[1:]]))
    return HoldTiming(hold, float(np.sum(dt)) - hold)


def ratios(neutral: HoldTiming, emotional: HoldTiming) -> tuple[float, float]:
    """(moving ratio M_E/M_N, held ratio H_E/H_N), each within [1/TEMPO_CAP, TEMPO_CAP]."""
    move = emotional.moving / neutral.moving if neutral.moving > 0 else 1.0
    move = float(np.clip(move, 1 / TEMPO_CAP, TEMPO_CAP))
    if neutral.held < HOLD_MIN or emotional.held < HOLD_MIN:
        return move, move
    return move, float(np.clip(emotional.held / neutral.held, 1 / TEMPO_CAP, TEMPO_CAP))


def interval_gain(mask: np.ndarray, move: float, hold: float) -> np.ndarray:
    """Time stretch per frame interval: `hold` where both ends are held, else `move`."""
    return np.where(mask[:-1] & mask[1:], hold, move)


@dataclass(frozen=True)
class HoldsParams:
    """Moving time M_E/M_N and held time H_E/H_N of a pair."""

    move_ratio: float
    hold_ratio: float


class Holds(Component[HoldsParams]):
    """Stretches held and moving intervals of the input by their own blended ratios."""

    name = "holds"
    stage = Stage.TIMING

    def learn(self, pair: Pair) -> HoldsParams:
        """Both ratios from the takes' wrist speeds."""
        takes = (pair.neutral, pair.emotional)
        return HoldsParams(*ratios(*(timing(v, t.times)
                                     for v, t in zip(pair.speeds, takes, strict=True))))

    def apply(self, value: np.ndarray, terms: Sequence[Term[HoldsParams]],
              at: Styling) -> np.ndarray:
        """The gain per interval times Π hold^w where the input holds, Π move^w elsewhere."""
        weights = [t.arm for t in terms]
        move = float(product((t.params.move_ratio for t in terms), weights))
        hold = float(product((t.params.hold_ratio for t in terms), weights))
        return value * interval_gain(held(at.speed, at.times), move, hold)

    def pool(self, params: Sequence[HoldsParams], shrinkage: Shrinkage) -> HoldsParams:
        """Both ratios pooled in log space (family "tempo")."""
        rho = shrinkage.rho("tempo")
        move, hold = log_pool([[p.move_ratio, p.hold_ratio] for p in params], rho,
                              shrinkage.agreement)
        return HoldsParams(float(move), float(hold))

    def to_json(self, params: HoldsParams) -> dict[str, Any]:
        """{"move_ratio", "hold_ratio"}."""
        return {"move_ratio": round(params.move_ratio, 9),
                "hold_ratio": round(params.hold_ratio, 9)}

    def from_json(self, doc: Any, source: str) -> HoldsParams:
        """Both ratios, positive."""
        return HoldsParams(*(read_ratio(doc, k, source, self.field)
                             for k in ("move_ratio", "hold_ratio")))
