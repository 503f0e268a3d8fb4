"""Keyframed gestures: the `styler.gesture` file format and its compiler to a smooth Trajectory.

Gestures are authored as one readable JSON file each and compiled on load::

    {"format": "styler.gesture", "version": 1,
     "name": "knock", "description": "three knocks on a door in front",
     "rate": 100, "interpolation": "minjerk",
     "keyframes": [{"t": 0.0, "pose": "rest"},
                   {"t": 1.6, "pose": {"shoulder_flex": 1.1, "elbow_flex": 1.6}, "hold": 0.2},
                   {"t": 2.3, "deg": {"elbow_flex": 80}},
                   {"t": 4.0, "pose": "rest"}],
     "boundaries": [1.6, 2.3]}

Fields (version 1):
  format, version   "styler.gesture" and 1; other versions are refused, not guessed at.
  name              non-empty string; description: one line saying what the gesture is.
  rate              sampling rate of the compiled trajectory in Hz, 0 < rate ≤ 1000 (default 100).
  interpolation     "minjerk" (default) or "spline", see below.
  keyframes         at least two, each {"t": seconds, "pose": ..., "hold": seconds (optional)}.
                    `t` starts at 0 and increases; a key held for `hold` seconds (≥ 0) stays put
                    until t + hold, and the next key must come after that. A key with a hold,
                    even "hold": 0, is a stop: the motion comes to rest there. The first and
                    last keys are the rest pose, so every gesture starts and ends at rest.
                    A pose is "rest" (the model's `rest` keyframe) or a mapping joint → radians;
                    "deg": {joint: degrees} is the same in degrees (give one of the two). Joints
                    a key does not name keep the previous key's value (the first key's: rest),
                    so a key lists only what it changes. Every key angle must lie inside the
                    joint's range in the arm model, the single source of truth for ranges.
                    "anchor": true marks a key where the hand meets the world (the cup on the
                    table, the door): styling passes through that key's pose exactly
                    (styler.style.anchors); the compiled trajectory lists the anchored spans
                    [t, t + hold] in `metadata["anchors"]`.
                    "marker": "contact" names the key's instant (a knock, the cup grasp), for
                    speech and sound to sync with: `metadata["markers"]` lists [name, t], and
                    styling and repair carry each marker to its styled time.
  boundaries        optional basic-period boundaries, interior times in seconds, increasing;
                    they become `Trajectory.boundaries`.

Interpolation:
  minjerk  every segment between keys is a minimum-jerk rest-to-rest move
           (q = q0 + (q1 − q0)(10u³ − 15u⁴ + 6u⁵)): zero velocity and acceleration at every key,
           so keys are natural basic-period boundaries.
  spline   a C² curve through the keys that stops only at the ends and at keys with a hold.
           Each segment is a quintic with zero acceleration at both keys; the velocity at a
           key it passes is the shape-preserving (Fritsch–Carlson) slope of its neighbours,
           zero where a joint turns back. So every joint moves monotonically between keys and
           never overshoots them, and between two stops the segment is a minimum-jerk move.

Bad files raise InputError naming the file, the field (e.g. `keyframes[3].pose.elbow_flx`) and
the problem.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from styler.errors import InputError
from styler.motion.numbers import finite_number, is_integer, kind
from styler.motion.trajectory import Trajectory, check_rate, frame_count
from styler.robot.arm import JOINTS, Arm, load_arm

FORMAT = "styler.gesture"
VERSION = 1
INTERPOLATIONS: tuple[str, ...] = ("minjerk", "spline")
DEFAULT_RATE = 100.0
REST_TOLERANCE = 1e-6
"""How close (rad) the first and last keys must be to the rest pose."""

_FIELDS = ("format", "version", "name", "description", "rate", "interpolation", "keyframes",
           "boundaries")
_REQUIRED = ("format", "version", "name", "description", "keyframes")
_KEY_FIELDS = ("t", "pose", "deg", "hold", "anchor", "marker")


@dataclass(frozen=True)
class Keyframe:
    """One key: the full pose (9 radians, JOINTS order) reached at `t` and held `hold` seconds.

    `hold` None means the key was given no hold: a spline passes through it without stopping.
    """

    t: float
    pose: tuple[float, ...]
    hold: float | None = None
    anchor: bool = False  # styling keeps this pose exactly (contact with the world)
    marker: str | None = None  # a name for this key's instant (speech sync)

    @property
    def until(self) -> float:
        """When the motion leaves this key: the end of its hold."""
        return self.t + (self.hold or 0.0)


@dataclass(frozen=True)
class GestureSpec:
    """A gesture as authored, with every key's pose resolved to all 9 joints in radians."""

    name: str
    description: str
    keyframes: tuple[Keyframe, ...]
    interpolation: str = "minjerk"
    rate: float = DEFAULT_RATE
    boundaries: tuple[float, ...] | None = None
    source: str | None = field(default=None, compare=False)

    @property
    def duration(self) -> float:
        """Seconds from the first key to the end of the last key's hold."""
        return self.keyframes[-1].until - self.keyframes[0].t


