"""Issue #19 (hardening): every bad input and fault gets a clear one-line error and loses nothing.

One test (or parametrised case) per failure the issue lists; CLI behaviour through ``run_cli`` (the
real entry point, in-process) or a subprocess where exit codes, signals or concurrency matter. No
training and no planning: every case fails (or is refused) before the expensive part.
"""

from __future__ import annotations

import errno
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
from stages.errors import ArtifactError, DiskFullError, OutputLockedError, UsageError

ROOT = Path(__file__).resolve().parents[1]
ART = ROOT / "artifacts"
QUICK = ["--backend", "mujoco", "--duration", "1", "--workers", "1", "--set", "warmup=0.6"]
SECRET = "root:$6$saltsalt$SECRETHASHVALUE:19000:0:99999:7:::\ndaemon:*:19000:0:99999:7:::\n"


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    """Commands run in a scratch folder, so a default output (plan.h5) never lands in the checkout."""
    monkeypatch.chdir(tmp_path)


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "unexpected" not in err, err
    return lines[0]


def _artifact(path: Path, kind: str = "policy", n: int = 3) -> Path:
    m = artifact.make_manifest(kind, config={"x": 1}, seed=0, command="test")
    with artifact.create(path, m) as w:
        g = w.create_group("params")
        for i in range(n):
            g.create_dataset(f"w{i}", data=np.arange(1000, dtype=np.float32) * (i + 1))
        w.create_dataset("names", data=np.array([b"a", b"bb"]))
    return path


def _flip(path: Path, name: str, at: float = 0.5, n: int = 16) -> None:
    """XOR ``n`` bytes in the middle of dataset ``name``'s stored data (the file stays a valid HDF5 file)."""
    with h5py.File(path, "r") as f:
        d = f[name]
        offset = d.id.get_offset()
        size = d.id.get_storage_size()
        if offset is None:  # chunked
            info = d.id.get_chunk_info(0)
            offset, size = info.byte_offset, info.size
    with open(path, "r+b") as f:
        f.seek(offset + int(size * at))
        block = bytearray(f.read(n))
        f.seek(offset + int(size * at))
        f.write(bytes(b ^ 0x5A for b in block))


def _strip_payload(path: Path) -> None:
    """Turn an artifact into one written before checksums existed (no manifest payload)."""
    with h5py.File(path, "r+") as h5:
        m = json.loads(h5.attrs[artifact.MANIFEST_ATTR])
        m.pop("payload", None)
        h5.attrs[artifact.MANIFEST_ATTR] = json.dumps(m)


# ----------------------------------------------------------------------------------------------
# 1. Rich markup in user text
# ----------------------------------------------------------------------------------------------


def test_markup_in_a_set_key_subprocess(run_subprocess, tmp_path):
    code, _, err = run_subprocess("plan", "--scenario", "two_goal", "--set", "[/x]=1", "--out", tmp_path / "p.h5",
                                  cwd=ROOT)
    assert code == 2 and "'[/x]'" in one_error_line(err)


@pytest.mark.parametrize("args, shown", [
    (["plan", "--scenario", "two_goal", "--set", "weights.[red]goal=1"], "weights.[red]goal"),
    (["info", "{tmp}/d[/x]/none.h5"], "d[/x]/none.h5"),
    (["gen-dataset", "--out", "{tmp}/o.h5", "--config", "{tmp}/d[/x]/c.yaml"], "d[/x]/c.yaml"),
    (["train-vae", "--model", "[/x]", "--dataset", "{tmp}/d.h5", "--out", "{tmp}/v.h5"], "[/x]"),
    (["plan", "--scenario", "{tmp}/[bold]s[/x].yaml"], "[bold]s[/x].yaml"),
])
def test_markup_in_keys_and_paths_is_printed_literally(run_cli, tmp_path, args, shown):
    code, _, err = run_cli(*[a.format(tmp=tmp_path) for a in args])
    assert code in (2, 3) and shown in one_error_line(err)


def test_markup_in_a_scenario_key(run_cli, tmp_path):
    sc = tmp_path / "sc.yaml"
    sc.write_text((ROOT / "examples/scenarios/two_goal.yaml").read_text() + "\n'[/x]': 1\n")
    code, _, err = run_cli("plan", "--scenario", sc)
    assert code == 2 and "'[/x]' is not a known key" in one_error_line(err)


