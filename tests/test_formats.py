"""Files: round trips of both trajectory formats and of transforms, bad input, atomic writes."""

import json

import numpy as np
import pytest
from conftest import swing
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from styler.errors import InputError
from styler.motion.files import (
    read_trajectory,
    trajectory_from_csv,
    trajectory_from_dict,
    trajectory_to_dict,
    write_atomic,
    write_trajectory,
)
from styler.motion.trajectory import Trajectory
from styler.resources import emotions_dir
from styler.robot.arm import JOINTS
from styler.style.transform import Provenance, Source, learn, style
from styler.style.transform_file import (
    read_transform,
    transform_from_dict,
    transform_to_dict,
    write_transform,
)


@settings(max_examples=25, deadline=None)
@given(arrays(np.float64, (7, 9), elements=st.floats(-3.0, 3.0)),
       st.sampled_from([".json", ".csv"]))
def test_round_trip(tmp_path_factory, q, ext):
    path = tmp_path_factory.mktemp("rt") / f"t{ext}"
    traj = Trajectory(np.linspace(0.0, 0.6, 7), q, boundaries=(0.25,) if ext == ".json" else None)
    back = read_trajectory(write_trajectory(traj, path))
    assert np.allclose(back.times, traj.times, atol=1e-8)
    assert np.allclose(back.positions, traj.positions, atol=1e-8)
    assert back.boundaries == traj.boundaries


def test_csv_header_and_column_order(tmp_path):
    path = write_trajectory(swing(), tmp_path / "s.csv")
    assert path.read_text().splitlines()[0] == "time," + ",".join(JOINTS)
    shuffled = "time," + ",".join(reversed(JOINTS)) + "\n0," + ",".join(
        str(i) for i in range(9)) + "\n1," + ",".join(str(i) for i in range(9)) + "\n"
    traj = trajectory_from_csv(shuffled.replace(",8", ",0.8").replace(",7", ",0.7"), "x.csv")
    assert traj.positions[0, JOINTS.index("wrist_dev")] == 0.0


def test_a_csv_with_a_byte_order_mark_reads_as_without():
    text = "time," + ",".join(JOINTS) + "\n0" + ",0" * 9 + "\n1" + ",0.1" * 9 + "\n"
    assert np.array_equal(trajectory_from_csv("\ufeff" + text).positions,
                          trajectory_from_csv(text).positions)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty"),
        ("t," + ",".join(JOINTS) + "\n", "time"),
        ("time,knee\n0,1\n", "knee"),
        ("time," + ",".join(JOINTS[:-1]) + "\n0" + ",0" * 8 + "\n1" + ",0" * 8 + "\n",
         "wrist_dev"),
        ("time," + ",".join(JOINTS) + "\n0" + ",0" * 9 + "\n1,x" + ",0" * 8 + "\n",
         "line 3, column 'sternum_flex': 'x' is not a number"),
        ("time," + ",".join(JOINTS) + "\n0" + ",0" * 9 + "\n1" + ",0" * 8 + ",\n",
         "line 3, column 'wrist_dev': '' is not a number"),
        ("time," + ",".join(JOINTS) + "\n0" + ",0" * 9 + "\n0" + ",0" * 9 + "\n", "increase"),
        # the last row cut short (was StopIteration); the line counts comments too
        ("# c\ntime," + ",".join(JOINTS) + "\n0" + ",0" * 9 + "\n1,0.5\n", "line 4: 2 values"),
        ("time," + ",".join(JOINTS) + "\n0" + ",0" * 9 + "\n1" + ",0" * 10 + "\n", "line 3"),
    ],
)
def test_bad_csv(text, match):
    with pytest.raises(InputError, match=match) as e:
        trajectory_from_csv(text, "bad.csv")
    assert e.value.source == "bad.csv"


def test_bad_json(tmp_path):
    doc = trajectory_to_dict(swing())
    ragged = [*doc["positions"][:2], doc["positions"][2][:5], *doc["positions"][3:]]
    for change, field in [({"format": "x"}, "format"), ({"version": 9}, "version"),
                          ({"joints": ["a"] * 9}, "joints"), ({"times": ["x"]}, "times"),
                          ({"positions": ragged}, "positions"),
                          ({"times": [True, *doc["times"][1:]]}, "times"),
                          ({"positions": [[*doc["positions"][0][:8], "0.1"],
                                          *doc["positions"][1:]]}, "positions"),
                          ({"joints": list(JOINTS[:-1])}, "joints")]:
        p = tmp_path / "t.json"
        p.write_text(json.dumps({**doc, **change}))
        with pytest.raises(InputError) as e:
            read_trajectory(p)
        assert e.value.source == str(p) and e.value.field == field
    (tmp_path / "t.json").write_text(json.dumps({k: v for k, v in doc.items() if k != "times"}))
    with pytest.raises(InputError, match="times: missing"):  # not "must be numbers"
        read_trajectory(tmp_path / "t.json")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(InputError, match="JSON"):
        read_trajectory(tmp_path / "broken.json")
    with pytest.raises(InputError, match="not found"):
        read_trajectory(tmp_path / "missing.csv")
    with pytest.raises(InputError, match="extension"):
        write_trajectory(swing(), tmp_path / "t.txt")
    bad = {**doc, "positions": [[0.0] * 9, [float("nan")] * 9, *doc["positions"][2:]]}
    with pytest.raises(InputError, match="non-finite"):
        trajectory_from_dict(json.loads(json.dumps(bad)), "x.json")


