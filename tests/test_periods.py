"""Basic periods: found at wrist stops, invariant to frame rate and to playing slower."""

import numpy as np
import pytest
from conftest import keyed_motion, swing
from hypothesis import given, settings
from hypothesis import strategies as st

from styler.errors import InputError
from styler.style.periods import Segmentation, longest, period_pairs, segment

KEYS = [0.0, 0.8, 1.3, 1.8, 2.3, 3.2]


def test_boundaries_at_the_wrist_stops(arm):
    traj = swing(KEYS)
    bounds = segment(traj, arm)
    assert np.allclose(traj.times[bounds], KEYS, atol=0.02)


@pytest.mark.parametrize("rate", [30.0, 60.0, 120.0, 240.0])
def test_same_periods_at_any_frame_rate(arm, rate):
    traj = swing(KEYS).resample(rate)
    bounds = segment(traj, arm)
    assert np.allclose(traj.times[bounds], KEYS, atol=1.0 / rate + 0.01)


@settings(max_examples=8, deadline=None)
@given(st.floats(1.0, 3.0))
def test_a_slowed_copy_segments_the_same_way(k):
    base = swing(KEYS)
    slow = swing([k * t for t in KEYS])
    assert len(segment(slow)) == len(segment(base))
    assert np.allclose(slow.times[segment(slow)], k * base.times[segment(base)], atol=0.02 * k)


def test_user_boundaries_override(arm):
    traj = swing(KEYS)
    bounds = segment(traj, arm, boundaries=(1.0, 2.0))
    assert np.allclose(traj.times[bounds], [0.0, 1.0, 2.0, 3.2])
    stored = traj.replace(boundaries=(1.5,))
    assert np.allclose(stored.times[segment(stored, arm)], [0.0, 1.5, 3.2])


def test_still_motion_is_one_period(arm):
    traj = keyed_motion([{}, {}], [0.0, 2.0])
    assert list(segment(traj, arm)) == [0, len(traj) - 1]


def test_single_move_is_one_period(arm):
    traj = keyed_motion([{}, {"shoulder_flex": 1.0}], [0.0, 1.5])
    assert list(segment(traj, arm)) == [0, len(traj) - 1]


def test_short_periods_are_merged(arm):
    # a 0.06 s twitch between two long moves cannot stand as a period of its own
    traj = keyed_motion([{}, {"shoulder_flex": 1.0}, {"shoulder_flex": 1.02},
                         {"shoulder_flex": 0.0}], [0.0, 1.0, 1.06, 2.0])
    bounds = segment(traj, arm)
    lengths = np.diff(traj.times[bounds])
    assert lengths.min() > 0.2
    assert len(bounds) == 3


def test_extremum_mode_splits_flexion_from_extension(arm):
    keys = [{}, {"elbow_flex": 1.5}, {"elbow_flex": 0.4}, {"elbow_flex": 1.5}, {}]
    traj = keyed_motion(keys, [0.0, 1.0, 2.0, 3.0, 4.0])
    bounds = segment(traj, arm, Segmentation(mode="extremum", joint="elbow_flex"))
    assert np.allclose(traj.times[bounds], [0, 1, 2, 3, 4], atol=0.02)


def test_pairs_and_longest():
    times = np.array([0.0, 1.0, 3.0, 3.5])
    bounds = np.array([0, 1, 2, 3])
    assert period_pairs(bounds) == [(0, 1), (1, 2), (2, 3)]
    assert longest(bounds, times) == (1, 2)


def test_bad_settings():
    with pytest.raises(InputError, match="mode"):
        Segmentation(mode="nope")
    with pytest.raises(InputError, match="joint"):
        Segmentation(joint="knee")