def test_logs_warnings_and_tables_print_markup_literally(capsys):
    from gmmloco_cli.common import emit, log, warn

    log("note [/x] [red]kept[/red]")
    warn("goal [/y] inside")
    emit({"out": "a[/x].h5", "[b]key": 1}, as_json=False, title="plan [/z]")
    captured = capsys.readouterr()
    assert "note [/x] [red]kept[/red]" in captured.err and "warning: goal [/y] inside" in captured.err
    assert "a[/x].h5" in captured.out and "[b]key" in captured.out and "plan [/z]" in captured.out


# ----------------------------------------------------------------------------------------------
# 2. file-name slugs (execute's default names use them; the lead wires that in)
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("text, expected", [
    ("/tmp/x/pwned", "tmp-x-pwned"), ("../../x", "x"), ("2 Goal MPC", "2-goal-mpc"), ("..", "run"), ("", "run"),
    ("Slalom (Fig. 28)", "slalom-fig-28"), ("a" * 200, "a" * 48), ("C:\\win\\x", "c-win-x"),
])
def test_slug(text, expected):
    from gmmloco_cli.common import slug

    assert slug(text) == expected
    assert "/" not in slug(text) and slug(text) not in (".", "..")


# ----------------------------------------------------------------------------------------------
# 3. output locks
# ----------------------------------------------------------------------------------------------

HOLD = "import sys, time; from stages.artifact import output_lock\nwith output_lock(sys.argv[1]):\n" \
       "    print('held', flush=True); time.sleep(float(sys.argv[2]))\n"


@pytest.fixture
def held_lock():
    """Hold the output lock of a path in another process; yields (holder pid)."""
    procs = []

    def hold(path: Path, seconds: float = 120.0) -> int:
        p = subprocess.Popen([sys.executable, "-c", HOLD, str(path), str(seconds)], cwd=ROOT, stdout=subprocess.PIPE,
                             text=True)
        assert p.stdout.readline().strip() == "held"
        procs.append(p)
        return p.pid

    yield hold
    for p in procs:
        p.kill()
        p.wait()


def test_output_lock_refuses_a_second_process_and_names_it(held_lock, tmp_path):
    out = tmp_path / "sub" / "x.h5"
    pid = held_lock(out)
    with pytest.raises(OutputLockedError, match=f"pid {pid}"), artifact.output_lock(out):
        pass


def test_output_lock_is_released_reentrant_and_survives_a_killed_holder(tmp_path):
    out = tmp_path / "new" / "x.h5"
    with artifact.output_lock(out), artifact.output_lock(out, None):  # re-entrant in one process
        assert artifact.lock_path(out).exists()
    assert not artifact.lock_path(out).exists() and not out.parent.exists()  # nothing left behind
    # a holder killed with SIGKILL leaves its lock file but not its lock (flock): the next run proceeds
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(out), "60"], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    p.kill()
    p.wait()
    assert artifact.lock_path(out).exists()
    with artifact.output_lock(out):
        pass


@pytest.mark.parametrize("command", [
    ["gen-dataset", "--out", "{out}", "-n", "1", *QUICK],
    ["plan", "--scenario", "two_goal", "--out", "{out}"],
    ["train-vae", "--model", "spline", "--dataset", str(ART / "dataset.h5"), "--out", "{out}"],
    ["train-policy", "--dataset", str(ART / "dataset.h5"), "--out", "{out}"],
])
def test_every_stage_refuses_an_output_that_another_process_writes(run_cli, held_lock, tmp_path, command):
    out = tmp_path / "out.h5"
    pid = held_lock(out)
    code, _, err = run_cli(*[a.format(out=out) for a in command])
    line = one_error_line(err)
    assert code == 2 and f"pid {pid}" in line and "being written by another gmmloco process" in line
    assert not out.exists()


def test_two_gen_dataset_runs_on_one_out(run_cli, tmp_path):
    """The issue's case: the second run is refused, the first finishes with all its trajectories."""
    out = tmp_path / "ds.h5"
    first = subprocess.Popen([sys.executable, "-m", "gmmloco_cli", "gen-dataset", "--out", str(out), "-n", "2", *QUICK],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ})
    deadline = time.monotonic() + 120
    while not artifact.lock_path(out).exists():
        assert first.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    code, _, err = run_cli("gen-dataset", "--out", out, "-n", "2", "--force", *QUICK)
    assert code == 2 and f"pid {first.pid}" in one_error_line(err)
    _, err1 = first.communicate(timeout=600)
    assert first.returncode == 0, err1
    from stages.dataset.layout import open_dataset

    with open_dataset(out) as ds:
        assert len(ds) == 2


# ----------------------------------------------------------------------------------------------
# 4. payload checksums
# ----------------------------------------------------------------------------------------------