def test_a_path_or_trajectory_of_the_wrong_kind_is_named(tmp_path):
    with pytest.raises(InputError, match="path: must be a file path, not 123"):
        read_trajectory(123)
    with pytest.raises(InputError, match="traj: must be a Trajectory, not dict"):
        write_trajectory(trajectory_to_dict(swing()), tmp_path / "t.json")
    assert not (tmp_path / "t.json").exists()


def test_binary_file_is_named_not_a_traceback(tmp_path):
    for name in ("bin.csv", "bin.json"):
        (tmp_path / name).write_bytes(b"\xff\xfetime\n")
        with pytest.raises(InputError, match="not a UTF-8 text file") as e:
            read_trajectory(tmp_path / name)
        assert e.value.source == str(tmp_path / name)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"boundaries": "x"}, "boundaries"),
        ({"boundaries": [0.5, "x"]}, "boundaries"),
        ({"metadata": 5}, "metadata"),
        ({"metadata": {"markers": "junk"}}, "metadata.markers"),
        ({"metadata": {"markers": [["contact"]]}}, "metadata.markers"),
        ({"metadata": {"anchors": [[0.5, "x"]]}}, "metadata.anchors"),
        ({"metadata": {"anchors": [[1.0, 0.5]]}}, "metadata.anchors"),
    ],
)
def test_bad_boundaries_and_metadata_name_the_field(change, field):
    doc = trajectory_to_dict(swing()) | change
    with pytest.raises(InputError) as e:
        trajectory_from_dict(json.loads(json.dumps(doc)), "x.json")
    assert e.value.source == "x.json" and e.value.field == field


def test_transform_round_trip(tmp_path):
    keys = [0.0, 0.8, 1.3, 1.8, 2.3, 3.2]
    prov = Provenance((Source("neutral", "a.bvh", "00"),), "0.1.0", "by someone", "CC BY-NC")
    t = learn(swing(keys), swing([1.3 * k for k in keys]), name="slow", provenance=prov)
    back = read_transform(write_transform(t, tmp_path / "slow.json"))
    assert back.name == "slow" and back.provenance == prov
    assert np.allclose(back.speed_emotional.rho, t.speed_emotional.rho, rtol=1e-5)
    assert back.amplitude_ratio == pytest.approx(t.amplitude_ratio)
    assert back.settings == t.settings
    c, b = t.components, back.components
    assert b.keys() == c.keys()
    assert b["tempo"].ratio == pytest.approx(c["tempo"].ratio) and b["tempo"].source == "both"
    assert b["reach"].ratio == pytest.approx(c["reach"].ratio)
    assert np.allclose(b["posture"].offset, c["posture"].offset)
    assert np.allclose(b["gating"].spread, c["gating"].spread)
    motion = swing([0.0, 0.5, 1.0, 1.5, 2.0, 2.6])
    assert np.allclose(style(motion, back).positions, style(motion, t).positions, atol=1e-6)
    doc = json.loads((tmp_path / "slow.json").read_text())
    assert doc["version"] == 3
    v2 = doc | {"version": 2}  # one pair, never tuned: a version-2 file says the same
    (tmp_path / "v2.json").write_text(json.dumps(v2))
    assert read_transform(tmp_path / "v2.json").components["tempo"].ratio == pytest.approx(
        c["tempo"].ratio)  # version 2 still reads
    old = {k: v for k, v in doc.items() if k != "components"} | {"version": 1}
    (tmp_path / "v1.json").write_text(json.dumps(old))
    assert read_transform(tmp_path / "v1.json").components is None  # version 1 still reads
    doc["components"]["tempo"]["ratio"] = 0
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="ratio") as e:
        read_transform(tmp_path / "bad.json")
    assert e.value.field == "components.tempo"
    doc = json.loads((tmp_path / "slow.json").read_text())
    doc["amplitude"]["neutral"]["elbow"] = -1
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="elbow") as e:
        read_transform(tmp_path / "bad.json")
    assert e.value.field == "amplitude.neutral"