def load_gesture(path: str | Path, arm: Arm | None = None) -> Trajectory:
    """Read a gesture file and compile it (metadata: name, description, source, ...)."""
    return compile_keyframes(read_gesture_spec(path, arm), arm)


def read_gesture_spec(path: str | Path, arm: Arm | None = None) -> GestureSpec:
    """Read and validate a gesture file into a GestureSpec."""
    source = str(path)
    from styler.motion.files import read_text

    text = read_text(Path(path))
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})", source=source
        ) from None
    return parse_gesture_spec(data, source=source, arm=arm)


def parse_gesture_spec(
    data: Any, source: str | None = None, arm: Arm | None = None
) -> GestureSpec:
    """Validate a decoded gesture document (see the module docstring) into a GestureSpec."""
    arm = arm or load_arm()
    try:
        spec = _parse(data, arm, source)
        _check_spec(spec, arm)
    except InputError as exc:
        raise exc.at(source=source) from None
    return spec


def write_gesture_spec(spec: GestureSpec, path: str | Path, arm: Arm | None = None) -> None:
    """Write a spec as a gesture file that reads back to an equal spec."""
    text = json.dumps(gesture_spec_to_dict(spec, arm), indent=1, ensure_ascii=False)
    Path(path).write_text(text + "\n", encoding="utf-8")


def gesture_spec_to_dict(spec: GestureSpec, arm: Arm | None = None) -> dict[str, Any]:
    """The JSON document of a spec: rest keys as "rest", other keys listing only changed joints."""
    rest = (arm or load_arm()).rest_pose()
    keys: list[dict[str, Any]] = []
    previous = rest
    for key in spec.keyframes:
        pose = np.asarray(key.pose)
        entry: dict[str, Any] = {"t": key.t}
        if np.array_equal(pose, rest):
            entry["pose"] = "rest"
        else:
            entry["pose"] = {j: float(v) for j, v, p in zip(JOINTS, pose, previous, strict=True)
                             if v != p}
        if key.hold is not None:
            entry["hold"] = key.hold
        if key.anchor:
            entry["anchor"] = True
        if key.marker is not None:
            entry["marker"] = key.marker
        keys.append(entry)
        previous = pose
    doc: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "name": spec.name,
        "description": spec.description,
        "rate": spec.rate,
        "interpolation": spec.interpolation,
        "keyframes": keys,
    }
    if spec.boundaries is not None:
        doc["boundaries"] = list(spec.boundaries)
    return doc


def compile_keyframes(spec: GestureSpec, arm: Arm | None = None) -> Trajectory:
    """Sample the gesture at `spec.rate` into a Trajectory that starts and ends at rest."""
    arm = arm or load_arm()
    try:
        _check_spec(spec, arm)
        n = frame_count(spec.duration, spec.rate, "the gesture", field="keyframes")
    except InputError as exc:
        raise exc.at(source=spec.source) from None
    times = spec.keyframes[0].t + np.linspace(0.0, spec.duration, n)
    positions = evaluate_keyframes(spec, times)
    return Trajectory(
        times=times,
        positions=positions,
        boundaries=spec.boundaries,
        metadata={
            "name": spec.name,
            "description": spec.description,
            "source": spec.source,
            "format": FORMAT,
            "version": VERSION,
            "interpolation": spec.interpolation,
            "keyframe_times": [k.t for k in spec.keyframes],
            "anchors": [[k.t, k.until] for k in spec.keyframes if k.anchor],
            "markers": [[k.marker, k.t] for k in spec.keyframes if k.marker is not None],
        },
    )