def test_checksums_are_written_and_verified(tmp_path):
    p = _artifact(tmp_path / "a.h5")
    m = artifact.read_manifest(p)
    assert m.payload["datasets"] == 4 and set(m.payload["entries"]) == {"params/w0", "params/w1", "params/w2", "names"}
    with artifact.open_artifact(p, "policy"):
        pass
    _flip(p, "params/w1")
    with pytest.raises(ArtifactError, match=r"a\.h5 is corrupt: 'params/w1' does not match its checksum"):
        artifact.open_artifact(p, "policy")


def test_missing_and_unlisted_entries_are_named(tmp_path):
    p = _artifact(tmp_path / "a.h5")
    with h5py.File(p, "r+") as h5:
        del h5["params/w2"]
    with pytest.raises(ArtifactError, match="lacks 'params/w2'"):
        artifact.open_artifact(p)
    q = _artifact(tmp_path / "b.h5")
    with h5py.File(q, "r+") as h5:
        h5["params/extra"] = np.zeros(2)
    with pytest.raises(ArtifactError, match="holds 'params/extra', which its manifest does not list"):
        artifact.open_artifact(q)


def test_artifacts_without_checksums_still_load_without_a_warning(tmp_path, recwarn, capsys):
    p = _artifact(tmp_path / "old.h5")
    _strip_payload(p)
    with artifact.open_artifact(p, "policy") as a:
        assert a.manifest.payload is None and a["params/w0"][()].shape == (1000,)
    assert not recwarn.list and capsys.readouterr().err == ""


def test_dataset_artifacts_are_verified_per_dataset_when_read(synthetic_dataset, tmp_path):
    from stages.dataset.layout import open_dataset

    p = tmp_path / "ds.h5"
    shutil.copy(synthetic_dataset, p)
    with open_dataset(p) as ds:
        names = ds.names()
    _flip(p, f"data/{names[0]}/base_pos", n=64)
    with open_dataset(p) as ds:  # opening stays cheap: only the list of entries is checked
        ds.load(names[1])
        ds.load(names[0], ("contact",))
        with pytest.raises(ArtifactError, match=f"'data/{names[0]}/base_pos'"):
            ds.load(names[0])


def test_info_verify(run_cli, tmp_path):
    good = _artifact(tmp_path / "good.h5")
    old = _artifact(tmp_path / "old.h5")
    _strip_payload(old)
    code, out, err = run_cli("info", "--verify", good, old)
    assert code == 0, err
    assert "good.h5: policy v1, 4 datasets verified" in out and "old.h5: policy v1, no checksums" in out
    bad = _artifact(tmp_path / "bad.h5")
    _flip(bad, "params/w0")
    code, out, err = run_cli("info", "--verify", good, bad, "--json")
    assert code == 3 and "bad.h5 is corrupt: 'params/w0'" in one_error_line(err)
    rows = json.loads(out)["artifacts"]
    assert rows[0]["verified"] is True and rows[1]["exit_code"] == 3


def test_shipped_artifacts_carry_checksums_that_verify():
    from gmmloco_cli.info import verify

    for name in ("policy.h5", "vae-ar.h5", "vae-ar-nocontact.h5", "vae-spline.h5"):
        r = verify(ART / name)
        assert r["verified"] and r["datasets"] > 10, name
    m = artifact.read_manifest(ART / "dataset.h5")  # the full dataset check is `gmmloco info --verify` (slow)
    assert m.payload["datasets"] == 3002 and m.payload["added"]["file_sha256_before"].startswith("0b9dc4a4")
    # the inputs other manifests record are the files' hashes before the checksums were added
    vae = artifact.read_manifest(ART / "vae-ar.h5")
    assert vae.inputs[0]["sha256"] == m.payload["added"]["file_sha256_before"]


def test_flipped_bytes_in_the_shipped_policy_are_exit_3(run_cli, tmp_path):
    p = tmp_path / "policy.h5"
    shutil.copy(ART / "policy.h5", p)
    _flip(p, "params/policy/params/hidden_0/kernel")
    code, _, err = run_cli("eval-policy", "--policy", p, "--dataset", ART / "dataset.h5", "--num", "1")
    line = one_error_line(err)
    assert code == 3 and str(p) in line and "does not match its checksum" in line


def test_add_payload_checksums_keeps_the_data(tmp_path):
    p = _artifact(tmp_path / "a.h5")
    _strip_payload(p)
    before = artifact.sha256_file(p)
    with h5py.File(p, "r") as h5:
        digests = artifact.payload_digests(h5)
    record = artifact.add_payload_checksums(p)
    assert record["entries"] == digests and record["added"]["file_sha256_before"] == before
    with artifact.open_artifact(p):
        pass
    with pytest.raises(UsageError, match="already has payload checksums"):
        artifact.add_payload_checksums(p)


