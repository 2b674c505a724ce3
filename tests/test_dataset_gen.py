"""gmmloco gen-dataset end to end: the real stack, the layout, errors, resume, determinism, Ray."""

import json

import numpy as np
import pytest

from stages.artifact import sha256_file
from stages.dataset.layout import FIELDS, open_dataset
from stages.robot import constants as C

JSON_KEYS = {"out", "trajectories", "kept", "filtered", "realtime_factor", "vel_rmse", "yaw_rate_rmse",
             "height_rmse", "slip_speed", "seconds"}
QUICK = ["--backend", "mujoco", "--duration", "1", "--workers", "1", "--set", "warmup=0.6"]


def _arrays(path):
    with open_dataset(path) as ds:
        return {n: ds.load(n) for n in ds.names()}


def _same(a, b):
    assert a.keys() == b.keys()
    for name in a:
        for field in FIELDS:
            np.testing.assert_array_equal(a[name][field], b[name][field], err_msg=f"{name}/{field}")


def test_two_trajectories_through_the_drake_stack(run_cli, tmp_path):
    out = tmp_path / "ds.h5"
    code, stdout, err = run_cli("gen-dataset", "--out", out, "-n", "2", "--duration", "3", "--workers", "1",
                                "--set", "warmup=1.5", "--json")
    assert code == 0, err
    result = json.loads(stdout)
    assert JSON_KEYS <= set(result)
    assert result["trajectories"] == 2 and result["kept"] == 2 and result["filtered"] == 0
    assert result["realtime_factor"] > 0
    with open_dataset(out) as ds:
        assert ds.fps == 50 and ds.manifest.config["backend"] == "drake"
        assert ds.names() == ["traj_00000", "traj_00001"]
        assert ds.names("train") == ["traj_00000"] and ds.names("valid") == ["traj_00001"]
        for name in ds.names():
            a = ds.load(name)
            assert set(a) == set(FIELDS)
            assert a["time"].shape == (150,)
            np.testing.assert_allclose(np.diff(a["time"]), 0.02, atol=1e-9)
            assert a["time"][0] == 0.0
            assert a["contact"].dtype == bool
            attrs = ds.attrs(name)
            assert attrs["fell"] == False and attrs["seed"] == 0  # noqa: E712
            # walking, not falling: base high, upright; feet at the foot radius while in contact
            assert a["base_pos"][:, 2].min() > 0.24
            assert np.abs(a["base_rpy"][:, :2]).max() < 0.2
            c = a["contact"]
            assert 0.35 < c.mean() < 0.9 and (~c).any(axis=0).all()  # every foot steps
            np.testing.assert_allclose(a["feet_pos"][..., 2][c], C.FOOT_RADIUS, atol=4e-3)
            assert a["feet_pos"][..., 2][~c].max() > 0.05  # swing height
            np.testing.assert_allclose(np.linalg.norm(a["base_quat"], axis=1), 1.0, atol=1e-5)
            # the command is the Table A.1 range and the trajectory's commands are recorded
            assert np.all(np.abs(a["command"][:, :2]) <= 0.35) and np.all(np.abs(a["command"][:, 2]) <= 0.8)
        rel = ds.rel("traj_00000")
        assert rel.shape == (150, 22) and np.all(np.isfinite(rel))
    code, stdout, _ = run_cli("info", out, "--kind", "dataset", "--json")
    assert code == 0 and json.loads(stdout)["metrics"]["kept"] == 2


@pytest.mark.parametrize(
    "args, message",
    [
        (["-n", "0"], "--num-trajectories"),
        (["--duration", "-1"], "--duration"),
        (["--duration", "0.011"], "multiple of 1/50"),
        (["--backend", "bullet"], "--backend"),
        (["--workers", "-2"], "--workers"),
        (["--set", "mpc.horizon=zero"], "mpc.horizon"),
    ],
)
def test_bad_input_is_a_usage_error(run_cli, tmp_path, args, message):
    out = tmp_path / "ds.h5"
    code, _, err = run_cli("gen-dataset", "--out", out, *args)
    assert code == 2 and message in err
    assert not out.exists()


