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
from styler.servos import Servo, servo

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
        """World positions (frames, 3) of a site for joint positions (frames, 9), by MuJoCo FK."""
        data = mujoco.MjData(self.model)
        site_id = self.model.site(site).id
        qadr = self.qpos_index
        out = np.empty((len(positions), 3))
        for k, q in enumerate(np.asarray(positions, dtype=float)):
            data.qpos[qadr] = q
            mujoco.mj_kinematics(self.model, data)
            out[k] = data.site_xpos[site_id]
        return out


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