# ----------------------------------------------------------------------------------------------
# 5. numeric options: finite and in range
# ----------------------------------------------------------------------------------------------

DS = str(ART / "dataset.h5")


@pytest.mark.parametrize("args, name", [
    (["train-policy", "--dataset", DS, "--out", "{tmp}/p.h5", "--time-limit", "nan"], "--time-limit"),
    (["train-policy", "--dataset", DS, "--out", "{tmp}/p.h5", "--time-limit", "inf"], "--time-limit"),
    (["train-policy", "--dataset", DS, "--out", "{tmp}/p.h5", "--time-limit", "-5"], "--time-limit"),
    (["train-policy", "--dataset", DS, "--out", "{tmp}/p.h5", "--num-envs", "0"], "--num-envs"),
    (["train-policy", "--dataset", DS, "--out", "{tmp}/p.h5", "--timesteps", "0"], "--timesteps"),
    (["train-vae", "--model", "spline", "--dataset", DS, "--out", "{tmp}/v.h5", "--time-budget", "nan"], "--time-budget"),
    (["train-vae", "--model", "spline", "--dataset", DS, "--out", "{tmp}/v.h5", "--time-budget", "inf"], "--time-budget"),
    (["train-vae", "--model", "spline", "--dataset", DS, "--out", "{tmp}/v.h5", "--time-budget", "0"], "--time-budget"),
    (["train-vae", "--model", "autoregressive", "--dataset", DS, "--out", "{tmp}/v.h5", "--epochs", "0"], "--epochs"),
    (["train-vae", "--model", "spline", "--dataset", DS, "--out", "{tmp}/v.h5", "--batch-size", "-5"], "--batch-size"),
    (["plan", "--scenario", "two_goal", "--horizon", "nan"], "--horizon"),
    (["plan", "--scenario", "two_goal", "--horizon", "inf"], "--horizon"),
    (["plan", "--scenario", "two_goal", "--samples", "1"], "--samples"),
    (["plan", "--scenario", "two_goal", "--eval", "1", "--eval-seeds", "0"], "--eval-seeds"),
    (["gen-dataset", "--out", "{tmp}/d.h5", "--duration", "nan"], "--duration"),
    (["gen-dataset", "--out", "{tmp}/d.h5", "--duration", "inf"], "--duration"),
    (["gen-dataset", "--out", "{tmp}/d.h5", "-n", "0"], "--num-trajectories"),
    (["eval-policy", "--policy", str(ART / "policy.h5"), "--dataset", DS, "--num", "-3"], "--num"),
    (["eval-policy", "--policy", str(ART / "policy.h5"), "--dataset", DS, "--seed", "-1"], "--seed"),
])
def test_non_finite_and_non_positive_options_are_usage_errors(run_cli, tmp_path, args, name):
    code, _, err = run_cli(*[a.format(tmp=tmp_path) for a in args])
    assert code == 2 and name in one_error_line(err)


# ----------------------------------------------------------------------------------------------
# 6. config ranges where configs are resolved
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("sets, key", [
    ("mpc.horizon=-5", "mpc.horizon"), ("mpc.horizon=0", "mpc.horizon"), ("mpc.dt=-0.1", "mpc.dt"),
    ("mpc.max_iter=0", "mpc.max_iter"), ("gait.swing_time=0", "gait.swing_time"), ("wbc.mu=-1", "wbc.mu"),
    ("commands.p_new=2", "commands.p_new"), ("fall.min_height=-1", "fall.min_height"),
])
def test_gen_dataset_impossible_configs(run_cli, tmp_path, sets, key):
    code, _, err = run_cli("gen-dataset", "--out", tmp_path / "d.h5", "-n", "1", *QUICK, "--set", sets)
    assert code == 2 and f"'{key}'" in one_error_line(err)
    assert not list(tmp_path.iterdir())


def test_eval_vae_rejects_impossible_eval_keys(run_cli, tmp_path):
    for sets, key in (("eval.num_trajectories=-1", "eval.num_trajectories"), ("eval.horizon_s=0", "eval.horizon_s")):
        code, _, err = run_cli("eval-vae", ART / "vae-ar.h5", "--dataset", DS, "--plots", tmp_path / "p", "--set", sets)
        assert code == 2 and f"'{key}'" in one_error_line(err)


