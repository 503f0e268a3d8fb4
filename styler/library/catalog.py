"""Gestures and emotions by name: the built-in library plus user folders and plain file paths.

A gesture is a neutral motion: a keyframe file (`styler.gesture`), a trajectory file (JSON, CSV)
or a BVH capture. An emotion is a transform file (`styler.transform`); `neutral` is
the identity.
Names are looked up in the user folders first, then in the built-in `trajectories/`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

from styler.errors import InputError
from styler.library.emotions import RECIPES
from styler.motion.files import read_trajectory
from styler.motion.numbers import kind
from styler.motion.trajectory import Trajectory
from styler.resources import emotions_dir, gestures_dir
from styler.style.transform import Blend, Transform, parse_blend
from styler.style.transform_file import read_transform

if TYPE_CHECKING:
    from styler.library.prepare import Prepared

NEUTRAL = "neutral"
"""The identity emotion."""


def _is_path(name: str) -> bool:
    return "/" in name or "\\" in name or Path(name).suffix.lower() in (".json", ".csv", ".bvh")


def _file_format(path: Path) -> str | None:
    if path.suffix.lower() != ".json":
        return None
    try:
        return json.loads(path.read_text()).get("format")
    except (OSError, ValueError, AttributeError):
        return None


@lru_cache(maxsize=256)
def _load_gesture_file(path: str, mtime: float) -> Trajectory:
    p = Path(path)
    if _file_format(p) == "styler.gesture":
        from styler.motion.keyframes import load_gesture

        return load_gesture(p)
    return read_trajectory(p)


@lru_cache(maxsize=256)
def _load_emotion_file(path: str, mtime: float) -> Transform:
    return read_transform(path)


@dataclass(frozen=True)
class Library:
    """Where gestures and emotions are found: user folders first, then the built-in ones;
    with `files` False, names only (no file paths: `styler serve` reached over a network
    must not read the host's files, whose parse errors would quote them)."""

    gesture_dirs: tuple[Path, ...] = field(default_factory=tuple)
    emotion_dirs: tuple[Path, ...] = field(default_factory=tuple)
    builtin: bool = True
    files: bool = True

    def __post_init__(self) -> None:
        for name in ("gesture_dirs", "emotion_dirs"):
            dirs = getattr(self, name)
            if isinstance(dirs, str | Path):  # one folder, not its characters
                dirs = (dirs,)
            folders = tuple(Path(d) for d in dirs)
            missing = [str(d) for d in folders if not d.is_dir()]
            if missing:
                raise InputError("not a folder", source=missing[0], field=name)
            object.__setattr__(self, name, folders)

    def _dirs(self, user: Sequence[Path], builtin: Path) -> list[Path]:
        return [Path(d) for d in user] + ([builtin] if self.builtin else [])

    def gesture_names(self) -> list[str]:
        """Names of the gestures in the library folders."""
        return _names(self._dirs(self.gesture_dirs, gestures_dir()), ("*.json", "*.csv"))

    def emotion_names(self) -> list[str]:
        """Names of the emotions in the library folders, `neutral` first."""
        names = _names(self._dirs(self.emotion_dirs, emotions_dir()), ("*.json",))
        return [NEUTRAL, *(n for n in names if n != Path(RECIPES).stem)]

    def gesture(self, name: str | Trajectory) -> Trajectory:
        """A neutral gesture by name or file path (compiled gestures are cached); a Trajectory
        is its own gesture."""
        if isinstance(name, Trajectory):
            return name
        path = self._find(name, self._dirs(self.gesture_dirs, gestures_dir()),
                          (".json", ".csv"), "gesture", self.gesture_names)
        return _load_gesture_file(str(path), path.stat().st_mtime)

    def emotion(self, name: str) -> Transform | None:
        """An emotion transform by name or file path; None for `neutral`."""
        if name == NEUTRAL:
            return None
        _check_name(name, "emotion")
        path = self._find(name, self._dirs(self.emotion_dirs, emotions_dir()), (".json",),
                          "emotion", self.emotion_names)
        return _load_emotion_file(str(path), path.stat().st_mtime)

    def blend(self, spec: str) -> Blend:
        """An emotion or blend such as `angry@0.6+tired@0.4` (names or transform files)."""
        _check_name(spec, "emotion")
        return parse_blend(spec, self.emotion)

    def style(self, gesture: str | Trajectory, emotion: str = NEUTRAL, intensity: float = 1.0,
              **options) -> Trajectory:
        """The gesture styled with an emotion or blend (`angry@0.6+tired@0.4`); options go to
        `styler.style.transform.style` (parts, speed_mode, rate, method, components)."""
        from styler.style.transform import style

        return style(self.gesture(gesture), self.blend(emotion), intensity, **options)

    def check(self, gesture: str | Trajectory, emotion: str = NEUTRAL, intensity: float = 1.0,
              *, fix: bool = False, **options) -> Prepared:
        """Style and check in MuJoCo: a `styler.library.prepare.Prepared` (report, playable)."""
        from styler.library.prepare import prepare

        if not isinstance(fix, bool):
            raise InputError(f"must be True or False, not {kind(fix)}", field="fix")
        return prepare(self.gesture(gesture), self.blend(emotion), intensity, fix=fix,
                       **options)

    def _find(self, name, dirs, suffixes, what, names) -> Path:
        _check_name(name, what)
        if _is_path(name) and not self.files:
            raise InputError(f"a file path is not taken here, only a {what} name: "
                             f"{', '.join(names()) or 'none'}", field=what)
        if _is_path(name):
            path = Path(name)
            if not path.exists():
                raise InputError("file not found", source=name)
            if not path.is_file():  # a FIFO would block the reader, /dev/zero never end
                raise InputError("not a regular file", source=name)
            return path
        for d in dirs:
            for s in suffixes:
                if (d / f"{name}{s}").exists():
                    return d / f"{name}{s}"
        raise InputError(f"unknown {what} {name!r}; known: {', '.join(names()) or 'none'}",
                         field=what)


def _check_name(name: object, what: str) -> None:
    """InputError unless `name` is a string (a name, a file path or a blend)."""
    if not isinstance(name, str):
        extra = " or a Trajectory" if what == "gesture" else ""
        article = "an" if what[0] in "aeiou" else "a"
        raise InputError(f"must be {article} {what} name or a file path{extra}, not {kind(name)}",
                         field=what)


def _names(dirs: Sequence[Path], patterns: Sequence[str]) -> list[str]:
    seen: list[str] = []
    for d in dirs:
        for pattern in patterns:
            for p in sorted(d.glob(pattern)):
                if p.stem not in seen:
                    seen.append(p.stem)
    return seen
