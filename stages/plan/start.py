"""Start states for the planner: the default standing pose or a state from the dataset.

A start is built from a short absolute history (``start_state_from_abs`` needs CONTEXT_STEPS + 1 = 3
steps) and rigidly moved so that the current base sits at the scenario's start xy with its heading
(thesis 4.3 fixes the start xy of dataset states; we also align their heading with the scenario's).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from stages.errors import UsageError
from stages.plan.scenario import sample_goals, sample_start
from stages.robot import constants as C
from stages.robot.kinematics import feet_in_base
from stages.robot.representation import AbsTrajectory
from stages.robot.rotations import rot_z2
from stages.vae.api import CONTEXT_STEPS, StartState, start_state_from_abs

HISTORY_STEPS = CONTEXT_STEPS + 1

#: Base height at which the default joint pose puts the foot spheres on the ground (m).
STANDING_HEIGHT = float(C.FOOT_RADIUS - feet_in_base(C.DEFAULT_JOINT_POS)[:, 2].mean())


def standing_history(steps: int = HISTORY_STEPS) -> AbsTrajectory:
    """The Go2 standing still in the default joint pose at the origin, heading +x, all feet in contact."""
    feet = feet_in_base(C.DEFAULT_JOINT_POS) + np.array([0.0, 0.0, STANDING_HEIGHT])
    return AbsTrajectory(
        base_pos=np.tile([0.0, 0.0, STANDING_HEIGHT], (steps, 1)),
        base_rpy=np.zeros((steps, 3)),
        feet_pos=np.tile(feet, (steps, 1, 1)),
        contact=np.ones((steps, 4)),
    )


def place(history: AbsTrajectory, xy, yaw: float | None) -> AbsTrajectory:
    """Rotate about z and translate the history so its last base pose is at xy (heading yaw; None keeps it)."""
    pos, rpy = np.asarray(history.base_pos, float), np.asarray(history.base_rpy, float)
    dyaw = 0.0 if yaw is None else float(yaw) - rpy[-1, 2]
    R = rot_z2(np.asarray(dyaw))
    pivot = pos[-1, :2]
    new_pos = pos.copy()
    new_pos[:, :2] = (pos[:, :2] - pivot) @ R.T + np.asarray(xy, float)
    feet = np.asarray(history.feet_pos, float).copy()
    feet[..., :2] = (feet[..., :2] - pivot) @ R.T + np.asarray(xy, float)
    new_rpy = rpy.copy()
    new_rpy[:, 2] += dyaw
    return AbsTrajectory(new_pos, new_rpy, feet, np.asarray(history.contact, float))


def parse_start(spec: str) -> tuple[str, str | None, int | None]:
    """``standing`` or ``dataset:NAME:STEP`` -> (kind, name, step)."""
    spec = spec.strip()
    if spec == "standing":
        return "standing", None, None
    parts = spec.split(":")
    if len(parts) == 3 and parts[0] == "dataset":
        try:
            step = int(parts[2])
        except ValueError:
            step = -1
        if step < 0:
            raise UsageError(f"--start {spec!r}: STEP must be an integer >= 0 (dataset:NAME:STEP)")
        return "dataset", parts[1], step
    raise UsageError(f"--start must be 'standing' or 'dataset:NAME:STEP' (e.g. dataset:traj_00012:150), got {spec!r}")


def dataset_history(dataset_path: str | Path, name: str, step: int) -> AbsTrajectory:
    """Steps step-2 .. step of a dataset trajectory (world frame, as recorded)."""
    from stages.dataset.layout import open_dataset

    with open_dataset(dataset_path) as ds:
        names = ds.names()
        if name not in names:
            raise UsageError(f"--start: {dataset_path} has no trajectory {name!r} (it has {names[0]} ... {names[-1]})")
        traj = ds.abs_trajectory(name)
    T = traj.base_pos.shape[0]
    if not HISTORY_STEPS - 1 <= step < T:
        raise UsageError(f"--start: step {step} of {name} is outside {HISTORY_STEPS - 1}..{T - 1}")
    sl = slice(step - HISTORY_STEPS + 1, step + 1)
    return AbsTrajectory(*(np.asarray(a)[sl] for a in traj))


def make_start(spec: str, xy, yaw: float | None, dataset_path: str | Path | None = None) -> tuple[StartState, dict[str, Any]]:
    """Build the StartState for ``spec`` placed at (xy, yaw). Returns (start, description)."""
    kind, name, step = parse_start(spec)
    if kind == "standing":
        hist = standing_history()
    else:
        if dataset_path is None or not Path(dataset_path).exists():
            raise UsageError(f"--start {spec}: dataset {dataset_path} not found; make one with `gmmloco gen-dataset` "
                             "or pass --dataset PATH")
        hist = dataset_history(dataset_path, name, step)
    hist = place(hist, xy, yaw)
    info = {"start": spec, "xy": [float(v) for v in xy], "yaw": None if yaw is None else float(yaw)}
    if kind == "dataset":
        info["dataset"] = str(dataset_path)
    return start_state_from_abs(hist), info


def random_dataset_starts(dataset_path: str | Path, n: int, rng: np.random.Generator, margin: int = 50) -> list[str]:
    """n start specs ``dataset:NAME:STEP`` drawn from the dataset's validation (else all) trajectories."""
    from stages.dataset.layout import open_dataset

    with open_dataset(dataset_path) as ds:
        try:
            names = ds.names("valid") or ds.names()
        except Exception:  # noqa: BLE001 - no mask: use all
            names = ds.names()
        lengths = {nm: ds.load(nm, ("time",))["time"].shape[0] for nm in names}
    specs = []
    for _ in range(n):
        nm = names[int(rng.integers(len(names)))]
        hi = max(HISTORY_STEPS, lengths[nm] - margin)
        specs.append(f"dataset:{nm}:{int(rng.integers(HISTORY_STEPS - 1, hi))}")
    return specs


def sample_cases(scenario: Any, rng: np.random.Generator, *, starts: int, goals: int = 1,
                 dataset_path: str | Path | None = None) -> list[tuple[str, Any]]:
    """The evaluation draws of thesis 4.3 (``plan --eval``) and of ``gmmloco eval`` (one per seed).

    ``starts`` start specs (random dataset states when ``dataset_path`` is given, else ``standing``), then
    per start its xy/yaw from ``start.sample`` and ``goals`` goal sets from ``goals.sample``, in this order
    from ``rng``. Returns [(start spec, scenario with the drawn start and goals)], start-major.
    """
    specs = random_dataset_starts(dataset_path, starts, rng) if dataset_path is not None else ["standing"] * starts
    cases = []
    for spec in specs:
        sc_i = sample_start(scenario, rng)
        cases += [(spec, sample_goals(sc_i, rng)) for _ in range(goals)]
    return cases
