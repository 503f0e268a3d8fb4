"""Legibility: does every shipped emotion move the way its description says?

For an emotion and each shipped gesture, the styled gesture (intensity 1, default method) is
compared with the neutral one by three figures, through the model's forward kinematics:
  hand speed   mean speed of the `hand` site, styled / neutral (×);
  arm spread   RMS distance of the hand from its time-averaged position, styled / neutral (×):
               how much room the hand's movement takes;
  chest lean   time-averaged sternum_flex, styled − neutral (degrees, + leans forward).
The emotion's figure is the median over the gestures. Each word of its description that
promises a direction (`WORDS`) is a rule it must pass: "fast" wants hand speed ≥ FASTER, "small"
arm spread ≤ SMALLER, "upright" a chest lean ≤ −LEAN, and so on.

Run `python -m styler.library.legibility -o docs/legibility.md` to regenerate the report (a test
keeps it in sync); `--learned DIR` adds the figures of untuned transforms for comparison.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from styler.motion.trajectory import Trajectory
from styler.robot.arm import JOINTS, Arm, load_arm
from styler.style.transform import Transform, style

FASTER, SLOWER = 1.1, 0.9
"""Hand speed ratios a "fast" and a "slow" emotion must reach."""

LARGER, SMALLER = 1.05, 0.95
"""Arm spread ratios a "big" and a "small" emotion must reach."""

LEAN = 1.0
"""Degrees of chest lean a "sunken" (forward) or "upright" (backward) emotion must reach."""

WORDS: dict[str, tuple[str, str]] = {
    "fast": ("speed", ">"), "quick": ("speed", ">"), "brisk": ("speed", ">"),
    "lively": ("speed", ">"), "energetic": ("speed", ">"),
    "slow": ("speed", "<"),
    "small": ("spread", "<"), "exaggerated": ("spread", ">"), "big": ("spread", ">"),
    "sunken": ("lean", ">"), "drooping": ("lean", ">"), "slumped": ("lean", ">"),
    "upright": ("lean", "<"),
}
"""Description words that promise a direction: (figure, > or <)."""

FIGURES = ("speed", "spread", "lean")


@dataclass(frozen=True)
class Figures:
    """An emotion's medians over the gestures: hand speed ×, arm spread ×, chest lean (deg)."""

    speed: float
    spread: float
    lean: float

    def get(self, figure: str) -> float:
        """A figure by name."""
        return float(getattr(self, figure))


def rules(description: str) -> list[tuple[str, str, str]]:
    """(word, figure, direction) for every promising word of a description, in order (without
    its parentheses: what it promises, not where it was learned)."""
    text = promise(description).lower()
    found = []
    for word in re.findall(r"[a-z]+", text):
        if word in WORDS and all(word != w for w, _, _ in found):
            found.append((word, *WORDS[word]))
    return found


def promise(description: str) -> str:
    """A description without its parenthesised remarks."""
    text = re.sub(r"\s+", " ", re.sub(r"\([^()]*\)", "", description))
    return re.sub(r"\s+([:;,.])", r"\1", text).strip()


def passes(figures: Figures, figure: str, direction: str) -> bool:
    """Whether a figure moves the promised way by the required margin."""
    value = figures.get(figure)
    if figure == "lean":
        return value >= LEAN if direction == ">" else value <= -LEAN
    hi, lo = (FASTER, SLOWER) if figure == "speed" else (LARGER, SMALLER)
    return value >= hi if direction == ">" else value <= lo


def _hand(traj: Trajectory, arm: Arm) -> tuple[float, float, float]:
    path = arm.site_path(traj.positions, "hand")
    speed = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)) / traj.duration)
    w = np.gradient(traj.times)
    w = w / w.sum()
    centre = (path * w[:, None]).sum(axis=0)
    spread = float(np.sqrt((np.sum((path - centre) ** 2, axis=1) * w).sum()))
    lean = float((traj.positions[:, JOINTS.index("sternum_flex")] * w).sum())
    return speed, spread, lean


def measure(transform: Transform, gestures: Mapping[str, Trajectory],
            arm: Arm | None = None) -> tuple[Figures, dict[str, Figures]]:
    """The emotion's medians over the gestures, and the figures per gesture."""
    arm = arm or load_arm()
    each = {}
    for name, neutral in gestures.items():
        s0, r0, l0 = _hand(neutral, arm)
        s1, r1, l1 = _hand(style(neutral, transform, arm=arm), arm)
        each[name] = Figures(s1 / s0 if s0 > 0 else 1.0, r1 / r0 if r0 > 0 else 1.0,
                             float(np.degrees(l1 - l0)))
    med = Figures(*(float(np.median([f.get(k) for f in each.values()])) for k in FIGURES))
    return med, each


