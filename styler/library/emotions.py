"""The shipped emotion set: which capture pair each emotion is learned from, chosen by
measurement, and the one command that regenerates every transform file from the dataset.

`trajectories/emotions/recipes.json` names each emotion, the dataset style it comes from and a
description. For each, every content that has both a neutral and that style is a candidate
source: the emotion is learned from it and applied to the other contents' neutral takes
(styler.library.evaluate, leave-one-content-out), and the source whose transfer comes closest to the
captured emotional takes (lowest mean of the duration, mean speed, amplitude and DTW error
ratios) is kept. A recipe may pin a content instead.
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
SCORE_METRICS = ("duration", "mean_speed", "amplitude", "dtw")


@dataclass(frozen=True)
class Recipe:
    """One shipped emotion: its name, the dataset style, an optional pinned content."""

    name: str
    style: str
    description: str
    content: str | None = None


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
        items = tuple(Recipe(r["name"], r["style"], r["description"], r.get("content"))
                      for r in doc["emotions"])
        return Recipes(items, doc["attribution"], doc["license"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(f"cannot read recipes ({e})", source=str(path)) from None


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
        out[style][source] = (float(np.mean([r[m] for m in SCORE_METRICS])), len(cases))
    return out


def build_emotions(data: Path, out: Path | None = None,
                   recipes: Path | None = None) -> list[Path]:
    """Learn every shipped emotion from the dataset folder and write its transform file.

    The command recorded in each file's provenance (`styler learn ...`, paths relative to the
    dataset folder) reproduces it exactly.
    """
    from styler import __version__
    from styler.library.evaluate import captures, first_takes
    from styler.motion.files import read_trajectory, sha256_file
    from styler.style.transform import Provenance, Source, learn
    from styler.style.transform_file import write_transform

    data = Path(data)
    out = Path(out) if out else emotions_dir()
    book = read_recipes(recipes)
    takes = first_takes(captures(data))
    all_scores = source_scores(data, sorted({r.style for r in book.emotions}))
    written = []
    for r in book.emotions:
        scores = all_scores[r.style]
        measured = ", ".join(f"{c} {s:.2f}" for c, (s, _) in sorted(scores.items()))
        chosen, note = r.content, f"pinned in recipes.json; measured: {measured}"
        if chosen is None:
            if not scores:
                raise InputError(f"style {r.style!r} is not in two contents with a neutral take",
                                 source=str(data), field=r.name)
            chosen = min(scores, key=lambda c: (scores[c][0], c))
            note = f"chosen by measurement: {measured}"
        try:
            pair = [takes[(chosen, "normal")], takes[(chosen, r.style)]]
        except KeyError:
            raise InputError(f"no {chosen} normal/{r.style} takes", source=str(data),
                             field=r.name) from None
        rel = [c.path.relative_to(data).as_posix() for c in pair]
        side = pair[0].side
        description = f"{r.description} (learned from {chosen}; {note})"
        command = (f"styler learn {rel[0]} {rel[1]} -o {r.name}.json --name {r.name}"
                   + (" --side left" if side == "left" else "")
                   + f" --description {json.dumps(description)}"
                   f" --attribution {json.dumps(book.attribution)}"
                   f" --license {json.dumps(book.license)}")
        sources = tuple(Source(role, c.path.name, sha256_file(c.path))
                        for role, c in zip(("neutral", "emotional"), pair, strict=True))
        transform = learn(read_trajectory(pair[0].path, side=side),
                          read_trajectory(pair[1].path, side=side), name=r.name,
                          description=description,
                          provenance=Provenance(sources, __version__, book.attribution,
                                                book.license, command))
        written.append(write_transform(transform, out / f"{r.name}.json"))
    return written
