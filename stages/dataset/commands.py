"""Random command schedule of thesis 3.1 / Table A.1.

A 10 Hz command loop: while not waiting, each tick samples a new target command with probability
``p_new`` (0.06); the applied command then moves linearly from the old one to the new one over
``interp_ticks`` (13) ticks, and no new command is sampled for ``wait_ticks`` (14) ticks after the one
that sampled. Targets: vx, vy ~ U(-0.35, 0.35) m/s (yaw frame), yaw rate ~ U(-0.8, 0.8) rad/s,
height ~ U(0.28, 0.32) m; roll and pitch are fixed at 0 (not part of the command vector).

Before the first sample the command is the given initial command. The schedule is a pure function of
the numpy Generator, so a trajectory's commands are reproducible from its seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CommandParams:
    vel_range: float = 0.35  # m/s, |vx|, |vy| bound
    yaw_rate_range: float = 0.8  # rad/s
    height_range: tuple[float, float] = (0.28, 0.32)  # m
    p_new: float = 0.06  # per tick
    interp_ticks: int = 13
    wait_ticks: int = 14
    rate: float = 10.0  # Hz


def sample_target(rng: np.random.Generator, p: CommandParams) -> np.ndarray:
    return np.array([
        rng.uniform(-p.vel_range, p.vel_range),
        rng.uniform(-p.vel_range, p.vel_range),
        rng.uniform(-p.yaw_rate_range, p.yaw_rate_range),
        rng.uniform(*p.height_range),
    ])


def command_schedule(
    rng: np.random.Generator, duration: float, p: CommandParams, initial: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Commands at the 10 Hz ticks k = 0..K-1 (time k / rate s) over ``duration`` s.

    ``initial`` [4] is the command in force before the first sample.
    Returns (commands [K, 4]: vx, vy m/s, yaw rate rad/s, height m; interpolating [K] bool)."""
    K = int(np.floor(duration * p.rate + 1e-9)) + 1
    cmds = np.zeros((K, 4))
    interp = np.zeros(K, bool)
    current = np.asarray(initial, float).copy()
    start, target = current.copy(), current.copy()
    since_sample = p.wait_ticks  # not waiting at first
    progress = p.interp_ticks
    for k in range(K):
        if since_sample >= p.wait_ticks and rng.random() < p.p_new:
            start, target = current.copy(), sample_target(rng, p)
            since_sample, progress = 0, 0
        if progress < p.interp_ticks:
            progress += 1
            current = start + (target - start) * (progress / p.interp_ticks)
            interp[k] = True
        cmds[k] = current
        since_sample += 1
    return cmds, interp


def command_at(cmds: np.ndarray, t: float, rate: float) -> np.ndarray:
    """The command in force at time ``t`` (s): the last 10 Hz tick at or before ``t`` (zero-order hold)."""
    k = min(int(np.floor(t * rate + 1e-9)), len(cmds) - 1)
    return cmds[max(k, 0)]
