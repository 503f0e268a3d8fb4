"""The runtime: playing checked motions on a backend (`play`), and the performer, styler as a
social robot's live motion runtime (`Performer` on a `SimBackend` or `HwBackend`; `styler serve`
puts it behind HTTP and a WebSocket)."""

from styler.runtime.backends import HwBackend, SimBackend
from styler.runtime.performance import Performance
from styler.runtime.performer import Performer
from styler.runtime.play import BACKENDS, play

__all__ = ["BACKENDS", "HwBackend", "Performance", "Performer", "SimBackend", "play"]
