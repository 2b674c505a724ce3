import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from stages import artifact
from stages.errors import ArtifactError, OutputExistsError


def _write(path, kind="dataset", value=1.0, force=False, metrics=None):
    m = artifact.make_manifest(kind, config={"a": 1, "nested": {"b": [1, 2]}}, seed=7, command="test")
    with artifact.create(path, m, force=force) as w:
        w.create_dataset("x", data=np.full(3, value))
        w.manifest.metrics.update(metrics or {"score": value})
    return m


def test_manifest_fields_roundtrip(tmp_path):
    src = tmp_path / "src.h5"
    _write(src, "dataset")
    m = artifact.make_manifest("vae", config={"lr": 1e-4}, seed=3, inputs={"dataset": src}, command="gmmloco x")
    assert m.kind == "vae" and m.schema_version == artifact.SCHEMA_VERSIONS["vae"]
    assert m.seed == 3 and m.command == "gmmloco x" and m.config == {"lr": 1e-4}
    assert m.inputs[0]["sha256"] == artifact.sha256_file(src) and m.inputs[0]["kind"] == "dataset"
    assert m.inputs[0]["role"] == "dataset"
    assert m.created_at.endswith("+00:00") and m.package_version
    assert "python" in m.environment and "numpy" in m.environment
    back = artifact.Manifest.from_json(m.to_json())
    assert back == m


def test_create_and_open(tmp_path):
    p = tmp_path / "a.h5"
    _write(p, "plan", 2.0)
    with artifact.open_artifact(p, "plan") as a:
        assert a.manifest.kind == "plan" and a.manifest.metrics == {"score": 2.0}
        np.testing.assert_array_equal(a["x"][()], [2.0, 2.0, 2.0])
    with h5py.File(p) as h5:  # plain attrs for non-gmmloco tools
        assert h5.attrs["kind"] == "plan" and h5.attrs["schema_version"] == 1
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".")]  # no temp files left
    assert p.stat().st_mode & 0o044  # readable by others (mkstemp's 0600 is not kept)


def test_existing_output_needs_force(tmp_path):
    p = tmp_path / "a.h5"
    _write(p, value=1.0)
    with pytest.raises(OutputExistsError, match="--force"):
        _write(p, value=2.0)
    with artifact.open_artifact(p) as a:
        assert a["x"][0] == 1.0
    _write(p, value=3.0, force=True)
    with artifact.open_artifact(p) as a:
        assert a["x"][0] == 3.0


def test_exception_inside_block_keeps_old_file(tmp_path):
    p = tmp_path / "a.h5"
    _write(p, value=1.0)
    m = artifact.make_manifest("dataset", config={}, command="t")
    with pytest.raises(RuntimeError):
        with artifact.create(p, m, force=True) as w:
            w.create_dataset("x", data=np.zeros(3))
            raise RuntimeError("boom")
    with artifact.open_artifact(p) as a:
        assert a["x"][0] == 1.0
    assert sorted(os.listdir(tmp_path)) == ["a.h5"]


def test_killed_write_leaves_old_file_intact(tmp_path):
    p = tmp_path / "a.h5"
    _write(p, value=1.0)
    before = artifact.sha256_file(p)
    ready = tmp_path / "ready"
    script = textwrap.dedent(f"""
        import time, numpy as np
        from stages import artifact
        m = artifact.make_manifest("dataset", config={{}}, command="t")
        with artifact.create({str(p)!r}, m, force=True) as w:
            w.create_dataset("x", data=np.zeros(1_000_000))
            w.h5.flush()
            open({str(ready)!r}, "w").close()
            time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script])
    try:
        for _ in range(600):
            if ready.exists():
                break
            time.sleep(0.05)
        assert ready.exists(), "writer did not start"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        proc.kill()
    assert artifact.sha256_file(p) == before
    with artifact.open_artifact(p, "dataset") as a:
        assert a["x"][0] == 1.0


def test_wrong_kind_and_schema(tmp_path):
    p = tmp_path / "a.h5"
    _write(p, "policy")
    with pytest.raises(ArtifactError, match="is a 'policy' artifact, expected 'vae'"):
        artifact.open_artifact(p, "vae")
    with h5py.File(p, "r+") as h5:
        m = json.loads(h5.attrs[artifact.MANIFEST_ATTR])
        m["schema_version"] = 99
        h5.attrs[artifact.MANIFEST_ATTR] = json.dumps(m)
    with pytest.raises(ArtifactError, match="schema version 99.*reads version 1.*upgrade"):
        artifact.open_artifact(p, "policy")


def test_missing_corrupt_truncated_foreign(tmp_path):
    with pytest.raises(ArtifactError, match="does not exist"):
        artifact.open_artifact(tmp_path / "nope.h5")
    txt = tmp_path / "t.h5"
    txt.write_text("hello")
    with pytest.raises(ArtifactError, match="not an HDF5 file"):
        artifact.open_artifact(txt)
    good = tmp_path / "g.h5"
    _write(good)
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(good.read_bytes()[:1500])
    with pytest.raises(ArtifactError, match=str(trunc.name)):
        artifact.open_artifact(trunc)
    foreign = tmp_path / "f.h5"
    with h5py.File(foreign, "w") as h5:
        h5["x"] = 1
    with pytest.raises(ArtifactError, match="without a gmmloco manifest"):
        artifact.open_artifact(foreign)


def test_tree_roundtrip(tmp_path):
    tree = {"dense": {"kernel": np.arange(6.0).reshape(2, 3), "bias": np.zeros(3, np.float32)},
            "layers": [np.ones(2), {"w": np.int32(4)}], "none": None, "t": (np.array(1.5),)}
    p = tmp_path / "t.h5"
    m = artifact.make_manifest("vae", config={}, command="t")
    with artifact.create(p, m) as w:
        artifact.save_tree(w.h5, tree)
    with artifact.open_artifact(p, "vae") as a:
        back = artifact.load_tree(a.h5)
    np.testing.assert_array_equal(back["dense"]["kernel"], tree["dense"]["kernel"])
    assert back["dense"]["bias"].dtype == np.float32
    assert isinstance(back["layers"], list) and back["layers"][1]["w"] == 4
    assert back["none"] is None and isinstance(back["t"], tuple)


def test_check_output_unwritable(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(Exception, match="not a directory"):
        artifact.check_output(blocker / "out.h5", force=False)
