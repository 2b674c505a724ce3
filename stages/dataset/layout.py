"""The dataset artifact's HDF5 layout and a reader every later stage uses.

Layout (schema version 1)::

    /data/traj_NNNNN/          one group per trajectory (attrs: seed, fell, index)
        time         [T]        s, 50 Hz from 0
        base_pos     [T, 3]     world, base body origin, m
        base_rpy     [T, 3]     roll, pitch, yaw, rad
        base_quat    [T, 4]     w, x, y, z (base to world)
        base_linvel  [T, 3]     world frame, m/s
        base_angvel  [T, 3]     body frame, rad/s
        feet_pos     [T, 4, 3]  world, foot sphere centres, FL FR RL RR, m
        joint_pos    [T, 12]    qpos order (FL FR RL RR x hip thigh calf), rad
        joint_vel    [T, 12]    rad/s
        joint_torque [T, 12]    N m
        contact      [T, 4]     bool, from simulated contact forces
        command      [T, 4]     vx, vy (yaw frame, m/s), yaw rate (rad/s), height (m)
    /mask/train, /mask/valid   lists of trajectory names (bytes)
    root attrs: fps (= 50), kind, schema_version, gmmloco_manifest
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from stages.artifact import Artifact, open_artifact
from stages.errors import ArtifactError
from stages.robot.representation import AbsTrajectory, abs_from_arrays, abs_to_rel

FIELDS: dict[str, tuple[int, ...]] = {
    "time": (),
    "base_pos": (3,),
    "base_rpy": (3,),
    "base_quat": (4,),
    "base_linvel": (3,),
    "base_angvel": (3,),
    "feet_pos": (4, 3),
    "joint_pos": (12,),
    "joint_vel": (12,),
    "joint_torque": (12,),
    "contact": (4,),
    "command": (4,),
}
FPS = 50


def traj_name(index: int) -> str:
    return f"traj_{index:05d}"


def validate_trajectory(arrays: dict[str, np.ndarray], name: str = "trajectory") -> None:
    """Check shapes against :data:`FIELDS` (ValueError naming the field otherwise)."""
    T = None
    for field, tail in FIELDS.items():
        if field not in arrays:
            raise ValueError(f"{name}: missing '{field}'")
        a = arrays[field]
        if T is None:
            T = a.shape[0]
        if a.shape != (T, *tail):
            raise ValueError(f"{name}: '{field}' has shape {a.shape}, expected {(T, *tail)}")


class Dataset:
    """Read access to a dataset artifact. Use as a context manager, or call :meth:`close`."""

    def __init__(self, artifact: Artifact):
        self.artifact = artifact
        self.path = artifact.path
        self.manifest = artifact.manifest
        try:
            with artifact.reading():
                if "data" not in artifact.h5:
                    raise ArtifactError(f"{self.path} has no /data group; the dataset is incomplete")
                self.fps = int(artifact.h5.attrs.get("fps", FPS))
                if not 0 < self.fps <= 10_000:
                    raise ValueError(f"its fps attribute is {self.fps}")
                self._names = sorted(artifact.h5["data"].keys())
        except BaseException:
            artifact.close()
            raise

    def __enter__(self) -> Dataset:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.artifact.__exit__(*exc)  # closes it; a reader's error inside the block is an ArtifactError

    def close(self) -> None:
        self.artifact.close()

    @property
    def dt(self) -> float:
        return 1.0 / self.fps

    def names(self, split: str = "all") -> list[str]:
        """Trajectory names, sorted: all, or those of the ``train`` / ``valid`` mask."""
        if split == "all":
            return list(self._names)
        key = f"mask/{split}"
        if key not in self.artifact.h5:
            raise ArtifactError(f"{self.path} has no '{key}' list")
        return sorted(n.decode() if isinstance(n, bytes) else str(n) for n in self.artifact.h5[key][()])

    def __len__(self) -> int:
        return len(self._names)

    def load(self, name: str, fields: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
        g = self.artifact[f"data/{name}"]
        return {f: g[f][()] for f in (fields or tuple(FIELDS)) if f in g}

    def attrs(self, name: str) -> dict[str, Any]:
        return dict(self.artifact[f"data/{name}"].attrs)

    def abs_trajectory(self, name: str) -> AbsTrajectory:
        a = self.load(name, ("base_pos", "base_rpy", "feet_pos", "contact"))
        return abs_from_arrays(a["base_pos"], a["base_rpy"], a["feet_pos"], a["contact"])

    def rel(self, name: str) -> np.ndarray:
        """Relative representation o [T, 22] of one trajectory."""
        return abs_to_rel(self.abs_trajectory(name), self.dt)


def open_dataset(path: str | Path) -> Dataset:
    return Dataset(open_artifact(path, "dataset"))