def evaluate_keyframes(spec: GestureSpec, times: np.ndarray) -> np.ndarray:
    """Joint positions (len(times), 9) of the gesture's curve at any times (clamped to its span)."""
    keys = spec.keyframes
    t = np.clip(np.asarray(times, dtype=float), keys[0].t, keys[0].t + spec.duration)
    q = np.array([k.pose for k in keys])
    v = key_velocities(spec)
    start = np.array([k.until for k in keys[:-1]])  # a segment leaves key i at the end of its hold
    h = np.array([k.t for k in keys[1:]]) - start
    i = np.clip(np.searchsorted(start, t, side="right") - 1, 0, len(start) - 1)
    # Before a segment starts (a hold) u clips to 0, after it ends (the next key's hold) to 1.
    u = np.clip((t - start[i]) / h[i], 0.0, 1.0)[:, None]
    u3 = u**3
    reach = u3 * (10.0 - 15.0 * u + 6.0 * u**2)  # quintic Hermite basis, zero end accelerations
    leave = u - u3 * (6.0 - 8.0 * u + 3.0 * u**2)
    arrive = -u3 * (4.0 - 7.0 * u + 3.0 * u**2)
    return q[i] + (q[i + 1] - q[i]) * reach + h[i, None] * (v[i] * leave + v[i + 1] * arrive)


SLOPE_CAP = 2.0
"""Largest key velocity as a multiple of either neighbouring segment's mean slope: up to 15/7 a
quintic segment with zero end accelerations stays monotone, so a spline never overshoots a key."""


def key_velocities(spec: GestureSpec) -> np.ndarray:
    """Joint velocities (keys, 9) the curve passes each key with: zero at stops and for minjerk.

    For a spline, a key that is not a stop gets the Fritsch–Carlson (PCHIP) slope: the weighted
    harmonic mean of the mean slopes of the segments either side, zero where a joint changes
    direction, capped at SLOPE_CAP times the smaller one.
    """
    keys = spec.keyframes
    q = np.array([k.pose for k in keys])
    v = np.zeros_like(q)
    if spec.interpolation != "spline" or len(keys) < 3:
        return v
    h = np.array([b.t - a.until for a, b in pairwise(keys)])[:, None]
    slope = np.diff(q, axis=0) / h
    left, right = slope[:-1], slope[1:]
    w1 = 2.0 * h[1:] + h[:-1]
    w2 = h[1:] + 2.0 * h[:-1]
    same = left * right > 0
    # (w1 + w2) / (w1/left + w2/right), written without dividing by a small slope
    denominator = np.where(same, w1 * right + w2 * left, 1.0)
    mean = np.where(same, (w1 + w2) * left * right / denominator, 0.0)
    cap = SLOPE_CAP * np.minimum(np.abs(left), np.abs(right))
    inner = np.clip(mean, -cap, cap)
    moving = np.array([k.hold is None for k in keys[1:-1]])[:, None]
    v[1:-1] = np.where(moving, inner, 0.0)
    return v


# --- parsing -------------------------------------------------------------------------------


