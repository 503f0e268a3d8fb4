"""The servo registry: each Dynamixel model's figures, read from `models/servos.toml`, the only
place servo numbers live.

The MJCF actuator classes (`models/arm9.xml`), the physics check, the hardware layer and the fake
bus read these values, or are checked against them by a test. Every figure names its source.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from styler.resources import data_dir


@dataclass(frozen=True)
class Servo:
    """One Dynamixel model at its supply voltage, with where each number comes from."""

    name: str
    model_number: int
    voltage: float  # V
    stall_torque: float  # N·m at `voltage` (momentary peak)
    no_load_speed_rpm: float  # rpm at `voltage`
    gear_ratio: float
    mass: float  # kg
    armature: float  # kg·m², joint-side reflected rotor inertia
    position_p_gain: int  # default Position P Gain register value (addr 84)
    continuous_fraction: float  # continuous torque as a fraction of stall
    current_unit: float  # A per Present Current unit (0: no current sensing)
    friction: float  # N·m, dry friction at the output (estimate)
    sources: tuple[tuple[str, str], ...] = ()  # (fields, where they come from)

    @property
    def no_load_speed(self) -> float:
        """No-load speed in rad/s."""
        return self.no_load_speed_rpm * 2.0 * math.pi / 60.0

    @property
    def continuous_torque(self) -> float:
        """Continuous torque rating in N·m (ROBOTIS suggests about 20 % of stall)."""
        return self.continuous_fraction * self.stall_torque

    @property
    def back_emf_damping(self) -> float:
        """Slope of the torque-speed line, τs/ω0 in N·m·s/rad.

        A servo driven at fixed voltage loses τs/ω0 of torque per rad/s: in the model this is
        the joint's damping, so the actuator's clamp at ±τs reproduces the voltage-limited band.
        """
        return self.stall_torque / self.no_load_speed

    @property
    def kp(self) -> float:
        """MuJoCo position gain in N·m/rad from the default Position P Gain.

        The firmware's PWM = (P/128)·error_ticks, saturating at PWM_LIMIT = stall torque, so
        kp = (P/128)·(4096/2π)/885·τs (about 19 N·m/rad for the XM430-W350; treat as ±2×).
        """
        ticks_per_rad = TICKS_PER_TURN / (2.0 * math.pi)
        return self.position_p_gain / 128.0 * ticks_per_rad / PWM_LIMIT * self.stall_torque

    def torque_band(self, velocity, derate: float = 1.0):
        """Lowest and highest torque available at joint velocity ω (voltage-limited band).

        −τs(1 + ω/ω0) ≤ τ ≤ τs(1 − ω/ω0), each side scaled by `derate`, for scalars or arrays.
        """
        ratio = velocity / self.no_load_speed
        tau = derate * self.stall_torque
        return -tau * (1.0 + ratio), tau * (1.0 - ratio)


def read_registry(path: Path) -> tuple[dict, dict[str, Servo]]:
    """The X-series constants and the servos of the registry file, each figure with its source."""
    with open(path, "rb") as f:
        data = tomllib.load(f)
    refs = data["references"]
    fields = {f.name for f in dataclasses.fields(Servo)} - {"name", "sources"}
    servos = {}
    for entry in data["servo"]:
        sources = tuple((k, v.format(**refs)) for k, v in entry.pop("sources").items())
        named = {f.strip() for k, _ in sources for f in k.split(",")}
        if set(entry) - {"name"} != fields or named != fields:
            raise ValueError(f"{path}: servo {entry.get('name')!r} must give, and source, "
                             f"exactly {', '.join(sorted(fields))}")
        servos[entry["name"]] = Servo(**entry, sources=sources)
    return data["x_series"], servos


_X_SERIES, SERVOS = read_registry(data_dir("models") / "servos.toml")
"""Every servo model the arm may use, by name (from `models/servos.toml`)."""

TICKS_PER_TURN: int = _X_SERIES["ticks_per_turn"]
"""X-series position resolution: 4096 ticks per turn (0.088 deg per tick)."""

PWM_LIMIT: int = _X_SERIES["pwm_limit"]
"""X-series PWM limit register default (885 = 100 % duty), e-manual control table addr 36."""

SERVO_BY_MODEL_NUMBER: dict[int, Servo] = {s.model_number: s for s in SERVOS.values()}


def servo(name: str) -> Servo:
    """The registry entry for a servo model name, with the valid names in the error."""
    try:
        return SERVOS[name]
    except KeyError:
        raise KeyError(f"unknown servo {name!r}; known: {', '.join(SERVOS)}") from None
