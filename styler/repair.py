"""Repair an infeasible styled trajectory: slow it down uniformly, or style it less intensely.

Slowing by k (time scaled by k about the start) keeps the emotional timing profile, divides
inertial torque by k², damping-side losses and speeds by k, and leaves gravity and the path
unchanged: it fixes speed, dynamic torque and tracking violations, never a joint limit or a
collision, nor a gravity-bound torque. Those need a smaller intensity, found by bisection on the
caller's `style_fn(intensity)`. Every returned trajectory is the exact object that passed the
check.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from styler.arm import Arm, load_arm
from styler.check import DEFAULT_LIMITS, CheckLimits, Report, check
from styler.errors import InputError
from styler.trajectory import Trajectory

PATH_KINDS = frozenset({"limit", "collision"})
"""Violations of the path itself, which no retiming changes (unless found on the simulated
arm's path, which lags differently at another speed)."""


@dataclass(frozen=True, eq=False)
class RepairResult:
    """What repair changed and the check of what it returns.

    `slowdown` is k ≥ 1 (times scaled by k); `intensity_requested` and `intensity` are None
    when no `style_fn` was given. When `feasible` is False, `trajectory` is None and `report`
    is the check of the original. `checks` counts the checks run.
    """

    feasible: bool
    trajectory: Trajectory | None
    slowdown: float
    intensity_requested: float | None
    intensity: float | None
    report: Report
    original: Report
    reason: str
    checks: int


def slowed(trajectory: Trajectory, k: float) -> Trajectory:
    """The same path k times slower: times (and boundaries) scaled by k about the first instant.

    The interpolating spline of the scaled samples is the original spline at t/k, so velocities
    scale by 1/k and accelerations by 1/k² exactly.
    """
    if not (math.isfinite(k) and k > 0):
        raise InputError(f"must be positive, got {k:g}", field="slowdown")
    t0 = float(trajectory.times[0])
    bounds = (None if trajectory.boundaries is None
              else tuple(t0 + k * (b - t0) for b in trajectory.boundaries))
    meta = {**trajectory.metadata, "slowdown": float(k)}
    return trajectory.replace(times=t0 + k * (trajectory.times - t0), boundaries=bounds,
                              metadata=meta)


def repair(
    trajectory: Trajectory,
    style_fn: Callable[[float], Trajectory] | None = None,
    arm: Arm | None = None,
    limits: CheckLimits = DEFAULT_LIMITS,
    *,
    intensity: float = 1.0,
    max_slowdown: float = 4.0,
    tolerance: float = 0.01,
    progress: Callable[[int], None] | None = None,
) -> RepairResult:
    """Make `trajectory` (styled at `intensity`) feasible with as little change as possible.

    1. Feasible as it is: returned unchanged.
    2. Else the smallest slow-down k in [1, max_slowdown] that passes, by bisection to a relative
       `tolerance` (k·(1 − tolerance) fails), unless a path violation or a check at
       `max_slowdown` shows that slowing cannot help.
    3. Else, with `style_fn`, the largest intensity in [0, intensity] that passes with some
       k ≤ max_slowdown (bisection to `tolerance`·intensity), then the smallest k for it.
    4. Else not feasible: no trajectory.
    `progress`, if given, is called with the number of checks run after each check.
    """
    arm = arm or load_arm()
    for name, value, low in (("max_slowdown", max_slowdown, 1.0), ("tolerance", tolerance, 0.0),
                             ("intensity", intensity, 0.0)):
        if not (math.isfinite(value) and value >= low) or (name == "tolerance" and value <= 0):
            raise InputError(f"{value:g} out of range", field=name)
    search = _Search(arm, limits, max_slowdown, tolerance, progress=progress)
    original = search.check(trajectory)
    asked = intensity if style_fn is not None else None
    if original.feasible:
        return RepairResult(True, trajectory, 1.0, asked, asked, original, original,
                            "feasible as it is", search.checks)

    why = _summary(original)
    retimed = search.slowest_needed(trajectory, original)
    if retimed is not None:
        k, fixed, report = retimed
        return RepairResult(True, fixed, k, asked, asked, report, original,
                            f"{why}: slowed down {k:.3f}×", search.checks)
    cannot = (f"{why}: slowing cannot help (path violation)" if _on_path(original)
              else f"{why}: still infeasible slowed down {max_slowdown:g}×")
    if style_fn is None:
        return RepairResult(False, None, 1.0, None, None, original, original,
                            cannot + "; no style function to lower the intensity",
                            search.checks)

    neutral = style_fn(0.0)
    if not search.passes(neutral):
        return RepairResult(False, None, 1.0, asked, None, original, original,
                            cannot + "; even intensity 0 (the neutral motion) is infeasible",
                            search.checks)
    lo, hi, best = 0.0, float(intensity), neutral
    while hi - lo > tolerance * intensity:
        mid = 0.5 * (lo + hi)
        candidate = style_fn(mid)
        if search.passes(candidate):
            lo, best = mid, candidate
        else:
            hi = mid
    first = search.check(best)
    if first.feasible:
        k, fixed, report = 1.0, best, first
    else:
        found = search.slowest_needed(best, first)
        if found is None:  # feasibility was not monotone in k; report honestly
            return RepairResult(False, None, 1.0, asked, None, original, original,
                                cannot + f"; intensity {lo:.3f} passed once but not again",
                                search.checks)
        k, fixed, report = found
    change = f"intensity {intensity:.3f} → {lo:.3f}" + (f", slowed down {k:.3f}×" if k > 1
                                                         else "")
    return RepairResult(True, fixed, k, asked, lo, report, original, f"{cannot}; {change}",
                        search.checks)


def format_repair(result: RepairResult) -> str:
    """One line on what changed (or why nothing works)."""
    verdict = "repaired" if result.feasible else "cannot repair"
    return f"{verdict}: {result.reason} ({result.checks} checks)"


@dataclass
class _Search:
    """Checks with a counter, and the slow-down bisection."""

    arm: Arm
    limits: CheckLimits
    max_slowdown: float
    tolerance: float
    checks: int = 0
    progress: Callable[[int], None] | None = None

    def check(self, trajectory: Trajectory) -> Report:
        self.checks += 1
        report = check(trajectory, self.arm, limits=self.limits)
        if self.progress is not None:
            self.progress(self.checks)
        return report

    def passes(self, trajectory: Trajectory) -> bool:
        """Feasible as it is or slowed down by at most max_slowdown."""
        report = self.check(trajectory)
        if report.feasible:
            return True
        if _on_path(report) or self.max_slowdown <= 1.0:
            return False
        return self.check(slowed(trajectory, self.max_slowdown)).feasible

    def slowest_needed(
        self, trajectory: Trajectory, report: Report
    ) -> tuple[float, Trajectory, Report] | None:
        """Smallest feasible k (with its trajectory and report) for an infeasible trajectory."""
        if _on_path(report) or self.max_slowdown <= 1.0:
            return None
        hi = self.max_slowdown
        best = slowed(trajectory, hi)
        best_report = self.check(best)
        if not best_report.feasible:
            return None
        lo = 1.0
        while hi / lo > 1.0 + self.tolerance:
            mid = math.sqrt(lo * hi)
            candidate = slowed(trajectory, mid)
            candidate_report = self.check(candidate)
            if candidate_report.feasible:
                hi, best, best_report = mid, candidate, candidate_report
            else:
                lo = mid
        return hi, best, best_report


def _on_path(report: Report) -> bool:
    """Whether the trajectory's own path breaks a limit or collides."""
    return any(v.kind in PATH_KINDS and v.source == "path" for v in report.violations)


def _summary(report: Report) -> str:
    """`torque at elbow_flex, limit at wrist_dev` — the kinds and where, in order of appearance."""
    seen: dict[str, list[str]] = {}
    for v in report.violations:
        where = seen.setdefault(v.kind, [])
        name = v.joint + (" (simulated)" if v.kind == "collision" and v.source != "path" else "")
        if name not in where:
            where.append(name)
    return ", ".join(f"{kind} at {'/'.join(w) if kind != 'collision' else ' & '.join(w)}"
                     for kind, w in seen.items())
