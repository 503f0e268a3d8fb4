"""X-series control tables (Protocol 2.0 addresses) for the arm's four servo models.

Addresses, sizes, access, initial values and ranges from the ROBOTIS e-manual pages of the
XM540-W270, XM430-W350, XL430-W250 and XC330-T288; the model number and default Position P
Gain come from the servo registry (styler.robot.servos). Indirect addresses and external ports are
not emulated: reading them returns zeros, writing them is an access error.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, cached_property
from itertools import pairwise

from styler.robot.servos import SERVOS, Servo

FIRMWARE_VERSION = 48
"""Firmware reported by ping and address 6 (any ≥ 38 has Bus Watchdog and Drive Mode)."""

EXTENDED_POSITION_RANGE = 1_048_575
HOMING_OFFSET_RANGE = 1_044_479

# address → (name, size, access, lo, hi); lo/hi None = not range-checked (read-only items)
_COMMON: dict[int, tuple[str, int, str, int | None, int | None]] = {
    0: ("model_number", 2, "R", None, None),
    2: ("model_information", 4, "R", None, None),
    6: ("firmware_version", 1, "R", None, None),
    7: ("id", 1, "RW", 0, 252),
    8: ("baud_rate", 1, "RW", 0, 7),
    9: ("return_delay_time", 1, "RW", 0, 254),
    10: ("drive_mode", 1, "RW", 0, 13),
    11: ("operating_mode", 1, "RW", 0, 16),
    12: ("secondary_id", 1, "RW", 0, 255),
    13: ("protocol_type", 1, "RW", 1, 2),
    20: ("homing_offset", 4, "RW", -HOMING_OFFSET_RANGE, HOMING_OFFSET_RANGE),
    24: ("moving_threshold", 4, "RW", 0, 1023),
    31: ("temperature_limit", 1, "RW", 0, 100),
    32: ("max_voltage_limit", 2, "RW", 95, 160),
    34: ("min_voltage_limit", 2, "RW", 95, 160),
    36: ("pwm_limit", 2, "RW", 0, 885),
    38: ("current_limit", 2, "RW", 0, 1193),
    44: ("velocity_limit", 4, "RW", 0, 1023),
    48: ("max_position_limit", 4, "RW", 0, 4095),
    52: ("min_position_limit", 4, "RW", 0, 4095),
    63: ("shutdown", 1, "RW", 0, 0x3D),
    64: ("torque_enable", 1, "RW", 0, 1),
    65: ("led", 1, "RW", 0, 1),
    68: ("status_return_level", 1, "RW", 0, 2),
    69: ("registered_instruction", 1, "R", None, None),
    70: ("hardware_error_status", 1, "R", None, None),
    76: ("velocity_i_gain", 2, "RW", 0, 16383),
    78: ("velocity_p_gain", 2, "RW", 0, 16383),
    80: ("position_d_gain", 2, "RW", 0, 16383),
    82: ("position_i_gain", 2, "RW", 0, 16383),
    84: ("position_p_gain", 2, "RW", 0, 16383),
    88: ("feedforward_2nd_gain", 2, "RW", 0, 16383),
    90: ("feedforward_1st_gain", 2, "RW", 0, 16383),
    98: ("bus_watchdog", 1, "RW", 0, 127),
    100: ("goal_pwm", 2, "RW", None, None),  # ±PWM Limit, checked by the servo
    102: ("goal_current", 2, "RW", None, None),  # ±Current Limit
    104: ("goal_velocity", 4, "RW", None, None),  # ±Velocity Limit
    108: ("profile_acceleration", 4, "RW", 0, 32767),
    112: ("profile_velocity", 4, "RW", 0, 32767),
    116: ("goal_position", 4, "RW", None, None),  # position limits, by operating mode
    120: ("realtime_tick", 2, "R", None, None),
    122: ("moving", 1, "R", None, None),
    124: ("present_pwm", 2, "R", None, None),
    126: ("present_current", 2, "R", None, None),
    128: ("present_velocity", 4, "R", None, None),
    132: ("present_position", 4, "R", None, None),
    136: ("velocity_trajectory", 4, "R", None, None),
    140: ("position_trajectory", 4, "R", None, None),
    144: ("present_input_voltage", 2, "R", None, None),
    146: ("present_temperature", 1, "R", None, None),
}

_FORMATS = {1: "B", 2: "H", 4: "I"}
"""struct codes of unsigned items by size (lower case for signed)."""

_SIGNED = {"homing_offset", "goal_pwm", "goal_current", "goal_velocity", "present_pwm",
           "present_current", "present_velocity", "present_position", "velocity_trajectory",
           "position_trajectory", "bus_watchdog"}

# Per-model initial values (e-manual control tables) and differences from _COMMON.
_MODELS: dict[str, dict] = {
    "XM540-W270": dict(
        defaults=dict(temperature_limit=80, max_voltage_limit=160, min_voltage_limit=95,
                      current_limit=2047, velocity_limit=128, velocity_i_gain=1920,
                      velocity_p_gain=100),
        ranges=dict(current_limit=(0, 2047)),
        modes=(0, 1, 3, 4, 5, 16),
    ),
    "XM540-W150": dict(
        defaults=dict(temperature_limit=80, max_voltage_limit=160, min_voltage_limit=95,
                      current_limit=2047, velocity_limit=230, velocity_i_gain=1920,
                      velocity_p_gain=100),
        ranges=dict(current_limit=(0, 2047)),
        modes=(0, 1, 3, 4, 5, 16),
    ),
    "XM430-W350": dict(
        defaults=dict(temperature_limit=80, max_voltage_limit=160, min_voltage_limit=95,
                      current_limit=1193, velocity_limit=200, velocity_i_gain=1920,
                      velocity_p_gain=100),
        ranges=dict(current_limit=(0, 1193)),
        modes=(0, 1, 3, 4, 5, 16),
    ),
    "XL430-W250": dict(
        defaults=dict(temperature_limit=72, max_voltage_limit=140, min_voltage_limit=60,
                      velocity_limit=265, velocity_i_gain=1000, velocity_p_gain=100),
        ranges=dict(max_voltage_limit=(60, 140), min_voltage_limit=(60, 140)),
        drop=("current_limit", "goal_current"),
        rename={"present_current": "present_load"},
        modes=(1, 3, 4, 16),
    ),
    "XC330-T288": dict(
        defaults=dict(temperature_limit=70, max_voltage_limit=140, min_voltage_limit=55,
                      current_limit=910, velocity_limit=320, velocity_i_gain=1200,
                      velocity_p_gain=40),
        ranges=dict(current_limit=(0, 910), max_voltage_limit=(55, 140),
                    min_voltage_limit=(55, 140), baud_rate=(0, 6), velocity_limit=(0, 2047),
                    protocol_type=(2, 22)),
        modes=(0, 1, 3, 4, 5, 16),
    ),
}

_BASE_DEFAULTS = dict(
    firmware_version=FIRMWARE_VERSION, id=1, baud_rate=1, return_delay_time=250,
    operating_mode=3, secondary_id=255, protocol_type=2, moving_threshold=10,
    pwm_limit=885, max_position_limit=4095, shutdown=52, status_return_level=2,
)


@dataclass(frozen=True)
class Item:
    """One control table entry."""

    name: str
    address: int
    size: int
    writable: bool
    eeprom: bool  # addresses 0..63: writable only with torque off
    default: int
    lo: int | None
    hi: int | None
    signed: bool

    @property
    def end(self) -> int:
        return self.address + self.size


@dataclass(frozen=True)
class ControlTable:
    """A model's control table: its items by address and name, and the modes it supports."""

    model: Servo
    items: tuple[Item, ...]
    operating_modes: tuple[int, ...]

    @property
    def size(self) -> int:
        """One past the last emulated address."""
        return max(item.end for item in self.items)

    def at(self, address: int) -> Item | None:
        """The item starting at `address`, if any."""
        return self._by_address.get(address)

    def __getitem__(self, name: str) -> Item:
        return self._by_name[name]

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    @cached_property
    def layout(self) -> dict[str, tuple[int, int, int, bool]]:
        """name → (address, end, size, signed), for fast memory access."""
        return {i.name: (i.address, i.end, i.size, i.signed) for i in self.items}

    @cached_property
    def codecs(self) -> dict[str, tuple[int, Callable, Callable, int]]:
        """name → (address, unpack_from, pack_into, mask): reads the item (signed where it is)
        from a buffer, writes an unsigned value (mask it first: the value modulo the size)."""
        out = {}
        for i in self.items:
            read = struct.Struct("<" + _FORMATS[i.size].lower() if i.signed else
                                 "<" + _FORMATS[i.size])
            write = struct.Struct("<" + _FORMATS[i.size])
            out[i.name] = (i.address, read.unpack_from, write.pack_into, (1 << 8 * i.size) - 1)
        return out

    def packer(self, names: tuple[str, ...]) -> tuple[int, Callable]:
        """(address, pack_into) writing unsigned values into consecutive items at once."""
        items = [self[n] for n in names]
        if any(a.end != b.address for a, b in pairwise(items)):
            raise ValueError(f"items not adjacent: {names}")
        fmt = "<" + "".join(_FORMATS[i.size] for i in items)
        return items[0].address, struct.Struct(fmt).pack_into

    @cached_property
    def spans(self) -> dict[tuple[int, int], object]:
        """A memo for the servos of this model: (address, length) → what a write there covers."""
        return {}

    @cached_property
    def _by_address(self) -> dict[int, Item]:
        return {i.address: i for i in self.items}

    @cached_property
    def _by_name(self) -> dict[str, Item]:
        return {i.name: i for i in self.items}


@cache
def control_table(model: str) -> ControlTable:
    """The control table of a servo model from the registry (KeyError for unknown models)."""
    servo = SERVOS[model]
    spec = _MODELS[model]
    defaults = {**_BASE_DEFAULTS, **spec["defaults"], "model_number": servo.model_number,
                "position_p_gain": servo.position_p_gain}
    ranges = spec.get("ranges", {})
    drop = set(spec.get("drop", ()))
    rename = spec.get("rename", {})
    items = []
    for address, (name, size, access, lo, hi) in _COMMON.items():
        if name in drop:
            continue
        lo, hi = ranges.get(name, (lo, hi))
        items.append(Item(
            name=rename.get(name, name), address=address, size=size, writable=access == "RW",
            eeprom=address < 64, default=defaults.get(name, 0), lo=lo, hi=hi,
            signed=name in _SIGNED,
        ))
    return ControlTable(model=servo, items=tuple(items), operating_modes=spec["modes"])


def item_for(address: int, length: int) -> Item | None:
    """The X-series item exactly covering `address..address+length` (any model), for logs."""
    item = control_table("XM430-W350").at(address)
    return item if item is not None and item.size == length else None
