"""The library API and the committed feasibility matrix."""

import numpy as np
import pytest

from styler.errors import InputError
from styler.library import Library, feasibility
from styler.library.prepare import Infeasible
from styler.resources import data_dir, emotions_dir
from styler.runtime import play
from styler.style.transform_file import read_transform


def test_names_and_helpful_errors():
    lib = Library()
    assert {"knock", "drink", "wave", "point", "beckon", "offer", "cheer", "bow", "think",
            "idle"} <= set(lib.gesture_names())
    assert {"neutral", "angry", "sad", "happy", "tired", "proud", "not-confident", "excited",
            "elderly"} <= set(lib.emotion_names())
    with pytest.raises(InputError) as e:
        lib.gesture("knok")
    assert "knock" in str(e.value) and "drink" in str(e.value)
    with pytest.raises(InputError) as e:
        lib.emotion("angy")
    assert "angry" in str(e.value)


def test_style_check_play_by_name():
    lib = Library()
    knock = lib.gesture("knock")
    assert lib.gesture("knock") is knock  # compiled gestures are cached
    sad = lib.style("knock", "sad")
    assert sad.duration > knock.duration  # sad is slower
    blended = lib.style("knock", "sad@0.5+angry@0.5")
    assert np.all(np.isfinite(blended.positions))
    prepared = lib.check("knock", "sad")
    assert prepared.feasible and prepared.playable is prepared.styled
    sim = play(prepared, backend="sim")
    assert sim.qpos.shape[1] == 9
    with pytest.raises(Infeasible):
        play(lib.check("knock", "angry", 2.0), backend="sim")
    with pytest.raises(InputError, match="backend"):
        play(prepared, backend="cloud")


def test_user_folders_come_first(tmp_path):
    gestures = tmp_path / "g"
    gestures.mkdir()
    src = data_dir("trajectories") / "gestures" / "wave.json"
    (gestures / "knock.json").write_text(src.read_text())  # a user "knock" that waves
    lib = Library(gesture_dirs=(gestures,))
    assert lib.gesture("knock").metadata["name"] == "wave"


def test_every_emotion_file_validates_and_names_its_data():
    for path in sorted(emotions_dir().glob("*.json")):
        if path.stem == "recipes":
            continue
        t = read_transform(path)
        assert t.name == path.stem
        assert "Bandai Namco" in t.provenance.attribution and "NC" in t.provenance.license
        assert len(t.provenance.sources) == 2 and all(len(s.sha256) == 64
                                                      for s in t.provenance.sources)


@pytest.fixture(scope="module")
def cells():
    return feasibility.matrix()


def test_the_committed_matrix_is_in_sync(cells):
    committed = (data_dir("models").parent / "docs" / "library.md").read_text()
    assert committed.strip() == feasibility.markdown(cells).strip()


def test_nothing_is_infeasible_even_after_repair(cells):
    assert [c for c in cells if c.verdict == "no"] == []