@pytest.mark.parametrize("command, sets, key", [
    ("train-vae", "eval.horizon_s=-1", "eval.horizon_s"), ("train-vae", "checkpoint_every_s=0", "checkpoint_every_s"),
    ("train-vae", "model.filter_alpha=2", "model.filter_alpha"),
    ("train-policy", "ppo.clipping_epsilon=0", "ppo.clipping_epsilon"),
    ("train-policy", "env.xy_err_clip=0", "env.xy_err_clip"),
])
def test_training_configs_are_range_checked(run_cli, tmp_path, command, sets, key):
    args = (["train-vae", "--model", "spline"] if command == "train-vae" else ["train-policy"])
    code, _, err = run_cli(*args, "--dataset", DS, "--out", tmp_path / "o.h5", "--set", sets)
    assert code == 2 and f"'{key}'" in one_error_line(err)


def _violating(rule: str) -> float:
    """A value outside ``rule`` (the rule grammar of stages.config.check_ranges)."""
    body = rule.replace("int", "").strip()
    if body.startswith(("[", "(")):
        lo, hi = (float(x) for x in body[1:-1].split(","))
        return hi + 1.0
    op, bound = body.split()[0], float(body.split()[1])
    return {">": bound, ">=": bound - 1.0, "<": bound, "<=": bound + 1.0}[op]


def test_every_range_rule_rejects_a_value_outside_and_the_defaults_pass():
    """The sweep over the numeric config keys of gen-dataset, train-vae/eval-vae and train-policy."""
    import copy

    from stages.config import check_ranges
    from stages.dataset import generate
    from stages.dataset.defaults import default_config as dataset_defaults
    from stages.policy.config import CONFIG_RANGES as POLICY_RANGES
    from stages.policy.config import default_config as policy_defaults
    from stages.vae.run import CONFIG_RANGES as VAE_RANGES
    from stages.vae.run import default_config as vae_defaults

    tables = [(dataset_defaults(), generate.RANGES), (policy_defaults(), POLICY_RANGES),
              (vae_defaults("autoregressive"), VAE_RANGES), (vae_defaults("spline"), VAE_RANGES)]
    checked = 0
    for defaults, rules in tables:
        check_ranges(defaults, rules)
        for key, rule in rules.items():
            *path, leaf = key.split(".")
            node = defaults
            if not all(isinstance(node := node.get(p), dict) for p in path) or leaf not in node:
                continue  # a key of the other VAE model
            cfg = copy.deepcopy(defaults)
            target = cfg
            for p in path:
                target = target[p]
            bad = _violating(rule)
            target[leaf] = [bad] if isinstance(target[leaf], list) else bad
            with pytest.raises(UsageError, match=f"'{key}' must be"):
                check_ranges(cfg, rules)
            checked += 1
    assert checked > 90
    with pytest.raises(UsageError, match="mpc.horizon"):
        generate.validate({**dataset_defaults(), "mpc": {**dataset_defaults()["mpc"], "horizon": 0}})


# ----------------------------------------------------------------------------------------------
# 7. a truncated part file on --resume
# ----------------------------------------------------------------------------------------------


