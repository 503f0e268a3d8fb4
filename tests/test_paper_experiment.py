"""The paper's experiment on real captures (runs when STYLER_MOCAP names the Bandai Namco folder).

Learn an emotion from one content's neutral and emotional takes, apply it to another content's
neutral take, and compare with that content's captured emotional take, against leaving the
neutral take unchanged (styler.library.evaluate). The measured ratios are printed (pytest -s) and
in the README; the assertions are what the faithful method achieves on this data.
"""

import json

import numpy as np
import pytest
from conftest import mocap_dir

from styler.library import evaluate
from styler.library.emotions import build_emotions
from styler.motion.mocap import import_bvh
from styler.resources import emotions_dir
from styler.style.transform import learn, style
from styler.style.transform_file import read_transform


@pytest.fixture(scope="module")
def cases():
    """Every leave-one-content-out case, styled the paper's way and styler's default way."""
    variants = {k: evaluate.VARIANTS[k] for k in ("paper", "default")}
    return evaluate.by_variant(evaluate.run(mocap_dir(), variants=variants))


def test_every_emotion_present_in_two_contents_is_evaluated(cases):
    paper = cases["paper"]
    emotions = {c.emotion for c in paper}
    assert {"angry", "sad", "happy", "tired", "proud", "not-confident", "active",
            "elderly"} <= emotions
    assert all(c.source != c.target for c in paper)  # never tested on the content learned from
    assert all(np.isfinite(list(c.styled.values())).all() for c in paper)
    assert len(cases["default"]) == len(paper)


def test_the_paper_method_brings_the_wrist_speed_closer(cases):
    r = evaluate.ratios(cases["paper"])
    print("\n" + evaluate.table(cases["paper"]))
    assert r["wrist_speed"] < 1.0


def test_the_default_beats_the_paper_on_every_overall_ratio_and_stays_in_range(cases):
    paper, default = (evaluate.ratios(cases[k]) for k in ("paper", "default"))
    for metric in ("duration", "wrist_speed", "amplitude", "dtw"):
        assert default[metric] < paper[metric], metric
    assert default["duration"] < 1 and default["dtw"] < 1
    assert not any(c.out_of_range for c in cases["default"])


def test_speed_part_alone_moves_the_tempo_toward_the_capture():
    data = mocap_dir()
    cases = evaluate.run(data, emotions=["sad", "tired", "old", "elderly"],
                         variants={"speed": {"parts": ("speed",), "method": "paper"}})
    r = evaluate.ratios(cases)
    assert r["mean_speed"] < 1.0 and r["wrist_speed"] < 1.0


def test_a_take_paired_with_itself_is_the_identity_on_real_data():
    data = mocap_dir()
    take = import_bvh(next(data.rglob("dataset-1_bye_normal_*.bvh")))
    other = import_bvh(next(data.rglob("dataset-1_byebye_normal_*.bvh")))
    same = learn(take, take, name="same")
    out = style(other, same, method="paper")
    assert out.duration == pytest.approx(other.duration, rel=1e-6)
    assert np.abs(out.at(other.times) - other.positions).max() < 1e-3


def test_amplitude_moves_each_category_the_learned_way():
    data = mocap_dir()
    neutral = import_bvh(next(data.rglob("dataset-1_bye_normal_*.bvh")))
    target = import_bvh(next(data.rglob("dataset-1_byebye_normal_*.bvh")))
    for emotion in ("sad", "angry"):
        t = learn(neutral, import_bvh(next(data.rglob(f"dataset-1_bye_{emotion}_*.bvh"))),
                  name=emotion)
        out = style(target, t, parts=("amplitude",), method="paper")
        before = evaluate.amplitudes(target, evaluate.load_arm(), t.settings.segmentation)
        after = evaluate.amplitudes(out, evaluate.load_arm(), t.settings.segmentation)
        for k, (c, r) in enumerate(t.amplitude_ratio.items()):
            if abs(r - 1) > 0.1:
                assert (after[k] - before[k]) * (r - 1) > 0, (emotion, c, r)


def test_shipped_emotions_reproduce_from_the_dataset(tmp_path):
    data = mocap_dir()
    for path in build_emotions(data, tmp_path):
        shipped = emotions_dir() / path.name
        assert json.loads(path.read_text()) == json.loads(shipped.read_text()), path.name
        t = read_transform(shipped)
        assert "Bandai Namco" in t.provenance.attribution
        assert "NC" in t.provenance.license
        assert t.provenance.command.startswith("styler learn ")
