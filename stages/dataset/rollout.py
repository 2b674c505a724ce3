"""Simulate and record one reference trajectory (thesis 3.1): command schedule -> controller -> simulator,
recorded at 50 Hz in the dataset layout (:mod:`stages.dataset.layout`).

A trajectory is a pure function of (config, seed, index): the numpy Generator is seeded with
``SeedSequence([seed, index])``, and the controller (including the QP solvers' warm starts) and the
simulator state are created fresh for each trajectory.

Filtering ("abrupt falls", thesis 3.1): a trajectory is dropped as soon as, at any 50 Hz sample (warm-up
included), the base height is below ``fall.min_height`` (0.15 m), roll or pitch exceeds ``fall.max_tilt``
(0.7 rad), or any robot geometry other than the four foot spheres touches the ground; the reason is kept
in the manifest (``filtered_trajectories``).

Timeline: ``warmup`` s are simulated first and not recorded: 0.5 s trotting in place, then a linear ramp
(``interp_ticks`` command ticks) from rest to the trajectory's first command. Recording then runs for
``duration`` s, sampling the state at exactly 50 Hz (times 0, 0.02, ...); the torques stored for a sample
are those applied over the following control period.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stages.dataset.commands import command_at, command_schedule, sample_target
from stages.dataset.controller import LocomotionController
from stages.dataset.defaults import command_params, controller_params
from stages.dataset.dynamics import RobotDynamics
from stages.dataset.sim import Simulator, make_simulator
from stages.robot import constants
from stages.robot.kinematics import feet_world_from_qpos
from stages.robot.rotations import quat_to_rpy, rpy_to_quat


@dataclass
class TrajectoryResult:
    index: int
    seed: int
    fell: bool
    reason: str  # why it was filtered ("" if kept)
    arrays: dict[str, np.ndarray] | None  # the recorded fields (None when it fell)
    sim_time: float  # s simulated (warm-up included)
    wall_time: float  # s
    cpu_time: float  # s of process CPU time
    stats: dict[str, Any] = field(default_factory=dict)


class Worker:
    """Holds one simulator and one dynamics model for a process; runs trajectories by index."""

    def __init__(self, cfg: dict[str, Any]):
        self.cfg = cfg
        self.sim: Simulator = make_simulator(cfg["backend"], cfg["sim"]["time_step"])
        self.dynamics = RobotDynamics()

    def run(self, index: int) -> TrajectoryResult:
        return simulate_trajectory(self.cfg, index, self.sim, self.dynamics)


def initial_qpos(height: float, yaw: float) -> np.ndarray:
    """Default joint pose with the feet on the ground, base yawed by ``yaw``; ``height`` is unused by the
    pose itself (the controller raises the base to the commanded height)."""
    q = constants.STANDING_QPOS.copy()
    q[3:7] = rpy_to_quat(np.array([0.0, 0.0, yaw]))
    q[2] += constants.FOOT_RADIUS - feet_world_from_qpos(q)[:, 2].min()
    return q


def _fall_reason(cfg: dict[str, Any], qpos: np.ndarray, sim: Simulator) -> str:
    rpy = quat_to_rpy(qpos[3:7])
    if qpos[2] < cfg["fall"]["min_height"]:
        return f"base height {qpos[2]:.3f} m below {cfg['fall']['min_height']} m"
    if max(abs(rpy[0]), abs(rpy[1])) > cfg["fall"]["max_tilt"]:
        return f"tilt (roll {rpy[0]:.2f}, pitch {rpy[1]:.2f} rad) beyond {cfg['fall']['max_tilt']} rad"
    if sim.body_ground_contact():
        return "a non-foot robot geometry touched the ground"
    return ""


def simulate_trajectory(
    cfg: dict[str, Any], index: int, sim: Simulator | None = None, dynamics: RobotDynamics | None = None
) -> TrajectoryResult:
    wall0, cpu0 = time.perf_counter(), time.process_time()
    seed = int(cfg["seed"])
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    cp = command_params(cfg)
    sim = sim or make_simulator(cfg["backend"], cfg["sim"]["time_step"])
    ctl = LocomotionController(controller_params(cfg), dynamics)
    control_dt = 1.0 / cfg["sim"]["control_rate"]
    fps = int(cfg["record"]["fps"])
    steps_per_sample = int(round(1.0 / (fps * control_dt)))
    if abs(steps_per_sample * control_dt * fps - 1.0) > 1e-9:
        raise ValueError("control_rate must be a multiple of the record fps")
    duration, warmup = float(cfg["duration"]), float(cfg["warmup"])
    first = sample_target(rng, cp)
    yaw0 = rng.uniform(-np.pi, np.pi)
    cmds, _interp = command_schedule(rng, duration, cp, initial=first)
    ramp_start = 0.5
    ramp_len = cp.interp_ticks / cp.rate

    def command(t: float) -> np.ndarray:
        if t < warmup:
            rest = np.array([0.0, 0.0, 0.0, first[3]])
            a = np.clip((t - ramp_start) / ramp_len, 0.0, 1.0) if warmup > ramp_start else 1.0
            return rest + (first - rest) * np.floor(a * cp.interp_ticks) / cp.interp_ticks
        return command_at(cmds, t - warmup, cp.rate)

    q0 = initial_qpos(first[3], yaw0)
    sim.reset(q0, np.zeros(constants.NV))
    ctl.reset(0.0)
    n_warm = int(round(warmup / control_dt))
    n_rec = int(round(duration * fps))
    rec = {k: [] for k in ("time", "qpos", "qvel", "tau", "forces", "command", "sole_vel")}
    tau = np.zeros(12)
    mpc_bad = 0
    for i in range(n_warm + n_rec * steps_per_sample):
        s = sim.state()
        t = i * control_dt
        cmd = command(t)
        tau = ctl.step(t, s.qpos, s.qvel, cmd)
        if not ctl.info.mpc_status.startswith("solved"):
            mpc_bad += 1
        if i >= n_warm and (i - n_warm) % steps_per_sample == 0:
            rec["time"].append((i - n_warm) * control_dt)
            rec["qpos"].append(s.qpos)
            rec["qvel"].append(s.qvel)
            rec["tau"].append(tau)
            rec["forces"].append(sim.foot_forces())
            rec["command"].append(cmd)
            rec["sole_vel"].append(ctl.dyn.sole_velocities(s.qpos, s.qvel))
        if i % steps_per_sample == 0:
            reason = _fall_reason(cfg, s.qpos, sim)
            if reason:
                return TrajectoryResult(index, seed, True, f"t={t - warmup:.2f} s: {reason}", None, t,
                                        time.perf_counter() - wall0, time.process_time() - cpu0)
        sim.step(tau, control_dt)
    arrays = _arrays(rec, cfg)
    sim_time = (n_warm + n_rec * steps_per_sample) * control_dt
    sole = np.linalg.norm(np.asarray(rec["sole_vel"])[..., :2], axis=-1)[arrays["contact"]]
    stats = {"mpc_not_solved_ticks": mpc_bad, "sole_slip_sum": float(sole.sum()), "sole_slip_n": int(sole.size)}
    return TrajectoryResult(index, seed, False, "", arrays, sim_time, time.perf_counter() - wall0,
                            time.process_time() - cpu0, stats)


def _arrays(rec: dict[str, list], cfg: dict[str, Any]) -> dict[str, np.ndarray]:
    qpos = np.asarray(rec["qpos"])
    qvel = np.asarray(rec["qvel"])
    quat = qpos[:, 3:7] / np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True)
    quat = quat * np.where(quat[:, :1] < 0, -1.0, 1.0)
    return {
        "time": np.asarray(rec["time"]),
        "base_pos": qpos[:, 0:3],
        "base_rpy": quat_to_rpy(quat),
        "base_quat": quat,
        "base_linvel": qvel[:, 0:3],
        "base_angvel": qvel[:, 3:6],
        "feet_pos": feet_world_from_qpos(qpos),
        "joint_pos": qpos[:, 7:19],
        "joint_vel": qvel[:, 6:18],
        "joint_torque": np.asarray(rec["tau"]),
        "contact": np.asarray(rec["forces"]) > float(cfg["record"]["contact_threshold"]),
        "command": np.asarray(rec["command"]),
    }