def _parse(data: Any, arm: Arm, source: str | None) -> GestureSpec:
    if not isinstance(data, Mapping):
        raise InputError(f"a gesture file holds one JSON object, not {kind(data)}")
    unknown = [k for k in data if k not in _FIELDS]
    if unknown:
        raise InputError(f"unknown field; valid fields: {', '.join(_FIELDS)}", field=unknown[0])
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise InputError("missing required field", field=missing[0])
    if data["format"] != FORMAT:
        raise InputError(f"not a gesture file: format must be {FORMAT!r}, got {data['format']!r}",
                         field="format")
    version = data["version"]
    if not is_integer(version) or version != VERSION:
        raise InputError(f"version {version!r} is not supported (this styler reads {VERSION})",
                         field="version")
    name = _text(data["name"], "name")
    description = _text(data["description"], "description")
    rate = _number(data.get("rate", DEFAULT_RATE), "rate")
    interpolation = data.get("interpolation", "minjerk")
    if interpolation not in INTERPOLATIONS:
        raise InputError(
            f"unknown interpolation {interpolation!r}; valid: {', '.join(INTERPOLATIONS)}",
            field="interpolation",
        )
    raw_keys = data["keyframes"]
    if not isinstance(raw_keys, list):
        raise InputError(f"must be a list of keyframes, not {kind(raw_keys)}", field="keyframes")
    keys: list[Keyframe] = []
    previous = arm.rest_pose()
    for i, raw in enumerate(raw_keys):
        key = _keyframe(raw, f"keyframes[{i}]", previous, arm)
        keys.append(key)
        previous = np.array(key.pose)
    boundaries = None
    if "boundaries" in data:
        raw_b = data["boundaries"]
        if not isinstance(raw_b, list):
            raise InputError(f"must be a list of times, not {kind(raw_b)}", field="boundaries")
        boundaries = tuple(_number(b, f"boundaries[{i}]") for i, b in enumerate(raw_b))
    return GestureSpec(
        name=name,
        description=description,
        keyframes=tuple(keys),
        interpolation=interpolation,
        rate=rate,
        boundaries=boundaries,
        source=source,
    )


def _keyframe(raw: Any, where: str, previous: np.ndarray, arm: Arm) -> Keyframe:
    if not isinstance(raw, Mapping):
        raise InputError(f"a keyframe is an object with t and pose, not {kind(raw)}", field=where)
    unknown = [k for k in raw if k not in _KEY_FIELDS]
    if unknown:
        raise InputError(f"unknown field; valid keyframe fields: {', '.join(_KEY_FIELDS)}",
                         field=f"{where}.{unknown[0]}")
    if "t" not in raw:
        raise InputError("missing required field (the key's time in seconds)", field=f"{where}.t")
    t = _number(raw["t"], f"{where}.t")
    hold = _number(raw["hold"], f"{where}.hold") if "hold" in raw else None
    anchor = raw.get("anchor", False)
    if not isinstance(anchor, bool):
        raise InputError(f"must be true or false, not {kind(anchor)}", field=f"{where}.anchor")
    marker = raw.get("marker")
    if marker is not None and not (isinstance(marker, str) and marker.strip()):
        raise InputError(f"must be a non-empty name, not {kind(marker)}",
                         field=f"{where}.marker")
    if "pose" in raw and "deg" in raw:
        raise InputError("give either 'pose' (radians) or 'deg' (degrees), not both", field=where)
    if "pose" in raw:
        pose = _pose(raw["pose"], f"{where}.pose", previous, arm, degrees=False)
    elif "deg" in raw:
        pose = _pose(raw["deg"], f"{where}.deg", previous, arm, degrees=True)
    else:
        raise InputError("missing required field: give 'pose' (radians or \"rest\") or 'deg'",
                         field=f"{where}.pose")
    return Keyframe(t=t, pose=tuple(float(v) for v in pose), hold=hold, anchor=anchor,
                    marker=marker)


def _pose(raw: Any, where: str, previous: np.ndarray, arm: Arm, degrees: bool) -> np.ndarray:
    if raw == "rest" and not degrees:
        return arm.rest_pose()
    if not isinstance(raw, Mapping):
        what = "a mapping joint → degrees" if degrees else '"rest" or a mapping joint → radians'
        raise InputError(f"a pose is {what}, not {kind(raw)}", field=where)
    pose = previous.copy()
    for joint, value in raw.items():
        item = f"{where}.{joint}"
        if joint not in JOINTS:
            raise InputError(f"unknown joint; valid joints: {', '.join(JOINTS)}", field=item)
        j = JOINTS.index(joint)
        angle = _number(value, item)
        pose[j] = math.radians(angle) if degrees else angle
        _check_range(pose[j], j, arm, item, degrees)
    return pose


