"""The one interface of the components beyond the paper (as mink's tasks and limits share theirs).

A component learns its own small, frozen params from a neutral/emotional take pair (`learn`),
applies them to a motion at the blend's weights (`apply`), and writes them to and reads them from
its object in a transform file's "components" (`to_json`, `from_json`). The transform runs the
enabled ones stage by stage (`Stage`), by `rank` within a stage; `styler.style.components`
registers them by name.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Generic, TypeVar

import numpy as np

from styler.errors import InputError
from styler.motion.numbers import finite_number
from styler.motion.trajectory import MAX_ABS_ANGLE, Trajectory, not_radians
from styler.robot.arm import CATEGORIES, JOINTS, Arm, per_joint
from styler.style.pooling import Shrinkage

P = TypeVar("P")


class Stage(enum.IntEnum):
    """Where in the transform a component acts (in this order), and what its `apply` shapes."""

    GATING = 0  # each term's gate per GATES entry, an array (terms, len(GATES))
    SPATIAL = 1  # poses (frames, 9) on the input's time base, after the paper's amplitude part
    TIMING = 2  # time stretch per frame interval of the input, for the speed part's warp
    FINISH = 3  # poses of the re-timed motion, before the gesture's anchors are pinned
    LIMITS = 4  # poses of the re-timed motion after the anchors: the last word (joint limits)


GATES = (*CATEGORIES, "arm")
"""What a gate is given for: each category (the spatial stage, the amplitude part) and the whole
arm (the speed part, the timing and finish stages)."""


@dataclass(frozen=True, eq=False)
class Pair:
    """A neutral and an emotional take of one action: what every component learns from."""

    neutral: Trajectory
    emotional: Trajectory
    speeds: tuple[np.ndarray, np.ndarray]  # each take's wrist speed per frame
    periods: tuple[int, int]  # each take's number of basic periods
    tempo_source: str = "both"  # how tempo estimates its ratio (tempo.TempoSource)
    bounds: tuple[np.ndarray, np.ndarray] | None = None  # each take's basic periods (frames)


@dataclass(frozen=True, eq=False)
class Term(Generic[P]):
    """One blend term as a component sees it: what its emotion learned, its weight (intensity)
    and its gates (all 1 without gating)."""

    params: P
    weight: float
    gate: Mapping[str, float]

    @property
    def joints(self) -> np.ndarray:
        """The weight per joint, gated by the joint's category (9,)."""
        return self.weight * per_joint(self.gate)

    @property
    def arm(self) -> float:
        """The weight gated for the whole arm."""
        return self.weight * self.gate["arm"]


@dataclass(frozen=True, eq=False)
class Styling:
    """The neutral motion being styled, as the components see it."""

    motion: Trajectory  # the input
    bounds: np.ndarray  # its basic periods (frame indices, first and last frame included)
    speed: np.ndarray  # its wrist speed per frame
    tau_c: float  # its characteristic time (s)
    arm: Arm
    times: np.ndarray  # frame times of what a stage shapes: the input's, or the re-timed ones
    kept: dict[str, Any] = field(default_factory=dict)  # what `input_fact` computed, by name
    source: np.ndarray | None = None  # the input time each frame of `times` reads from (None:
    # `times` are the input's own)

    @property
    def duration(self) -> float:
        """Length of `times` (s), as Trajectory.duration."""
        return float(self.times[-1] - self.times[0])

    def frame_bounds(self) -> np.ndarray:
        """The input's basic periods as frames of `times`: the first frame reading from each
        interior boundary (the first and last frame at the ends; periods left without a frame
        of their own merge)."""
        if self.source is None:
            return self.bounds
        inner = np.searchsorted(self.source, self.motion.times[self.bounds[1:-1]])
        return np.unique(np.concatenate(([0], np.clip(inner, 0, len(self.source) - 1),
                                         [len(self.source) - 1])))

    def input_fact(self, name: str, compute: Callable[[], Any]) -> Any:
        """A figure of the input motion, computed once per input (`kept` lives as long as the
        transform keeps the input's analysis: restyling a gesture reuses it)."""
        if name not in self.kept:
            self.kept[name] = compute()
        return self.kept[name]


