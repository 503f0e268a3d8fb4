"""The arm: joint names and order, joint categories, the MuJoCo model and wrist kinematics.

One model, one truth: joint ranges, kinematics and which servo drives which joint all come from
`models/arm9.xml`; this module only reads it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

import mujoco
import numpy as np

from styler.resources import model_path
from styler.robot.servos import Servo, servo

JOINTS: tuple[str, ...] = (
    "sternum_flex",
    "sternum_twist",
    "shoulder_flex",
    "shoulder_abd",
    "shoulder_rot",
    "elbow_flex",
    "wrist_pron",
    "wrist_flex",
    "wrist_dev",
)
"""The arm's 9 hinge joints, in model order (radians)."""

CATEGORIES: dict[str, tuple[str, ...]] = {
    "sternum": ("sternum_flex", "sternum_twist"),
    "shoulder": ("shoulder_flex", "shoulder_abd", "shoulder_rot"),
    "elbow": ("elbow_flex",),
    "wrist": ("wrist_pron", "wrist_flex", "wrist_dev"),
}
"""Joint groups by level in the kinematic hierarchy, for the spatial amplitude transform."""

CATEGORY_INDEX: dict[str, np.ndarray] = {
    name: np.array([JOINTS.index(j) for j in joints]) for name, joints in CATEGORIES.items()
}
"""Column indices of each category's joints in a (frames, 9) position array."""


def per_joint(by_category: dict[str, float]) -> np.ndarray:
    """A value per category spread over the category's joints, (9,) in JOINTS order."""
    out = np.empty(len(JOINTS))
    for c, idx in CATEGORY_INDEX.items():
        out[idx] = by_category[c]
    return out


@dataclass(frozen=True)
class Arm:
    """The compiled arm model and what styler reads off it."""

    model: mujoco.MjModel
    path: Path
    lower: np.ndarray  # (9,) joint lower limits, rad
    upper: np.ndarray  # (9,) joint upper limits, rad
    servos: tuple[Servo, ...]  # the servo driving each joint, in JOINTS order

    @property
    def qpos_index(self) -> np.ndarray:
        """qpos addresses of JOINTS in the model."""
        ids = [self.model.joint(j).id for j in JOINTS]
        return self.model.jnt_qposadr[ids]

    @property
    def dof_index(self) -> np.ndarray:
        """qvel/qfrc addresses of JOINTS in the model."""
        ids = [self.model.joint(j).id for j in JOINTS]
        return self.model.jnt_dofadr[ids]

    def rest_pose(self) -> np.ndarray:
        """The model's `rest` keyframe, in JOINTS order."""
        return self.model.key("rest").qpos[self.qpos_index].copy()

    def site_path(self, positions: np.ndarray, site: str = "wrist") -> np.ndarray:
        """World positions (frames, 3) of a site for joint positions (frames, 9).

        Vectorised over frames with the model's own body poses and hinge axes (no MuJoCo call
        per frame); `site_path_mujoco` is the per-frame MuJoCo reference it is tested against.
        """
        positions = np.asarray(positions, dtype=float)
        qpos = np.zeros((len(positions), self.model.nq))
        qpos[:, self.qpos_index] = positions
        return _chain(self.model, self.model.site(site).id)(qpos)

    def site_path_mujoco(self, positions: np.ndarray, site: str = "wrist") -> np.ndarray:
        """World positions of a site by `mj_kinematics`, frame by frame (the reference)."""
        data = mujoco.MjData(self.model)
        site_id = self.model.site(site).id
        qadr = self.qpos_index
        out = np.empty((len(positions), 3))
        for k, q in enumerate(np.asarray(positions, dtype=float)):
            data.qpos[qadr] = q
            mujoco.mj_kinematics(self.model, data)
            out[k] = data.site_xpos[site_id]
        return out


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


