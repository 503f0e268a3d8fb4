"""The shipped emotion set: every emotion learned from every pair of its style in the data,
and the one command that regenerates every transform file from the dataset.

`trajectories/emotions/recipes.json` names each emotion, the dataset style it comes from and a
description. Each is learned from the first neutral and emotional take of every content that has
both (`styler learn N1 E1 N2 E2 ...`: pooled, each feature shrunk toward no change where the
contents disagree; styler.style.transform.pool). A recipe may list its `contents` instead, and
may `tune` the learned emotion where the data cannot give it what its name promises (tempo,
amplitude per joint group, lean: `styler tune`, recorded in the provenance; docs/legibility.md
shows the learned and tuned figures side by side).
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from styler.errors import InputError
from styler.resources import emotions_dir

RECIPES = "recipes.json"


@dataclass(frozen=True)
class Tuning:
    """A hand adjustment of a learned emotion (styler.style.tuning.tune), and why."""

    tempo: float = 1.0
    amplitude: tuple[tuple[str, float], ...] = ()
    lean_deg: float = 0.0
    why: str = ""

    def arguments(self) -> list[str]:
        """The `styler tune` options that make it."""
        out = [f"--tempo {self.tempo:g}"] if self.tempo != 1 else []
        out += [f"--amplitude {g}={f:g}" for g, f in self.amplitude]
        return out + ([f"--lean {self.lean_deg:g}deg"] if self.lean_deg else [])


@dataclass(frozen=True)
class Recipe:
    """One shipped emotion: its name, the dataset style, optional contents to learn from
    (default: every content with the style), an optional tuning."""

    name: str
    style: str
    description: str
    contents: tuple[str, ...] | None = None
    tune: Tuning | None = None


@dataclass(frozen=True)
class Recipes:
    """The recipe file: the emotions and the attribution and licence of their data."""

    emotions: tuple[Recipe, ...]
    attribution: str
    license: str


def read_recipes(path: Path | None = None) -> Recipes:
    """Read `recipes.json` (the built-in one by default)."""
    path = Path(path) if path else emotions_dir() / RECIPES
    try:
        doc = json.loads(path.read_text())
        items = tuple(Recipe(r["name"], r["style"], r["description"],
                             tuple(r["contents"]) if r.get("contents") else None,
                             _tuning(r["tune"]) if r.get("tune") else None)
                      for r in doc["emotions"])
        return Recipes(items, doc["attribution"], doc["license"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(f"cannot read recipes ({e})", source=str(path)) from None


def _tuning(doc: dict) -> Tuning:
    return Tuning(float(doc.get("tempo", 1.0)),
                  tuple((str(g), float(f)) for g, f in doc.get("amplitude", {}).items()),
                  float(doc.get("lean_deg", 0.0)), str(doc.get("why", "")))


def source_scores(data: Path, styles: Sequence[str]) -> dict[str, dict[str, tuple[float, int]]]:
    """Per style, per candidate source content: (mean error ratio over SCORE_METRICS, cases),
    from one leave-one-content-out run styled the default way."""
    from styler.library import evaluate

    groups = defaultdict(list)
    for case in evaluate.run(data, emotions=list(styles)):
        groups[case.emotion, case.source].append(case)
    out: dict[str, dict[str, tuple[float, int]]] = {s: {} for s in styles}
    for (style, source), cases in groups.items():
        r = evaluate.ratios(cases)
        out[style][source] = (float(np.mean([r[m] for m in evaluate.SCORE_METRICS])),
                              len(cases))
    return out


def _checkout_emotions(root: Path) -> Path | None:
    """`root`/trajectories/emotions if `root` is a styler checkout (its data marker and
    recipes are there), else None."""
    trajectories = root / "trajectories"
    emotions = trajectories / "emotions"
    if (trajectories / ".styler-data").is_file() and (emotions / RECIPES).is_file():
        return emotions
    return None


def default_output(cwd: Path | None = None) -> tuple[Path, Path]:
    """Where `build_emotions` writes by default, and the recipes it follows there: the
    trajectories/emotions folder of the styler checkout in `cwd` (default: the current
    folder), else of the checkout styler runs from. An installed styler outside a checkout has
    no default (its built-in emotions are not rewritten in place): InputError."""
    here = Path.cwd() if cwd is None else Path(cwd)
    found = _checkout_emotions(here) or _checkout_emotions(emotions_dir().parent.parent)
    if found is None:
        raise InputError("say where to write: the current folder is not a styler checkout (no "
                         "trajectories/emotions/recipes.json) and this styler is an installed "
                         "copy, whose built-in emotions are not rewritten in place; run it from "
                         "the checkout or give -o DIR", field="-o")
    return found, found / RECIPES


def build_emotions(data: Path, out: Path | None = None,
                   recipes: Path | None = None) -> list[Path]:
    """Learn every shipped emotion from the dataset folder and write its transform file into
    `out` (default: `default_output()`, with that checkout's recipes): all of them once all
    are learned, none if any fails.

    The command recorded in each file's provenance (`styler learn ...`, paths relative to the
    dataset folder) reproduces it exactly.
    """
    from styler import __version__
    from styler.library.evaluate import captures, first_takes
    from styler.motion.files import read_trajectory, sha256_file
    from styler.style.transform import Provenance, Source, learn
    from styler.style.transform_file import write_transform

    data = Path(data)
    if out is None:
        out, own_recipes = default_output()
        recipes = recipes or own_recipes
    out = Path(out)
    book = read_recipes(recipes)
    takes = first_takes(captures(data))
    contents = {}
    for r in book.emotions:  # every emotion's takes found before any is learned
        have = sorted(c for c, st in takes if st == r.style and (c, "normal") in takes)
        contents[r.name] = [c for c in have if r.contents is None or c in r.contents]
        if not contents[r.name]:
            raise InputError(f"no content has both normal and {r.style!r} takes",
                             source=str(data), field=r.name)
    learned = []
    for r in book.emotions:
        chosen = contents[r.name]
        pairs = [(takes[(c, "normal")], takes[(c, r.style)]) for c in chosen]
        files = [cap for pair in pairs for cap in pair]
        rel = [c.path.relative_to(data).as_posix() for c in files]
        sides = [n.side for n, _ in pairs]
        description = f"{r.description} (learned from {', '.join(chosen)})"
        side_arg = ("" if set(sides) == {"right"} else
                    f" --side {sides[0]}" if len(set(sides)) == 1 else f" --side {','.join(sides)}")
        command = (f"styler learn {' '.join(rel)} -o {r.name}.json --name {r.name}" + side_arg
                   + f" --description {json.dumps(description)}"
                   f" --attribution {json.dumps(book.attribution)}"
                   f" --license {json.dumps(book.license)}")
        sources = tuple(Source(role, c.path.name, sha256_file(c.path))
                        for c, role in zip(files, ("neutral", "emotional") * len(pairs),
                                           strict=True))
        transform = learn([(read_trajectory(n.path, side=n.side),
                            read_trajectory(e.path, side=n.side)) for n, e in pairs],
                          name=r.name, description=description,
                          provenance=Provenance(sources, __version__, book.attribution,
                                                book.license, command))
        if r.tune is not None:
            from styler.style.tuning import describe, tune

            amplitude = dict(r.tune.amplitude)
            lean = float(np.radians(r.tune.lean_deg))
            note = (describe(r.tune.tempo, amplitude, lean) + f" (styler tune {r.name}.json "
                    + " ".join(r.tune.arguments()) + f" -o {r.name}.json"
                    + (f"; {r.tune.why}" if r.tune.why else "") + ")")
            transform = tune(transform, tempo=r.tune.tempo, amplitude=amplitude, lean=lean,
                             note=note)
        learned.append((transform, out / f"{r.name}.json"))
    # written only once every one is learned: an error or Ctrl-C leaves the old set whole
    return [write_transform(transform, path) for transform, path in learned]
