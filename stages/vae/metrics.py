"""Reconstruction metrics in physical units, shared by both VAEs' evaluations (numpy)."""

from __future__ import annotations

from typing import Any

import numpy as np

from stages.robot.representation import CONTACT, FEET, ROLL_PITCH, VEL_XY, YAW_RATE, Z
from stages.robot.rotations import wrap_angle


def rel_errors(pred: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """RMSEs of relative trajectories pred/true [..., T, 22] (contact of pred as probability).

    feet_rel_cm (all 12 feet coordinates, cm), base_vel_xy_mps (m/s), yaw_rate_radps, base_z_cm,
    roll_pitch_rad, contact_accuracy (pred > 0.5 vs true > 0.5, share of foot-steps).
    """
    d = pred - true

    def rmse(sl: Any) -> float:
        return float(np.sqrt(np.mean(d[..., sl] ** 2)))

    acc = float(np.mean((pred[..., CONTACT] > 0.5) == (true[..., CONTACT] > 0.5)))
    return {
        "feet_rel_cm": 100.0 * rmse(FEET),
        "base_vel_xy_mps": rmse(VEL_XY),
        "yaw_rate_radps": rmse(slice(YAW_RATE, YAW_RATE + 1)),
        "base_z_cm": 100.0 * rmse(slice(Z, Z + 1)),
        "roll_pitch_rad": rmse(ROLL_PITCH),
        "contact_accuracy": acc,
    }


def drift(pred_pos: np.ndarray, true_pos: np.ndarray, pred_yaw: np.ndarray, true_yaw: np.ndarray) -> dict[str, float]:
    """Absolute drift at the last step: pred/true base positions [n, T, 3], yaws [n, T] (rad)."""
    xy = np.linalg.norm(pred_pos[:, -1, :2] - true_pos[:, -1, :2], axis=-1)
    yaw = np.abs(wrap_angle(pred_yaw[:, -1] - true_yaw[:, -1]))
    return {"xy_m_mean": float(xy.mean()), "xy_m_max": float(xy.max()),
            "yaw_rad_mean": float(yaw.mean()), "yaw_rad_max": float(yaw.max())}


def foot_slip_share(feet_world: np.ndarray, contact: np.ndarray, threshold_m: float = 0.01) -> dict[str, float]:
    """Share of in-contact foot-steps whose foot moves more than ``threshold_m`` (3-D) in one step.

    feet_world [..., T, 4, 3] m; contact [..., T, 4] probabilities. A foot-step counts when the foot is
    in contact (p > 0.5) at both t - 1 and t.
    """
    move = np.linalg.norm(feet_world[..., 1:, :, :] - feet_world[..., :-1, :, :], axis=-1)
    c = contact > 0.5
    both = c[..., 1:, :] & c[..., :-1, :]
    n = int(both.sum())
    slips = int((both & (move > threshold_m)).sum())
    return {"share": slips / n if n else 0.0, "contact_foot_steps": n,
            "mean_contact_move_cm": float(100.0 * move[both].mean()) if n else 0.0}