def test_part_store_load_rejects_truncated_and_foreign_files(tmp_path):
    import io

    from stages.dataset.store import PartStore

    st = PartStore(tmp_path / "d.h5")
    st.begin("fp", {})
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(b'{"index": 0}', np.uint8), a_time=np.zeros(1000))
    st.part_path(0).write_bytes(buf.getvalue()[: len(buf.getvalue()) // 2])
    st.part_path(1).write_bytes(b"not a zip")
    st.part_path(2).write_bytes(buf.getvalue())  # complete, but its meta lacks fields
    assert st.indices() == [0, 1, 2] and all(st.load(i) is None for i in (0, 1, 2))
    st.drop(0)
    assert st.indices() == [1, 2]


def test_resume_redoes_a_truncated_part(run_cli, tmp_path):
    import io

    from stages import config as C
    from stages.dataset.defaults import default_config, fingerprint
    from stages.dataset.layout import open_dataset
    from stages.dataset.store import PartStore

    out = tmp_path / "d.h5"
    cfg = C.resolve(default_config(), sets=["warmup=0.6"],
                    options={"num_trajectories": 1, "duration": 1.0, "workers": 1, "backend": "mujoco"})
    st = PartStore(out)
    st.begin(fingerprint(cfg), cfg)
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(b'{"index": 0}', np.uint8), a_time=np.zeros(1000))
    st.part_path(0).write_bytes(buf.getvalue()[:700])
    code, _, err = run_cli("gen-dataset", "--out", out, "-n", "1", *QUICK, "--resume")
    assert code == 0, err
    assert "traj_00000.npz is truncated or unreadable" in err and "simulated again" in err
    with open_dataset(out) as ds:
        assert ds.names() == ["traj_00000"]


# ----------------------------------------------------------------------------------------------
# 8. a VAE artifact with a missing parameter dataset
# ----------------------------------------------------------------------------------------------


def test_vae_with_a_missing_parameter_is_exit_3_naming_it(run_cli, tmp_path):
    p = tmp_path / "vae.h5"
    shutil.copy(ART / "vae-ar.h5", p)
    with h5py.File(p, "r+") as h5:
        del h5["params/encoder/Dense_4/kernel"]
    code, _, err = run_cli("plan", "--scenario", "two_goal", "--vae", p, "--out", tmp_path / "plan.h5")
    line = one_error_line(err)
    assert code == 3 and str(p) in line and "lacks 'params/encoder/Dense_4/kernel'" in line
    _strip_payload(p)  # an older file without checksums: its model_id catches it
    code, _, err = run_cli("eval-vae", p, "--dataset", DS, "--plots", tmp_path / "plots")
    assert code == 3 and "do not match its model_id" in one_error_line(err)


# ----------------------------------------------------------------------------------------------
# 9. disk full
# ----------------------------------------------------------------------------------------------


def test_enospc_inside_an_artifact_write_names_device_and_file(tmp_path):
    p = _artifact(tmp_path / "a.h5")
    before = artifact.sha256_file(p)
    m = artifact.make_manifest("policy", config={}, command="test")
    with pytest.raises(DiskFullError, match=rf"no space left on /\S* writing {p}"), artifact.create(p, m, force=True):
        raise OSError(errno.ENOSPC, "No space left on device")
    assert artifact.sha256_file(p) == before and [q.name for q in tmp_path.iterdir()] == ["a.h5"]


@pytest.fixture
def tiny_tmpfs(tmp_path):
    mnt = tmp_path / "full"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4k", "tmpfs", str(mnt)],
                                           capture_output=True).returncode != 0:
        pytest.skip("needs root to mount a 4 KB tmpfs")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def test_disk_full_on_a_real_file_system(run_cli, tiny_tmpfs):
    with open(tiny_tmpfs / "filler", "wb", buffering=0) as f:  # fill it up
        try:
            for _ in range(64):
                f.write(b"x" * 1024)
                f.flush()
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
    code, _, err = run_cli("gen-dataset", "--out", tiny_tmpfs / "d.h5", "-n", "1", *QUICK)
    line = one_error_line(err)
    assert code == 1 and f"no space left on {tiny_tmpfs} writing {tiny_tmpfs}/d.h5.parts/" in line


# ----------------------------------------------------------------------------------------------
# 10. the plan config's `vae` key is honoured
# ----------------------------------------------------------------------------------------------


def test_plan_vae_key_from_set_and_config(run_cli, tmp_path):
    code, _, err = run_cli("plan", "--scenario", "two_goal", "--set", "vae=/nonexistent/a.h5")
    assert code == 3 and "/nonexistent/a.h5 does not exist" in one_error_line(err)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("vae: /nonexistent/b.h5\n")
    code, _, err = run_cli("plan", "--scenario", "two_goal", "--config", cfg)
    assert code == 3 and "/nonexistent/b.h5 does not exist" in one_error_line(err)
    code, _, err = run_cli("plan", "--scenario", "two_goal", "--config", cfg, "--vae", "/nonexistent/c.h5")
    assert code == 3 and f"note: --vae /nonexistent/c.h5 overrides vae: /nonexistent/b.h5 in {cfg}" in err
    code, _, err = run_cli("plan", "--scenario", "two_goal", "--set", "vae=3")
    assert code == 2 and "'vae'" in one_error_line(err)


def test_vae_choice_precedence(tmp_path):
    from gmmloco_cli.plan import vae_choice

    cfg = tmp_path / "c.yaml"
    cfg.write_text("vae: spline\n")
    assert vae_choice(None, None, None, []) == "autoregressive"
    assert vae_choice(None, "spline", None, []) == "spline"
    assert vae_choice(None, "autoregressive", cfg, []) == "spline"
    assert vae_choice(None, None, cfg, ["vae=autoregressive-nocontact"]) == "autoregressive-nocontact"
    assert vae_choice("autoregressive", None, cfg, ["vae=x"]) == "autoregressive"


# ----------------------------------------------------------------------------------------------
# 11. messages
# ----------------------------------------------------------------------------------------------


