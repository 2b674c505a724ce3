"""Planned references for policy training: the thesis's suggestion (4.4, 5) to fine-tune the tracking policy
on the trajectories the planner produces, whose distribution differs from the dataset's.

:func:`load_planned` reads ``rollout`` artifacts (``gmmloco execute``, ``gmmloco eval --rollouts``: the
``/reference`` the policy tracked, step by step, MPC replans included) and ``plan`` artifacts (``gmmloco
plan``: the best trajectory), given as files or folders searched recursively (other artifact kinds in a
folder are skipped, given as a file they are an error). A reference is cut where it jumps (an MPC replan
switch: the base moves more than ``JUMP_M`` or turns more than ``JUMP_RAD`` in one step) and into pieces of
at most ``chunk_steps``; pieces shorter than ``min_steps`` are dropped. :func:`mix` repeats the planned
pieces so that they make ``share`` of the bank's references (episodes pick a reference uniformly).

Use them with ``gmmloco train-policy --references DIR`` (usually with ``--resume`` from a trained policy).
Only tuning seeds belong there: the references of the seeds a success rate is reported on must not be.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from stages import artifact, rollout
from stages.errors import ArtifactError, GmmlocoError, UsageError
from stages.policy.reference import Reference, from_abs
from stages.robot.representation import AbsTrajectory

KINDS = ("rollout", "plan")
JUMP_M = 0.05  # m of base travel in one 50 Hz step (2.5 m/s) that counts as a reference jump
JUMP_RAD = 0.15  # rad of base rotation in one step that counts as a jump


def _kind(path: Path) -> str | None:
    """The artifact kind of a file in a folder, None for a file that is no gmmloco artifact."""
    try:
        return artifact.read_manifest(path).kind
    except GmmlocoError:
        return None


def expand(paths: Sequence[str | Path]) -> list[Path]:
    """The artifact files of ``paths``: files as given (checked to exist), folders' ``*.h5`` of a
    rollout or plan kind (recursively, sorted)."""
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files += [f for f in sorted(p.rglob("*.h5")) if _kind(f) in KINDS]
        elif p.is_file():
            files.append(p)
        else:
            raise UsageError(f"--references {p}: no such file or folder")
    if not files:
        raise UsageError(f"--references {', '.join(map(str, paths))}: no rollout or plan artifacts found "
                         "(made by gmmloco execute / eval --rollouts / plan)")
    return files


def trajectories(path: Path) -> list[AbsTrajectory]:
    """The trajectory of one rollout (its tracked reference) or plan (its best) artifact."""
    kind = artifact.read_manifest(path).kind  # says what is wrong with a missing, non-HDF5 or foreign file
    if kind == "rollout":
        r = rollout.read_arrays(path, ("reference",))["reference"]
        return [AbsTrajectory(r["base_pos"], r["base_rpy"], r["feet_pos"], r["contact"])]
    if kind == "plan":
        from stages.plan.stage import read_plan

        return [read_plan(path)["best_abs"]]
    raise ArtifactError(f"{path} is a {kind!r} artifact; --references takes rollout or plan artifacts "
                        "(gmmloco execute / eval --rollouts / plan)")


def pieces(traj: AbsTrajectory, chunk_steps: int, min_steps: int) -> list[AbsTrajectory]:
    """``traj`` cut at jumps and into pieces of at most ``chunk_steps`` (pieces < ``min_steps`` dropped)."""
    pos = np.asarray(traj.base_pos, np.float64)
    rpy = np.asarray(traj.base_rpy, np.float64)
    T = pos.shape[0]
    if T < 2:
        return []
    step = np.linalg.norm(np.diff(pos, axis=0), axis=-1)
    turn = np.max(np.abs((np.diff(rpy, axis=0) + math.pi) % (2 * math.pi) - math.pi), axis=-1)
    cuts = [0, *(np.flatnonzero((step > JUMP_M) | (turn > JUMP_RAD)) + 1).tolist(), T]
    out = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        for s in range(a, b, chunk_steps):
            e = min(s + chunk_steps, b)
            if e - s >= min_steps:
                out.append(AbsTrajectory(*(np.asarray(x)[s:e] for x in traj)))
    return out


def load_planned(paths: Sequence[str | Path], chunk_steps: int = 300, min_steps: int = 50) -> tuple[list[Reference], list[str]]:
    """(references, names) of every piece of every trajectory in ``paths`` (see the module docstring)."""
    if chunk_steps < 2 or min_steps < 2 or min_steps > chunk_steps:
        raise UsageError(f"need 2 <= min_steps ({min_steps}) <= chunk_steps ({chunk_steps})")
    refs, names, files = [], [], expand(paths)
    for f in files:
        for i, traj in enumerate(trajectories(f)):
            for j, piece in enumerate(pieces(traj, chunk_steps, min_steps)):
                refs.append(from_abs(piece))
                names.append(f"{f}#{i}.{j}")
    if not refs:
        raise UsageError(f"--references: no piece of at least {min_steps} steps in {len(files)} artifact(s)")
    return refs, names


def repeats(n_dataset: int, n_planned: int, share: float) -> int:
    """How many copies of each planned reference make them ``share`` of the bank (at least 1)."""
    if not 0.0 < share < 1.0:
        raise UsageError(f"dataset.planned_share must be in (0, 1), got {share}")
    return max(1, round(share / (1.0 - share) * n_dataset / max(n_planned, 1)))


def mix(dataset_refs: Sequence[Reference], planned_refs: Sequence[Reference], share: float) -> list[Reference]:
    """The dataset's references and ``repeats`` copies of the planned ones."""
    return list(dataset_refs) + list(planned_refs) * repeats(len(dataset_refs), len(planned_refs), share)
