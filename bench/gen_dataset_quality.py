"""Plot the quality of a dataset artifact: commanded vs achieved motion of one trajectory, foot heights
and contacts, and error histograms over all trajectories.

    python bench/gen_dataset_quality.py DATASET.h5 [--out quality.png] [--trajectory traj_00000]

Prints the pooled quality numbers (same definitions as the manifest, see stages/dataset/quality.py).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset")
    ap.add_argument("--out", default="dataset-quality.png")
    ap.add_argument("--trajectory", default=None)
    args = ap.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from stages.dataset.layout import open_dataset
    from stages.dataset.quality import settled_mask, summarise, trajectory_sums
    from stages.robot.rotations import quat_to_matrix, rot_z

    def achieved(a):
        yaw = a["base_rpy"][:, 2]
        v = np.einsum("tji,tj->ti", rot_z(yaw)[:, :2, :2], a["base_linvel"][:, :2])
        wz = np.einsum("tij,tj->ti", quat_to_matrix(a["base_quat"]), a["base_angvel"])[:, 2]
        return v, wz

    with open_dataset(args.dataset) as ds:
        names = ds.names()
        name = args.trajectory or names[0]
        all_arrays = [ds.load(n) for n in names]
        a = ds.load(name)
        fps = ds.fps
    q = summarise([trajectory_sums(x, fps) for x in all_arrays])
    print(f"{args.dataset}: {len(names)} trajectories; " + ", ".join(f"{k} {v:.4f}" for k, v in q.items()))

    t = a["time"]
    v, wz = achieved(a)
    fig, axes = plt.subplots(3, 2, figsize=(11, 7.5), constrained_layout=True)
    for ax, (cmd, got, label) in zip(
        axes[:2].ravel(),
        [(a["command"][:, 0], v[:, 0], "vx (m/s, yaw frame)"), (a["command"][:, 1], v[:, 1], "vy (m/s)"),
         (a["command"][:, 2], wz, "yaw rate (rad/s)"), (a["command"][:, 3], a["base_pos"][:, 2], "base z (m)")],
        strict=True,
    ):
        ax.plot(t, got, lw=0.8, label="achieved")
        ax.plot(t, cmd, lw=1.5, label="command")
        ax.set_ylabel(label)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[0, 0].set_title(f"{name}")
    ax = axes[2, 0]
    for f, leg in enumerate(("FL", "FR", "RL", "RR")):
        ax.plot(t, a["feet_pos"][:, f, 2] + 0.1 * f, lw=0.8, label=leg)
        ax.fill_between(t, 0.1 * f, 0.1 * f + 0.02, where=a["contact"][:, f], color="k", alpha=0.25, lw=0)
    ax.set_xlim(t[0], min(t[-1], t[0] + 3.0))
    ax.set_ylabel("foot z + 0.1 k (m); grey = contact")
    ax.set_xlabel("t (s)")
    ax.legend(fontsize=7, ncol=4)
    errs_v, errs_w = [], []
    for x in all_arrays:
        m = settled_mask(x["command"], fps)
        vx, w = achieved(x)
        errs_v.append(np.linalg.norm(vx - x["command"][:, :2], axis=1)[m])
        errs_w.append((w - x["command"][:, 2])[m])
    ax = axes[2, 1]
    ax.hist(np.concatenate(errs_v), bins=60, alpha=0.6, label="|v - v_cmd| (m/s)")
    ax.hist(np.concatenate(errs_w), bins=60, alpha=0.6, label="yaw rate error (rad/s)")
    ax.set_xlabel("settled-sample errors, all trajectories")
    ax.legend(fontsize=8)
    fig.suptitle(f"{Path(args.dataset).name}: vel RMSE {q['vel_rmse']:.3f} m/s, yaw-rate RMSE "
                 f"{q['yaw_rate_rmse']:.3f} rad/s, height RMSE {1000 * q['height_rmse']:.1f} mm, "
                 f"foot-centre slip {q['slip_speed']:.3f} m/s", fontsize=10)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
