"""The servo registry: the only place servo numbers live.

The MJCF actuator classes (`models/arm9.xml`), the physics check, the hardware layer and the fake
bus read these values, or are checked against them by a test. Every figure names its source.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

TICKS_PER_TURN = 4096
"""X-series position resolution: 4096 ticks per turn (0.088 deg per tick)."""

PWM_LIMIT = 885
"""X-series PWM limit register default (885 = 100 % duty), e-manual control table addr 36."""

EMANUAL = "ROBOTIS e-manual, X-series page for the model (control table and specifications)"
DOCS = "shared/docs/dynamixel.md (specs at the stated supply voltage)"
PHYSICS = "shared/docs/physics.md (identified joint-side armature)"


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
    continuous_fraction: float = 0.2  # continuous torque as a fraction of stall
    current_unit: float = 2.69e-3  # A per Present Current unit
    friction: float = 0.03  # N·m, dry friction at the output (estimate)
    sources: tuple[tuple[str, str], ...] = ()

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


SERVOS: dict[str, Servo] = {
    s.name: s
    for s in (
        Servo(
            name="XM540-W270",
            model_number=1120,
            voltage=12.0,
            stall_torque=10.6,
            no_load_speed_rpm=30.0,
            gear_ratio=272.5,
            mass=0.165,
            armature=0.09,
            position_p_gain=800,
            sources=(
                ("model_number, position_p_gain, current_unit", EMANUAL),
                ("stall_torque, no_load_speed_rpm, gear_ratio, mass", DOCS),
                ("armature", "estimate: twice the identified XM430-W350 value (larger rotor)"),
            ),
        ),
        Servo(
            name="XM540-W150",
            model_number=1130,
            voltage=12.0,
            stall_torque=7.3,
            no_load_speed_rpm=53.0,
            gear_ratio=152.3,
            mass=0.165,
            armature=0.028,
            position_p_gain=800,
            sources=(
                ("model_number, position_p_gain, current_unit, stall_torque, "
                 "no_load_speed_rpm, gear_ratio, mass", EMANUAL + " (not in shared/docs)"),
                ("armature", "estimate: the XM540-W270 value scaled by the gear ratio squared"),
            ),
        ),
        Servo(
            name="XM430-W350",
            model_number=1020,
            voltage=12.0,
            stall_torque=4.1,
            no_load_speed_rpm=46.0,
            gear_ratio=353.5,
            mass=0.082,
            armature=0.045,
            position_p_gain=800,
            sources=(
                ("model_number, position_p_gain, current_unit", EMANUAL),
                ("stall_torque, no_load_speed_rpm, gear_ratio, mass", DOCS),
                ("armature", PHYSICS + ", identified ROBOTIS OP3 model"),
            ),
        ),
        Servo(
            name="XL430-W250",
            model_number=1060,
            voltage=12.0,
            stall_torque=1.5,
            no_load_speed_rpm=61.0,
            gear_ratio=258.5,
            mass=0.0572,
            armature=0.012,
            position_p_gain=640,
            current_unit=0.0,  # no current sensing: Present Load in 0.1 % instead
            friction=0.02,
            sources=(
                ("model_number, position_p_gain", EMANUAL),
                ("stall_torque, no_load_speed_rpm, gear_ratio, mass", DOCS),
                ("armature", "estimate: the MX-64 value in " + PHYSICS),
            ),
        ),
        Servo(
            name="XC330-T288",
            model_number=1220,
            voltage=12.0,
            stall_torque=1.0,
            no_load_speed_rpm=71.0,
            gear_ratio=288.35,
            mass=0.023,
            armature=0.0025,
            position_p_gain=400,
            current_unit=1.0e-3,
            friction=0.01,
            sources=(
                ("model_number, position_p_gain, current_unit", EMANUAL),
                ("stall_torque, no_load_speed_rpm, gear_ratio, mass", DOCS),
                ("armature", "estimate: the XL330 value in " + PHYSICS + " scaled for its motor"),
            ),
        ),
    )
}

SERVO_BY_MODEL_NUMBER: dict[int, Servo] = {s.model_number: s for s in SERVOS.values()}


def servo(name: str) -> Servo:
    """The registry entry for a servo model name, with the valid names in the error."""
    try:
        return SERVOS[name]
    except KeyError:
        raise KeyError(f"unknown servo {name!r}; known: {', '.join(SERVOS)}") from None
