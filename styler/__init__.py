"""styler: physics-validated emotional motion styling for a 9-DOF robot arm."""

import importlib

from styler.errors import InputError

__version__ = "0.1.0"

__all__ = [
    "CATEGORIES",
    "JOINTS",
    "SERVOS",
    "Arm",
    "Infeasible",
    "InputError",
    "Library",
    "Prepared",
    "Servo",
    "Trajectory",
    "__version__",
    "load_arm",
]


_LAZY = {"CATEGORIES": "styler.robot.arm", "JOINTS": "styler.robot.arm", "Arm": "styler.robot.arm",
         "load_arm": "styler.robot.arm", "SERVOS": "styler.robot.servos",
         "Servo": "styler.robot.servos", "Trajectory": "styler.motion.trajectory",
         "Library": "styler.library", "Prepared": "styler.library.prepare",
         "Infeasible": "styler.library.prepare"}
"""Where each public name lives: imported on first use, so that `import styler` (and the
command line's start) loads neither MuJoCo nor the library until a name is needed."""


def __getattr__(name: str):
    """A public name from its module, imported on first use."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'styler' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
