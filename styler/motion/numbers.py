"""What styler reads as a number: a finite real (NumPy's too), never a bool, never a string.

JSON's `true` would otherwise read as 1 and "1.5" as 1.5 wherever `float()` or NumPy convert,
so the files and API fields that take numbers are checked with these first.
"""

from __future__ import annotations

import json
import math
from numbers import Integral, Real
from typing import Any

import numpy as np


def is_real(value: Any) -> bool:
    """A real number (NumPy's too; infinite and NaN included), not a bool."""
    return isinstance(value, Real) and not isinstance(value, bool | np.bool_)


def is_integer(value: Any) -> bool:
    """An integer (NumPy's too), not a bool."""
    return isinstance(value, Integral) and not isinstance(value, bool | np.bool_)


def finite_number(value: Any) -> bool:
    """A finite real number, not a bool."""
    return is_real(value) and math.isfinite(value)


def not_a_number(value: Any) -> str | None:
    """The first value in a number or a list (of lists...) of them that is not a real number,
    as a user wrote it (`true`, `'1.5'`), or None when there is none (infinite and NaN pass:
    the caller names those problems itself)."""
    if isinstance(value, np.ndarray):
        kinds = {"b": "bools", "U": "strings", "S": "strings", "O": "objects"}
        return (None if value.dtype.kind in "iuf"
                else f"an array of {kinds.get(value.dtype.kind, value.dtype.name)}")
    if isinstance(value, list | tuple):
        return next((bad for v in value if (bad := not_a_number(v)) is not None), None)
    return None if is_real(value) else kind(value)


def kind(value: Any) -> str:
    """A value as its user wrote it, for a message: `true`, `null`, `'1.5'`, `a list`."""
    if isinstance(value, str):
        return repr(value) if len(value) <= 20 else "a string"
    if isinstance(value, bool | np.bool_) or value is None:
        return json.dumps(None if value is None else bool(value))
    if isinstance(value, int | float):
        return repr(value)
    return {dict: "an object", list: "a list", tuple: "a list"}.get(type(value),
                                                                    type(value).__name__)
