"""A *synthetic* kinematic trotting dataset for unit tests of the learning stages (not real walking).

Feet follow a trot (period 0.5 s, duty 0.6): stance feet stay fixed in the world, swing feet move on a
smooth arc to a Raibert-style foothold. Joint angles are the default pose (this is a test fixture; the
real dataset comes from ``gmmloco gen-dataset``). Written through the real artifact code and layout.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stages import artifact
from stages.dataset.layout import FPS, traj_name, validate_trajectory
from stages.robot import constants as C
from stages.robot.rotations import rpy_to_quat, wrap_angle

NOMINAL = np.array([[0.19, 0.14], [0.19, -0.14], [-0.19, 0.14], [-0.19, -0.14]])
OFFSETS = np.array([0.0, 0.5, 0.5, 0.0])


def synthetic_trajectory(seed: int, T: int = 300, dt: float = 1.0 / FPS) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    vx, vy, wz = rng.uniform(-0.3, 0.3), rng.uniform(-0.15, 0.15), rng.uniform(-0.6, 0.6)
    height = rng.uniform(0.28, 0.32)
    t = np.arange(T) * dt
    yaw = wrap_angle(rng.uniform(-np.pi, np.pi) + wz * t)
    c, s = np.cos(yaw), np.sin(yaw)
    v_world = np.stack([c * vx - s * vy, s * vx + c * vy], -1)
    xy = np.cumsum(v_world, 0) * dt
    z = height + 0.004 * np.sin(2 * np.pi * 4 * t)
    base_pos = np.column_stack([xy, z])
    rpy = np.column_stack([0.02 * np.sin(2 * np.pi * 2 * t), 0.01 * np.cos(2 * np.pi * 2 * t), yaw])
    period, duty = 0.5, 0.6
    phase = (t[:, None] / period + OFFSETS[None]) % 1.0
    contact = phase < duty
    Rz = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    nominal_world = np.einsum("tij,fj->tfi", Rz, NOMINAL) + xy[:, None]
    stance_shift = v_world[:, None] * period * duty / 2
    feet = np.zeros((T, 4, 3))
    for f in range(4):
        anchor = nominal_world[0, f].copy()
        for k in range(T):
            if contact[k, f]:
                if k > 0 and not contact[k - 1, f]:
                    anchor = nominal_world[k, f] + stance_shift[k, 0]
                feet[k, f, :2] = anchor
                feet[k, f, 2] = C.FOOT_RADIUS
            else:
                s_ = (phase[k, f] - duty) / (1 - duty)
                target = nominal_world[k, f] + stance_shift[k, 0]
                w = 3 * s_**2 - 2 * s_**3
                feet[k, f, :2] = (1 - w) * anchor + w * target
                feet[k, f, 2] = C.FOOT_RADIUS + 0.06 * np.sin(np.pi * s_)
    quat = rpy_to_quat(rpy)
    linvel = np.gradient(base_pos, dt, axis=0)
    angvel = np.column_stack([np.gradient(rpy[:, 0], dt), np.gradient(rpy[:, 1], dt), np.full(T, wz)])
    joint_pos = np.tile(C.DEFAULT_JOINT_POS, (T, 1))
    return {
        "time": t,
        "base_pos": base_pos,
        "base_rpy": rpy,
        "base_quat": quat,
        "base_linvel": linvel,
        "base_angvel": angvel,
        "feet_pos": feet,
        "joint_pos": joint_pos,
        "joint_vel": np.zeros((T, 12)),
        "joint_torque": np.zeros((T, 12)),
        "contact": contact,
        "command": np.tile([vx, vy, wz, height], (T, 1)),
    }


def write_synthetic_dataset(path: str | Path, num: int = 6, T: int = 300, seed: int = 0) -> Path:
    """Write ``num`` synthetic trajectories as a dataset artifact; the last one is the validation split."""
    path = Path(path)
    m = artifact.make_manifest("dataset", config={"synthetic": True, "num": num, "T": T}, seed=seed,
                               metrics={"trajectories": num}, command="tests/synthetic.py")
    names = [traj_name(i) for i in range(num)]
    with artifact.create(path, m, force=True) as w:
        w.h5.attrs["fps"] = FPS
        data = w.h5.create_group("data")
        for i, name in enumerate(names):
            arrays = synthetic_trajectory(seed * 1000 + i, T)
            validate_trajectory(arrays, name)
            g = data.create_group(name)
            for k, v in arrays.items():
                g.create_dataset(k, data=v)
            g.attrs["seed"] = seed * 1000 + i
            g.attrs["fell"] = False
            g.attrs["index"] = i
        mask = w.h5.create_group("mask")
        mask.create_dataset("train", data=np.array(names[:-1], dtype="S"))
        mask.create_dataset("valid", data=np.array(names[-1:], dtype="S"))
    return path