def test_unwritable_output_and_existing_output(run_cli, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run_cli("gen-dataset", "--out", blocker / "ds.h5", "-n", "1", *QUICK)
    assert code == 2 and "not a directory" in err
    existing = tmp_path / "ds.h5"
    existing.write_bytes(b"precious")
    code, _, err = run_cli("gen-dataset", "--out", existing, "-n", "1", *QUICK)
    assert code == 2 and "--force" in err
    assert existing.read_bytes() == b"precious"


def test_resume_determinism_and_extension(run_cli, tmp_path, monkeypatch):
    from stages.dataset import generate, rollout
    from stages.dataset.defaults import default_config
    from stages.dataset.store import parts_dir

    a = tmp_path / "a.h5"
    code, _, err = run_cli("gen-dataset", "--out", a, "-n", "3", *QUICK)
    assert code == 0, err
    ref = _arrays(a)
    assert len(ref) == 3

    # an interrupted run leaves finished trajectories in the parts folder and no output
    b = tmp_path / "b.h5"
    cfg = default_config()
    cfg.update(num_trajectories=3, duration=1.0, workers=1, backend="mujoco", warmup=0.6)

    def stop_after_first(done, total, info):
        if done >= 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        generate.run(cfg, b, progress=stop_after_first)
    assert not b.exists() and len(list(parts_dir(b).glob("traj_*.npz"))) == 1
    code, _, err = run_cli("gen-dataset", "--out", b, "-n", "3", *QUICK)
    assert code == 2 and "--resume" in err

    calls = []
    real = rollout.simulate_trajectory

    def counting(cfg, index, *args, **kw):
        calls.append(index)
        return real(cfg, index, *args, **kw)

    monkeypatch.setattr(rollout, "simulate_trajectory", counting)
    code, _, err = run_cli("gen-dataset", "--out", b, "-n", "3", "--resume", *QUICK)
    assert code == 0, err
    assert sorted(calls) == [1, 2]  # trajectory 0 was not simulated again
    assert not parts_dir(b).exists()
    _same(ref, _arrays(b))  # same (seed, index): same trajectory, whatever the run

    # a finished dataset can be extended with --resume; a different config cannot resume it
    calls.clear()
    before = sha256_file(a)
    code, _, err = run_cli("gen-dataset", "--out", a, "-n", "4", "--resume", *QUICK)
    assert code == 0, err
    assert calls == [3]
    ext = _arrays(a)
    _same(ref, {k: ext[k] for k in ref})
    code, _, err = run_cli("gen-dataset", "--out", a, "-n", "5", "--resume", "--seed", "1", *QUICK)
    assert code == 2 and "different configuration" in err
    code, _, err = run_cli("gen-dataset", "--out", a, "-n", "2", "--resume", *QUICK)  # would drop two
    assert code == 2 and "beyond --num-trajectories" in err
    assert sha256_file(a) != before and len(_arrays(a)) == 4


def test_two_worker_processes_give_the_same_trajectories(run_cli, tmp_path):
    one, two = tmp_path / "one.h5", tmp_path / "two.h5"
    args = ["-n", "2", "--backend", "mujoco", "--duration", "1", "--set", "warmup=0.6"]
    assert run_cli("gen-dataset", "--out", one, *args, "--workers", "1")[0] == 0
    code, _, err = run_cli("gen-dataset", "--out", two, *args, "--workers", "2")
    assert code == 0, err
    _same(_arrays(one), _arrays(two))


@pytest.mark.slow
def test_ray_tasks_on_a_local_instance(run_cli, tmp_path):
    pytest.importorskip("ray")
    local, ray_out = tmp_path / "local.h5", tmp_path / "ray.h5"
    args = ["-n", "2", "--backend", "mujoco", "--duration", "1", "--set", "warmup=0.6"]
    assert run_cli("gen-dataset", "--out", local, *args, "--workers", "1")[0] == 0
    code, stdout, err = run_cli("gen-dataset", "--out", ray_out, *args, "--ray-address", "local", "--json")
    assert code == 0, err
    assert json.loads(stdout)["kept"] == 2
    _same(_arrays(local), _arrays(ray_out))


def test_example_config_file(run_cli, tmp_path):
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "datasets" / "quick-mujoco.yaml"
    out = tmp_path / "quick.h5"
    code, stdout, err = run_cli("gen-dataset", "--config", example, "--out", out, "-n", "1", "--duration", "1",
                                "--workers", "1", "--json")
    assert code == 0, err
    with open_dataset(out) as ds:
        cfg = ds.manifest.config
        assert cfg["backend"] == "mujoco" and cfg["commands"]["vel_range"] == 0.25 and cfg["num_trajectories"] == 1
        a = ds.load(ds.names()[0])
        assert np.all(np.abs(a["command"][:, :2]) <= 0.25) and a["time"].shape == (50,)


def test_unreachable_ray_cluster_is_a_usage_error(run_cli, tmp_path, monkeypatch):
    pytest.importorskip("ray")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    out = tmp_path / "ds.h5"
    code, _, err = run_cli("gen-dataset", "--out", out, "-n", "1", "--ray-address", "auto", *QUICK)
    assert code == 2 and "cannot connect to Ray" in err
    assert not out.exists() and not (tmp_path / "ds.h5.parts").exists()
