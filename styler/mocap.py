"""BVH motion capture: reading, forward kinematics, and retargeting onto the arm (draft)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from styler.errors import InputError
from styler.trajectory import Trajectory

_AXES = {"X": 0, "Y": 1, "Z": 2}
END_SUFFIX = "/End"


@dataclass(frozen=True, eq=False)
class Bvh:
    """A parsed BVH file: the skeleton and its motion, channels as written in the file.

    Joints are listed depth first as in the file; an `End Site` is a joint with no channels named
    after its parent plus "/End". `parents[j]` is -1 for the root. `offsets` (J, 3) are in the file's
    units; `motion` is (frames, channels) with each joint's channels in `channels[j]` order.
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    frame_time: float
    motion: np.ndarray
    source: str = ""

    @property
    def frames(self) -> int:
        return len(self.motion)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def columns(self, joint: int) -> np.ndarray:
        """Columns of `motion` holding `joint`'s channels."""
        start = sum(len(c) for c in self.channels[:joint])
        return np.arange(start, start + len(self.channels[joint]))



_CHANNELS = {f"{a}{kind}" for a in "XYZ" for kind in ("position", "rotation")}


class _Tokens:
    """The words of a BVH hierarchy with their line numbers, for error messages."""

    def __init__(self, lines: list[str], source: str):
        self.source = source
        self.items = [(n + 1, w) for n, line in enumerate(lines) for w in line.split()]
        self.pos = 0

    def error(self, problem: str) -> InputError:
        line = self.items[min(self.pos, len(self.items) - 1)][0] if self.items else 1
        return InputError(f"line {line}: {problem}", source=self.source, field="HIERARCHY")

    def peek(self) -> str | None:
        return self.items[self.pos][1] if self.pos < len(self.items) else None

    def take(self, what: str) -> str:
        if self.pos >= len(self.items):
            raise self.error(f"unexpected end of the hierarchy, expected {what}")
        self.pos += 1
        return self.items[self.pos - 1][1]

    def expect(self, word: str) -> None:
        if self.peek() != word:
            raise self.error(f"expected {word!r}, found {self.peek()!r}")
        self.pos += 1

    def number(self, what: str) -> float:
        word = self.take(what)
        try:
            value = float(word)
        except ValueError:
            self.pos -= 1
            raise self.error(f"expected {what}, found {word!r}") from None
        if not np.isfinite(value):
            self.pos -= 1
            raise self.error(f"{what} is not finite")
        return value


