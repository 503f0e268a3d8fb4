"""Playing a prepared motion on a backend: MuJoCo (`sim`) or the servos (`hw`).

Only `Prepared.playable`, the trajectory that passed the physics check, is ever played; an
infeasible motion raises `Infeasible` before any backend is touched.
"""

from __future__ import annotations

import inspect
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
    if not isinstance(prepared, Prepared):
        raise InputError(f"must be a Prepared (Library.check or prepare: a motion is checked "
                         f"before it plays), not {type(prepared).__name__}", field="prepared")
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; use sim or hw", field="backend")
    own = ("trajectory", "port", "report")  # given here, not by the caller
    takes = [k for k in inspect.signature(simulate if backend == "sim" else play_hw).parameters
             if k not in own]
    unknown = [k for k in options if k not in takes]
    if unknown:
        raise InputError(f"{backend} takes no option {unknown[0]!r}; it takes "
                         f"{', '.join(takes)}", field=unknown[0])
    if prepared.playable is None:
        raise Infeasible(prepared)
    if backend == "sim":
        return simulate(prepared.playable, **options)
    return play_hw(prepared.playable, port, report=prepared.report, **options)
