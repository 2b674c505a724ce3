import json

import h5py
import numpy as np

from stages import artifact


def _artifact(path, kind="dataset"):
    m = artifact.make_manifest(kind, config={"x": 1, "sub": {"y": 2.5}}, seed=0, metrics={"loss": 0.1}, command="test")
    with artifact.create(path, m) as w:
        w.create_dataset("data", data=np.zeros(3))


def test_version_and_help(run_cli):
    code, out, _ = run_cli("--version")
    assert code == 0 and out.startswith("gmmloco ")
    code, out, _ = run_cli("--help")
    assert code == 0 and "info" in out and "Exit codes" in out


def test_info_table_and_json(run_cli, tmp_path):
    p = tmp_path / "d.h5"
    _artifact(p)
    code, out, err = run_cli("info", p)
    assert code == 0, err
    assert "dataset v1" in out and "metrics.loss" in out and "config.sub.y" in out
    code, out, _ = run_cli("info", p, "--json")
    data = json.loads(out)
    assert data["kind"] == "dataset" and data["metrics"] == {"loss": 0.1} and data["seed"] == 0
    assert data["contents"]["data"].startswith("dataset (3,)")


def test_info_errors_are_one_line(run_cli, tmp_path):
    code, out, err = run_cli("info", tmp_path / "missing.h5")
    assert code == 3 and out == "" and err.strip().count("\n") == 0 and "does not exist" in err
    txt = tmp_path / "notes.txt"
    txt.write_text("not hdf5")
    code, _, err = run_cli("info", txt)
    assert code == 3 and "not an HDF5 file" in err and err.strip().count("\n") == 0
    p = tmp_path / "v.h5"
    _artifact(p, "vae")
    code, _, err = run_cli("info", p, "--kind", "dataset")
    assert code == 3 and "is a 'vae' artifact, expected 'dataset'" in err.replace("\n", " ")
    code, _, err = run_cli("info", p, "--kind", "banana")
    assert code == 2 and "--kind must be one of" in err
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as h5:
        h5["x"] = 1
    code, _, err = run_cli("info", foreign)
    assert code == 3 and "without a gmmloco manifest" in err


def test_usage_error_exit_2(run_cli):
    code, _, err = run_cli("info")
    assert code == 2 and "Missing argument" in err
    code, _, err = run_cli("no-such-command")
    assert code == 2


def test_subprocess_exit_codes(run_subprocess, tmp_path):
    code, out, err = run_subprocess("info", tmp_path / "missing.h5")
    assert code == 3 and "error:" in err and "Traceback" not in err
    code, out, err = run_subprocess("-v", "info", tmp_path / "missing.h5")
    assert code == 3 and "Traceback" in err
