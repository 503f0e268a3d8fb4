"""The evaluation's folds and nested selection never let a content judge itself
(styler.library.evaluate; runs when STYLER_MOCAP names the Bandai Namco folder)."""

import pytest
from conftest import mocap_dir

from styler.library import evaluate
from styler.style.transform import DEFAULT_COMPONENTS, DEFAULT_SETTINGS


@pytest.fixture(scope="module")
def experiment():
    return evaluate.Experiment(mocap_dir())


def test_folds_leave_the_target_and_the_held_out_content_out(experiment):
    one = experiment.folds(None, None, pooled=False)
    pooled = experiment.folds(None, None, pooled=True)
    assert all(t not in s for _, s, t in one + pooled)
    assert all(len(s) == 1 for _, s, _ in one)
    for e, s, t in pooled:  # every other content of the emotion, at once
        assert set(s) == set(experiment.contents[e]) - {t}
    inner = experiment.folds(None, None, pooled=True, outside=["bye"])
    assert all("bye" not in s and t != "bye" for _, s, t in inner)
    assert len(one) == sum(len(c) * (len(c) - 1) for c in experiment.contents.values())


def test_new_action_folds_learn_from_no_content_of_the_targets_action(experiment):
    one = experiment.folds(None, None, pooled=False)
    strict = experiment.folds(None, None, pooled=False, new_action=True)
    assert set(strict) < set(one)  # fewer cases, none of them new
    assert all(evaluate.family(c) != evaluate.family(t) for _, s, t in strict for c in s)
    assert ("sad", ("byebye",), "bye") in one and ("sad", ("byebye",), "bye") not in strict
    assert ("sad", ("bow",), "bye") in strict
    twins = [(e, s, t) for e, s, t in one if evaluate.family(s[0]) == evaluate.family(t)]
    assert twins and set(one) - set(strict) == set(twins)  # exactly the twins are left out
    pooled = experiment.folds(None, None, pooled=True, new_action=True)
    for e, s, t in pooled:  # every content of the emotion from another action
        assert set(s) == {c for c in experiment.contents[e]
                          if evaluate.family(c) != evaluate.family(t)}


def test_nested_selection_chooses_without_the_scored_content(experiment, monkeypatch):
    """Every case scored to choose a held-out content's candidate has neither its source nor
    its target there."""
    calls = []
    real = experiment.case

    def spy(emotion, sources, target, label, *args, **kw):
        calls.append((label, sources, target))
        return real(emotion, sources, target, label, *args, **kw)

    monkeypatch.setattr(experiment, "case", spy)
    few = {k: evaluate.CANDIDATES[k] for k in list(evaluate.CANDIDATES)[:2]}
    cases = experiment.nested(True, "nested", emotions=["sad", "angry"], candidates=few)
    assert {c.target for c in cases} == {"bow", "bye", "byebye"}
    assert all(c.chosen in few for c in cases)
    inner, checked = [], set()
    for label, sources, target in calls:
        if label != "nested":
            inner.append((sources, target))
            continue
        assert inner or target in checked
        assert all(target not in s and target != t for s, t in inner), target
        checked.add(target)
        inner = []
    assert checked == {"bow", "bye", "byebye"}


def test_the_shipped_default_is_a_candidate():
    names = [n for n, c in evaluate.CANDIDATES.items()
             if tuple(c.style["components"]) == DEFAULT_COMPONENTS
             and c.settings == DEFAULT_SETTINGS and not any(c.shrinkage.prior.values())]
    assert names == [evaluate.DEFAULT_CANDIDATE]


def test_no_takes_give_no_case_and_no_warning(tmp_path):
    """An empty folder: no case, and no numpy warning from a mean over nothing."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert evaluate.run(tmp_path, variants=evaluate.VARIANTS) == []
