"""styler: physics-validated emotional motion styling for a 9-DOF robot arm."""

from styler.errors import InputError
from styler.motion.trajectory import Trajectory
from styler.robot.arm import CATEGORIES, JOINTS, Arm, load_arm
from styler.robot.servos import SERVOS, Servo

__version__ = "0.1.0"

__all__ = [
    "CATEGORIES",
    "JOINTS",
    "SERVOS",
    "Arm",
    "InputError",
    "Library",
    "Servo",
    "Trajectory",
    "__version__",
    "load_arm",
]


def __getattr__(name: str):
    """`styler.Library` without importing the whole library at `import styler`."""
    if name == "Library":
        from styler.library import Library

        return Library
    raise AttributeError(f"module 'styler' has no attribute {name!r}")
