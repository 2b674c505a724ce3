"""Dataset quality measures (issue #3, "Quality report"), from the recorded 50 Hz arrays.

Per trajectory we accumulate sums so that dataset-level numbers are exact pooled RMSEs/means:

- velocity error: base xy velocity in the yaw frame minus the commanded (vx, vy), m/s, Euclidean norm;
- yaw-rate error: world-frame base yaw rate minus the commanded yaw rate, rad/s;
- height error: base z minus the commanded height, m;

each over the *settled* samples only: those whose command has been constant for at least ``settle`` s
(default 0.5 s), which excludes the 1.3 s interpolation ramps and the transient after them. Instantaneous
(unfiltered) 50 Hz values are used, so the trot's own within-stride oscillation counts as error.

- slip speed: mean horizontal speed (m/s) of the foot-sphere centres (the recorded ``feet_pos``) while
  in contact at two consecutive samples. It includes rolling: a sphere rolling on the ground moves its
  centre by radius x angular velocity, about 0.02 m/s in this trot, without any sliding;
- sole slip speed (computed during simulation, see :mod:`stages.dataset.rollout`): mean horizontal speed
  of the lowest point of each foot sphere while in contact, i.e. the actual sliding at the ground.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from stages.robot.rotations import quat_to_matrix, rot_z

SUM_KEYS = ("vel_sq", "yaw_sq", "height_sq", "settled", "slip_sum", "slip_n", "samples")


def settled_mask(command: np.ndarray, fps: int, settle: float = 0.5) -> np.ndarray:
    """[T] bool: the command has not changed during the last ``settle`` s."""
    T = len(command)
    changed = np.zeros(T, bool)
    changed[1:] = np.any(np.abs(np.diff(command, axis=0)) > 1e-12, axis=1)
    last_change = np.maximum.accumulate(np.where(changed, np.arange(T), 0))
    n = int(round(settle * fps))
    return (np.arange(T) - last_change) >= n


def trajectory_sums(arrays: dict[str, np.ndarray], fps: int, settle: float = 0.5) -> dict[str, float]:
    """Sums of squared errors etc. for one trajectory (keys :data:`SUM_KEYS`)."""
    cmd = np.asarray(arrays["command"], float)
    yaw = np.asarray(arrays["base_rpy"], float)[:, 2]
    v_world = np.asarray(arrays["base_linvel"], float)[:, :2]
    v_yaw = np.einsum("tji,tj->ti", rot_z(yaw)[:, :2, :2], v_world)
    R = quat_to_matrix(np.asarray(arrays["base_quat"], float))
    yaw_rate = np.einsum("tij,tj->ti", R, np.asarray(arrays["base_angvel"], float))[:, 2]
    m = settled_mask(cmd, fps, settle)
    vel_err = np.linalg.norm(v_yaw - cmd[:, :2], axis=1)
    feet = np.asarray(arrays["feet_pos"], float)
    c = np.asarray(arrays["contact"], bool)
    both = c[1:] & c[:-1]
    speed = np.linalg.norm(np.diff(feet[:, :, :2], axis=0), axis=2) * fps
    return {
        "vel_sq": float(np.sum(vel_err[m] ** 2)),
        "yaw_sq": float(np.sum((yaw_rate - cmd[:, 2])[m] ** 2)),
        "height_sq": float(np.sum((np.asarray(arrays["base_pos"], float)[:, 2] - cmd[:, 3])[m] ** 2)),
        "settled": float(m.sum()),
        "slip_sum": float(np.sum(speed[both])),
        "slip_n": float(both.sum()),
        "samples": float(len(cmd)),
    }


def summarise(sums: list[dict[str, float]]) -> dict[str, Any]:
    """Pooled vel/yaw-rate/height RMSE and mean slip speed over trajectories (NaN when undefined)."""
    tot = {k: float(sum(s.get(k, 0.0) for s in sums)) for k in SUM_KEYS}
    n = tot["settled"]
    nan = float("nan")
    return {
        "vel_rmse": float(np.sqrt(tot["vel_sq"] / n)) if n else nan,
        "yaw_rate_rmse": float(np.sqrt(tot["yaw_sq"] / n)) if n else nan,
        "height_rmse": float(np.sqrt(tot["height_sq"] / n)) if n else nan,
        "slip_speed": tot["slip_sum"] / tot["slip_n"] if tot["slip_n"] else nan,
        "settled_fraction": n / tot["samples"] if tot["samples"] else nan,
    }