def read_bvh(path: str | Path) -> Bvh:
    """Parse a BVH file (HIERARCHY and MOTION); malformed files raise InputError naming the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", source=str(path)) from None
    return parse_bvh(text, source=str(path))


def parse_bvh(text: str, source: str = "") -> Bvh:
    """Parse BVH text; `source` names it in errors."""
    lines = text.splitlines()
    split = next((k for k, line in enumerate(lines) if line.split()[:1] == ["MOTION"]), None)
    if split is None:
        raise InputError("no MOTION section", source=source)
    tokens = _Tokens(lines[:split], source)
    tokens.expect("HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    channels: list[tuple[str, ...]] = []

    def joint(name: str, parent: int) -> None:
        if name in names:
            raise tokens.error(f"joint {name!r} defined twice")
        me = len(names)
        names.append(name)
        parents.append(parent)
        tokens.expect("{")
        tokens.expect("OFFSET")
        offsets.append(tuple(tokens.number(f"OFFSET {a} of {name}") for a in "xyz"))
        if name.endswith(END_SUFFIX):
            channels.append(())
            tokens.expect("}")
            return
        tokens.expect("CHANNELS")
        count = tokens.number(f"channel count of {name}")
        if count != int(count) or not 0 <= count <= 6:
            raise tokens.error(f"{name}: channel count must be 0 to 6, got {count:g}")
        own = tuple(tokens.take(f"a channel of {name}") for _ in range(int(count)))
        unknown = [c for c in own if c not in _CHANNELS]
        if unknown or len(set(own)) != len(own):
            raise tokens.error(f"{name}: bad channels {' '.join(own)}")
        channels.append(own)
        while (word := tokens.peek()) != "}":
            if word == "JOINT":
                tokens.pos += 1
                joint(tokens.take("a joint name"), me)
            elif word == "End":
                tokens.pos += 1
                tokens.expect("Site")
                joint(name + END_SUFFIX, me)
            else:
                raise tokens.error(f"expected JOINT, End Site or '}}' in {name}, found {word!r}")
        tokens.pos += 1

    while tokens.peek() == "ROOT":
        tokens.pos += 1
        joint(tokens.take("the root's name"), -1)
    if not names:
        raise tokens.error("no ROOT joint")
    if tokens.peek() is not None:
        raise tokens.error(f"unexpected {tokens.peek()!r} after the hierarchy")
    frames, frame_time, motion = _motion(lines[split + 1 :], split + 2, sum(map(len, channels)),
                                         source)
    return Bvh(
        names=tuple(names),
        parents=tuple(parents),
        offsets=np.array(offsets, dtype=float).reshape(-1, 3),
        channels=tuple(channels),
        frame_time=frame_time,
        motion=motion,
        source=source,
    )


def _motion(lines: list[str], first_line: int, width: int,
            source: str) -> tuple[int, float, np.ndarray]:
    """The MOTION section: frame count, frame time and the (frames, width) channel values."""
    header = [line.split() for line in lines[:2]]
    if len(header) < 2 or header[0][:1] != ["Frames:"] or len(header[0]) != 2:
        raise InputError(f"line {first_line}: expected 'Frames: <count>'", source=source,
                         field="MOTION")
    if header[1][:2] != ["Frame", "Time:"] or len(header[1]) != 3:
        raise InputError(f"line {first_line + 1}: expected 'Frame Time: <seconds>'",
                         source=source, field="MOTION")
    try:
        frames = int(header[0][1])
        frame_time = float(header[1][2])
    except ValueError:
        raise InputError(f"lines {first_line}-{first_line + 1}: bad frame count or frame time",
                         source=source, field="MOTION") from None
    if frames < 1 or not (np.isfinite(frame_time) and frame_time > 0):
        raise InputError(f"need at least one frame and a positive frame time, got {frames} "
                         f"frames of {frame_time:g} s", source=source, field="MOTION")
    rows = [line for line in lines[2:] if line.strip()]
    if len(rows) != frames:
        raise InputError(f"'Frames: {frames}' but {len(rows)} lines of data", source=source,
                         field="MOTION")
    try:
        values = np.array(" ".join(rows).split(), dtype=float)
    except ValueError:
        bad = next(k for k, row in enumerate(rows) if not _numbers(row))
        raise InputError(f"frame {bad}: not a number", source=source, field="MOTION") from None
    if values.size != frames * width:
        lengths = [len(row.split()) for row in rows]
        bad = next(k for k, n in enumerate(lengths) if n != width)
        raise InputError(f"frame {bad} has {lengths[bad]} values, the hierarchy has {width} "
                         "channels", source=source, field="MOTION")
    if not np.all(np.isfinite(values)):
        bad = int(np.argmax(~np.isfinite(values))) // max(width, 1)
        raise InputError(f"frame {bad}: non-finite value", source=source, field="MOTION")
    return frames, frame_time, values.reshape(frames, width)


def _numbers(row: str) -> bool:
    try:
        [float(w) for w in row.split()]
    except ValueError:
        return False
    return True


def local_transforms(bvh: Bvh) -> tuple[np.ndarray, np.ndarray]:
    """Each joint's rotation (n, J, 3, 3) and translation (n, J, 3) relative to its parent.

    Rotation channels compose in the order listed (intrinsic: "Zrotation Xrotation Yrotation" is
    Rz·Rx·Ry), in degrees; a position channel replaces that component of the joint's OFFSET.
    """
    n, count = bvh.frames, len(bvh.names)
    rotations = np.broadcast_to(np.eye(3), (n, count, 3, 3)).copy()
    translations = np.broadcast_to(bvh.offsets, (n, count, 3)).copy()
    for j, own in enumerate(bvh.channels):
        if not own:
            continue
        values = bvh.motion[:, bvh.columns(j)]
        order = "".join(c[0] for c in own if c.endswith("rotation"))
        if order:
            angles = values[:, [k for k, c in enumerate(own) if c.endswith("rotation")]]
            rotations[:, j] = Rotation.from_euler(order, angles, degrees=True).as_matrix()
        for k, c in enumerate(own):
            if c.endswith("position"):
                translations[:, j, _AXES[c[0]]] = values[:, k]
    return rotations, translations


def global_transforms(bvh: Bvh) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics: world rotations (n, J, 3, 3) and positions (n, J, 3) of every joint."""
    local_r, local_t = local_transforms(bvh)
    rotations = np.empty_like(local_r)
    positions = np.empty_like(local_t)
    for j, p in enumerate(bvh.parents):
        if p < 0:
            rotations[:, j] = local_r[:, j]
            positions[:, j] = local_t[:, j]
        else:
            rotations[:, j] = rotations[:, p] @ local_r[:, j]
            positions[:, j] = positions[:, p] + np.einsum("nab,nb->na", rotations[:, p],
                                                          local_t[:, j])
    return rotations, positions


