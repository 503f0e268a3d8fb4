"""The arm's servo configuration file (hw.config)."""

import math

import numpy as np
import pytest

from hw.config import default_config, load_config, watchdog_warning
from styler.errors import InputError
from styler.robot.arm import JOINTS, load_arm


def test_default_is_the_built_in_arm():
    config = default_config()
    arm = load_arm()
    assert [j.joint for j in config.joints] == list(JOINTS)
    assert config.ids == tuple(range(1, 10))
    assert [j.model for j in config.joints] == [s.name for s in arm.servos]
    assert all(j.direction == 1 and j.offset == 0 for j in config.joints)
    assert config.bus.baud == 1_000_000
    assert config.safety.safe_state in ("hold", "torque_off")
    assert 1 <= config.safety.watchdog <= 127
    assert config.playback.end in ("hold", "rest")
    assert load_config(None) == config


def test_ticks_of_the_default_arm():
    config = default_config()
    np.testing.assert_array_equal(config.to_ticks(np.zeros(9)), np.full(9, 2048))
    q = np.linspace(-0.3, 0.3, 9)
    np.testing.assert_allclose(config.to_radians(config.to_ticks(q)), q, atol=math.pi / 4096)
    lo, hi = config.limit_ticks()
    arm = load_arm()
    np.testing.assert_array_equal(lo, 2048 + np.round(arm.lower * 4096 / (2 * math.pi)))
    np.testing.assert_array_equal(hi, 2048 + np.round(arm.upper * 4096 / (2 * math.pi)))


def write(tmp_path, text):
    path = tmp_path / "arm.toml"
    path.write_text(text)
    return path


def test_only_a_watchdog_that_is_off_is_warned_of(tmp_path):
    assert watchdog_warning(default_config()) is None
    off = load_config(write(tmp_path, "[safety]\nwatchdog = 0\n"))
    assert "safety.watchdog is 0 (off)" in watchdog_warning(off)
    assert watchdog_warning(load_config(write(tmp_path, "[safety]\nwatchdog = 1\n"))) is None


def test_partial_file_keeps_defaults_and_mirrors(tmp_path):
    config = load_config(write(tmp_path, """
[bus]
port = "/dev/ttyACM0"
[joints.elbow_flex]
id = 12
direction = -1
offset = 500
"""))
    assert config.bus.port == "/dev/ttyACM0"
    assert config.bus.baud == 1_000_000
    elbow = config.joint("elbow_flex")
    assert (elbow.id, elbow.direction, elbow.offset) == (12, -1, 500)
    assert config.by_id(12) is elbow
    assert config.joint("wrist_dev").id == 9
    # +0.1 rad on a mirrored servo with zero at 2548 ticks
    ticks = config.to_ticks(np.full(9, 0.1))
    assert ticks[JOINTS.index("elbow_flex")] == 2548 - round(0.1 * 4096 / (2 * math.pi))
    lo, hi = config.limit_ticks()
    k = JOINTS.index("elbow_flex")
    assert lo[k] < hi[k]


@pytest.mark.parametrize("text, field", [
    ('[joints.elbow]\nid = 3', "joints.elbow"),
    ('[joints.elbow_flex]\nservo = "XM999"', "joints.elbow_flex.servo"),
    ('[joints.elbow_flex]\nid = 1', "joints.elbow_flex.id"),
    ('[joints.elbow_flex]\nid = "6"', "joints.elbow_flex.id"),
    ('[joints.elbow_flex]\nid = 253', "joints.elbow_flex.id"),
    ('[joints.elbow_flex]\ndirection = 2', "joints.elbow_flex.direction"),
    ('[joints.elbow_flex]\ndirection = true', "joints.elbow_flex.direction"),
    ('[joints.elbow_flex]\noffset = 1.5', "joints.elbow_flex.offset"),
    ('[joints.elbow_flex]\noffset = 900', "joints.elbow_flex.offset"),
    ('[joints.elbow_flex]\nspeed = 3', "joints.elbow_flex.speed"),
    ('[bus]\nbaud = 4500000', "bus.baud"),
    ('[bus]\nport = 3', "bus.port"),
    ('[safety]\nsafe_state = "panic"', "safety.safe_state"),
    ('[safety]\ntracking_error_limit = -1', "safety.tracking_error_limit"),
    ('[safety]\nwatchdog = 128', "safety.watchdog"),
    ('[playback]\nend = "loop"', "playback.end"),
    ('joints = 3', "joints"),
    ('[motors]\nx = 1', "motors"),
])
def test_bad_values_name_file_and_field(tmp_path, text, field):
    path = write(tmp_path, text)
    with pytest.raises(InputError) as e:
        load_config(path)
    assert e.value.source == str(path)
    assert e.value.field == field


def test_duplicate_id_names_both_joints(tmp_path):
    with pytest.raises(InputError, match="sternum_flex") as e:
        load_config(write(tmp_path, "[joints.wrist_dev]\nid = 1"))
    assert e.value.field == "joints.wrist_dev.id"


def test_unreadable_or_invalid_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    with pytest.raises(InputError, match="TOML"):
        load_config(write(tmp_path, "[bus\nport="))
