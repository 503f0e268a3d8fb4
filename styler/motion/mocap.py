"""Motion capture: read BVH files and retarget a captured arm onto the robot arm.

`read_bvh` parses a file, `global_transforms` is the skeleton's forward kinematics, `retarget`
turns the motion into the arm's 9 joint angles and `import_bvh` wraps them as a Trajectory.

Retargeting is geometric (directions and frames; the BVH's Euler angles are never copied across,
since its rest pose, bones along local X with joint orientations baked into the rotations, has
nothing to do with the robot's zero pose: arm hanging, palm facing the thigh, thumb forward).
BVH joints → robot angles, in robot axes (x forward, y left, z up):

- pelvis frame: up from the pelvis (Hips) to its child toward the chest (Spine), left from the
  right to the left upper leg (UpperLeg_R → UpperLeg_L); chest frame: up from the chest (Chest)
  to the neck (Neck), left from the right to the left clavicle (Shoulder_R → Shoulder_L). Those
  children are rigid in their parent, so clavicle or leg motion does not move the frames.
- sternum_flex, sternum_twist: the chest frame in the pelvis frame as Ry(flex)·Rz(twist); flex
  leans the chest's up axis to its sagittal projection, twist brings the forward axis closest.
- shoulder_flex, shoulder_abd, shoulder_rot: the upper arm (UpperArm → LowerArm) and the elbow's
  hinge (forearm × upper arm, LowerArm → Hand) in the chest frame, as Ry(−flex)·Rx(−abd)·Rz(rot)
  with the arm along −z and the hinge along +y (arm9.xml). With the elbow nearly straight the
  hinge comes from the skeleton's own elbow axis (fixed in the upper arm's local axes, found from
  the file) so rot stays defined. Where the arm comes within `_SINGULAR` (20°) of the shoulder
  axis (straight out sideways) the chain is singular; see `_shoulder`.
- elbow_flex: the angle between the upper-arm and forearm bones, exactly.
- wrist_pron, wrist_flex, wrist_dev: the hand frame in the robot's forearm frame (the one the
  shoulder and elbow angles give) as Rz(pron)·Rx(flex)·Ry(−dev), so the hand's orientation is
  reproduced exactly. Hand frame: fingers along the hand's bone (toward its End Site, or along its
  own bone's axis when the End Site sits at the wrist, as in this dataset), palm normal along the
  elbow's hinge axis in the hand's local axes (skeleton arms share local axes: with the local
  rotations at zero the palm faces the body and the thumb points forward; checked on the data).
- side="left": every direction is mirrored across the chest's sagittal plane (y → −y), so a left
  arm drives the right-arm model with the same anatomical meaning.
- Angles are continuous over time, shifted by whole turns (and, for the shoulder, chosen among
  equivalent poses) to lie in the model's ranges where possible; never clamped: limits are the
  physics check's business.

Lost: lateral bend of the trunk (up to 31° in the Bandai Namco captures: kicks, punches, vigorous
raises); clavicle motion (the robot's shoulder is fixed in the chest); bone lengths, the hand's
position and the fingers (only orientations are kept); the arm's exact direction while it is
within 20° of the shoulder axis (4 % of the dataset's frames; error at most that distance).
BVH conventions: rotation channels compose in the listed order (intrinsic: "Zrotation Xrotation
Yrotation" is Rz·Rx·Ry), in degrees; a position channel replaces that component of the OFFSET
(the Bandai Namco files give every joint position channels: the Hips' carry the translation,
the others repeat their OFFSET).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from styler.errors import InputError
from styler.motion.trajectory import Trajectory
from styler.robot.arm import Arm, load_arm

Side = Literal["right", "left"]
END_SUFFIX = "/End"

MAX_ROTATION = 1e5
"""Degrees: a rotation channel beyond this (almost 280 turns, even unwrapped) is a broken
file."""


@dataclass(frozen=True, eq=False)
class Bvh:
    """A parsed BVH file: skeleton and motion, with the channels as written in the file.

    Joints are listed depth first as in the file; an End Site is a joint without channels named
    after its parent plus "/End". `parents[j]` is -1 for a root. `offsets` (J, 3) are in the
    file's units; `motion` (frames, channels) holds each joint's channels in `channels[j]` order.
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

    def columns(self, joint: int) -> np.ndarray:
        """Columns of `motion` holding `joint`'s channels."""
        start = sum(len(c) for c in self.channels[:joint])
        return np.arange(start, start + len(self.channels[joint]))