def _check_range(angle: float, j: int, arm: Arm, where: str, degrees: bool = False) -> None:
    lo, hi = arm.lower[j], arm.upper[j]
    if lo <= angle <= hi:
        return
    model = arm.path.name
    if degrees:
        raise InputError(
            f"{math.degrees(angle):g}° is outside {JOINTS[j]}'s range "
            f"[{math.degrees(lo):.1f}°, {math.degrees(hi):.1f}°] in {model}",
            field=where,
        )
    raise InputError(f"{angle:g} rad is outside {JOINTS[j]}'s range [{lo:g}, {hi:g}] in {model}",
                     field=where)


def _check_spec(spec: GestureSpec, arm: Arm) -> None:
    """Checks that hold for a spec however it was made (file or code)."""
    if not spec.name:
        raise InputError("must be a non-empty string", field="name")
    if spec.interpolation not in INTERPOLATIONS:
        raise InputError(
            f"unknown interpolation {spec.interpolation!r}; valid: {', '.join(INTERPOLATIONS)}",
            field="interpolation",
        )
    check_rate(spec.rate)
    keys = spec.keyframes
    if len(keys) < 2:
        raise InputError(f"need at least 2 keyframes (rest … rest), got {len(keys)}",
                         field="keyframes")
    rest = arm.rest_pose()
    for i, key in enumerate(keys):
        where = f"keyframes[{i}]"
        if len(key.pose) != len(JOINTS):
            raise InputError(f"a pose has {len(JOINTS)} joints, got {len(key.pose)}",
                             field=f"{where}.pose")
        for j, angle in enumerate(key.pose):
            if not math.isfinite(angle):
                raise InputError("must be a finite number", field=f"{where}.pose.{JOINTS[j]}")
            _check_range(angle, j, arm, f"{where}.pose.{JOINTS[j]}")
        if key.hold is not None and not (math.isfinite(key.hold) and key.hold >= 0):
            raise InputError(f"must be ≥ 0 s, got {key.hold:g}", field=f"{where}.hold")
        if not math.isfinite(key.t):
            raise InputError("must be a finite number", field=f"{where}.t")
        if i == 0 and key.t != 0:
            raise InputError(f"the first keyframe must be at t = 0, got {key.t:g}",
                             field=f"{where}.t")
        if i > 0:
            before = keys[i - 1]
            free = before.until
            if key.t <= free:
                held = f", held until {free:g} s" if free > before.t else ""
                raise InputError(
                    f"times must increase: {key.t:g} s is not after keyframes[{i - 1}] "
                    f"at {before.t:g} s{held}",
                    field=f"{where}.t",
                )
    for i in (0, len(keys) - 1):
        off = np.abs(np.asarray(keys[i].pose) - rest)
        if off.max() > REST_TOLERANCE:
            j = int(np.argmax(off))
            end = "start" if i == 0 else "end"
            raise InputError(
                f'a gesture must {end} at the rest pose (write "rest"); {JOINTS[j]} is '
                f"{keys[i].pose[j]:g}, rest is {rest[j]:g}",
                field=f"keyframes[{i}].pose",
            )
    if spec.boundaries is not None:
        t0, t1 = keys[0].t, keys[0].t + spec.duration
        for i, b in enumerate(spec.boundaries):
            if not (math.isfinite(b) and t0 < b < t1):
                raise InputError(f"{b:g} s is not inside the gesture ({t0:g}, {t1:g}) s",
                                 field=f"boundaries[{i}]")
            if i > 0 and b <= spec.boundaries[i - 1]:
                raise InputError(f"boundaries must increase: {b:g} s after "
                                 f"{spec.boundaries[i - 1]:g} s", field=f"boundaries[{i}]")


def _number(value: Any, where: str) -> float:
    if not finite_number(value):
        raise InputError(f"must be a finite number, not {kind(value)}", field=where)
    return float(value)


def _text(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise InputError("must be a non-empty string", field=where)
    if "\n" in value:
        raise InputError("must be one line", field=where)
    return value




