"""Playing a prepared motion on a backend: MuJoCo (`sim`) or the servos (`hw`).

Only `Prepared.playable`, the trajectory that passed the physics check, is ever played; an
infeasible motion raises `Infeasible` before any backend is touched.
"""

from __future__ import annotations

from typing import Literal

from hw.stream import StreamResult, play_hw
from styler.errors import InputError
from styler.library.prepare import Infeasible, Prepared
from styler.physics.sim import SimResult, simulate

Backend = Literal["sim", "hw"]
BACKENDS = ("sim", "hw")


def play(prepared: Prepared, backend: Backend = "sim", *, port: str | None = None,
         **options) -> SimResult | StreamResult:
    """Play a prepared motion: in MuJoCo (returns the simulation; options go to `simulate`) or
    on the servos (`port` may be None for the configuration's; options go to `hw.stream.play_hw`:
    baud, rate, config_path, log, end, torque_off_at_end, progress)."""
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; use sim or hw", field="backend")
    if prepared.playable is None:
        raise Infeasible(prepared)
    if backend == "sim":
        return simulate(prepared.playable, **options)
    return play_hw(prepared.playable, port, report=prepared.report, **options)
