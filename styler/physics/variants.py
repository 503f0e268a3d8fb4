"""MuJoCo model variants with some physics switched off, made once per model and shared (a model
is only read while the check uses it), and a reset scratch MjData per thread (a data is written).

The check and the simulation used to copy the model and allocate a data on every call: about
2 ms each, a fifth of a performer's cut-in check.
"""

from __future__ import annotations

import copy
import threading

import mujoco

KEEP = 16
"""Variants kept (a few arms, a few flag sets); the oldest is dropped past it."""

_variants: dict[tuple[int, int], tuple[mujoco.MjModel, mujoco.MjModel]] = {}
_lock = threading.Lock()
_local = threading.local()


def variant(model: mujoco.MjModel, disable: int) -> mujoco.MjModel:
    """`model` with the mjtDisableBit flags `disable` set as well (the same object if none)."""
    if not disable:
        return model
    key = (id(model), int(disable))
    with _lock:
        hit = _variants.get(key)
        if hit is None or hit[0] is not model:  # an id can be reused by a new model
            changed = copy.copy(model)
            changed.opt.disableflags |= int(disable)
            hit = _variants[key] = (model, changed)
            while len(_variants) > KEEP:
                _variants.pop(next(iter(_variants)))
    return hit[1]


def scratch(model: mujoco.MjModel) -> mujoco.MjData:
    """This thread's MjData for `model`, reset to the model's defaults."""
    cache: dict = _local.__dict__.setdefault("data", {})
    hit = cache.get(id(model))
    if hit is None or hit[0] is not model:
        hit = cache[id(model)] = (model, mujoco.MjData(model))
        while len(cache) > KEEP:
            cache.pop(next(iter(cache)))
    mujoco.mj_resetData(model, hit[1])
    return hit[1]
