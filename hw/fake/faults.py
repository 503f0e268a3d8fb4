"""Faults the fake bus can inject, parsed from `--fault` specs.

    drop=ID@T       servo ID falls off the bus T s after its torque is first enabled: it hears
                    nothing more (so its bus watchdog, if set, trips) and answers nothing
    overload=ID@T   servo ID reports an overload T s after its torque is first enabled
                    (Hardware Error Status 0x20; torque off when Shutdown selects it)
    corrupt=P       each status packet has one byte flipped with probability P (0..1)
    delay=MS        the replies to every instruction start MS milliseconds later (0 to 1000)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from styler.errors import InputError

MAX_ID = 252

MAX_DELAY_MS = 1000.0
"""Longest reply delay, ms: the SDK waits far less for a reply (tens of ms)."""


@dataclass(frozen=True)
class Faults:
    """The faults in force for one run."""

    drops: tuple[tuple[int, float], ...] = ()  # (servo ID, seconds after first torque on)
    overloads: tuple[tuple[int, float], ...] = ()
    corrupt: float = 0.0  # probability per status packet
    delay: float = 0.0  # seconds added before the replies to each instruction

    @property
    def ids(self) -> set[int]:
        """Servo IDs named by a fault."""
        return {i for i, _ in self.drops + self.overloads}


def parse_faults(specs: list[str], source: str = "--fault") -> Faults:
    """Parse fault specs (each may hold several, comma-separated); InputError on bad ones."""
    drops: list[tuple[int, float]] = []
    overloads: list[tuple[int, float]] = []
    corrupt, delay = 0.0, 0.0
    for spec in (s.strip() for text in specs for s in text.split(",")):
        if not spec:
            continue
        kind, sep, value = spec.partition("=")
        if not sep:
            raise InputError(f"{spec!r}: expected KIND=VALUE (drop, overload, corrupt, delay)",
                             source=source)
        if kind in ("drop", "overload"):
            event = _id_at(value, spec, source)
            (drops if kind == "drop" else overloads).append(event)
        elif kind == "corrupt":
            corrupt = _number(value, spec, source)
            if not 0.0 <= corrupt <= 1.0:
                raise InputError(f"{spec!r}: probability must be in 0..1", source=source)
        elif kind == "delay":
            ms = _number(value, spec, source)
            if not 0 <= ms <= MAX_DELAY_MS:
                raise InputError(f"{spec!r}: delay must be 0 to {MAX_DELAY_MS:g} ms (beyond, "
                                 "every reply comes after the client has given up)",
                                 source=source)
            delay = ms / 1000.0
        else:
            raise InputError(f"{spec!r}: unknown fault {kind!r} (drop, overload, corrupt, delay)",
                             source=source)
    return Faults(drops=tuple(drops), overloads=tuple(overloads), corrupt=corrupt, delay=delay)


def _id_at(value: str, spec: str, source: str) -> tuple[int, float]:
    servo_id, sep, at = value.partition("@")
    if not sep:
        raise InputError(f"{spec!r}: expected ID@SECONDS", source=source)
    try:
        number = int(servo_id)
    except ValueError:
        raise InputError(f"{spec!r}: servo ID {servo_id!r} is not an integer",
                         source=source) from None
    if not 0 <= number <= MAX_ID:
        raise InputError(f"{spec!r}: servo ID must be 0..{MAX_ID}", source=source)
    seconds = _number(at, spec, source)
    if seconds < 0:
        raise InputError(f"{spec!r}: time must be ≥ 0 s", source=source)
    return number, seconds


def _number(text: str, spec: str, source: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{spec!r}: {text!r} is not a number", source=source) from None
    if not math.isfinite(value):
        raise InputError(f"{spec!r}: {text!r} is not a finite number", source=source)
    return value