# ---------------------------------------------------------------------------------------------
# Retargeting

Side = Literal["right", "left"]

ROLE_NAMES: dict[str, tuple[str, ...]] = {
    "neck": ("Neck", "Neck1", "Neck_01"),
    "upper_leg": ("UpperLeg_{S}", "{Side}UpLeg", "{Side}UpperLeg", "{Side}Thigh", "{Side}Hip",
                  "Thigh_{S}"),
    "upper_arm": ("UpperArm_{S}", "{Side}Arm", "{Side}UpperArm", "UpArm_{S}"),
    "forearm": ("LowerArm_{S}", "{Side}ForeArm", "{Side}LowerArm", "{Side}Elbow", "ForeArm_{S}"),
    "hand": ("Hand_{S}", "{Side}Hand", "{Side}Wrist"),
}
"""BVH joint names tried for each role ({S} = R/L, {Side} = Right/Left), case-insensitively and
ignoring a namespace prefix such as "mixamorig:". The pelvis and the chest are not named but found
in the tree: the chest is the joint where the neck and both upper arms branch (Chest here, Spine2
or Spine3 elsewhere), the pelvis the joint where the spine and both upper legs branch (Hips)."""

_SIDES = {"right": ("R", "Right"), "left": ("L", "Left")}
_MIRROR = np.array([1.0, -1.0, 1.0])
_BEND_BLEND = np.sin(np.radians([5.0, 15.0]))  # elbow bend over which the hinge turns geometric
_SINGULAR = np.sin(np.radians(25.0))  # arm this close to the shoulder axis: flex interpolated


@dataclass(frozen=True)
class _Rig:
    """Joint indices the retargeting reads, found once per skeleton."""

    pelvis: int
    spine: int  # the pelvis' child toward the chest
    hips: tuple[int, int]  # the pelvis' children toward the left and the right upper leg
    chest: int
    neck: int  # the chest's child toward the neck
    clavicles: tuple[int, int]  # the chest's children toward the left and the right upper arm
    upper_arm: int
    forearm: int
    hand: int
    names: dict[str, str]


def _find(bvh: Bvh, role: str, side: Side | None) -> int | None:
    keys = {name.rsplit(":", 1)[-1].lower(): j for j, name in enumerate(bvh.names)}
    letter, word = _SIDES[side] if side else ("", "")
    for pattern in ROLE_NAMES[role]:
        j = keys.get(pattern.format(S=letter, Side=word).lower())
        if j is not None:
            return j
    return None


def _chain(bvh: Bvh, j: int) -> list[int]:
    """Joints from the root down to j."""
    out = [j]
    while bvh.parents[out[-1]] >= 0:
        out.append(bvh.parents[out[-1]])
    return out[::-1]


def _branch(bvh: Bvh, joints: list[int]) -> int:
    """The deepest joint that is an ancestor of (or equal to) all `joints`."""
    chains = [_chain(bvh, j) for j in joints]
    common = [a for a, *rest in zip(*chains, strict=False) if all(a == r for r in rest)]
    return common[-1] if common else -1


def _child_toward(bvh: Bvh, ancestor: int, j: int) -> int:
    chain = _chain(bvh, j)
    return chain[chain.index(ancestor) + 1]


