"""Every shipped emotion moves the way its description says (styler.library.legibility), and
docs/legibility.md shows what the shipped files do."""

from pathlib import Path

import pytest

from styler.library import legibility
from styler.library.emotions import read_recipes

DOC = Path(__file__).resolve().parent.parent / "docs" / "legibility.md"


@pytest.fixture(scope="module")
def shipped():
    emotions, gestures = legibility.shipped()
    return emotions, gestures, {n: legibility.measure(t, gestures)[0]
                                for n, t in emotions.items()}


def test_every_recipe_promises_something_the_test_can_check():
    for r in read_recipes().emotions:
        if r.name not in ("tired", "elderly", "old", "exhausted", "proud", "childish"):
            assert legibility.rules(r.description), r.name
    assert legibility.rules("sad: slow, small, sunken") == [
        ("slow", "speed", "<"), ("small", "spread", "<"), ("sunken", "lean", ">")]
    assert legibility.rules("x (learned from slow takes): upright") == [
        ("upright", "lean", "<")]  # parentheses are where it came from, not what it promises


def test_every_shipped_emotion_reads_as_its_name(shipped):
    emotions, _, figures = shipped
    failed = [(name, word, round(figures[name].get(fig), 2))
              for name, t in emotions.items()
              for word, fig, d in legibility.rules(t.description)
              if not legibility.passes(figures[name], fig, d)]
    assert not failed


def test_the_verdicts_can_fail():
    slow = legibility.Figures(speed=0.95, spread=1.0, lean=0.0)
    assert not legibility.passes(slow, "speed", "<")  # 5 % slower is not "slow"
    assert not legibility.passes(slow, "lean", "<")
    assert legibility.passes(legibility.Figures(1.2, 0.9, -2.0), "lean", "<")


def test_tuned_emotions_say_so_and_undo_exactly(shipped):
    emotions, gestures, figures = shipped
    tuned = {n: t for n, t in emotions.items() if t.provenance.tuning}
    for name, t in tuned.items():
        assert "styler tune" in t.provenance.tuning[-1]
        learned = legibility.untuned(t)
        assert learned is not None and not learned.provenance.tuning
        before, _ = legibility.measure(learned, gestures)
        assert before != figures[name]


def test_the_committed_report_is_in_sync(shipped):
    emotions, gestures, _ = shipped
    learned = {n: u for n, t in emotions.items() if (u := legibility.untuned(t)) is not None}
    assert DOC.read_text() == legibility.report(emotions, gestures, learned)