class Component(ABC, Generic[P]):
    """A component beyond the paper, learned from the same pair as the paper's two parts.

    `name` is its key in `--components` and in a transform file's "components"; `stage` and
    `rank` (lower first within a stage) place it in the transform; `stored` is False for one
    that learns nothing (it has no object in the file).
    """

    name: ClassVar[str]
    stage: ClassVar[Stage]
    rank: ClassVar[int] = 0
    stored: ClassVar[bool] = True

    @abstractmethod
    def learn(self, pair: Pair) -> P:
        """Its params, learned from a take pair."""

    @abstractmethod
    def apply(self, value: np.ndarray, terms: Sequence[Term[P]], at: Styling) -> np.ndarray:
        """`value` (what its stage shapes, see Stage) after this component, for every term of
        the blend at once."""

    def pool(self, params: Sequence[P], shrinkage: Shrinkage) -> P:
        """Its params from several pairs of one emotion (each learned by `learn`), each feature
        shrunk toward no change by `shrinkage` (styler.style.pooling). A component that does
        not override it can only be learned from one pair."""
        if len(params) == 1:
            return params[0]
        raise InputError(f"component {self.name} cannot be learned from several pairs",
                         field=self.field)

    def unchanged(self) -> P | None:
        """Its params for "no change", used when a file written before it existed lacks its
        object (None: the object is required)."""
        return None

    @abstractmethod
    def to_json(self, params: P) -> dict[str, Any]:
        """Its params as its object in a transform file (numbers rounded to 9 digits)."""

    @abstractmethod
    def from_json(self, doc: Any, source: str) -> P:
        """Its params from its object in a transform file, validated (errors name `field`)."""

    @property
    def field(self) -> str:
        """Where its object sits in a transform file, for error messages."""
        return f"components.{self.name}"


class Fixed(Component[None]):
    """A component that learns nothing from the pair (its params are None, nothing is stored)."""

    stored = False

    def learn(self, pair: Pair) -> None:
        """Nothing to learn."""

    def pool(self, params: Sequence[None], shrinkage: Shrinkage) -> None:
        """Nothing to pool."""

    def to_json(self, params: None) -> dict[str, Any]:
        """Nothing to store."""
        return {}

    def from_json(self, doc: Any, source: str) -> None:
        """Nothing to read."""


def product(values: Iterable[Any], weights: Iterable[Any]) -> Any:
    """Π values^weights (elementwise for arrays): how the ratios of a blend's terms combine."""
    return np.exp(sum(w * np.log(v) for v, w in zip(values, weights, strict=True)))


def weighted_sum(values: Iterable[Any], weights: Iterable[Any]) -> Any:
    """Σ weights·values: how the offsets and lags of a blend's terms combine."""
    return sum(w * v for v, w in zip(values, weights, strict=True))


def rounded(values: Mapping[str, float] | np.ndarray, names: tuple[str, ...] = JOINTS
            ) -> dict[str, float]:
    """A mapping (or an array named by `names`) with its numbers rounded to 9 digits."""
    items = values.items() if isinstance(values, Mapping) else zip(names, values, strict=True)
    return {k: round(float(v), 9) for k, v in items}


def numbers(doc: Any, names: tuple[str, ...], source: str, field: str,
            positive: bool = False, others: tuple[str, ...] | None = None) -> np.ndarray:
    """Finite numbers for each name of a mapping (positive ones if asked); with `others`, any
    key neither a name nor one of them is refused (a misspelt joint is not silently ignored)."""
    if not isinstance(doc, dict):
        raise InputError(f"must map {', '.join(names[:2])}, ... to numbers", source=source,
                         field=field)
    unknown = [] if others is None else [k for k in doc if k not in names and k not in others]
    if unknown:
        kind = "joint" if names == JOINTS else "name"
        raise InputError(f"unknown {kind} {unknown[0]!r} (use {', '.join(names)})",
                         source=source, field=field)
    out = []
    for k in names:
        v = doc.get(k)
        if not finite_number(v) or (positive and v <= 0):
            raise InputError(f"{k} must be a {'positive ' if positive else ''}number",
                             source=source, field=field)
        out.append(float(v))
    return np.array(out)


def angles(doc: Any, source: str, field: str, others: tuple[str, ...] = ()) -> np.ndarray:
    """An angle per joint (rad) of a mapping with no other keys but `others`; one larger than
    any joint turns is refused as degrees, as the trajectory files' angles are."""
    values = numbers(doc, JOINTS, source, field, others=others)
    for name, v in zip(JOINTS, values, strict=True):
        if abs(v) > MAX_ABS_ANGLE:
            raise InputError(not_radians(v), source=source, field=f"{field}.{name}")
    return values


def read_ratio(doc: Any, name: str, source: str, field: str) -> float:
    """One positive number of a mapping (a learned ratio)."""
    return float(numbers(doc, (name,), source, field, True)[0])


def by_category(doc: Any, source: str, field: str, positive: bool = False) -> dict[str, float]:
    """A number per category of a mapping."""
    return dict(zip(CATEGORIES, numbers(doc, CATEGORIES, source, field, positive),
                    strict=True))
