"""Pooling several pairs of one emotion: per-feature shrinkage toward no change.

Each learned feature is a change y (a log ratio, or an offset) that the pair's action showed.
Across actions the same emotion's change varies a lot (research notes, style-transfer §4/§5.1),
so a feature is trusted in proportion to how consistently the pairs agree on it:

    ŷ = ȳ · a · n/(n + ρ),    a = ȳ² / (ȳ² + s²/n)

with ȳ the mean over the n pairs, s² their variance (ddof 1; a = 1 for one pair), and ρ a prior
per feature family (how much a single action's change is expected to differ from the emotion's:
0 trusts one pair fully). Where the pairs disagree in sign or size, a falls toward 0 and the
feature toward no change; where they agree, a ≈ 1. This is the posterior mean of the notes'
hierarchical model y_i = μ + u_i, u_i ~ N(0, ρ·S²), with the agreement factor as an empirical
estimate of μ²/(μ² + var ȳ).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

FAMILIES = ("tempo", "speed", "amplitude", "posture", "posture_arm", "other")
"""Feature families with one prior each: tempo (time ratios, speed templates), speed (mean joint
speed, band gains), amplitude (spread ratios), posture (the sternum's mean-pose offsets),
posture_arm (the other joints' offsets; default: posture's prior), other (lags)."""


@dataclass(frozen=True)
class Shrinkage:
    """The prior ρ per feature family (missing: 0) and whether the agreement factor is used."""

    prior: Mapping[str, float] = field(default_factory=dict)
    agreement: bool = True

    def rho(self, family: str) -> float:
        """ρ of a family (0 unless given)."""
        return float(self.prior.get(family, 0.0))

    def to_json(self) -> dict[str, Any]:
        """{"prior": {family: ρ}, "agreement": bool}."""
        return {"prior": {k: round(float(v), 9) for k, v in self.prior.items()},
                "agreement": self.agreement}


def shrink(values: Any, rho: float = 0.0, agreement: bool = True) -> np.ndarray:
    """The pooled change per feature from `values` (pairs, ...): see the module. One pair with
    ρ = 0 gives its own values exactly."""
    y = np.asarray(values, dtype=float)
    n = y.shape[0]
    mean = y.mean(axis=0)
    factor = n / (n + rho)
    if n > 1 and agreement:
        var = y.var(axis=0, ddof=1) / n
        sq = mean**2
        with np.errstate(invalid="ignore", divide="ignore"):
            a = np.where(sq + var > 0, sq / (sq + var), 1.0)
        return mean * a * factor
    return mean * factor


def log_pool(ratios: Any, rho: float = 0.0, agreement: bool = True) -> np.ndarray:
    """Pooled ratios (pairs, ...) > 0: shrunk in log space, so no change is ratio 1."""
    return np.exp(shrink(np.log(np.asarray(ratios, dtype=float)), rho, agreement))
