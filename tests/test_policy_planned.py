"""Planned references for policy training (stages.policy.planned, train-policy --references): reading rollout
artifacts, the cuts at jumps and into pieces, the bank mix, and the CLI's errors before any training."""

import numpy as np
import pytest

from stages import artifact
from stages.errors import ArtifactError, UsageError
from stages.execute.run import ExecuteOutput
from stages.execute.scene import Rect, SceneSpec
from stages.execute.store import write_rollout
from stages.policy import planned
from stages.robot import constants as C
from stages.robot.representation import AbsTrajectory


def _walk(T, v=0.3, jump_at=None):
    """A straight walk along x at v m/s, with the standing feet, and a 0.2 m jump of the base (and feet) at
    step ``jump_at`` (an MPC replan switch)."""
    x = v * C.CONTROL_DT * np.arange(T)
    if jump_at is not None:
        x[jump_at:] += 0.2
    base = np.stack([x, np.zeros(T), np.full(T, 0.3)], -1)
    offsets = np.array([[0.19, 0.14, -0.28], [0.19, -0.14, -0.28], [-0.19, 0.14, -0.28], [-0.19, -0.14, -0.28]])
    feet = base[:, None, :] + offsets
    return AbsTrajectory(base, np.zeros((T, 3)), feet, np.ones((T, 4)))


def _rollout(path, traj):
    T = traj.base_pos.shape[0]
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
    log = {"time": np.arange(T) * C.CONTROL_DT, "qpos": np.zeros((T, 19)), "base_pos": traj.base_pos, "base_quat": quat,
           "base_rpy": traj.base_rpy, "feet_pos": traj.feet_pos, "contact": traj.contact,
           "ref_base_pos": traj.base_pos, "ref_base_rpy": traj.base_rpy, "ref_feet_pos": traj.feet_pos,
           "ref_contact": traj.contact, "collisions": np.zeros(T), "goal_index": np.zeros(T), "plan_index": np.zeros(T)}
    out = ExecuteOutput(log=log, replans=[], metrics={"mode": "mpc"}, scene=SceneSpec(step_obstacles=(Rect(1, 0, 0.2, 1),)),
                        config={}, model=None)
    write_rollout(path, out, artifact.make_manifest("rollout", config={}), {"name": "test"})
    return path


def test_pieces_cut_at_jumps_and_into_chunks():
    parts = planned.pieces(_walk(700, jump_at=400), chunk_steps=300, min_steps=60)
    # [0, 400) -> 300 + 100; [400, 700) -> 300
    assert [p.base_pos.shape[0] for p in parts] == [300, 100, 300]
    assert all(np.max(np.linalg.norm(np.diff(p.base_pos, axis=0), axis=-1)) < planned.JUMP_M for p in parts)
    assert [p.base_pos.shape[0] for p in planned.pieces(_walk(700, jump_at=400), 300, 150)] == [300, 300]
    # a yaw that wraps from +pi to -pi is no jump
    t = _walk(100)
    rpy = np.zeros((100, 3))
    rpy[:, 2] = np.where(np.arange(100) < 50, np.pi - 0.001, -np.pi + 0.001)
    assert len(planned.pieces(AbsTrajectory(t.base_pos, rpy, t.feet_pos, t.contact), 300, 50)) == 1


def test_repeats_make_the_planned_share_of_the_bank():
    assert planned.repeats(200, 20, 0.5) == 10  # 200 dataset + 200 planned
    assert planned.repeats(200, 20, 0.2) == 2  # 200 + 40 (1/6 of 240: the nearest whole number of copies)
    assert planned.repeats(10, 1000, 0.5) == 1  # never fewer than one copy
    mixed = planned.mix(["d"] * 4, ["p1", "p2"], 0.5)
    assert mixed == ["d"] * 4 + ["p1", "p2"] * 2
    for bad in (0.0, 1.0, -0.5):
        with pytest.raises(UsageError, match="planned_share"):
            planned.repeats(10, 10, bad)


def test_load_planned_reads_rollouts_from_files_and_folders(tmp_path):
    (tmp_path / "runs").mkdir()
    a = _rollout(tmp_path / "runs" / "a.h5", _walk(250))
    _rollout(tmp_path / "runs" / "b.h5", _walk(650, jump_at=320))
    (tmp_path / "runs" / "notes.h5").write_text("not an artifact")  # skipped inside a folder
    refs, names = planned.load_planned([tmp_path / "runs"], chunk_steps=300, min_steps=100)
    assert [int(r.length) for r in refs] == [250, 300, 300]  # b: [0, 320) -> 300 (+20 dropped), [320, 650) -> 300 (+30)
    assert names[0].endswith("a.h5#0.0")
    r = refs[0]
    np.testing.assert_allclose(r.base_linvel[5:-5, 0], 0.3, atol=1e-4)  # float32 in the rollout
    np.testing.assert_array_equal(r.contact, 1.0)
    # the standing feet give the standing joints back (IK)
    np.testing.assert_allclose(r.joint_pos[0], C.DEFAULT_JOINT_POS, atol=0.1)
    assert len(planned.load_planned([a])[0]) == 1


def test_load_planned_errors_are_one_line(tmp_path):
    with pytest.raises(UsageError, match="no such file or folder"):
        planned.expand([tmp_path / "missing"])
    with pytest.raises(UsageError, match="no rollout or plan artifacts found"):
        planned.expand([tmp_path])
    bad = tmp_path / "x.h5"
    bad.write_text("hello")
    with pytest.raises(ArtifactError, match="not an HDF5 file"):
        planned.load_planned([bad])
    short = _rollout(tmp_path / "short.h5", _walk(40))
    with pytest.raises(UsageError, match="no piece of at least 50 steps"):
        planned.load_planned([short])
    with pytest.raises(UsageError, match="min_steps"):
        planned.load_planned([short], chunk_steps=10, min_steps=20)


def test_train_policy_rejects_bad_references_before_training(run_cli, tmp_path, synthetic_dataset):
    out = tmp_path / "p.h5"
    code, _, err = run_cli("train-policy", "--dataset", str(synthetic_dataset), "--out", str(out),
                           "--references", str(tmp_path / "missing"), "--timesteps", "10")
    assert code == 2 and "--references" in err and "no such file or folder" in err and not out.exists()
    code, _, err = run_cli("train-policy", "--dataset", str(synthetic_dataset), "--out", str(out),
                           "--references", str(synthetic_dataset), "--timesteps", "10")
    assert code == 3 and "--references takes rollout or plan artifacts" in err and not out.exists()
    code, _, err = run_cli("train-policy", "--dataset", str(synthetic_dataset), "--out", str(out),
                           "--set", "dataset.planned_share=1", "--timesteps", "10")
    assert code == 2 and "dataset.planned_share must be in (0, 1)" in err and not out.exists()