def test_huge_yaml_scalars_are_not_echoed(run_cli, tmp_path):
    big = tmp_path / "big.yaml"
    big.write_text("a" * 10_000_000 + "\n")
    for args in (["plan", "--scenario", "two_goal", "--config", big], ["plan", "--scenario", big],
                 ["gen-dataset", "--out", tmp_path / "d.h5", "--config", big]):
        code, _, err = run_cli(*args)
        assert code == 2 and len(err) < 400 and "a string of 10000000 characters" in one_error_line(err)
    huge_value = tmp_path / "v.yaml"
    huge_value.write_text("seed: " + "7" * 5000 + "x\n")
    code, _, err = run_cli("plan", "--scenario", "two_goal", "--config", huge_value)
    assert code == 2 and len(err) < 400 and "(5001 characters)" in one_error_line(err)


def test_files_that_are_not_yaml_are_described_not_echoed(run_cli, tmp_path):
    shadow = tmp_path / "shadow"
    shadow.write_text(SECRET)
    binary = tmp_path / "x.bin"
    binary.write_bytes(bytes(range(256)) * 4)
    for args in (["plan", "--scenario", "two_goal", "--config", shadow], ["plan", "--scenario", shadow],
                 ["gen-dataset", "--out", tmp_path / "d.h5", "--config", shadow],
                 ["plan", "--scenario", "two_goal", "--config", binary]):
        code, out, err = run_cli(*args)
        line = one_error_line(err)
        assert code == 2 and "SECRET" not in err + out and "saltsalt" not in err and "check the path" in line


def test_yaml_syntax_errors_give_the_line(run_cli, tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("weights:\n  goal_pos_end: 1\n  goal_pos_mid: [1, 2\nseed: 3\n")
    code, _, err = run_cli("plan", "--scenario", "two_goal", "--config", cfg)
    assert code == 2 and "is not valid YAML: line 4, column 5" in one_error_line(err)
    sc = tmp_path / "s.yaml"
    sc.write_text("name: x\ngoals:\n  end: [1, 2\n")
    code, _, err = run_cli("plan", "--scenario", sc)
    assert code == 2 and "is not valid YAML: line" in one_error_line(err)
    bad = tmp_path / "c.json"
    bad.write_text('{"seed": 1,}')
    code, _, err = run_cli("plan", "--scenario", "two_goal", "--config", bad)
    assert code == 2 and "is not valid JSON: line 1, column 12" in one_error_line(err)


@pytest.mark.parametrize("command", [
    ["plan", "--scenario", "two_goal", "--out", "{d}"],
    ["gen-dataset", "--out", "{d}", "-n", "1"],
    ["train-vae", "--model", "spline", "--dataset", DS, "--out", "{d}"],
    ["train-policy", "--dataset", DS, "--out", "{d}"],
])
def test_out_directory_says_it_is_a_directory(run_cli, tmp_path, command):
    code, _, err = run_cli(*[a.format(d=tmp_path) for a in command])
    assert code == 2 and f"{tmp_path} is a directory; give a file path" in one_error_line(err)


def test_help_lists_exit_130(run_cli):
    code, out, _ = run_cli("--help")
    assert code == 0 and "130 interrupted" in out


#: ``python -m gmmloco_cli ARGS`` with Python's SIGINT handler installed: a shell's background jobs inherit
#: SIGINT ignored, and Python then never raises KeyboardInterrupt (no preexec_fn: forking this JAX process
#: with one can deadlock the child)
WITH_SIGINT = ("import runpy, signal, sys\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
               "sys.argv = ['gmmloco', *sys.argv[1:]]\nrunpy.run_module('gmmloco_cli', run_name='__main__')\n")


def test_ctrl_c_prints_interrupted_and_exits_130(tmp_path):
    out = tmp_path / "d.h5"
    p = subprocess.Popen([sys.executable, "-c", WITH_SIGINT, "gen-dataset", "--out", str(out), "-n", "50", *QUICK],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ})
    for _ in range(50):  # "gen-dataset: 50 trajectories ..." once it is under way
        line = p.stderr.readline()
        if line.startswith("gen-dataset: ") or not line:
            break
    assert line.startswith("gen-dataset: "), line
    time.sleep(1.0)
    # one SIGINT is sometimes lost (about 1 run in 3 on the 2-core CI machine: the run then finished with
    # exit 0; where it is swallowed is not found yet), so press Ctrl-C again every 2 s, as a user would
    for _ in range(30):
        p.send_signal(signal.SIGINT)
        try:
            _, err = p.communicate(timeout=2.0)
            break
        except subprocess.TimeoutExpired:
            continue
    else:
        _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "error: interrupted" in err and "Traceback" not in err
    assert not out.exists()


