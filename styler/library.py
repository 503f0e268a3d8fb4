"""Gestures and emotions by name: the built-in library plus user folders and plain file paths.

A gesture is a neutral motion: a keyframe file (`styler.gesture`), a trajectory file (JSON, CSV)
or a BVH capture. An emotion is a transform file (`styler.transform`); `neutral` is the identity.
Names are looked up in the user folders first, then in the built-in `trajectories/`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from styler.errors import InputError
from styler.formats import read_trajectory, read_transform, sha256_file
from styler.resources import emotions_dir, gestures_dir
from styler.trajectory import Trajectory
from styler.transform import Blend, Transform, parse_blend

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
        from styler.keyframes import load_gesture

        return load_gesture(p)
    return read_trajectory(p)


@lru_cache(maxsize=256)
def _load_emotion_file(path: str, mtime: float) -> Transform:
    return read_transform(path)


@dataclass(frozen=True)
class Library:
    """Where gestures and emotions are found: user folders first, then the built-in ones."""

    gesture_dirs: tuple[Path, ...] = field(default_factory=tuple)
    emotion_dirs: tuple[Path, ...] = field(default_factory=tuple)
    builtin: bool = True

    def _dirs(self, user: Sequence[Path], builtin: Path) -> list[Path]:
        return [Path(d) for d in user] + ([builtin] if self.builtin else [])

    def gesture_names(self) -> list[str]:
        """Names of the gestures in the library folders."""
        return _names(self._dirs(self.gesture_dirs, gestures_dir()), ("*.json", "*.csv"))

    def emotion_names(self) -> list[str]:
        """Names of the emotions in the library folders, `neutral` first."""
        names = _names(self._dirs(self.emotion_dirs, emotions_dir()), ("*.json",))
        return [NEUTRAL, *(n for n in names if n != Path(RECIPES).stem)]

    def gesture(self, name: str) -> Trajectory:
        """A neutral gesture by name or file path (compiled gestures are cached)."""
        path = self._find(name, self._dirs(self.gesture_dirs, gestures_dir()),
                          (".json", ".csv"), "gesture", self.gesture_names)
        return _load_gesture_file(str(path), path.stat().st_mtime)

    def emotion(self, name: str) -> Transform | None:
        """An emotion transform by name or file path; None for `neutral`."""
        if name == NEUTRAL:
            return None
        path = self._find(name, self._dirs(self.emotion_dirs, emotions_dir()), (".json",),
                          "emotion", self.emotion_names)
        return _load_emotion_file(str(path), path.stat().st_mtime)

    def blend(self, spec: str) -> Blend:
        """An emotion or blend such as `angry@0.6+tired@0.4` (names or transform files)."""
        return parse_blend(spec, self.emotion)

    def _find(self, name, dirs, suffixes, kind, names) -> Path:
        if _is_path(name):
            path = Path(name)
            if not path.exists():
                raise InputError("file not found", source=name)
            return path
        for d in dirs:
            for s in suffixes:
                if (d / f"{name}{s}").exists():
                    return d / f"{name}{s}"
        raise InputError(f"unknown {kind} {name!r}; known: {', '.join(names()) or 'none'}",
                         field=kind)


RECIPES = "recipes.json"
"""The file in the emotions folder that says how each shipped emotion is learned."""


@dataclass(frozen=True)
class Recipe:
    """How one shipped emotion is learned: which dataset style and content (first take)."""

    name: str
    style: str
    content: str
    description: str


def read_recipes(path: Path | None = None) -> tuple[list[Recipe], str, str]:
    """The recipes, the attribution and the licence of the shipped emotions."""
    path = path or emotions_dir() / RECIPES
    try:
        doc = json.loads(Path(path).read_text())
        recipes = [Recipe(r["name"], r["style"], r["content"], r["description"])
                   for r in doc["emotions"]]
        return recipes, doc["attribution"], doc["license"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(f"cannot read recipes ({e})", source=str(path)) from None


def build_emotions(data: Path, out: Path | None = None,
                   recipes: Path | None = None) -> list[Path]:
    """Learn every shipped emotion from the dataset folder and write its transform file.

    The command recorded in each file's provenance (`styler learn ...`, paths relative to the
    dataset folder) reproduces it exactly.
    """
    from styler import __version__
    from styler.formats import write_transform
    from styler.transform import Provenance, Source, learn

    data = Path(data)
    out = Path(out) if out else emotions_dir()
    items, attribution, license_ = read_recipes(recipes)
    written = []
    for r in items:
        pair = []
        for style_name in ("normal", r.style):
            matches = sorted(data.rglob(f"*_{r.content}_{style_name}_*.bvh"))
            if not matches:
                raise InputError(f"no {r.content} {style_name} take", source=str(data),
                                 field=r.name)
            pair.append(matches[0])
        rel = [p.relative_to(data).as_posix() for p in pair]
        sources = tuple(Source(role, p.name, sha256_file(p))
                        for role, p in zip(("neutral", "emotional"), pair, strict=True))
        command = (f"styler learn {rel[0]} {rel[1]} -o {r.name}.json --name {r.name} "
                   f"--description {json.dumps(r.description)} "
                   f"--attribution {json.dumps(attribution)} --license {json.dumps(license_)}")
        transform = learn(read_trajectory(pair[0]), read_trajectory(pair[1]), name=r.name,
                          description=r.description,
                          provenance=Provenance(sources, __version__, attribution, license_,
                                                command))
        written.append(write_transform(transform, out / f"{r.name}.json"))
    return written


def _names(dirs: Sequence[Path], patterns: Sequence[str]) -> list[str]:
    seen: list[str] = []
    for d in dirs:
        for pattern in patterns:
            for p in sorted(d.glob(pattern)):
                if p.stem not in seen:
                    seen.append(p.stem)
    return seen
