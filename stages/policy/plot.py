"""Training curves of a policy artifact as a PNG (return, episode length, tracking errors, throughput).

``python -m stages.policy.plot POLICY.h5 OUT.png`` (matplotlib is needed; the GPU machine may lack it,
so the CLI skips the plot there and it can be drawn afterwards with this command).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from stages.artifact import atomic_path
from stages.policy.store import load_output
from stages.policy.train import ERROR_CURVES


def plot_curves(curves: dict[str, np.ndarray], path: str | Path, title: str = "train-policy") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    step = np.asarray(curves.get("step", []), dtype=float)
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    panels = [
        (axes[0, 0], [("eval.episode_reward", "eval return")], "return", False),
        (axes[0, 1], [("eval.avg_episode_length", "episode length")], "steps", False),
        (axes[1, 0], [(k, k) for k in ERROR_CURVES if k != "contact_match"], "tracking error (m, rad)", True),
        (axes[1, 1], [("training.sps", "env steps/s (training)")], "steps/s", False),
    ]
    for ax, series, ylabel, log in panels:
        for key, label in series:
            if key in curves and len(curves[key]) == len(step):
                y = np.asarray(curves[key], dtype=float)
                ok = np.isfinite(y) & ((y > 0) if log else True)
                ax.plot(step[ok], y[ok], marker=".", label=label)
        ax.set_xlabel("env steps")
        ax.set_ylabel(ylabel)
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    falls = np.asarray(curves.get("fall_rate", []), dtype=float)
    if len(falls) == len(step) and np.any(np.isfinite(falls)):
        twin = axes[0, 1].twinx()
        ok = np.isfinite(falls)
        twin.plot(step[ok], falls[ok], color="tab:red", marker=".", label="fall rate")
        twin.set_ylabel("fall rate")
        twin.set_ylim(0, 1)
        twin.legend(fontsize=8, loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path, force=True) as tmp:  # never half a PNG, never over a device or a FIFO
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2:
        print("usage: python -m stages.policy.plot POLICY.h5 OUT.png", file=sys.stderr)
        return 2
    out = load_output(args[0])
    plot_curves(out.curves, args[1], title=f"{args[0]}: {out.env_steps:,} env steps")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
