"""Repair an infeasible styled trajectory: slow it down uniformly, or style it less intensely.

Slowing by k (time scaled by k about the start) keeps the emotional timing profile, divides
inertial torque by k², damping-side losses and speeds by k, and leaves gravity and the path
unchanged: it fixes speed, dynamic torque and tracking violations, never a joint limit or a
collision, nor a gravity-bound torque. Those need a smaller intensity, searched on the caller's
`style_fn(intensity)` by a coarse descending scan refined by bisection, since feasibility need
not be monotone in intensity. Every returned trajectory is the exact object that passed the
check.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from styler.errors import InputError
from styler.motion.trajectory import Trajectory
from styler.physics.check import DEFAULT_LIMITS, CheckLimits, Report, check
from styler.robot.arm import Arm, load_arm

PATH_KINDS = frozenset({"limit", "collision"})
"""Violations of the path itself, which no retiming changes (unless found on the simulated
arm's path, which lags differently at another speed)."""

SCAN_LEVELS = 10
"""Intensities tried from the top before bisecting: intensity·(1 − j/SCAN_LEVELS), j = 1…10."""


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
    """The same path k times slower: times (boundaries, markers) scaled by k about the first
    instant.

    The interpolating spline of the scaled samples is the original spline at t/k, so velocities
    scale by 1/k and accelerations by 1/k² exactly.
    """
    if not (math.isfinite(k) and k > 0):
        raise InputError(f"must be positive, got {k:g}", field="slowdown")
    t0 = float(trajectory.times[0])
    bounds = (None if trajectory.boundaries is None
              else tuple(t0 + k * (b - t0) for b in trajectory.boundaries))
    meta = {**trajectory.metadata, "slowdown": float(k)}
    if meta.get("markers"):
        meta["markers"] = [[name, t0 + k * (t - t0)] for name, t in meta["markers"]]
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
    as_is_margin: float = 0.05,
    progress: Callable[[int], None] | None = None,
) -> RepairResult:
    """Make `trajectory` (styled at `intensity`) feasible with as little change as possible.

    1. Feasible as it is: returned unchanged.
    2. Else the smallest slow-down k in [1, max_slowdown] that passes, by bisection to a relative
       `tolerance` (k·(1 − tolerance) fails), unless a path violation or a check at
       `max_slowdown` shows that slowing cannot help.
    3. Else, with `style_fn`, the largest intensity in [0, intensity] that passes with some
       k ≤ max_slowdown, then the smallest k for it. Feasibility need not be monotone in
       intensity (a component gating on, a collision the path grazes at one amplitude only), so
       the intensities intensity·(1 − j/SCAN_LEVELS) are tried from the top down, and the
       bracket between the first that passes and the level above it is bisected to
       `tolerance`·intensity. Missed at worst: intensities that pass only on an interval lying
       between two scan levels above the first that passes, or above a failing band inside the
       bracket (the answer is then a lower boundary of that bracket).
       If that intensity needs k > 1, a lower one that passes at the original speed is preferred
       when it is at most min(`as_is_margin`, k − 1)·intensity lower: losing a fraction f of the
       requested intensity counts as the same change as slowing down by 1 + f, and no more than
       `as_is_margin` of the intensity is given up to keep the tempo (0 turns this off).
    4. Else not feasible: no trajectory.
    `progress`, if given, is called with the number of checks run after each check.
    """
    arm = arm or load_arm()
    for name, value, low in (("max_slowdown", max_slowdown, 1.0), ("tolerance", tolerance, 0.0),
                             ("intensity", intensity, 0.0), ("as_is_margin", as_is_margin, 0.0)):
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

    found = _largest_intensity(search, style_fn, float(intensity), as_is_margin)
    if found is None:
        return RepairResult(False, None, 1.0, asked, None, original, original,
                            cannot + "; even intensity 0 (the neutral motion) is infeasible",
                            search.checks)
    x, k, fixed, report = found
    change = f"intensity {intensity:.3f} → {x:.3f}" + (f", slowed down {k:.3f}×" if k > 1
                                                        else "")
    return RepairResult(True, fixed, k, asked, x, report, original, f"{cannot}; {change}",
                        search.checks)


