"""From a gesture and an emotion to a motion that may be played: style, check, repair.

Nothing reaches a servo, simulated or real, unless `prepare` returned it with a feasible report:
`Prepared.playable` is the only trajectory a backend may play.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from styler.library.repair import RepairResult, repair
from styler.motion.trajectory import Trajectory
from styler.motion.transition import eased_to_rest
from styler.physics.check import DEFAULT_LIMITS, CheckLimits, Report, check
from styler.robot.arm import Arm, load_arm
from styler.style.speed import SpeedMode
from styler.style.transform import Blend, Method, Transform, style


@dataclass(frozen=True, eq=False)
class Prepared:
    """A styled gesture with its physics check (and the repair, if one was asked for)."""

    neutral: Trajectory
    styled: Trajectory  # as styled (its ends at rest), before any repair
    report: Report  # the check of `playable` if there is one, else of `styled`
    repair: RepairResult | None
    emotion: str
    intensity: float

    @property
    def feasible(self) -> bool:
        """Whether there is a checked trajectory to play."""
        return self.report.feasible

    @property
    def playable(self) -> Trajectory | None:
        """The checked trajectory to play, or None when the motion is infeasible."""
        if self.repair is not None:
            return self.repair.trajectory if self.repair.feasible else None
        return self.styled if self.report.feasible else None


class Infeasible(Exception):
    """A motion that failed the physics check and was not (or could not be) repaired."""

    def __init__(self, prepared: Prepared):
        self.prepared = prepared
        super().__init__(f"{prepared.emotion} at intensity {prepared.intensity:g} is not "
                         "feasible on this arm")


def prepare(
    neutral: Trajectory,
    emotion: Transform | Blend | None,
    intensity: float = 1.0,
    *,
    fix: bool = False,
    limits: CheckLimits = DEFAULT_LIMITS,
    parts: tuple[str, ...] = ("speed", "amplitude"),
    speed_mode: SpeedMode = "ratio",
    method: Method = "styler",
    components: Iterable[str] | None = None,
    arm: Arm | None = None,
    progress: Callable[[int], None] | None = None,
) -> Prepared:
    """Style `neutral`, bring its ends to rest where they move (`eased_to_rest`: the servos
    hold still before and after it), check it, and with `fix` repair it (slow-down, else lower
    intensity).

    `progress` is called with the number of repair checks run so far."""
    arm = arm or load_arm()

    def styled_at(x: float) -> Trajectory:  # to play, a motion starts and ends at rest
        return eased_to_rest(style(neutral, emotion, x, parts=parts, speed_mode=speed_mode,
                                   method=method, components=components, arm=arm))

    styled = styled_at(intensity)
    report = check(styled, arm, limits=limits)
    fixed = None
    if fix and not report.feasible:
        fixed = repair(styled, styled_at, arm, limits, intensity=intensity, progress=progress)
        report = fixed.report if fixed.feasible else report
    name = emotion.name if emotion is not None else "neutral"
    return Prepared(neutral, styled, report, fixed, name, intensity)
