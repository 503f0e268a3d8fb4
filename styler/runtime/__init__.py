"""Playing checked motions on a backend (MuJoCo or the servos)."""

from styler.runtime.play import BACKENDS, play

__all__ = ["BACKENDS", "play"]