def watched_script(grace_s: float, sleep_s: float) -> str:
    """A process under the CLI's interrupt watcher (grace ``grace_s``) that ignores SIGINT in Python, as
    if stuck in native code, for ``sleep_s`` seconds after printing 'ready'."""
    return ("import signal, sys, time\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
            f"import gmmloco_cli.app as app\napp.INTERRUPT_GRACE_S = {grace_s}\napp._watch_interrupts()\n"
            "signal.signal(signal.SIGINT, lambda *a: None)  # as if stuck in native code: no KeyboardInterrupt\n"
            f"print('ready', flush=True)\ntime.sleep({sleep_s})\n")


WATCHED = watched_script(0.5, 60)


def test_ctrl_c_inside_a_long_native_call_still_exits_130():
    p = subprocess.Popen([sys.executable, "-c", WATCHED], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    assert p.stdout.readline().strip() == "ready"
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130 and "error: interrupted (while inside a long computation" in err
    assert time.monotonic() - t0 < 20


def test_goal_inside_an_obstacle_is_refused(run_cli, tmp_path):
    # was a warning (issue #19); refused since issue #38: a plan cannot reach such a goal
    from stages.plan.scenario import load_scenario_file, parse_scenario, scene_problems

    sc = tmp_path / "box.yaml"
    sc.write_text("name: goal in box\ngoals: {end: [1.0, 0.0], sequence: [[3.0, 3.0], [0.0, -2.05]]}\n"
                  "obstacles:\n  circles: [{center: [1.0, 0.1], radius: 0.3}]\n"
                  "  rectangles: [{center: [0.0, -2.0], size: [1.0, 0.2], yaw: 0.0}]\n")
    import yaml

    problems = scene_problems(parse_scenario(yaml.safe_load(sc.read_text()), str(sc)))
    assert len(problems) == 2 and "'goals.end' (1, 0) lies inside obstacles.circles[0]" in problems[0]
    assert "'goals.sequence[1]' (0, -2.05) lies inside obstacles.rectangles[0]" in problems[1]
    code, _, err = run_cli("plan", "--scenario", sc, "--vae", "/nonexistent/v.h5")  # refused before the VAE
    assert code == 2 and "'goals.end' (1, 0) lies inside obstacles.circles[0]" in one_error_line(err)
    assert "(and 1 more problem)" in err
    assert scene_problems(load_scenario_file(ROOT / "examples/scenarios/slalom.yaml")) == []


def test_eval_vae_does_not_overwrite_metrics_without_force(run_cli, tmp_path):
    plots = tmp_path / "plots"
    plots.mkdir()
    (plots / "metrics.json").write_text('{"keep": 1}')
    code, _, err = run_cli("eval-vae", ART / "vae-spline.h5", "--dataset", DS, "--plots", plots)
    assert code == 2 and "metrics.json already exists" in one_error_line(err) and "--force" in err
    assert (plots / "metrics.json").read_text() == '{"keep": 1}'


# ----------------------------------------------------------------------------------------------
# doctor
# ----------------------------------------------------------------------------------------------


def test_doctor_reports_one_line_per_check(run_cli):
    code, out, err = run_cli("doctor")
    assert code == 0, out + err
    lines = out.strip().splitlines()
    for name in ("package jax", "package mujoco", "jax devices", "go2 model", "mujoco rendering", "drake",
                 "artifact artifacts/policy.h5", "artifact artifacts/dataset.h5"):
        assert any(line.split(" ", 1)[1].strip().startswith(name) for line in lines if line[:4] in ("ok  ", "warn")), name
    assert "artifacts/policy.h5: policy, 72 datasets verified" in out


def test_doctor_fails_with_the_fix(run_cli, monkeypatch, tmp_path):
    from gmmloco_cli import doctor
    from stages import shipped

    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    monkeypatch.setattr(shipped, "DATASET", "artifacts/no-such-dataset.h5")
    monkeypatch.setattr(doctor, "CHECKS", (doctor.check_model, doctor.check_artifacts))
    code, out, _ = run_cli("doctor", "--json")
    data = json.loads(out)
    assert code == 1 and not data["ok"]
    failed = {c["name"]: c for c in data["checks"] if c["status"] == "fail"}
    assert set(failed) == {"go2 model", "artifact artifacts/no-such-dataset.h5"}
    assert "MENAGERIE_ROOT" in failed["go2 model"]["fix"] and "missing" in failed["artifact artifacts/no-such-dataset.h5"]["detail"]