@cache
def _chain(model: mujoco.MjModel, site_id: int):
    """A vectorised forward-kinematics function for one site: (n, nq) qpos -> (n, 3) positions.

    The world rotation is kept as its three columns, each (n, 3); a hinge about a coordinate
    axis then only mixes two columns, which is what makes this fast.
    """
    links = []
    body = int(model.site_bodyid[site_id])
    while body != 0:
        joints = [j for j in range(model.njnt) if model.jnt_bodyid[j] == body]
        if any(model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE for j in joints):
            raise ValueError("site_path supports hinge joints only")
        rot = _quat_matrix(model.body_quat[body])
        hinges = []
        for j in joints:
            axis, anchor = model.jnt_axis[j].copy(), model.jnt_pos[j].copy()
            unit = np.flatnonzero(np.abs(axis) > 1 - 1e-12)
            coordinate = (int(unit[0]), float(np.sign(axis[unit[0]]))) if len(unit) == 1 else None
            hinges.append((int(model.jnt_qposadr[j]), axis, anchor if np.any(anchor) else None,
                           coordinate))
        links.append((model.body_pos[body].copy(),
                      None if np.allclose(rot, np.eye(3)) else rot, hinges))
        body = int(model.body_parentid[body])
    links.reverse()
    site_pos = model.site_pos[site_id].copy()

    def apply(cols, m):  # R · M for a constant 3x3 M, R given by columns
        return [sum(cols[j] * m[j, k] for j in range(3) if m[j, k] != 0.0) for k in range(3)]

    def point(cols, v):  # R · v
        return sum(cols[j] * v[j] for j in range(3) if v[j] != 0.0)

    def fk(q: np.ndarray) -> np.ndarray:
        n = len(q)
        cols = [np.tile(e, (n, 1)) for e in np.eye(3)]
        pos = np.zeros((n, 3))
        sin, cos = np.sin(q)[:, :, None], np.cos(q)[:, :, None]
        for body_pos, body_rot, hinges in links:
            pos = pos + point(cols, body_pos)
            if body_rot is not None:
                cols = apply(cols, body_rot)
            for adr, axis, anchor, coordinate in hinges:
                before = cols
                s, c = sin[:, adr], cos[:, adr]
                if coordinate is not None:
                    a, sign = coordinate
                    b, d = (a + 1) % 3, (a + 2) % 3
                    s = s * sign
                    cols = list(cols)
                    cols[b], cols[d] = c * before[b] + s * before[d], c * before[d] - s * before[b]
                else:  # Rodrigues: R·Rot = R + sin·(R K) + (1 − cos)·(R K²)
                    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]],
                                  [-axis[1], axis[0], 0]])
                    rk, rkk = apply(before, k), apply(before, k @ k)
                    cols = [before[i] + s * rk[i] + (1 - c) * rkk[i] for i in range(3)]
                if anchor is not None:
                    pos = pos + point(before, anchor) - point(cols, anchor)
        return pos + point(cols, site_pos)

    return fk


def load_arm(path: str | Path | None = None) -> Arm:
    """Load and check the arm model (the built-in `models/arm9.xml` by default)."""
    return _load(str(Path(path).resolve()) if path else str(model_path()))


@cache
def _load(path: str) -> Arm:
    spec = mujoco.MjSpec.from_file(path)
    model = spec.compile()
    names = tuple(model.joint(i).name for i in range(model.njnt))
    if names != JOINTS:
        raise ValueError(f"{path}: joints are {names}, expected {JOINTS}")
    if np.any(np.ptp(model.jnt_range, axis=1) >= 2 * np.pi):
        raise ValueError(f"{path}: a joint range spans 2π or more (angles must be radians)")
    classes = {j.name: j.classname.name for j in spec.joints}
    return Arm(
        model=model,
        path=Path(path),
        lower=model.jnt_range[:, 0].copy(),
        upper=model.jnt_range[:, 1].copy(),
        servos=tuple(servo(classes[j]) for j in JOINTS),
    )