def _largest_intensity(
    search: _Search, style_fn: Callable[[float], Trajectory], intensity: float, margin: float
) -> tuple[float, float, Trajectory, Report] | None:
    """Step 3 of `repair` (intensity, k, trajectory, report), or None when nothing passes."""
    probes: list[_Probe] = []

    def probe(x: float, slow: bool = True) -> _Probe:
        found = search.probe(x, style_fn(x), slow=slow)
        probes.append(found)
        return found

    levels = dict.fromkeys(intensity * (1 - j / SCAN_LEVELS) for j in range(1, SCAN_LEVELS + 1))
    top, best = intensity, None  # `top` fails (the requested intensity, or the level above)
    for x in levels:  # down to exactly 0, each once (all 0 when intensity is)
        best = probe(x)
        if best.passes:
            break
        top = x
    if best is None or not best.passes:
        return None
    while top - best.intensity > search.tolerance * intensity:
        candidate = probe(0.5 * (best.intensity + top))
        if candidate.passes:
            best = candidate
        else:
            top = candidate.intensity
    if best.as_is:
        return best.intensity, 1.0, best.trajectory, best.report
    slowest = search.slowest_needed(best.trajectory, best.report, best.slow)
    assert slowest is not None  # it passed slowed down by max_slowdown, and that check stands
    k, fixed, report = slowest
    floor = max(0.0, best.intensity - min(margin, k - 1.0) * intensity)
    if floor >= best.intensity:
        return best.intensity, k, fixed, report
    as_is = max((p for p in probes if p.as_is and p.intensity >= floor),
                key=lambda p: p.intensity, default=None)
    if as_is is None:
        as_is = probe(floor, slow=False)
        if not as_is.as_is:
            return best.intensity, k, fixed, report
    ceiling = min(p.intensity for p in probes if not p.as_is and p.intensity > as_is.intensity)
    while ceiling - as_is.intensity > search.tolerance * intensity:
        candidate = probe(0.5 * (as_is.intensity + ceiling), slow=False)
        if candidate.as_is:
            as_is = candidate
        else:
            ceiling = candidate.intensity
    return as_is.intensity, 1.0, as_is.trajectory, as_is.report


def format_repair(result: RepairResult) -> str:
    """One line on what changed (or why nothing works)."""
    verdict = "repaired" if result.feasible else "cannot repair"
    return f"{verdict}: {result.reason} ({result.checks} checks)"


@dataclass(frozen=True, eq=False)
class _Probe:
    """One intensity tried: its check as it is and, if run, at the maximal slow-down."""

    intensity: float
    trajectory: Trajectory
    report: Report
    slow: tuple[Trajectory, Report] | None

    @property
    def as_is(self) -> bool:
        return self.report.feasible

    @property
    def passes(self) -> bool:
        """Feasible as it is or slowed down by at most max_slowdown."""
        return self.as_is or (self.slow is not None and self.slow[1].feasible)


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

    def probe(self, intensity: float, trajectory: Trajectory, slow: bool = True) -> _Probe:
        """Check as it is and, if that fails, `slow` and slowing can help, at max_slowdown."""
        report = self.check(trajectory)
        at_max = None
        if slow and not report.feasible and not _on_path(report) and self.max_slowdown > 1.0:
            slowest = slowed(trajectory, self.max_slowdown)
            at_max = slowest, self.check(slowest)
        return _Probe(intensity, trajectory, report, at_max)

    def slowest_needed(
        self, trajectory: Trajectory, report: Report,
        at_max: tuple[Trajectory, Report] | None = None,
    ) -> tuple[float, Trajectory, Report] | None:
        """Smallest feasible k (with its trajectory and report) for an infeasible trajectory.

        `at_max`, if given, is the trajectory slowed down by max_slowdown and its check."""
        if _on_path(report) or self.max_slowdown <= 1.0:
            return None
        hi = self.max_slowdown
        if at_max is None:
            best = slowed(trajectory, hi)
            at_max = best, self.check(best)
        best, best_report = at_max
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