def _rig(bvh: Bvh, side: Side) -> _Rig:
    """Find the roles in the skeleton, or say which joints are missing."""
    wanted = {
        "neck": ("neck", None),
        "left upper leg": ("upper_leg", "left"),
        "right upper leg": ("upper_leg", "right"),
        "left upper arm": ("upper_arm", "left"),
        "right upper arm": ("upper_arm", "right"),
        f"{side} forearm": ("forearm", side),
        f"{side} hand": ("hand", side),
    }
    found = {label: _find(bvh, role, s) for label, (role, s) in wanted.items()}
    missing = [label for label, j in found.items() if j is None]
    if missing:
        tried = "; ".join(
            f"{label} ({'/'.join(p.format(S=_SIDES[s][0] if s else '', Side=_SIDES[s][1] if s else '') for p in ROLE_NAMES[wanted[label][0]])})"
            for label in missing
            for s in [wanted[label][1]]
        )
        raise InputError(f"skeleton lacks joints for: {tried}", source=bvh.source,
                         field="HIERARCHY")
    j = {label: int(v) for label, v in found.items()}
    upper, fore, hand = j[f"{side} upper arm"], j[f"{side} forearm"], j[f"{side} hand"]

    def problem(text: str) -> InputError:
        return InputError(text, source=bvh.source, field="HIERARCHY")

    if upper not in _chain(bvh, fore)[:-1] or fore not in _chain(bvh, hand)[:-1]:
        raise problem(f"{side} arm joints are not a chain upper arm → forearm → hand")
    arms = (j["left upper arm"], j["right upper arm"])
    legs = (j["left upper leg"], j["right upper leg"])
    chest = _branch(bvh, [j["neck"], *arms])
    pelvis = _branch(bvh, [chest, *legs])
    if chest < 0 or pelvis < 0 or pelvis == chest or chest in (j["neck"], *arms):
        raise problem("cannot find the chest (where neck and arms branch) below the pelvis "
                      "(where spine and legs branch)")
    clavicles = tuple(_child_toward(bvh, chest, a) for a in arms)
    hips = tuple(_child_toward(bvh, pelvis, leg) for leg in legs)
    neck = _child_toward(bvh, chest, j["neck"])
    spine = _child_toward(bvh, pelvis, chest)
    if len({neck, *clavicles}) < 3 or len({spine, *hips}) < 3:
        raise problem("neck, arms and legs must branch off the chest and pelvis separately")
    names = {"pelvis": bvh.names[pelvis], "chest": bvh.names[chest],
             **{label: bvh.names[v] for label, v in j.items()}}
    return _Rig(pelvis, spine, hips, chest, neck, clavicles, upper, fore, hand, names)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _in(frame: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World vectors (n, 3) in the coordinates of frames (n, 3, 3) (columns = axes)."""
    return np.einsum("nba,nb->na", frame, v)


def _apply(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ab,...b->...a", rot, v)


def _body_frame(up: np.ndarray, left: np.ndarray) -> np.ndarray:
    """Frames (n, 3, 3), columns forward, left, up: up kept, left made orthogonal to it."""
    z = _unit(up)
    y = _unit(left - np.sum(left * z, axis=-1, keepdims=True) * z)
    return np.stack([np.cross(y, z), y, z], axis=-1)


def _rot(axis: int, angle: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(np.multiply.outer(angle, np.eye(3)[axis])).as_matrix()


def _sternum(relative: np.ndarray) -> np.ndarray:
    """sternum_flex, sternum_twist (n, 2) from the chest frame in the pelvis frame.

    The robot's chest is Ry(flex)·Rz(twist): flex is the lean of the chest's up axis in the
    sagittal plane (its closest reachable direction), twist then turns the forward axis as close
    as it gets to the chest's. Lateral bend is dropped.
    """
    up, forward = relative[..., 2], relative[..., 0]
    flex = np.arctan2(up[:, 0], up[:, 2])
    g = _apply(np.swapaxes(_rot(1, flex), -1, -2), forward)
    return np.column_stack([flex, np.arctan2(g[:, 1], g[:, 0])])


def _flex_plane(upper: np.ndarray) -> np.ndarray:
    """shoulder_flex (n,) for upper-arm directions (n, 3) in the chest frame, continuous in time.

    Flex picks the plane through the shoulder axis (chest y) that holds the arm: atan2(x, -z) of
    the arm's direction, defined up to π (the same plane, abduction then runs past π/2), and
    singular on the axis (arm straight out to the side), where flex and rot turn about the same
    line. Close to the axis the exact plane swings wildly with tiny offsets (passing 5° behind it
    turns the plane by ~π), so frames nearer than `_SINGULAR` take the plane interpolated between
    the last and next frame outside, by the smaller turn: the arm then passes the side with
    abduction through π/2, and the direction error there is below the distance from the axis.
    """
    x, z = upper[:, 0], -upper[:, 2]
    r = np.hypot(x, z)
    n = len(r)
    outside = np.flatnonzero(r >= _SINGULAR)
    if len(outside) == 0:
        k = int(np.argmax(r))
        return np.full(n, np.arctan2(x[k], z[k]) if r[k] > 1e-9 else 0.0)
    turns = np.unwrap(2 * np.arctan2(x[outside], z[outside])) / 2
    return np.interp(np.arange(n), outside, turns)


def _shoulder(upper: np.ndarray, medial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """shoulder_flex, shoulder_abd, shoulder_rot (n, 3) and the robot upper-arm frame they give.

    `upper` is the arm's direction and `medial` the elbow's hinge direction (robot upper-arm +y),
    both unit, orthogonal, in the chest frame of a right arm; the chain is Ry(-flex)·Rx(-abd)·Rz(rot).
    """
    z = -upper
    target = np.stack([np.cross(medial, z), medial, z], axis=-1)
    plane = _flex_plane(upper)
    best = None
    for flex in (plane, plane + np.pi):
        across = np.column_stack([np.sin(flex), np.zeros_like(flex), -np.cos(flex)])
        abd = np.unwrap(np.arctan2(-upper[:, 1], np.sum(upper * across, axis=1)))
        cost = np.mean(np.abs(_wrap(flex)) + np.abs(_wrap(abd)))
        if best is None or cost < best[0]:
            best = (cost, flex, abd)
    _, flex, abd = best
    base = _rot(1, -flex) @ _rot(0, -abd)
    q = np.swapaxes(base, -1, -2) @ target
    rot = np.unwrap(np.arctan2(q[:, 1, 0] - q[:, 0, 1], q[:, 0, 0] + q[:, 1, 1]))
    return np.column_stack([flex, abd, rot]), base @ _rot(2, rot)


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles in (-π, π]."""
    return np.pi - np.mod(np.pi - angle, 2 * np.pi)


def _elbow_hinge_local(bvh: Bvh, rig: _Rig, rot: np.ndarray, pos: np.ndarray,
                       chest: np.ndarray, sign: float) -> np.ndarray:
    """The elbow's medial hinge direction in the upper arm's local axes, from the capture.

    Skeletons bend the elbow about a fixed local axis of the upper arm (this dataset: local Y,
    to within 0.7°); averaging forearm × upper arm over the file finds it. An arm that never
    bends falls back to the chest's medial direction on average.
    """
    upper = pos[:, rig.forearm] - pos[:, rig.upper_arm]
    fore = pos[:, rig.hand] - pos[:, rig.forearm]
    local = rot[:, rig.upper_arm]
    hinge = np.cross(_unit(fore), _unit(upper))
    total = _in(local, hinge).sum(axis=0) * sign
    if np.linalg.norm(total) < 0.02 * len(hinge):
        total = _in(local, chest[..., 1] * sign).sum(axis=0)
    bone = _unit(_in(local, upper).sum(axis=0))
    return _unit(total - (total @ bone) * bone)


def _finger_axis(bvh: Bvh, hand: int) -> np.ndarray:
    """The hand's bone direction in its local axes: toward its children (End Site, fingers), or,
    when those sit at the wrist (this dataset), along the axis its own bone has in the forearm."""
    children = [j for j, p in enumerate(bvh.parents) if p == hand]
    ahead = bvh.offsets[children].sum(axis=0) if children else np.zeros(3)
    own = bvh.offsets[hand]
    if np.linalg.norm(ahead) > 1e-6 * np.linalg.norm(own):
        return _unit(ahead)
    if not np.linalg.norm(own) > 0:
        raise InputError(f"{bvh.names[hand]}: zero-length hand, no direction", source=bvh.source,
                         field="HIERARCHY")
    return _unit(own)


def retarget(bvh: Bvh, side: Side = "right") -> np.ndarray:
    """Joint angles (frames, 9) in JOINTS order reproducing the capture's `side` arm and chest.

    See the module docstring for the mapping; the left arm is mirrored onto the right-arm model.
    """
    if side not in _SIDES:
        raise InputError(f"side must be right or left, got {side!r}", field="side")
    rig = _rig(bvh, side)
    rot, pos = global_transforms(bvh)
    pelvis = _body_frame(pos[:, rig.spine] - pos[:, rig.pelvis],
                         pos[:, rig.hips[0]] - pos[:, rig.hips[1]])
    chest = _body_frame(pos[:, rig.neck] - pos[:, rig.chest],
                        pos[:, rig.clavicles[0]] - pos[:, rig.clavicles[1]])
    sternum = _sternum(np.swapaxes(pelvis, -1, -2) @ chest)

    sign = 1.0 if side == "right" else -1.0
    mirror = np.ones(3) if side == "right" else _MIRROR
    medial_local = _elbow_hinge_local(bvh, rig, rot, pos, chest, sign)

    def in_chest(v: np.ndarray) -> np.ndarray:
        return _in(chest, v) * mirror

    upper = _unit(in_chest(pos[:, rig.forearm] - pos[:, rig.upper_arm]))
    fore = _unit(in_chest(pos[:, rig.hand] - pos[:, rig.forearm]))
    skeleton = in_chest(_apply(rot[:, rig.upper_arm], medial_local))
    fingers = in_chest(_apply(rot[:, rig.hand], _finger_axis(bvh, rig.hand)))
    palm = in_chest(_apply(rot[:, rig.hand], medial_local))

    hinge = np.cross(fore, upper)
    bend = np.linalg.norm(hinge, axis=1)
    elbow = np.arctan2(bend, np.sum(upper * fore, axis=1))
    geometric = hinge / np.maximum(bend, 1e-12)[:, None]
    geometric *= np.where(np.sum(geometric * skeleton, axis=1) < 0, -1.0, 1.0)[:, None]
    w = np.clip((bend - _BEND_BLEND[0]) / (_BEND_BLEND[1] - _BEND_BLEND[0]), 0.0, 1.0)
    w = (w * w * (3 - 2 * w))[:, None]
    medial = w * geometric + (1 - w) * skeleton
    medial = _unit(medial - np.sum(medial * upper, axis=1, keepdims=True) * upper)

    shoulder, upper_frame = _shoulder(upper, medial)
    forearm_frame = upper_frame @ _rot(1, -elbow)
    hand_frame = _body_frame(-fingers, palm)
    wrist = Rotation.from_matrix(np.swapaxes(forearm_frame, -1, -2) @ hand_frame).as_euler("ZXY")
    wrist[:, 2] *= -1
    return _continuous(np.column_stack([sternum, shoulder, elbow, wrist]))


def _continuous(q: np.ndarray) -> np.ndarray:
    """Unwrapped over time, each joint shifted by whole turns so its median lies in (-π, π]."""
    q = np.unwrap(q, axis=0)
    return q - 2 * np.pi * np.round(np.median(q, axis=0) / (2 * np.pi))


def import_bvh(path: str | Path, side: Side = "right") -> Trajectory:
    """A BVH capture's `side` arm as a Trajectory of the arm (times from 0 at the file's rate)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", source=str(path)) from None
    bvh = parse_bvh(data.decode("utf-8", errors="replace"), source=str(path))
    positions = retarget(bvh, side)
    metadata = {
        "source": path.name,
        "format": "bvh",
        "side": side,
        "frame_rate": 1.0 / bvh.frame_time,
        "sha256": hashlib.sha256(data).hexdigest(),
        "skeleton": _rig(bvh, side).names,
    }
    try:
        return Trajectory(np.arange(bvh.frames) * bvh.frame_time, positions, metadata=metadata)
    except InputError as e:
        raise e.at(str(path)) from None
