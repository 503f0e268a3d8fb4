"""Where styler's data files are: the repository's `models/` and `trajectories/`, or the copies
installed with the package (`styler_data`)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_REPO = Path(__file__).resolve().parent.parent


def data_dir(name: str) -> Path:
    """The folder `models` or `trajectories`, from a checkout or from the installed package."""
    local = _REPO / name
    if (local / ".styler-data").exists():
        return local
    # styler_data.* are namespace packages (no __init__.py): their location is the spec's search
    # path (importlib.resources.files would give a MultiplexedPath, not a folder).
    spec = importlib.util.find_spec(f"styler_data.{name}")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError(f"styler's {name} folder is not installed (reinstall styler)")
    return Path(next(iter(spec.submodule_search_locations)))


def model_path() -> Path:
    """Path of the arm's MJCF model."""
    return data_dir("models") / "arm9.xml"


def gestures_dir() -> Path:
    """Folder of the built-in neutral gestures."""
    return data_dir("trajectories") / "gestures"


def emotions_dir() -> Path:
    """Folder of the built-in emotion transforms."""
    return data_dir("trajectories") / "emotions"