def shipped() -> tuple[dict[str, Transform], dict[str, Trajectory]]:
    """The shipped emotions and gestures, by name."""
    from styler.library import Library

    lib = Library()
    emotions = {n: lib.emotion(n) for n in lib.emotion_names() if n != "neutral"}
    gestures = {n: lib.gesture(n) for n in lib.gesture_names()}
    return {n: t for n, t in emotions.items() if t is not None}, gestures


def _cell(f: Figures, figure: str, marks: Sequence[tuple[str, str, str]]) -> str:
    value = f.get(figure)
    text = f"{value:+.1f}°" if figure == "lean" else f"{value:.2f}×"
    wanted = [(w, d) for w, fig, d in marks if fig == figure]
    if not wanted:
        return text
    ok = all(passes(f, figure, d) for _, d in wanted)
    return f"{text} {'✓' if ok else '✗'} ({', '.join(w for w, _ in wanted)})"


def report(emotions: Mapping[str, Transform], gestures: Mapping[str, Trajectory],
           learned: Mapping[str, Transform] | None = None) -> str:
    """The Markdown report: per emotion its rules, figures and verdicts (and, for a tuned
    emotion, the learned transform's figures beside them)."""
    arm = load_arm()
    lines = [
        "# Legibility: do the shipped emotions move the way their names say?",
        "",
        "Generated by `python -m styler.library.legibility -o docs/legibility.md`; "
        "`tests/test_legibility.py` requires every verdict to pass and this file to be in sync.",
        "",
        f"Medians over the {len(gestures)} shipped gestures ({', '.join(gestures)}) of the "
        "gesture styled at intensity 1 (default method) against the neutral gesture, by "
        "forward kinematics of the arm model: **hand speed** (mean speed of the hand, ×), "
        "**arm spread** (RMS distance of the hand from its mean position, ×), **chest lean** "
        "(mean sternum flexion, styled − neutral, + is forward). A description word that "
        f"promises a direction is a rule: fast/quick/brisk/lively/energetic ≥ {FASTER:g}×, "
        f"slow ≤ {SLOWER:g}×; small ≤ {SMALLER:g}×, big/exaggerated ≥ {LARGER:g}×; "
        f"sunken/drooping ≥ +{LEAN:g}°, upright ≤ −{LEAN:g}°.",
        "",
        "Tuned emotions (`styler tune`, recorded in their provenance) show the learned "
        "transform's figures beside the shipped ones.",
        "",
        "| emotion | description | hand speed | arm spread | chest lean | tuning | "
        "learned: speed / spread / lean |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, t in emotions.items():
        marks = rules(t.description)
        f, _ = measure(t, gestures, arm)
        cells = " | ".join(_cell(f, k, marks) for k in FIGURES)
        tuning = "; ".join(x.split(" (")[0] for x in t.provenance.tuning) or "—"
        before = "—"
        if learned and name in learned and t.provenance.tuning:
            g, _ = measure(learned[name], gestures, arm)
            before = " / ".join(_cell(g, k, marks) for k in FIGURES)
        lines.append(f"| {name} | {promise(t.description)} | {cells} | {tuning} | "
                     f"{before} |")
    return "\n".join(lines) + "\n"


def untuned(transform: Transform) -> Transform | None:
    """The learned transform behind a tuned one, by undoing the recorded tunings (None if it
    was not tuned, or a tuning cannot be read back)."""
    from styler.style.tuning import angle, tune

    if not transform.provenance.tuning:
        return None
    t = transform
    for note in reversed(transform.provenance.tuning):
        head = note.split(" (")[0]
        tempo, amp, lean = 1.0, {}, 0.0
        for part in (p.strip() for p in head.split(",")):
            if part.startswith("tempo "):
                tempo = float(part.split()[1])
            elif part.startswith("amplitude "):
                g, _, v = part.split()[1].partition("=")
                amp[g] = float(v)
            elif part.startswith("lean "):
                lean = angle(part.split()[1])
            elif part != "no change":
                return None
        t = tune(t, tempo=1 / tempo, amplitude={g: 1 / v for g, v in amp.items()}, lean=-lean)
    from dataclasses import replace

    return replace(t, provenance=replace(t.provenance, tuning=()))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="legibility report of the shipped emotions")
    parser.add_argument("-o", "--output", help="write the Markdown here (docs/legibility.md)")
    args = parser.parse_args(argv)
    emotions, gestures = shipped()
    learned = {n: u for n, t in emotions.items() if (u := untuned(t)) is not None}
    text = report(emotions, gestures, learned)
    if args.output:
        from styler.motion.files import write_atomic

        write_atomic(Path(args.output), text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