def _edited(doc, path, value):
    """A deep copy of `doc` with the item at `path` (keys) set to `value` (None: deleted)."""
    doc = json.loads(json.dumps(doc))
    *parents, last = path
    inner = doc
    for k in parents:
        inner = inner[k]
    inner[last] = value
    return doc


@pytest.mark.parametrize(
    ("path", "value", "field", "words"),
    [
        (("amplitude", "ratio", "elbow"), float("nan"), "amplitude.ratio.elbow", "positive"),
        (("amplitude", "ratio", "elbow"), -3, "amplitude.ratio.elbow", "positive"),
        (("amplitude", "ratio", "elbow"), 1e9, "amplitude.ratio.elbow", "derived"),
        (("amplitude", "ratio", "foo"), 1, "amplitude.ratio", "unknown category 'foo'"),
        (("amplitude", "neutral", "foo"), 1, "amplitude.neutral", "unknown category 'foo'"),
        (("speed", "duration_ratio"), 0, "speed.duration_ratio", "positive"),
        (("speed", "duration_ratio"), 7.5, "speed.duration_ratio", "derived"),
        (("components", "posture", "elbow_flx"), 0.1, "components.posture",
         "unknown joint 'elbow_flx'"),
        (("components", "posture", "elbow_flex"), 57, "components.posture.elbow_flex",
         "degrees given?"),
        (("components", "unknown"), {}, "components", "unknown component 'unknown'"),
        (("name",), "", "name", "non-empty"),
        (("name",), 5, "name", "non-empty"),
        # JSON true is no number, nor is a number written as a string
        (("amplitude", "neutral", "elbow"), True, "amplitude.neutral", "number"),
        (("speed", "duration_ratio"), True, "speed.duration_ratio", "positive number"),
        (("speed", "neutral", "rate"), "100", "speed.neutral", "rate"),
        (("speed", "neutral", "rho", 3), True, "speed.neutral", "rho"),
        (("components", "posture", "elbow_flex"), True, "components.posture", "number"),
        (("components", "tempo", "ratio"), "0.5", "components.tempo", "number"),
    ],
)
def test_every_transform_field_is_checked_not_ignored(path, value, field, words):
    """Fields the reader derives (the ratios) or does not know are refused when they are
    wrong, naming them, instead of being loaded silently with no effect."""
    doc = json.loads((emotions_dir() / "angry.json").read_text())
    transform_from_dict(doc, "angry.json")  # as shipped: read
    with pytest.raises(InputError) as e:
        transform_from_dict(_edited(doc, path, value), "angry.json")
    assert e.value.source == "angry.json" and e.value.field == field
    assert words in e.value.problem


def test_shipped_components_read_and_write_back_unchanged():
    """Every component's object (keys, fields, rounding, order) survives a read and a write."""
    for path in sorted(emotions_dir().glob("*.json")):
        if path.name == "recipes.json":
            continue
        doc = json.loads(path.read_text())
        again = transform_to_dict(read_transform(path))
        assert json.dumps(again["components"]) == json.dumps(doc["components"]), path.name
        assert again["settings"] == doc["settings"], path.name


def test_a_failed_write_names_the_file_not_its_temporary(tmp_path):
    target = tmp_path / "out.csv"

    def fail(f):
        f.write("half")
        raise OSError(28, "No space left on device", str(tmp_path / ".out.csv.x.tmp"))

    with pytest.raises(OSError) as e:
        write_atomic(target, fail)
    assert e.value.filename == str(target) and e.value.strerror == "No space left on device"
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("old")

    def explode(f):
        f.write("partial")
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        write_atomic(target, explode)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]


def test_a_log_overwrites_a_log_but_no_other_file(tmp_path):
    from styler.motion.files import check_log

    (tmp_path / "old.jsonl").write_text('{"cycle": 0, "tick": 0}\n{"cycle": 1, "tick": 1}\n')
    (tmp_path / "empty.jsonl").write_text("")
    assert check_log(tmp_path / "old.jsonl") == tmp_path / "old.jsonl"
    assert check_log(tmp_path / "empty.jsonl") and check_log(tmp_path / "new.jsonl")
    write_trajectory(swing(), tmp_path / "mine.csv")
    write_trajectory(swing(), tmp_path / "mine.json")  # one JSON object, but a document
    (tmp_path / "notes.txt").write_text("my notes\n")
    for name in ("mine.csv", "mine.json", "notes.txt"):
        before = (tmp_path / name).read_bytes()
        with pytest.raises(InputError, match="exists and is not a log: not overwritten") as e:
            check_log(tmp_path / name)
        assert e.value.source == "--log" and (tmp_path / name).read_bytes() == before