_AXES = {"X": 0, "Y": 1, "Z": 2}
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
    return parse_bvh(_read(path).decode("utf-8", errors="replace"), source=str(path))


def _read(path: str | Path) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", source=str(path)) from None


def parse_bvh(text: str, source: str = "") -> Bvh:
    """Parse BVH text; `source` names it in errors."""
    lines = text.splitlines()
    first = next((line.split()[0] for line in lines if line.split()), "")
    if first.lstrip("\ufeff") != "HIERARCHY":
        raise InputError(f"not a BVH file: it begins {first[:20]!r}, not HIERARCHY" if first
                         else "empty: not a BVH file", source=source)
    split = next((k for k, line in enumerate(lines) if line.split()[:1] == ["MOTION"]), None)
    if split is None:
        raise InputError("no MOTION section", source=source)
    tokens = _Tokens(lines[:split], source)
    tokens.expect("HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    channels: list[tuple[str, ...]] = []

    def joint(name: str, parent: int, end: bool = False) -> None:
        if name in names:
            raise tokens.error(f"joint {name!r} defined twice")
        me = len(names)
        names.append(name)
        parents.append(parent)
        tokens.expect("{")
        tokens.expect("OFFSET")
        offsets.append(tuple(tokens.number(f"OFFSET {a} of {name}") for a in "xyz"))
        if end:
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
                joint(name + END_SUFFIX, me, end=True)
            elif word is None:
                raise tokens.error(f"unexpected end of the hierarchy, '}}' missing for {name}")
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
    width = sum(map(len, channels))
    frame_time, motion = _motion(lines[split + 1 :], split + 2, width, source)
    _check_rotations(motion, names, channels, source)
    offset_array = np.array(offsets, dtype=float).reshape(-1, 3)
    for a in (offset_array, motion):
        a.setflags(write=False)
    return Bvh(
        names=tuple(names),
        parents=tuple(parents),
        offsets=offset_array,
        channels=tuple(channels),
        frame_time=frame_time,
        motion=motion,
        source=source,
    )


def _motion(lines: list[str], first_line: int, width: int,
            source: str) -> tuple[float, np.ndarray]:
    """The MOTION section: the frame time and the (frames, width) channel values."""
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
    return frame_time, values.reshape(frames, width)


def _check_rotations(motion: np.ndarray, names: list[str], channels: list[tuple[str, ...]],
                     source: str) -> None:
    """InputError naming the first rotation beyond ±MAX_ROTATION degrees (its sine and cosine
    would be noise: a one-frame spike)."""
    rotation = np.array([c.endswith("rotation") for cs in channels for c in cs], dtype=bool)
    wild = np.abs(motion[:, rotation]) > MAX_ROTATION
    if wild.any():
        k, col = np.argwhere(wild)[0]
        column = np.flatnonzero(rotation)[col]
        owner = np.repeat(np.arange(len(names)), [len(cs) for cs in channels])[column]
        channel = [c for cs in channels for c in cs][column]
        raise InputError(f"frame {k}, {names[owner]} {channel}: {motion[k, column]:g}° is not a "
                         f"plausible rotation (beyond ±{MAX_ROTATION:g}°)", source=source,
                         field="MOTION")


def _numbers(row: str) -> bool:
    try:
        [float(w) for w in row.split()]
    except ValueError:
        return False
    return True


def _local_transforms(bvh: Bvh) -> tuple[np.ndarray, np.ndarray]:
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
    local_r, local_t = _local_transforms(bvh)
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


# --- retargeting ------------------------------------------------------------------------------

ROLE_NAMES: dict[str, tuple[str, ...]] = {
    "neck": ("Neck", "Neck1", "Neck_01"),
    "upper_leg": ("UpperLeg_{S}", "{Side}UpLeg", "{Side}UpperLeg", "{Side}Thigh", "{Side}Hip",
                  "Thigh_{S}"),
    "upper_arm": ("UpperArm_{S}", "{Side}Arm", "{Side}UpperArm", "UpArm_{S}"),
    "forearm": ("LowerArm_{S}", "{Side}ForeArm", "{Side}LowerArm", "{Side}Elbow", "ForeArm_{S}"),
    "hand": ("Hand_{S}", "{Side}Hand", "{Side}Wrist"),
}
"""BVH joint names tried for each role ({S} = R/L, {Side} = Right/Left), case-insensitively and
ignoring a namespace prefix such as "mixamorig:". The hand's child is its End Site (or fingers).
The pelvis and the chest are found in the tree rather than by name: the chest is the joint where
the neck and both upper arms branch (Chest here; Spine2 or Spine3 in other rigs, so spine
numbering does not matter), the pelvis the joint where the spine and both upper legs branch
(Hips); their children toward the neck, the arms (clavicles: Shoulder_L/R, LeftShoulder, ...),
the spine and the legs give the body frames."""

_SIDES = {"right": ("R", "Right"), "left": ("L", "Left")}
_MIRROR = np.array([1.0, -1.0, 1.0])
_BEND_BLEND = np.sin(np.radians([5.0, 15.0]))  # elbow bend over which the hinge turns geometric
_SINGULAR = np.sin(np.radians(20.0))  # arm this close to the shoulder axis: flex interpolated


@dataclass(frozen=True)
class _Rig:
    """The joints retargeting reads, found once per skeleton."""

    pelvis: int
    spine: int  # the pelvis' child toward the chest
    hips: tuple[int, int]  # the pelvis' children toward the left and the right upper leg
    chest: int
    neck: int  # the chest's child toward the neck
    clavicles: tuple[int, int]  # the chest's children toward the left and the right upper arm
    upper_arm: int
    forearm: int
    hand: int
    names: dict[str, str]  # role → BVH joint name, for provenance


def _candidates(role: str, side: Side | None) -> list[str]:
    letter, word = _SIDES[side] if side else ("", "")
    return [p.format(S=letter, Side=word) for p in ROLE_NAMES[role]]


def _chain(bvh: Bvh, j: int) -> list[int]:
    """Joints from the root down to j."""
    out = [j]
    while bvh.parents[out[-1]] >= 0:
        out.append(bvh.parents[out[-1]])
    return out[::-1]


def _branch(bvh: Bvh, joints: list[int]) -> int:
    """The deepest joint that is an ancestor of (or is) every one of `joints`, -1 if none."""
    common = [a for a, *rest in zip(*(_chain(bvh, j) for j in joints), strict=False)
              if all(a == b for b in rest)]
    return common[-1] if common else -1


def _child_toward(bvh: Bvh, ancestor: int, j: int) -> int:
    chain = _chain(bvh, j)
    return chain[chain.index(ancestor) + 1]


def _rig(bvh: Bvh, side: Side) -> _Rig:
    """Find the roles in the skeleton, or raise InputError saying which joints are missing."""
    wanted: dict[str, tuple[str, Side | None]] = {
        "neck": ("neck", None),
        "left upper leg": ("upper_leg", "left"),
        "right upper leg": ("upper_leg", "right"),
        "left upper arm": ("upper_arm", "left"),
        "right upper arm": ("upper_arm", "right"),
        f"{side} forearm": ("forearm", side),
        f"{side} hand": ("hand", side),
    }
    keys = {name.rsplit(":", 1)[-1].lower(): j for j, name in enumerate(bvh.names)}
    found: dict[str, int] = {}
    missing = []
    for label, (role, s) in wanted.items():
        names = _candidates(role, s)
        hits = [keys[n.lower()] for n in names if n.lower() in keys]
        if hits:
            found[label] = hits[0]
        else:
            missing.append(f"{label} ({', '.join(names)})")
    if missing:
        raise InputError(f"the skeleton has no joint for: {'; '.join(missing)}",
                         source=bvh.source, field="HIERARCHY")

    def problem(text: str) -> InputError:
        return InputError(text, source=bvh.source, field="HIERARCHY")

    upper, fore, hand = (found[f"{side} {part}"] for part in ("upper arm", "forearm", "hand"))
    if upper not in _chain(bvh, fore)[:-1] or fore not in _chain(bvh, hand)[:-1]:
        raise problem(f"the {side} arm is not a chain upper arm → forearm → hand")
    arms = (found["left upper arm"], found["right upper arm"])
    legs = (found["left upper leg"], found["right upper leg"])
    chest = _branch(bvh, [found["neck"], *arms])
    pelvis = _branch(bvh, [chest, *legs]) if chest >= 0 else -1
    if chest < 0 or pelvis < 0 or pelvis == chest or chest in (found["neck"], *arms):
        raise problem("no chest (where neck and arms branch) below a pelvis (where the spine "
                      "and the legs branch)")
    clavicles = tuple(_child_toward(bvh, chest, a) for a in arms)
    hips = tuple(_child_toward(bvh, pelvis, leg) for leg in legs)
    neck = _child_toward(bvh, chest, found["neck"])
    spine = _child_toward(bvh, pelvis, chest)
    if len({neck, *clavicles}) < 3 or len({spine, *hips}) < 3:
        raise problem("the neck and the arms must branch off the chest separately, and the "
                      "spine and the legs off the pelvis")
    names = {"pelvis": bvh.names[pelvis], "chest": bvh.names[chest],
             **{label: bvh.names[j] for label, j in found.items()}}
    return _Rig(pelvis, spine, hips, chest, neck, clavicles, upper, fore, hand, names)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _in(frame: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World vectors (n, 3) in the coordinates of frames (n, 3, 3) whose columns are the axes."""
    return np.einsum("nba,nb->na", frame, v)


def _apply(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ab,...b->...a", rot, v)


def _transpose(rot: np.ndarray) -> np.ndarray:
    return np.swapaxes(rot, -1, -2)


def _body_frame(up: np.ndarray, left: np.ndarray) -> np.ndarray:
    """Frames (n, 3, 3) with columns forward, left, up: up kept, left made orthogonal to it."""
    z = _unit(up)
    y = _unit(left - np.sum(left * z, axis=-1, keepdims=True) * z)
    return np.stack([np.cross(y, z), y, z], axis=-1)


def _rot(axis: int, angle: np.ndarray) -> np.ndarray:
    """Rotations (n, 3, 3) by `angle` about coordinate axis 0, 1 or 2."""
    return Rotation.from_rotvec(np.multiply.outer(angle, np.eye(3)[axis])).as_matrix()


def _sternum(relative: np.ndarray) -> np.ndarray:
    """sternum_flex, sternum_twist (n, 2) from the chest frame in the pelvis frame.

    The robot's chest is Ry(flex)·Rz(twist), which cannot bend sideways: flex tilts its up axis
    to the captured one's sagittal projection (the closest it can reach), then twist turns its
    forward axis closest to the captured one.
    """
    up, forward = relative[..., 2], relative[..., 0]
    flex = np.arctan2(up[:, 0], up[:, 2])
    g = _apply(_transpose(_rot(1, flex)), forward)
    return np.column_stack([flex, np.arctan2(g[:, 1], g[:, 0])])


def _shoulder(upper: np.ndarray, medial: np.ndarray, lower: np.ndarray,
              high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """shoulder_flex, shoulder_abd, shoulder_rot (n, 3) and the robot upper-arm frames they give.

    `upper` (the arm's direction) and `medial` (the elbow's hinge, robot upper-arm +y) are unit,
    orthogonal, in the chest frame of a right arm; `lower`, `high` are the joints' ranges. Flex
    picks the plane through the shoulder axis (chest y) that holds the arm, atan2(x, −z) of its
    direction, known up to π: (flex + π, π − abd, rot + π) is the same pose. On the axis (arm
    straight out sideways) flex and rot turn about one line, and near it the exact plane swings
    with tiny offsets (passing 5° behind the axis turns it by almost π, with flex and rot racing
    in opposite senses). So the plane is followed exactly, by the smaller turn between frames,
    wherever the arm is at least `_SINGULAR` from the axis, and interpolated in between, where
    the direction error stays below that distance. Which of the two equivalent poses each stretch
    takes, hence which way the plane turns across each gap, is chosen for the whole motion by
    dynamic programming: least squared excursion outside the joint ranges plus the squared turn
    per frame across the gaps. So a lateral raise overhead stays a lateral raise (abduction past
    π/2) and the arm ends in the pose it would start from, not one turned by π.
    """
    x, z = upper[:, 0], -upper[:, 2]
    r = np.hypot(x, z)
    kept = np.flatnonzero(r >= _SINGULAR)
    if len(kept) == 0:
        kept = np.array([int(np.argmax(r))])
    plane = np.unwrap(2 * np.arctan2(x[kept], z[kept])) / 2
    if r[kept[0]] < 1e-9:
        plane[:] = 0.0  # the arm never leaves the axis: abduct in the frontal plane
    starts = np.r_[0, np.flatnonzero(np.diff(kept) > 1) + 1]
    ends = np.r_[starts[1:], len(kept)] - 1
    excess = []
    for half in (0, 1):
        angles, _ = _shoulder_pose(upper[kept], medial[kept], plane + np.pi * half)
        excess.append(np.add.reduceat(_outside(angles, lower, high).sum(axis=1), starts))
    shifts = _half_turns(excess, plane[starts[1:]] - plane[ends[:-1]],
                         kept[starts[1:]] - kept[ends[:-1]])
    plane = plane + np.pi * np.repeat(shifts, ends - starts + 1)
    return _shoulder_pose(upper, medial, np.interp(np.arange(len(upper)), kept, plane))


def _shoulder_pose(upper: np.ndarray, medial: np.ndarray,
                   flex: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angles (n, 3) and upper-arm frames with the given flex: abd and rot fitted to the arm."""
    across = np.column_stack([np.sin(flex), np.zeros_like(flex), -np.cos(flex)])
    abd = np.unwrap(np.arctan2(-upper[:, 1], np.sum(upper * across, axis=1)))
    base = _rot(1, -flex) @ _rot(0, -abd)
    z = -upper
    q = _transpose(base) @ np.stack([np.cross(medial, z), medial, z], axis=-1)
    rot = np.unwrap(np.arctan2(q[:, 1, 0] - q[:, 0, 1], q[:, 0, 0] + q[:, 1, 1]))
    return np.column_stack([flex, abd, rot]), base @ _rot(2, rot)


def _half_turns(excess: list[np.ndarray], turns: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """Half turns k (one per stretch) added to each stretch's plane, by dynamic programming.

    `excess[k % 2][s]` is stretch s's cost; the gap before stretch s + 1 turns the plane by
    turns[s] + (k_{s+1} − k_s)·π over gaps[s] frames, costing turn² / gaps[s].
    """
    ks = np.arange(-2, 3)
    cost = np.array([excess[k % 2][0] for k in ks]) + 1e-9 * ks**2
    back = []
    for s in range(len(turns)):
        total = cost[:, None] + (turns[s] + (ks[None, :] - ks[:, None]) * np.pi) ** 2 / gaps[s]
        back.append(np.argmin(total, axis=0))
        cost = total.min(axis=0) + np.array([excess[k % 2][s + 1] for k in ks])
    path = [int(np.argmin(cost))]
    for b in reversed(back):
        path.append(int(b[path[-1]]))
    return ks[np.array(path[::-1])]


def _outside(q: np.ndarray, lower: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Squared distance of angles (n, j) from the ranges [lower, high], up to whole turns."""
    lifted = lower + np.mod(q - lower, 2 * np.pi)
    gap = np.minimum(lifted - high, lower + 2 * np.pi - lifted)
    return np.where(lifted <= high, 0.0, gap) ** 2


def _medial_axis(rig: _Rig, rot: np.ndarray, pos: np.ndarray, chest: np.ndarray,
                 sign: float) -> np.ndarray:
    """The elbow's hinge, pointing medially, in the upper arm's local axes.

    Capture skeletons bend the elbow about an axis fixed in the upper arm (this dataset: local Y,
    to within 0.7°); averaging forearm × upper arm over the motion finds it. An arm that hardly
    bends falls back to the chest's medial direction, on average.
    """
    upper = pos[:, rig.forearm] - pos[:, rig.upper_arm]
    fore = pos[:, rig.hand] - pos[:, rig.forearm]
    local = rot[:, rig.upper_arm]
    total = sign * _in(local, np.cross(_unit(fore), _unit(upper))).sum(axis=0)
    if np.linalg.norm(total) < 0.05 * len(upper):
        total = sign * _in(local, chest[..., 1]).sum(axis=0)
    bone = _unit(_in(local, upper).sum(axis=0))
    return _unit(total - (total @ bone) * bone)


def _finger_axis(bvh: Bvh, hand: int) -> np.ndarray:
    """The hand's bone direction in its local axes: toward its children (End Site, fingers), or,
    when they sit at the wrist (this dataset), the axis its own bone has in the forearm."""
    children = [j for j, p in enumerate(bvh.parents) if p == hand]
    ahead = bvh.offsets[children].sum(axis=0) if children else np.zeros(3)
    own = bvh.offsets[hand]
    if np.linalg.norm(ahead) > 1e-6 * np.linalg.norm(own):
        return _unit(ahead)
    if not np.linalg.norm(own) > 0:
        raise InputError(f"{bvh.names[hand]} has no length and no children: no hand direction",
                         source=bvh.source, field="HIERARCHY")
    return _unit(own)


def _elbow_hinge(upper: np.ndarray, fore: np.ndarray, skeleton: np.ndarray) -> np.ndarray:
    """The robot upper arm's +y axis (n, 3): forearm × upper arm once the elbow is bent, the
    skeleton's own hinge axis (`skeleton`) while it is nearly straight, blended in between."""
    hinge = np.cross(fore, upper)
    bend = np.linalg.norm(hinge, axis=1, keepdims=True)
    geometric = hinge / np.maximum(bend, 1e-12)
    geometric *= np.sign(np.sum(geometric * skeleton, axis=1, keepdims=True) + 1e-12)
    w = np.clip((bend - _BEND_BLEND[0]) / (_BEND_BLEND[1] - _BEND_BLEND[0]), 0.0, 1.0)
    w = w * w * (3 - 2 * w)
    medial = w * geometric + (1 - w) * skeleton
    return _unit(medial - np.sum(medial * upper, axis=1, keepdims=True) * upper)


def retarget(bvh: Bvh, side: Side = "right", arm: Arm | None = None) -> np.ndarray:
    """Joint angles (frames, 9), JOINTS order, reproducing the capture's chest and `side` arm.

    The mapping is in the module docstring; a left arm is mirrored onto the right-arm model.
    `arm` (default: the built-in model) supplies the ranges that pick among equivalent poses.
    """
    if side not in _SIDES:
        raise InputError(f"side must be right or left, got {side!r}", source=bvh.source,
                         field="side")
    rig = _rig(bvh, side)
    arm = arm or load_arm()
    rot, pos = global_transforms(bvh)
    pelvis = _body_frame(pos[:, rig.spine] - pos[:, rig.pelvis],
                         pos[:, rig.hips[0]] - pos[:, rig.hips[1]])
    chest = _body_frame(pos[:, rig.neck] - pos[:, rig.chest],
                        pos[:, rig.clavicles[0]] - pos[:, rig.clavicles[1]])
    sternum = _sternum(_transpose(pelvis) @ chest)
    if side == "left":
        sternum[:, 1] *= -1  # mirrored: a twist to the left drives the right-arm model's right

    mirror = np.ones(3) if side == "right" else _MIRROR
    medial = _medial_axis(rig, rot, pos, chest, 1.0 if side == "right" else -1.0)

    def in_chest(v: np.ndarray) -> np.ndarray:
        return _in(chest, v) * mirror

    upper = _unit(in_chest(pos[:, rig.forearm] - pos[:, rig.upper_arm]))
    fore = _unit(in_chest(pos[:, rig.hand] - pos[:, rig.forearm]))
    hinge = _elbow_hinge(upper, fore, in_chest(_apply(rot[:, rig.upper_arm], medial)))
    elbow = np.arctan2(np.linalg.norm(np.cross(upper, fore), axis=1),
                       np.sum(upper * fore, axis=1))
    shoulder, upper_frame = _shoulder(upper, hinge, arm.lower[2:5], arm.upper[2:5])

    fingers = in_chest(_apply(rot[:, rig.hand], _finger_axis(bvh, rig.hand)))
    palm = in_chest(_apply(rot[:, rig.hand], medial))
    wrist_frame = _transpose(upper_frame @ _rot(1, -elbow)) @ _body_frame(-fingers, palm)
    wrist = Rotation.from_matrix(wrist_frame).as_euler("ZXY") * [1.0, 1.0, -1.0]
    return _continuous(np.column_stack([sternum, shoulder, elbow, wrist]), arm)


def _continuous(q: np.ndarray, arm: Arm) -> np.ndarray:
    """Unwrapped over time, each joint shifted by the whole turns that keep it most in its
    range (then nearest zero)."""
    q = np.unwrap(q, axis=0)
    turns = 2 * np.pi * np.arange(-2, 3)
    lifted = q[None] + turns[:, None, None]
    excess = np.sum(np.maximum(arm.lower - lifted, 0) ** 2 + np.maximum(lifted - arm.upper, 0) ** 2,
                    axis=1)
    spread = np.abs(np.median(lifted, axis=1))
    return q + turns[np.lexsort((spread, np.round(excess, 6)), axis=0)[0]]


def import_bvh(path: str | Path, side: Side = "right", arm: Arm | None = None) -> Trajectory:
    """A BVH capture's chest and `side` arm as a Trajectory of the arm, from time 0 at the
    file's frame rate, with its provenance (file name, side, rate, sha256) in the metadata."""
    data = _read(path)
    bvh = parse_bvh(data.decode("utf-8", errors="replace"), source=str(path))
    positions = retarget(bvh, side, arm)
    metadata = {
        "source": Path(path).name,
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
