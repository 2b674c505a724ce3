"""Issue #38 (second reliability probe): the four classes of failures, each fixed at its root.

1. no output may replace an input or another output of the same command, nor a non-regular file;
2. artifacts with odd manifests, edited root attributes or links are refused (exit 3), ``info`` reports each;
3. scenes and numbers are validated and bounded before anything is compiled;
4. special files are named for what they are, control characters never reach the terminal, Ctrl-C exits 130.

Every CLI case fails (or is refused) before any training, planning or simulation; the one test that
needs a compile is marked ``full``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from stages import artifact
from stages.errors import ArtifactError, UsageError, printable
from tests.test_hardening import watched_script

ROOT = Path(__file__).resolve().parents[1]
ART = ROOT / "artifacts"
DS = str(ART / "dataset.h5")
TWO_GOAL = (ROOT / "examples/scenarios/two_goal.yaml").read_text()


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "unexpected" not in err and "\x1b" not in err, err
    return lines[0]


def sha(p: Path) -> str:
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def small_artifact(path: Path, kind: str = "policy", **attrs) -> Path:
    m = artifact.make_manifest(kind, config={"x": 1}, seed=0, command="test")
    with artifact.create(path, m) as w:
        w.create_dataset("params/w", data=np.arange(10.0))
        for k, v in attrs.items():
            w.h5.attrs[k] = v
    return path


def set_manifest(path: Path, value) -> None:
    with h5py.File(path, "r+") as h5:
        h5.attrs[artifact.MANIFEST_ATTR] = value


def manifest_of(path: Path) -> dict:
    with h5py.File(path, "r") as h5:
        return json.loads(h5.attrs[artifact.MANIFEST_ATTR])


# ----------------------------------------------------------------------------------------------
# 1. outputs never replace inputs, each other, or special files
# ----------------------------------------------------------------------------------------------


def test_check_io_refuses_coinciding_paths(tmp_path):
    a = tmp_path / "a.h5"
    a.write_bytes(b"data")
    os.symlink(a, tmp_path / "link.h5")
    os.link(a, tmp_path / "hard.h5")
    for alias in (a, tmp_path / "link.h5", tmp_path / "hard.h5", tmp_path / "sub" / ".." / "a.h5"):
        with pytest.raises(UsageError, match="is also the input --dataset"):
            artifact.check_io(inputs={"--dataset": a}, outputs={"--out": alias}, force=True)
    with pytest.raises(UsageError, match="are the same file"):  # two outputs, neither exists yet
        artifact.check_io(outputs={"--out": tmp_path / "x.png", "--plot": tmp_path / "x.png"})
    with pytest.raises(UsageError, match="the lock file of --out"):  # an input at an output's lock path
        artifact.check_io(inputs={"--config": tmp_path / ".o.h5.lock"}, outputs={"--out": tmp_path / "o.h5"})
    with pytest.raises(UsageError, match="lies in the runs folder"):
        artifact.check_io(inputs={"--policy": tmp_path / "e.h5.runs" / "p.h5"},
                          folders={"the runs folder": artifact.Folder(tmp_path / "e.h5.runs")})
    rollouts = artifact.Folder(tmp_path, ("seed*.h5",))  # only the names written there count
    artifact.check_io(inputs={"--policy": a}, folders={"--rollouts": rollouts})
    with pytest.raises(UsageError, match="lies in --rollouts"):
        artifact.check_io(inputs={"--policy": tmp_path / "seed00001.h5"}, folders={"--rollouts": rollouts})
    artifact.check_io(inputs={"--resume": a}, outputs={"--out": a}, same=[("--resume", "--out")])  # in place: allowed
    artifact.check_io(inputs={"--dataset": a, "--refs": [a, tmp_path / "b.h5"]}, outputs={"--out": tmp_path / "c.h5"})


@pytest.mark.parametrize("make, what", [
    (lambda p: os.mkfifo(p), "is a FIFO (named pipe)"),
    (lambda p: p.mkdir(), "is a directory"),
    (lambda p: os.symlink(p.name, p), "is a symbolic link loop"),
])
def test_a_non_regular_output_is_refused_whatever_force(tmp_path, make, what):
    p = tmp_path / "out.png"
    make(p)
    for force in (False, True):
        with pytest.raises(UsageError) as exc:
            artifact.check_output(p, force)
        assert what in str(exc.value) and "--force" not in str(exc.value)
    with pytest.raises(UsageError, match="is a character device") as exc:
        artifact.check_output("/dev/null", True)
    assert "--force" not in str(exc.value)
    dangling = tmp_path / "dangling.h5"  # a dangling link is replaced, as an absent file
    os.symlink(tmp_path / "nowhere", dangling)
    assert artifact.check_output(dangling, False) == dangling


def test_the_atomic_rename_never_replaces_a_special_file(tmp_path):
    target = tmp_path / "plot.png"
    with pytest.raises(UsageError, match="is a FIFO"):
        with artifact.atomic_path(target, force=True) as tmp:
            tmp.write_bytes(b"png")
            os.mkfifo(target)  # appears while the output is written
    assert target.is_fifo() and not list(tmp_path.glob(".plot.png.tmp-*"))


@pytest.mark.parametrize("args, keep, shown", [
    (["train-vae", "--model", "autoregressive", "--dataset", "X.h5", "--out", "X.h5", "--force", "--epochs", "1"], "X.h5",
     "--out X.h5 is also the input --dataset X.h5"),
    (["train-policy", "--dataset", "X.h5", "--out", "p.h5", "--plot", "X.h5"], "X.h5", "is also the input --dataset"),
    (["train-policy", "--dataset", "X.h5", "--out", "p.h5", "--config", "p_curves.png"], None,
     "the curve plot (<out>_curves.png) p_curves.png is also the input --config"),
    (["gen-dataset", "--out", "c.yaml", "--config", "c.yaml", "--force", "-n", "1"], "c.yaml", "is also the input --config"),
    (["plan", "--replot", "P.h5", "--plot", "P.h5", "--force"], "P.h5", "--plot P.h5 is also the input --replot P.h5"),
    (["plan", "--scenario", "s.yaml", "--out", "s.yaml", "--force"], "s.yaml", "--out s.yaml is also the input --scenario"),
    (["plan", "--scenario", "two_goal", "--out", "o.h5", "--plot", "o.h5"], None, "are the same file"),
    (["plan", "--scenario", "two_goal", "--out", "q.h5", "--dataset", "X.h5", "--plot", "X.h5", "--force"], "X.h5",
     "is also the input --dataset"),
    (["execute", "--scenario", "two_goal", "--plan", "P.h5", "--plot", "P.h5", "--force"], "P.h5",
     "--plot P.h5 is also the input --plan P.h5"),
    (["execute", "--scenario", "two_goal", "--plan", "P.h5", "--out", "r.png"], None,
     "--out r.png and the top-view plot"),
    (["execute", "--scenario", "two_goal", "--plan", "P.h5", "--out", "r-errors.png", "--plot", "r.png"], None,
     "are the same file"),
    (["execute", "--scenario", "two_goal", "--plan", "P.h5", "--out", "r.h5", "--video", "P.h5", "--force"], "P.h5",
     "--video P.h5 is also the input --plan"),
    (["eval", "--scenario", "two_goal", "--seeds", "0", "--out", "e.md"], None, "--out e.md and the summary"),
    (["eval", "--scenario", "two_goal", "--seeds", "0", "--out", "e.png"], None, "the grid plot (--out with .png)"),
    (["eval", "--scenario", "two_goal", "--seeds", "0", "--out", "c.h5", "--config", "c.md", "--force"], "c.md",
     "the summary (--out with .md) c.md is also the input --config c.md"),
    (["eval", "--scenario", "two_goal", "--seeds", "0", "--out", "e.h5", "--policy", "e.h5.runs/p.h5"], None,
     "lies in the finished-runs folder"),
    (["eval", "--scenario", "two_goal", "--seeds", "0", "--out", "e.h5", "--rollouts", ".", "--policy",
      "seed00000.h5"], None, "lies in --rollouts"),
    (["eval", "--scenario", "two_goal", "--seeds", "0", "--write-scene", ".", "--scenes-only", "--config",
      "two_goal-seed000.yaml"], "two_goal-seed000.yaml", "lies in --write-scene"),
])
def test_no_command_writes_over_its_inputs_or_its_own_outputs(run_cli, tmp_path, args, keep, shown):
    shutil.copy(ART / "vae-spline.h5", "X.h5")  # any artifact stands in for the dataset: refused before reading it
    Path("P.h5").write_bytes(b"stands in for a plan; refused before it is read")
    Path("s.yaml").write_text(TWO_GOAL)
    Path("c.yaml").write_text("seed: 1\n")
    Path("c.md").write_text("seed: 1\n")
    Path("p_curves.png").write_text("seed: 1\n")
    Path("two_goal-seed000.yaml").write_text("seed: 1\n")
    Path("seed00000.h5").write_bytes(b"x")
    Path("e.h5.runs").mkdir()
    Path("e.h5.runs/p.h5").write_bytes(b"x")
    before = {p: sha(p) for p in tmp_path.rglob("*") if p.is_file()}
    code, _, err = run_cli(*args)
    line = one_error_line(err)
    assert code == 2, err
    if shown is not None:
        assert shown in line
    if keep is not None:
        assert keep in line
    after = {p: sha(p) for p in tmp_path.rglob("*") if p.is_file()}
    assert after == before  # nothing written, nothing replaced, no lock or temporary file left


def test_train_vae_plots_folder_may_not_hold_its_dataset(run_cli, tmp_path):
    (tmp_path / "plots").mkdir()
    shutil.copy(ART / "vae-spline.h5", tmp_path / "plots" / "metrics.json")
    code, _, err = run_cli("train-vae", "--model", "spline", "--dataset", "plots/metrics.json", "--out", "v.h5",
                           "--plots", "plots", "--force")
    assert code == 2 and "the input --dataset plots/metrics.json lies in --plots plots" in one_error_line(err)


@pytest.mark.parametrize("target", ["dev", "fifo", "/dev/full"])
def test_special_outputs_are_refused_and_kept(run_cli, tmp_path, target):
    os.mkfifo("fifo")
    if os.geteuid() == 0:  # a character device of our own (the probe's mknod case)
        os.mknod("dev", 0o666 | 0o020000, os.makedev(1, 3))
    else:
        os.symlink("/dev/null", "dev")
    for extra in ([], ["--force"]):
        code, _, err = run_cli("plan", "--scenario", "two_goal", "--out", target, *extra)
        line = one_error_line(err)
        assert code == 2 and "not a regular file" in line and "--force" not in line
    assert Path("fifo").is_fifo() and Path("dev").is_char_device()


# ----------------------------------------------------------------------------------------------
# 2. manifests, root attributes and links
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("change, shown", [
    (lambda m: m.update(schema_version="1"), "'schema_version' must be an integer, got a string"),
    (lambda m: m.update(schema_version=True), "'schema_version' must be an integer, got a boolean"),
    (lambda m: m.update(kind=["policy"]), "'kind' must be a string, got a list"),
    (lambda m: m.update(payload="sha"), "'payload' must be an object or null, got a string"),
    (lambda m: m.update(metrics=[1]), "'metrics' must be an object, got a list"),
    (lambda m: m.update(config=None), "'config' must be an object, got null"),
    (lambda m: m.pop("command"), "lacks 'command'"),
    (lambda m: m["inputs"].append({"role": "dataset", "path": "d.h5"}), "inputs[0] lacks 'sha256'"),
    (lambda m: m["inputs"].append({"role": 1, "path": "d.h5", "sha256": "0"}), "inputs[0] 'role' must be a string"),
    (lambda m: m["inputs"].append("d.h5"), "inputs[0] must be an object, got a string"),
    (lambda m: m["payload"].update(datasets="1"), "payload 'datasets' must be an integer"),
    (lambda m: m["payload"]["entries"].update({"params/w": 5}), "payload entries 'params/w' must be a sha256 string"),
    (lambda m: m["metrics"].update(deep=json.loads("[" * 200 + "]" * 200)), "nested more than 100 levels"),
])
def test_odd_manifests_are_exit_3(run_cli, tmp_path, change, shown):
    p = small_artifact(tmp_path / "a.h5")
    m = manifest_of(p)
    change(m)
    set_manifest(p, json.dumps(m))
    with pytest.raises(ArtifactError, match="corrupt manifest"):
        artifact.open_artifact(p)
    for args in (["info", p], ["info", "--verify", p], ["info", "--kind", "policy", p]):
        code, _, err = run_cli(*args)
        assert code == 3 and shown in one_error_line(err), err


@pytest.mark.parametrize("value, shown", [
    (np.arange(5), "it is a (5,) int64 value, not a JSON string"),
    (np.int64(3), "int64 value, not a JSON string"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ("{not json", "corrupt manifest"),
    ("[1, 2]", "it is a list, not a JSON object"),
])
def test_manifests_that_are_not_json_objects_are_exit_3(run_cli, tmp_path, value, shown):
    p = small_artifact(tmp_path / "a.h5")
    set_manifest(p, value)
    code, _, err = run_cli("info", p)
    assert code == 3 and shown in one_error_line(err)


def test_root_attributes_are_covered_by_the_checksums(run_cli, tmp_path):
    p = small_artifact(tmp_path / "a.h5", model_config=json.dumps({"latent_dim": 16}))
    record = manifest_of(p)["payload"]["attributes"]
    assert set(record) == {"kind", "schema_version", "model_config"}
    code, out, _ = run_cli("info", "--verify", p)
    assert code == 0 and "1 datasets verified, 3 root attributes verified" in out
    for edit, shown in ((lambda h5: h5.attrs.__setitem__("model_config", json.dumps({"latent_dim": 8})),
                         "root attribute 'model_config' does not match its checksum"),
                        (lambda h5: h5.attrs.__setitem__("extra", 1), "root attribute 'extra' that its manifest does not list"),
                        (lambda h5: h5.attrs.__delitem__("model_config"), "lacks the root attribute 'model_config'")):
        q = tmp_path / "edited.h5"
        shutil.copy(p, q)
        with h5py.File(q, "r+") as h5:
            edit(h5)
        code, _, err = run_cli("info", "--verify", q)
        assert code == 3 and shown in one_error_line(err)
        with pytest.raises(ArtifactError, match="root attribute"):
            artifact.open_artifact(q)  # also at every open, not only with --verify


def test_add_payload_checksums_also_covers_the_root_attributes(tmp_path):
    p = small_artifact(tmp_path / "a.h5", model_config="{}")
    m = manifest_of(p)
    m.pop("payload")
    set_manifest(p, json.dumps(m))
    record = artifact.add_payload_checksums(p)
    assert set(record["attributes"]) == {"kind", "schema_version", "model_config"}
    with h5py.File(p, "r") as h5:
        assert artifact.verify_attributes(h5, artifact.read_manifest(p), p) == 3


def _spline_copy(tmp_path: Path, edit) -> Path:
    q = tmp_path / "vae.h5"
    shutil.copy(ART / "vae-spline.h5", q)
    with h5py.File(q, "r+") as h5:
        edit(h5)
    return q


def test_an_edited_model_config_is_refused_before_flax(run_cli, tmp_path):
    def latent(h5):
        mc = json.loads(h5.attrs["model_config"])
        mc["latent_dim"] = 12
        h5.attrs["model_config"] = json.dumps(mc)

    q = _spline_copy(tmp_path, latent)  # a shipped VAE: its model_id covers model_config
    for args in (["info", "--verify", q], ["plan", "--scenario", "two_goal", "--vae", q, "--out", "p.h5"],
                 ["eval-vae", q, "--dataset", DS, "--plots", "pl"]):
        code, _, err = run_cli(*args)
        assert code == 3 and "do not match its model_id" in one_error_line(err)
    assert not Path("p.h5").exists()


def test_a_model_config_that_does_not_fit_the_params_is_named(tmp_path):
    from stages.vae import kinds
    from stages.vae.store import model_id, read_vae

    stored = read_vae(ART / "vae-spline.h5")
    for change, shown in ((dict(latent_dim=12), "does not match its parameters: params['contact_decoder']"),
                          (dict(steps="25"), "must be an integer"), (dict(bogus=1), "unknown key 'bogus'"),
                          (dict(latent_dim=-3), "describes no valid spline network")):
        bad = {**stored, "model_config": {**stored["model_config"], **change}}
        with pytest.raises(ArtifactError, match=shown.replace("[", r"\[")):
            kinds.check_stored(bad)
    kinds.check_stored(stored)
    # the same edit with a consistent model_id (as a newly trained file would have it): still refused at read
    mc = {**stored["model_config"], "decoder_hidden": [32, 64, 256, 128]}
    mid = model_id("spline", mc, stored["params"], {**stored["norm"], **stored["stats"]})

    def consistent(h5):
        h5.attrs["model_config"] = json.dumps(mc)
        h5.attrs["model_id"] = mid
        m = json.loads(h5.attrs[artifact.MANIFEST_ATTR])
        m["payload"] = None  # no checksums: only the shape check is left to catch it
        h5.attrs[artifact.MANIFEST_ATTR] = json.dumps(m)

    with pytest.raises(ArtifactError, match="does not match its parameters"):
        read_vae(_spline_copy(tmp_path, consistent))


@pytest.mark.parametrize("value, shown", [
    ("{latent_dim: 10", "attribute 'model_config' is not valid JSON"),
    (np.arange(3), "attribute 'model_config' is a int64 value, not JSON text"),
    ("[1, 2]", "model_config is not a mapping"),
])
def test_a_model_config_that_is_not_json_is_exit_3(run_cli, tmp_path, value, shown):
    q = _spline_copy(tmp_path, lambda h5: h5.attrs.__setitem__("model_config", value))
    for args in (["info", "--verify", q], ["plan", "--scenario", "two_goal", "--vae", q, "--out", "p.h5"]):
        code, _, err = run_cli(*args)
        line = one_error_line(err)
        assert code == 3 and (shown in line or "do not match its model_id" in line), line


@pytest.mark.parametrize("make, shown", [
    (lambda h5, d: h5.__setitem__("extra", h5py.ExternalLink(str(d / "other.h5"), "/x")), "an external link (to "),
    (lambda h5, d: h5.__setitem__("ghost", h5py.SoftLink("/no/such")), "a soft link (to /no/such, which does not exist)"),
    (lambda h5, d: h5.__setitem__("alias", h5py.SoftLink("/params/w")), "a soft link (to /params/w)"),
    (lambda h5, d: h5["params"].__setitem__("ext", h5py.ExternalLink("missing.h5", "/y")), "'params/ext', an external link"),
])
def test_links_other_than_hard_links_are_refused(run_cli, tmp_path, make, shown):
    with h5py.File(tmp_path / "other.h5", "w") as h5:
        h5["x"] = np.arange(3)
    p = small_artifact(tmp_path / "a.h5")
    with h5py.File(p, "r+") as h5:
        make(h5, tmp_path)
    for args in (["info", "--verify", p], ["info", p]):
        code, _, err = run_cli(*args)
        assert code == 3 and shown in one_error_line(err)
    with pytest.raises(ArtifactError, match="hard links only"):
        artifact.open_artifact(p)


def test_a_second_hard_link_to_a_dataset_is_unlisted(tmp_path):
    p = small_artifact(tmp_path / "a.h5")
    with h5py.File(p, "r+") as h5:
        h5["copy"] = h5["params/w"]  # a hard link: the same data under a name the manifest does not list
    with pytest.raises(ArtifactError, match="holds 'copy', which its manifest does not list"):
        artifact.open_artifact(p)


def test_attributes_outside_the_checksums_that_readers_choke_on_are_exit_3(run_cli, tmp_path, synthetic_dataset):
    ds = tmp_path / "d.h5"
    shutil.copy(synthetic_dataset, ds)
    with h5py.File(ds, "r+") as h5:
        h5.attrs["fps"] = "fifty"  # written by this gmmloco: its checksums cover the root attributes
    code, _, err = run_cli("eval-policy", "--policy", ART / "policy.h5", "--dataset", ds)
    assert code == 3 and "root attribute 'fps' does not match its checksum" in one_error_line(err)
    old = tmp_path / "old.h5"  # an artifact from before the attribute checksums: the reader's own error is exit 3
    shutil.copy(synthetic_dataset, old)
    with h5py.File(old, "r+") as h5:
        m = json.loads(h5.attrs[artifact.MANIFEST_ATTR])
        m["payload"].pop("attributes", None)
        h5.attrs[artifact.MANIFEST_ATTR] = json.dumps(m)
        h5.attrs["fps"] = "fifty"
    with pytest.raises(ArtifactError, match=r"old.h5 cannot be read as a dataset artifact \(ValueError"):
        from stages.dataset.layout import open_dataset

        open_dataset(old)
    code, _, err = run_cli("eval-policy", "--policy", ART / "policy.h5", "--dataset", old)
    assert code == 3 and "cannot be read as a dataset artifact" in one_error_line(err)
    p = small_artifact(tmp_path / "a.h5")
    with pytest.raises(ArtifactError, match="cannot be read as a policy artifact .KeyError"):
        with artifact.open_artifact(p) as a:
            a.h5.attrs["missing"]  # any reader's KeyError inside the block


def test_info_reports_every_file(run_cli, tmp_path):
    good, other = small_artifact(tmp_path / "good.h5"), small_artifact(tmp_path / "other.h5", kind="plan")
    bad = small_artifact(tmp_path / "bad.h5")
    set_manifest(bad, np.arange(4))
    dangling = small_artifact(tmp_path / "dangling.h5")
    with h5py.File(dangling, "r+") as h5:
        h5["ghost"] = h5py.SoftLink("/nowhere")
    for verify in ([], ["--verify"]):
        code, out, err = run_cli("info", *verify, good, bad, dangling, tmp_path / "none.h5", other)
        assert code == 3 and "good.h5" in out and "other.h5" in out, out + err
        errors = [line for line in err.splitlines() if line.startswith("error:")]
        assert len(errors) == 3 and "bad.h5" in errors[0] and "dangling.h5" in errors[1] and "none.h5" in errors[2]
    code, out, _ = run_cli("info", "--json", good, bad, other)
    rows = json.loads(out)["artifacts"]
    assert code == 3 and [r.get("exit_code") for r in rows] == [None, 3, None] and rows[2]["kind"] == "plan"


def test_shipped_artifacts_still_open_and_verify(run_cli):
    code, out, err = run_cli("info", "--verify", *(ART / n for n in ("policy.h5", "vae-ar.h5", "vae-spline.h5")))
    assert code == 0, err
    assert out.count("root attributes not covered") == 3 and "model_id, which covers model_config, checked" in out
    for name in ("dataset.h5", "vae-ar-nocontact.h5"):
        artifact.open_artifact(ART / name).close()


# ----------------------------------------------------------------------------------------------
# 3. scenes and numbers
# ----------------------------------------------------------------------------------------------


def _scene(tmp_path: Path, text: str, name: str = "s.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, shown", [
    ("name: s\ngoals: {end: [2, 0]}\nobstacles: {circles: [{center: [0, 0], radius: 0.3}]}\n",
     "'start.xy' (0, 0) lies inside obstacles.circles[0] (an obstacle)"),
    ("name: s\ngoals: {end: [2, 0]}\nstep_obstacles: {rectangles: [{center: [0, 0], size: [0.2, 0.2]}]}\n",
     "'start.xy' (0, 0) lies inside step_obstacles.rectangles[0] (a hole)"),
    ("name: s\ngoals: {end: [2, 0]}\nstep_obstacles: {circles: [{center: [0.2, 0.14], radius: 0.05}]}\n",
     "the standing robot's feet (up to 0.24 m from the base) reach into step_obstacles.circles[0]"),
    ("name: s\ngoals: {end: [2, 0]}\nstart: {xy: [0.85, 0.45]}\nstep_obstacles: {checkerboard: {center: [1, 0], cell: 0.3, "
     "rows: 4, cols: 4}}\n", "a step_obstacles.checkerboard hole"),
    ("name: s\ngoals: {sequence: []}\n", "'goals.sequence' is empty"),
    ("name: s\n", "'goals' has no goal"),
    ("name: s\ngoals: {mid: [1, 0]}\n", "(goals.mid is a goal on the way to goals.end)"),
    ("name: s\ngoals: {sample: {mid: {x: [0, 1], y: [0, 1]}}}\n", "'goals' has no goal"),
    ("name: s\ngoals: {end: [2, 0], mid: [1, 0]}\nobstacles: {rectangles: [{center: [1, 0], size: [0.4, 0.4], yaw: 0.5}]}\n",
     "'goals.mid' (1, 0) lies inside obstacles.rectangles[0]"),
    ("name: s\ngoals: {end: [2, 0]}\nstep_obstacles: {circles: [{center: [2, 0], radius: 0.5}]}\n",
     "'goals.end' (2, 0) lies more than 0.24 m inside step_obstacles.circles[0]"),
    ("name: s\nstart: {xy: [1.0e308, 0]}\ngoals: {end: [2, 0]}\n", "'start.xy[0]' must be in [-100, 100]"),
    ("name: s\ngoals: {end: [2, -1.0e9]}\n", "'goals.end[1]' must be in [-100, 100]"),
    ("name: s\ngoals: {end: [2, 0]}\nobstacles: {circles: [{center: [5, 5], radius: 1.0e9}]}\n", "radius' must be in [0, 100]"),
    ("name: s\ngoals: {end: [2, 0]}\nobstacles: {rectangles: [{center: [5, 5], size: [1, 1.0e9]}]}\n", "size[1]' must be in [0, 200]"),
    ("name: s\ngoals: {end: [2, 0]}\nstep_obstacles: {checkerboard: {center: [5, 5], cell: 0.1, rows: 100000, cols: 100000}}\n",
     "has 100000 x 100000 = 10,000,000,000 cells, more than 2000"),
    ("name: s\ngoals: {end: [2, 0]}\nstep_obstacles: {checkerboard: {center: [5, 5], cell: 50, rows: 10, cols: 10}}\n",
     "larger than the workspace"),
    ("name: s\ngoals: {sample: {sequence: {count: 1000}}}\n", "'goals.sample.sequence.count' must be an integer in [1, 32]"),
    ("name: s\ngoals: {sequence: [" + ", ".join(["[1, 1]"] * 40) + "]}\n", "holds 40 goals, more than 32"),
    ("name: s\ngoals: {end: [2, 0], sample: {end: {x: [0, 1.0e6], y: [0, 1]}}}\n", "'goals.sample.end.x[1]' must be in"),
    ("name: s\niterations: 1e23\ngoals: {end: [2, 0]}\n", "'iterations' must be an integer >= 1, got 1e+23"),
    ("name: s\niterations: 10000000\ngoals: {end: [2, 0]}\n", "'iterations' must be an integer in [1, 100000]"),
    ("name: s\nhorizon_s: 1000\ngoals: {end: [2, 0]}\n", "'horizon_s' must be in [0, 60]"),
    ("name: s\nmpc: {duration_s: 1.0e9}\ngoals: {end: [2, 0]}\n", "'mpc.duration_s' must be in [0, 3600]"),
    ("name: s\ngoals: {end: [2, 0]}\nobstacles: {circles: [" + ", ".join(["{center: [9, 9], radius: 0.1}"] * 1001) + "]}\n",
     "holds 1001 shapes, more than 1000"),
    ("name: s\ngoals: &g {end: [1, 0], sequence: [*g]}\n", "an alias refers to a node that contains it (a cycle)"),
    ("name: s\ngoals: {end: [1, 0]}\ngoals: {end: [5, 5]}\n", "duplicate key 'goals'"),
    ("name: s\ngoals: {end: [1, 0], end: [2, 0]}\n", "duplicate key 'end'"),
])
def test_bad_scenes_are_exit_2_before_anything_runs(run_cli, tmp_path, text, shown):
    sc = _scene(tmp_path, text)
    for args in (["plan", "--scenario", sc, "--vae", "/nonexistent/v.h5"],  # refused before the VAE is looked at
                 ["execute", "--mpc", "--scenario", sc, "--policy", "/nonexistent/p.h5"],
                 ["eval", "--scenario", sc, "--seeds", "0", "--out", tmp_path / "e.h5"]):
        code, _, err = run_cli(*args)
        assert code == 2 and shown in one_error_line(err), (args[0], err)
    assert not (tmp_path / "e.h5").exists() and not list(tmp_path.glob(".*lock"))


def test_json_duplicates_and_yaml_bombs_are_refused(run_cli, tmp_path):
    _scene(tmp_path, '{"name": "s", "name": "t", "goals": {"end": [1, 0]}}', "s.json")
    code, _, err = run_cli("plan", "--scenario", tmp_path / "s.json")
    assert code == 2 and "is not valid JSON: duplicate key 'name'" in one_error_line(err)
    bomb = "a: &a [1,1,1,1,1,1,1,1,1,1]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 10)}]\n" for p, c in zip("abcdef", "bcdefg", strict=True))
    _scene(tmp_path, bomb, "bomb.yaml")
    t0 = time.monotonic()
    code, _, err = run_cli("plan", "--scenario", "two_goal", "--config", tmp_path / "bomb.yaml")
    assert code == 2 and "more than 1,000,000 values (aliases counted in full)" in one_error_line(err)
    assert time.monotonic() - t0 < 60  # refused from the node graph, never expanded
    code, _, err = run_cli("plan", "--scenario", "two_goal", "--set", "weights=&x [*x]")
    assert code == 2 and "a cycle" in one_error_line(err)


@pytest.mark.parametrize("args, shown", [
    (["plan", "--scenario", "two_goal", "--set", "iterations=1e23"], "iterations must be an integer in [1, 100000]"),
    (["plan", "--scenario", "two_goal", "--samples", "100000000"], "--samples must be an integer in [2, 10000]"),
    (["plan", "--scenario", "two_goal", "--set", "samples=5000", "--set", "components=50"], "components x samples x horizon"),
    (["plan", "--scenario", "two_goal", "--set", "polish.steps=1e23"], "the steps at most 100000"),
    (["plan", "--scenario", "two_goal", "--seed", "99999999999999999999"], "--seed must be an integer in [0, 4294967295]"),
    (["plan", "--scenario", "two_goal", "--set", "seed=4294967296"], "seed must be an integer in [0, 4294967295]"),
    (["execute", "--scenario", "two_goal", "--seed", "99999999999999999999"], "seed (--seed) must be an integer in [0, 4294967295]"),
    (["execute", "--scenario", "two_goal", "--duration", "0"], "--duration must be in (0, 3600]"),
    (["execute", "--mpc", "--scenario", "two_goal_mpc", "--duration", "0"], "--duration must be in (0, 3600]"),
    (["execute", "--mpc", "--scenario", "two_goal_mpc", "--set", "mpc.iterations=1e23"], "mpc.iterations must be in [1, 100000]"),
    (["eval", "--scenario", "two_goal", "--seeds", "99999999999999999999"], "seeds are integers in [0, 4294967295]"),
    (["eval", "--scenario", "two_goal", "--duration", "0"], "--duration must be > 0"),
    (["train-vae", "--model", "spline", "--dataset", DS, "--out", "v.h5", "--seed", "99999999999999999999"], "--seed"),
    (["train-policy", "--dataset", DS, "--out", "p.h5", "--seed", "99999999999999999999"], "--seed"),
    (["eval-policy", "--policy", "x.h5", "--dataset", DS, "--seed", "99999999999999999999"], "--seed"),
    (["gen-dataset", "--out", "d.h5", "--seed", "99999999999999999999"], "'seed' must be an integer in [0, 4294967295]"),
])
def test_numbers_are_bounded(run_cli, args, shown):
    code, _, err = run_cli(*args)
    assert code == 2 and shown in one_error_line(err)


def test_every_builtin_and_generated_scene_validates():
    from stages.eval import families as F
    from stages.plan.scenario import check_scene, list_scenarios, parse_scenario
    from stages.plan.start import sample_cases

    scenarios = list_scenarios()  # built-ins pass check_scene as they load
    assert len(scenarios) >= 7
    for sc in scenarios:
        for seed in range(120):  # sampled starts and goals are checked after each draw
            sample_cases(sc, np.random.default_rng(seed), starts=1, goals=1)
    for name in F.FAMILIES:
        for seed in range(120):
            check_scene(parse_scenario(F.generate(name, seed), f"{name} {seed}"))


def test_sampled_scenes_are_checked_after_each_draw(tmp_path):
    from stages.plan.scenario import load_scenario_file
    from stages.plan.start import sample_cases

    hole = _scene(tmp_path, "name: s\ngoals: {end: [3, 0], sample: {end: {x: [2.9, 3.1], y: [-0.1, 0.1]}}}\n"
                            "step_obstacles: {circles: [{center: [3, 0], radius: 1.0}]}\n")
    with pytest.raises(UsageError, match="lies more than 0.24 m inside step_obstacles.circles"):
        load_scenario_file(hole)  # the file's own goal
    sampled = _scene(tmp_path, "name: s\ngoals: {sample: {end: {x: [2.9, 3.1], y: [-0.1, 0.1]}}}\n"
                               "step_obstacles: {circles: [{center: [3, 0], radius: 1.0}]}\n", "t.yaml")
    sc = load_scenario_file(sampled)  # no goal in the file: passes, every draw is checked
    with pytest.raises(UsageError, match="'goals.end' .* lies more than 0.24 m inside"):
        sample_cases(sc, np.random.default_rng(0), starts=1, goals=1)
    start = _scene(tmp_path, "name: s\nstart: {sample: {x: [0.9, 1.1]}}\ngoals: {end: [3, 0]}\n"
                             "obstacles: {circles: [{center: [1, 0], radius: 0.3}]}\n", "u.yaml")
    with pytest.raises(UsageError, match="'start.xy' .* lies inside obstacles.circles"):
        sample_cases(load_scenario_file(start), np.random.default_rng(0), starts=1, goals=1)


def test_many_sampled_goals_are_quick():
    from stages.plan.scenario import parse_scenario, sample_goals

    sc = parse_scenario({"name": "s", "goals": {"sample": {"sequence": {"count": 32, "max_total": 3.0, "min_leg": 0.5}}}})
    t0 = time.monotonic()
    with pytest.raises(UsageError, match="cannot sample 32 goals"):  # infeasible: 10 000 tries, then a clear error
        sample_goals(sc, np.random.default_rng(0))
    assert time.monotonic() - t0 < 120


def test_a_plan_for_another_scene_is_refused():
    from stages.execute.stage import check_plan_scene
    from stages.plan.scenario import load_scenario

    two_goal = load_scenario("two_goal")
    plan = {"scenario": two_goal.raw}
    check_plan_scene(plan, two_goal, "P.h5")
    with pytest.raises(ArtifactError, match="P.h5 was planned for scenario '2 Goal', not for 'Slalom'.*goals, obstacles"):
        check_plan_scene(plan, load_scenario("slalom"), "P.h5")
    moved = {**two_goal.raw, "goals": {**two_goal.raw["goals"], "end": [1.3, -0.2]}}
    with pytest.raises(ArtifactError, match="their goals differ"):
        check_plan_scene({"scenario": moved}, two_goal, "P.h5")
    renamed = {**two_goal.raw, "name": "copy", "description": "same scene"}  # the name alone does not matter
    check_plan_scene({"scenario": renamed}, two_goal, "P.h5")


# ----------------------------------------------------------------------------------------------
# 4. special files, control characters, Ctrl-C
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("option, target, shown", [
    ("--scenario", "/dev/null", "scenario /dev/null is a character device, not a YAML/JSON file"),
    ("--scenario", "fifo", "scenario fifo is a FIFO (named pipe)"),
    ("--scenario", "loop", "scenario loop is a symbolic link loop"),
    ("--scenario", "dangling.yaml", "is a dangling symbolic link (to nowhere.yaml)"),
    ("--scenario", "loop/x.yaml", "goes through a symbolic link loop"),
    ("--config", "/dev/stdin", "config file /dev/stdin is a"),
    ("--config", "fifo", "config file fifo is a FIFO (named pipe)"),
    ("--config", "loop", "config file loop is a symbolic link loop"),
    ("--vae", "fifo", "fifo is a FIFO (named pipe), not an artifact file"),
    ("--vae", "loop", "loop is a symbolic link loop, not an artifact file"),
    ("--vae", "/dev/zero", "/dev/zero is a character device, not an artifact file"),
])
def test_special_inputs_are_named_for_what_they_are(run_cli, tmp_path, option, target, shown):
    os.mkfifo("fifo")
    os.symlink("loop", "loop")
    os.symlink("nowhere.yaml", "dangling.yaml")
    args = ["plan", "--out", "p.h5", option, target] + ([] if option == "--scenario" else ["--scenario", "two_goal"])
    code, _, err = run_cli(*args)
    line = one_error_line(err)
    assert code in (2, 3) and shown in line and "is a directory" not in line and "does not exist" not in line


def test_special_artifact_inputs_are_never_opened(run_cli, tmp_path):
    os.mkfifo("fifo")  # opening it would block the test forever
    for args in (["info", "fifo"], ["train-vae", "--model", "spline", "--dataset", "fifo", "--out", "v.h5"],
                 ["eval-policy", "--policy", "fifo", "--dataset", DS], ["execute", "--scenario", "two_goal", "--plan", "fifo"]):
        code, _, err = run_cli(*args)
        assert code == 3 and "fifo is a FIFO (named pipe)" in one_error_line(err), args


def test_printable_escapes_control_characters():
    assert printable("a\x1b[2Jb\x07c\nd\te\u202ef\x9b") == "a\\e[2Jb\\x07c\\nd\\te\\u202ef\\x9b"
    assert printable("line 1\nline\x1b 2", newlines=True) == "line 1\nline\\e 2"
    assert printable("plain [red]text[/red] ü") == "plain [red]text[/red] ü"


def test_escape_codes_from_files_and_arguments_never_reach_the_terminal(run_cli, tmp_path):
    esc = "\x1b[2J\x1b[31mFAKE-OK\x1b[0m"
    sc = _scene(tmp_path, TWO_GOAL + f'"{esc}": 1\n'.replace("\x1b", "\\e"))
    code, _, err = run_cli("plan", "--scenario", sc)
    assert code == 2 and "'\\e[2J\\e[31mFAKE-OK\\e[0m' is not a known key" in one_error_line(err)
    code, _, err = run_cli("plan", "--scenario", "two_goal", "--set", f"{esc}=1")
    assert code == 2 and "[2J" in one_error_line(err)  # shown as repr: \x1b[2J
    code, _, err = run_cli("plan", "--scenario", f"{esc}.yaml")
    assert code == 2 and "\\e[31mFAKE-OK" in one_error_line(err)
    code, _, err = run_cli("plan", f"--{esc}")  # click's own usage error
    assert code == 2 and "\x1b" not in err and "No such option" in err and "[2J" in err
    p = small_artifact(tmp_path / "a.h5")
    m = manifest_of(p)
    m.update(command=f"gmmloco {esc} \u202eevil", config={f"k{esc}": f"v{esc}"}, metrics={"n": "\x07bell"})
    set_manifest(p, json.dumps(m))
    for args in (["info", p], ["info", "--verify", p]):
        code, out, err = run_cli(*args)
        assert code == 0 and "\x1b" not in out + err and "\u202e" not in out and "\x07" not in out
    code, out, _ = run_cli("info", p)
    assert "\\e[31mFAKE-OK" in out and "\\u202eevil" in out and "k\\e[2J" in out and "\\x07bell" in out
    code, out, _ = run_cli("info", "--json", p)
    assert json.loads(out)["command"] == m["command"]  # JSON keeps the value, escaped as JSON


def test_logs_warnings_and_tables_escape_control_characters(capsys):
    from gmmloco_cli.common import emit, log, progress, warn

    log("note \x1b[2J")
    warn("goal \x1b[31m")
    emit({"out": "a\x1b[0m.h5", "k\x07": 1}, as_json=False, title="t\x1b]0;title\x07")
    with progress() as pr:
        pr.task("runs \x1b[2K", total=1).update(1, info="seed 3: \x1b[1A")
        pr.print("plan \x1b[H")
    captured = capsys.readouterr()
    assert "runs \\e[2K: 100.0%" in captured.err and "seed 3: \\e[1A" in captured.err and "plan \\e[H" in captured.err
    assert "\x1b" not in captured.out + captured.err and "\x07" not in captured.out
    assert "note \\e[2J" in captured.err and "a\\e[0m.h5" in captured.out and "t\\e]0;title\\x07" in captured.out


#: as the console script, with a command that raises KeyboardInterrupt while a non-daemon thread (think
#: XLA's compile threads) still runs: the interpreter's teardown would wait for it (or crash)
TEARDOWN = ("import signal, sys, threading, time\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "import gmmloco_cli.app as app\n"
            "threading.Thread(target=time.sleep, args=(60,), daemon=False).start()\n"
            "def command(**kw):\n    raise KeyboardInterrupt\n"
            "app.app = command\nsys.argv = ['gmmloco', 'plan']\nsys.exit(app.main())\n")


def test_ctrl_c_exits_130_without_the_interpreter_teardown():
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-c", TEARDOWN], cwd=ROOT, capture_output=True, text=True, timeout=90)
    assert p.returncode == 130 and "error: interrupted" in p.stderr and "Traceback" not in p.stderr
    assert time.monotonic() - t0 < 30  # not the 60 s of the thread


WATCHED = watched_script(120, 120)


def test_a_second_ctrl_c_inside_a_long_native_call_exits_at_once():
    p = subprocess.Popen([sys.executable, "-c", WATCHED], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    assert p.stdout.readline().strip() == "ready"
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    time.sleep(0.5)
    assert p.poll() is None  # the first one waits for the command (grace 120 s)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "error: interrupted (a second Ctrl-C" in err
    assert time.monotonic() - t0 < 30


WITH_SIGINT = ("import runpy, signal, sys\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
               "sys.argv = ['gmmloco', *sys.argv[1:]]\nrunpy.run_module('gmmloco_cli', run_name='__main__')\n")


@pytest.mark.full
def test_ctrl_c_during_a_cold_mpc_compile_exits_130(tmp_path):
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "cold-cache")}
    p = subprocess.Popen([sys.executable, "-c", WITH_SIGINT, "execute", "--mpc", "--scenario", "two_goal_mpc", "--out",
                          str(tmp_path / "r.h5")], cwd=ROOT, env=env, text=True, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    for line in p.stderr:
        if "compiling the planner once" in line:
            break
    time.sleep(20.0)  # inside the planner's trace / XLA compile
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "error: interrupted" in err and "Traceback" not in err
    assert time.monotonic() - t0 < 15 and not (tmp_path / "r.h5").exists()
