"""The arm's servo configuration: joint → servo ID, model, direction and zero offset, plus the
bus, safety and playback settings of the streaming layer, read from a TOML file.

The built-in file is `hw/arm9.toml` (IDs 1..9 in joint order, direction +1, offset 0, servos as
the MJCF assigns them). Bad values raise InputError naming the file and the field.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hw import units
from styler.errors import InputError
from styler.motion.numbers import finite_number, is_integer
from styler.robot.arm import JOINTS, load_arm
from styler.robot.servos import SERVOS, TICKS_PER_TURN, Servo

DEFAULT_PATH = Path(__file__).resolve().parent / "arm9.toml"

BAUD_RATES = (9600, 57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000)
"""Baud rates both the X-series servos and dynamixel-sdk 4.1.0 accept (the SDK refuses 4.5M)."""


def check_baud(baud: int | None, source: str = "--baud", field: str | None = None) -> None:
    """A baud rate the servos and adapters speak (None: the configuration's)."""
    if baud is not None and baud not in BAUD_RATES:
        raise InputError(f"{baud} is not one of {', '.join(map(str, BAUD_RATES))}",
                         source=source, field=field)


SAFE_STATES = ("hold", "torque_off")
PLAYBACK_ENDS = ("hold", "rest")
MAX_ID = 252
MAX_WATCHDOG = 127


@dataclass(frozen=True)
class JointServo:
    """One joint's servo: bus ID, model, mounting direction and zero offset in ticks."""

    joint: str
    id: int
    model: str
    direction: int  # +1 or -1
    offset: int  # ticks added to 2048 for the joint's zero angle

    @property
    def servo(self) -> Servo:
        """The registry entry of the model."""
        return SERVOS[self.model]


@dataclass(frozen=True)
class BusSettings:
    """Serial port and baud rate of the Dynamixel bus."""

    port: str
    baud: int


@dataclass(frozen=True)
class SafetySettings:
    """What the streaming layer does on a fault, and when it calls it one."""

    safe_state: str  # "hold" | "torque_off"
    tracking_error_limit: float  # rad
    watchdog: int  # servo Bus Watchdog (98), 20 ms units, 0 = off


def watchdog_warning(config: ArmConfig) -> str | None:
    """What to tell whoever streams to an arm whose bus watchdog is off (None when it is on)."""
    if config.safety.watchdog:
        return None
    return ("safety.watchdog is 0 (off) in the arm configuration: if styler stops mid-motion, "
            "the servos keep their last goal")


@dataclass(frozen=True)
class PlaybackSettings:
    """What happens after the last frame."""

    end: str  # "hold" | "rest"


@dataclass(frozen=True)
class ArmConfig:
    """The whole servo map, joints in `styler.robot.arm.JOINTS` order."""

    joints: tuple[JointServo, ...]
    bus: BusSettings
    safety: SafetySettings
    playback: PlaybackSettings
    source: str

    @property
    def ids(self) -> tuple[int, ...]:
        """Servo IDs in joint order."""
        return tuple(j.id for j in self.joints)

    @property
    def directions(self) -> np.ndarray:
        return np.array([j.direction for j in self.joints])

    @property
    def offsets(self) -> np.ndarray:
        return np.array([j.offset for j in self.joints])

    def joint(self, name: str) -> JointServo:
        """The servo of a joint by name."""
        return self.joints[JOINTS.index(name)]

    def by_id(self, servo_id: int) -> JointServo:
        """The joint driven by a servo ID (KeyError if none)."""
        for j in self.joints:
            if j.id == servo_id:
                return j
        raise KeyError(f"no joint has servo ID {servo_id}")

    def to_ticks(self, positions) -> np.ndarray:
        """Joint angles (..., 9) in rad to position register values (..., 9)."""
        return np.asarray(units.rad_to_ticks(positions, self.directions, self.offsets))

    def to_radians(self, ticks) -> np.ndarray:
        """Position register values (..., 9) to joint angles (..., 9) in rad."""
        return np.asarray(units.ticks_to_rad(ticks, self.directions, self.offsets))

    def limit_ticks(self) -> tuple[np.ndarray, np.ndarray]:
        """Min and Max Position Limit register values (9,) that cover each joint's MJCF range."""
        arm = load_arm()
        a, b = self.to_ticks(arm.lower), self.to_ticks(arm.upper)
        return np.minimum(a, b), np.maximum(a, b)


def default_config() -> ArmConfig:
    """The built-in arm configuration (`hw/arm9.toml`)."""
    return load_config(DEFAULT_PATH)


def load_config(path: str | Path | None = None) -> ArmConfig:
    """Read and check an arm configuration file (the built-in one when `path` is None)."""
    path = Path(path) if path is not None else DEFAULT_PATH
    source = str(path)
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", source=source) from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"not valid TOML: {e}", source=source) from None
    return parse_config(doc, source)


def parse_config(doc: dict[str, Any], source: str) -> ArmConfig:
    """Check a decoded TOML document and build the ArmConfig (errors name `source`)."""
    _keys(doc, {"bus", "safety", "playback", "joints"}, source, "")
    bus = _table(doc, "bus", source)
    safety = _table(doc, "safety", source)
    playback = _table(doc, "playback", source)
    joints = _table(doc, "joints", source)
    _keys(bus, {"port", "baud"}, source, "bus")
    _keys(safety, {"safe_state", "tracking_error_limit", "watchdog"}, source, "safety")
    _keys(playback, {"end"}, source, "playback")
    _keys(joints, set(JOINTS), source, "joints", what="joint")

    baud = _int(bus.get("baud", 1_000_000), source, "bus.baud")
    check_baud(baud, source, "bus.baud")
    bus_settings = BusSettings(port=_str(bus.get("port", "/dev/ttyUSB0"), source, "bus.port"),
                               baud=baud)

    limit = safety.get("tracking_error_limit", 0.35)
    if not (finite_number(limit) and 0 < limit < np.pi):
        raise InputError("must be a number of radians in (0, π)", source=source,
                         field="safety.tracking_error_limit")
    watchdog = _int(safety.get("watchdog", 10), source, "safety.watchdog")
    if not 0 <= watchdog <= MAX_WATCHDOG:
        raise InputError(f"must be 0..{MAX_WATCHDOG} (20 ms units)", source=source,
                         field="safety.watchdog")
    safety_settings = SafetySettings(
        safe_state=_choice(safety.get("safe_state", "hold"), SAFE_STATES, source,
                           "safety.safe_state"),
        tracking_error_limit=float(limit),
        watchdog=watchdog,
    )
    playback_settings = PlaybackSettings(
        end=_choice(playback.get("end", "hold"), PLAYBACK_ENDS, source, "playback.end")
    )

    arm = load_arm()
    entries = []
    for k, name in enumerate(JOINTS):
        entry = _table(joints, name, source, prefix="joints.")
        where = f"joints.{name}"
        _keys(entry, {"id", "servo", "direction", "offset"}, source, where)
        servo_id = _int(entry.get("id", k + 1), source, f"{where}.id")
        if not 0 <= servo_id <= MAX_ID:
            raise InputError(f"must be 0..{MAX_ID}", source=source, field=f"{where}.id")
        model = _str(entry.get("servo", arm.servos[k].name), source, f"{where}.servo")
        if model not in SERVOS:
            raise InputError(f"unknown servo {model!r}; known: {', '.join(SERVOS)}",
                             source=source, field=f"{where}.servo")
        direction = _int(entry.get("direction", 1), source, f"{where}.direction")
        if direction not in (1, -1):
            raise InputError("must be 1 or -1", source=source, field=f"{where}.direction")
        offset = _int(entry.get("offset", 0), source, f"{where}.offset")
        joint = JointServo(joint=name, id=servo_id, model=model, direction=direction,
                           offset=offset)
        lo, hi = (units.rad_to_ticks(x, direction, offset) for x in (arm.lower[k], arm.upper[k]))
        if min(lo, hi) < 0 or max(lo, hi) > TICKS_PER_TURN - 1:
            raise InputError(
                f"offset {offset} maps the joint range to ticks {min(lo, hi)}..{max(lo, hi)}, "
                f"outside 0..{TICKS_PER_TURN - 1}", source=source, field=f"{where}.offset")
        entries.append(joint)

    seen: dict[int, str] = {}
    for j in entries:
        if j.id in seen:
            raise InputError(f"ID {j.id} is also used by {seen[j.id]}", source=source,
                             field=f"joints.{j.joint}.id")
        seen[j.id] = j.joint

    return ArmConfig(joints=tuple(entries), bus=bus_settings, safety=safety_settings,
                     playback=playback_settings, source=source)


def _table(doc: dict, key: str, source: str, prefix: str = "") -> dict:
    value = doc.get(key, {})
    if not isinstance(value, dict):
        raise InputError("must be a table", source=source, field=prefix + key)
    return value


def _keys(table: dict, allowed: set[str], source: str, where: str, what: str = "key") -> None:
    for key in table:
        if key not in allowed:
            field = f"{where}.{key}" if where else key
            raise InputError(f"unknown {what}; expected one of {', '.join(sorted(allowed))}",
                             source=source, field=field)


def _int(value: Any, source: str, field: str) -> int:
    if not is_integer(value):
        raise InputError(f"must be an integer, got {value!r}", source=source, field=field)
    return int(value)


def _str(value: Any, source: str, field: str) -> str:
    if not isinstance(value, str):
        raise InputError(f"must be a string, got {value!r}", source=source, field=field)
    return value


def _choice(value: Any, choices: tuple[str, ...], source: str, field: str) -> str:
    if value not in choices:
        raise InputError(f"must be one of {', '.join(choices)}, got {value!r}", source=source,
                         field=field)
    return value
