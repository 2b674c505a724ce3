"""Rerun the instances of issue #38's reliability probe as CLI commands and write a markdown table.

Each case runs ``timeout 300 python -m gmmloco_cli ARGS`` in a scratch folder (fixtures made there: a
copy of the shipped dataset, plan and policy artifacts with edited manifests, links, model configs,
scenario files, a FIFO, a character device made with mknod, a symbolic link loop) and records the exit
code and the last line of output, and whether that is the expected outcome: a one-line ``error:`` (no
traceback, nothing "unexpected", no raw control character) with the expected exit code, and the inputs
unchanged. The Ctrl-C case starts ``execute --mpc`` with an empty JAX compilation cache, sends SIGINT
5, 20 and 40 s into the planner's compile (three runs) and times the exit.

Usage (from the repository root)::

    PYTHONPATH=$PWD python bench/probe_38.py PLAN.h5 [--out bench/results/probe-38.md] [--sigint-runs 3]

PLAN.h5 is a plan of the 2 Goal scenario (``gmmloco plan --scenario two_goal --iterations 3 --out PLAN.h5``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ART = ROOT / "artifacts"
MANIFEST = "gmmloco_manifest"
TWO_GOAL = (ROOT / "examples/scenarios/two_goal.yaml").read_text()
#: python -m gmmloco_cli with Python's SIGINT handler installed (a background job may inherit SIGINT ignored)
WITH_SIGINT = ("import runpy, signal, sys\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
               "sys.argv = ['gmmloco', *sys.argv[1:]]\nrunpy.run_module('gmmloco_cli', run_name='__main__')\n")


def sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def edit_manifest(src: Path, dst: Path, change: Callable[[dict], object]) -> Path:
    """A copy of ``src`` whose manifest attribute is ``change(manifest)`` (a dict edited in place if it
    returns None, else what it returns: any JSON value, or a numpy array stored as it is)."""
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as h5:
        m = json.loads(h5.attrs[MANIFEST])
        new = change(m)
        value = m if new is None else new
        h5.attrs[MANIFEST] = value if isinstance(value, np.ndarray | str) else json.dumps(value)
    return dst


def edit_h5(src: Path, dst: Path, change: Callable[[h5py.File], None]) -> Path:
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as h5:
        change(h5)
    return dst


def model_config_latent(h5: h5py.File) -> None:
    mc = json.loads(h5.attrs["model_config"])
    mc["latent_dim"] = 12
    h5.attrs["model_config"] = json.dumps(mc)


def fixtures(d: Path, plan: Path) -> None:
    shutil.copy(ART / "dataset.h5", d / "X.h5")
    shutil.copy(plan, d / "P.h5")
    pol = ART / "policy.h5"
    edit_manifest(pol, d / "m-schema-str.h5", lambda m: m.update(schema_version="1"))
    edit_manifest(pol, d / "m-kind-list.h5", lambda m: m.update(kind=["policy"]))
    edit_manifest(pol, d / "m-payload-str.h5", lambda m: m.update(payload="sha"))
    edit_manifest(pol, d / "m-metrics-list.h5", lambda m: m.update(metrics=[1, 2]))
    edit_manifest(pol, d / "m-input-nosha.h5", lambda m: m["inputs"][0].pop("sha256") and None)
    edit_manifest(pol, d / "m-int-array.h5", lambda m: np.arange(5))
    edit_manifest(pol, d / "m-deep.h5", lambda m: "[" * 100_000 + "]" * 100_000)
    edit_manifest(pol, d / "m-esc-command.h5", lambda m: m.update(command="gmmloco \x1b[2J\x1b[31mFAKE-OK\x1b[0m"))
    vae = ART / "vae-spline.h5"
    edit_h5(vae, d / "vae-latent.h5", model_config_latent)
    edit_h5(vae, d / "vae-notjson.h5", lambda h5: h5.attrs.__setitem__("model_config", "{latent_dim: 10"))
    ext = d / "other.h5"
    with h5py.File(ext, "w") as h5:
        h5["x"] = np.arange(3)
    edit_h5(pol, d / "l-external.h5", lambda h5: h5.__setitem__("extra", h5py.ExternalLink(str(ext), "/x")))
    edit_h5(pol, d / "l-dangling.h5", lambda h5: h5.__setitem__("ghost", h5py.SoftLink("/no/such/dataset")))
    shutil.copy(pol, d / "good.h5")
    scenes = {
        "start-obstacle.yaml": "name: s\ngoals: {end: [2.0, 0.0]}\nobstacles: {circles: [{center: [0.0, 0.0], radius: 0.3}]}\n",
        "start-hole.yaml": "name: s\ngoals: {end: [2.0, 0.0]}\nstep_obstacles: {circles: [{center: [0.0, 0.0], radius: 0.3}]}\n",
        "no-goals.yaml": "name: s\ngoals: {sequence: []}\n",
        "far-start.yaml": "name: s\nstart: {xy: [1.0e308, 0]}\ngoals: {end: [2.0, 0.0]}\n",
        "alias.yaml": "name: s\ngoals: &g {end: [1.0, 0.0], sequence: [*g]}\n",
        "dupkey.yaml": "name: s\ngoals: {end: [1.0, 0.0]}\ngoals: {end: [5.0, 5.0]}\n",
        "board.yaml": ("name: s\ngoals: {end: [2.0, 0.0]}\nstep_obstacles:\n  checkerboard: {center: [1.0, 0.0], cell: 0.15, "
                       "rows: 100000, cols: 100000}\n"),
        "count.yaml": "name: s\ngoals: {sample: {sequence: {count: 1000, max_total: 3.0, min_leg: 0.1}}}\n",
        "iter.yaml": TWO_GOAL.replace("iterations: {autoregressive: 200, spline: 150}", "iterations: {autoregressive: 1e23}"),
        "esc.yaml": TWO_GOAL + "\"\\e[2J\\e[31mFAKE-OK\\e[0m\": 1\n",
    }
    for name, text in scenes.items():
        (d / name).write_text(text)
    os.mkfifo(d / "fifo")
    os.symlink("loop", d / "loop")
    os.mknod(d / "dev", 0o666 | 0o020000, os.makedev(1, 3))  # a character device like /dev/null
    (d / "out").mkdir()


#: (class, what the probe found, args, expected exit code, paths that must be unchanged)
CASES: list[tuple[int, str, list[str], int, list[str]]] = [
    (1, "train-vae writes its VAE over its dataset", ["train-vae", "--model", "autoregressive", "--dataset", "X.h5",
                                                       "--out", "X.h5", "--force", "--epochs", "1"], 2, ["X.h5"]),
    (1, "eval --out e.md: summary over the artifact", ["eval", "--scenario", "two_goal", "--seeds", "0", "--out",
                                                        "out/e.md"], 2, []),
    (1, "plan --replot P --plot P: the plan becomes a PNG", ["plan", "--replot", "P.h5", "--plot", "P.h5", "--force"], 2, ["P.h5"]),
    (1, "execute --plan P --plot P", ["execute", "--scenario", "two_goal", "--plan", "P.h5", "--plot", "P.h5", "--force"],
     2, ["P.h5"]),
    (1, "execute --out out/r.png (its own plot)", ["execute", "--scenario", "two_goal", "--plan", "P.h5", "--out",
                                                    "out/r.png"], 2, []),
    (1, "a char device (mknod) renamed over by a PNG", ["plan", "--replot", "P.h5", "--plot", "dev", "--force"], 2, []),
    (1, "--out DEV --force (a mknod /dev/null stand-in)", ["execute", "--scenario", "two_goal", "--plan", "P.h5", "--out",
                                                          "dev", "--force"], 2, []),
    (1, "--out /dev/full advises --force", ["plan", "--scenario", "two_goal", "--out", "/dev/full"], 2, []),
    (1, "--plot FIFO", ["plan", "--replot", "P.h5", "--plot", "fifo", "--force"], 2, []),
    (2, "schema_version a string", ["info", "m-schema-str.h5"], 3, []),
    (2, "kind a list", ["info", "m-kind-list.h5"], 3, []),
    (2, "payload a string", ["info", "--verify", "m-payload-str.h5"], 3, []),
    (2, "metrics a list", ["info", "m-metrics-list.h5"], 3, []),
    (2, "an inputs entry without sha256", ["info", "m-input-nosha.h5"], 3, []),
    (2, "manifest stored as an int array", ["info", "m-int-array.h5"], 3, []),
    (2, "a 100 000-deep JSON list", ["info", "m-deep.h5"], 3, []),
    (2, "model_config edited (latent size): plan", ["plan", "--scenario", "two_goal", "--vae", "vae-latent.h5", "--out",
                                                    "out/p1.h5"], 3, []),
    (2, "model_config edited: info --verify", ["info", "--verify", "vae-latent.h5"], 3, []),
    (2, "model_config not JSON: plan", ["plan", "--scenario", "two_goal", "--vae", "vae-notjson.h5", "--out", "out/p2.h5"], 3, []),
    (2, "model_config not JSON: info --verify", ["info", "--verify", "vae-notjson.h5"], 3, []),
    (2, "an external link: info --verify", ["info", "--verify", "l-external.h5"], 3, []),
    (2, "a dangling soft link: info --verify", ["info", "--verify", "l-dangling.h5"], 3, []),
    (2, "a dangling soft link: info", ["info", "l-dangling.h5"], 3, []),
    (2, "info A B C stops at the first bad file", ["info", "good.h5", "l-dangling.h5", "P.h5"], 3, []),
    (3, "start inside an obstacle", ["plan", "--scenario", "start-obstacle.yaml", "--out", "out/p3.h5"], 2, []),
    (3, "start inside a hole", ["plan", "--scenario", "start-hole.yaml", "--out", "out/p4.h5"], 2, []),
    (3, "goals: {sequence: []}: plan", ["plan", "--scenario", "no-goals.yaml", "--out", "out/p5.h5"], 2, []),
    (3, "goals: {sequence: []}: execute --mpc", ["execute", "--mpc", "--scenario", "no-goals.yaml", "--out", "out/r1.h5"], 2, []),
    (3, "start.xy [1e308, 0]", ["plan", "--scenario", "far-start.yaml", "--out", "out/p6.h5"], 2, []),
    (3, "execute --scenario slalom --plan <2 Goal plan>", ["execute", "--scenario", "slalom", "--plan", "P.h5", "--out",
                                                           "out/r2.h5"], 3, []),
    (3, "YAML self-referencing alias", ["plan", "--scenario", "alias.yaml", "--out", "out/p7.h5"], 2, []),
    (3, "YAML duplicate keys", ["plan", "--scenario", "dupkey.yaml", "--out", "out/p8.h5"], 2, []),
    (3, "100 000 x 100 000 checkerboard", ["plan", "--scenario", "board.yaml", "--out", "out/p9.h5"], 2, []),
    (3, "goals.sample.sequence.count: 1000", ["eval", "--scenario", "count.yaml", "--seeds", "0", "--out", "out/e2.h5"], 2, []),
    (3, "iterations: 1e23 (scenario)", ["plan", "--scenario", "iter.yaml", "--out", "out/p10.h5"], 2, []),
    (3, "iterations: 1e23 (--set)", ["plan", "--scenario", "two_goal", "--set", "iterations=1e23", "--out", "out/p11.h5"], 2, []),
    (3, "--samples 100000000", ["plan", "--scenario", "two_goal", "--samples", "100000000", "--out", "out/p12.h5"], 2, []),
    (3, "--seed 99999999999999999999 (plan)", ["plan", "--scenario", "two_goal", "--seed", "99999999999999999999", "--out",
                                               "out/p13.h5"], 2, []),
    (3, "--seed 99999999999999999999 (execute)", ["execute", "--scenario", "two_goal", "--plan", "P.h5", "--seed",
                                                  "99999999999999999999", "--out", "out/r3.h5"], 2, []),
    (3, "execute --duration 0", ["execute", "--scenario", "two_goal", "--plan", "P.h5", "--duration", "0", "--out",
                                 "out/r4.h5"], 2, []),
    (4, "--scenario /dev/null", ["plan", "--scenario", "/dev/null", "--out", "out/p14.h5"], 2, []),
    (4, "--scenario FIFO", ["plan", "--scenario", "fifo", "--out", "out/p15.h5"], 2, []),
    (4, "--config /dev/stdin (a pipe)", ["plan", "--scenario", "two_goal", "--config", "/dev/stdin", "--out", "out/p16.h5"], 2, []),
    (4, "--scenario a symlink loop", ["plan", "--scenario", "loop", "--out", "out/p17.h5"], 2, []),
    (4, "ESC codes in a scenario key", ["plan", "--scenario", "esc.yaml", "--out", "out/p18.h5"], 2, []),
    (4, "ESC codes in a manifest command: info", ["info", "m-esc-command.h5"], 0, []),
]


def last_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    return lines[-1] if lines else ""


def judge(code: int, want: int, out: str, err: str) -> tuple[bool, str]:
    text = out + err
    if "\x1b" in text:
        return False, "raw ESC in the output"
    if "Traceback" in text or "unexpected" in text:
        return False, "traceback / unexpected"
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    if want == 0:
        return code == 0, ""
    return code == want and len(errors) == 1, "" if len(errors) == 1 else f"{len(errors)} error lines"


def run_case(d: Path, args: list[str], env: dict) -> tuple[int, str, str, float]:
    t0 = time.monotonic()
    p = subprocess.run(["timeout", "300", sys.executable, "-m", "gmmloco_cli", *args], cwd=d, env=env, text=True,
                       capture_output=True, input="")  # input="": /dev/stdin is an empty pipe
    return p.returncode, p.stdout, p.stderr, time.monotonic() - t0


#: seconds after "compiling the planner once" at which run i sends SIGINT (tracing, then XLA's native compile)
SIGINT_DELAYS = (5.0, 20.0, 40.0)


def sigint_run(d: Path, env: dict, i: int) -> tuple[int, float, str]:
    """execute --mpc with an empty compile cache; SIGINT SIGINT_DELAYS[i] s after 'compiling the planner once'."""
    env = {**env, "JAX_COMPILATION_CACHE_DIR": str(d / f"cold-cache-{i}")}
    p = subprocess.Popen([sys.executable, "-c", WITH_SIGINT, "execute", "--mpc", "--scenario", "two_goal_mpc", "--out",
                          f"out/mpc{i}.h5"], cwd=d, env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines = []
    for line in p.stderr:
        lines.append(line)
        if "compiling the planner once" in line:
            break
    time.sleep(SIGINT_DELAYS[i % len(SIGINT_DELAYS)])
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    try:
        out, err = p.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
    return p.returncode, time.monotonic() - t0, last_line("".join(lines) + err)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("plan", type=Path, help="a 2 Goal plan artifact")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/probe-38.md")
    ap.add_argument("--sigint-runs", type=int, default=3)
    args = ap.parse_args(argv)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu", "MPLBACKEND": "Agg"}
    rows, ok_count = [], 0
    with tempfile.TemporaryDirectory(prefix="probe38-") as tmp:
        d = Path(tmp)
        fixtures(d, args.plan.resolve())
        for cls, what, cmd, want, keep in CASES:
            before = {k: sha(d / k) for k in keep}
            code, out, err, secs = run_case(d, cmd, env)
            ok, why = judge(code, want, out, err)
            changed = [k for k in keep if sha(d / k) != before[k]]
            if changed:
                ok, why = False, f"{', '.join(changed)} changed"
            if "dev" in cmd and not (d / "dev").is_char_device():
                ok, why = False, "the device was replaced"
            ok_count += ok
            line = last_line(err) or last_line(out)
            if want == 0:  # a table: the row that shows what the case is about
                line = next((x for x in out.splitlines() if "FAKE-OK" in x), line).strip()
            rows.append((cls, what, "gmmloco " + " ".join(cmd), code, want, ok, why, line, secs))
            print(f"[{'ok' if ok else 'FAIL'}] {code} ({secs:.1f} s) {' '.join(cmd)}\n      {line[:200]}", flush=True)
        sig = [sigint_run(d, env, i) for i in range(args.sigint_runs)]
    n = len(CASES) + (1 if sig else 0)
    sig_ok = bool(sig) and all(code == 130 and secs < 12 for code, secs, _ in sig)
    md = ["# Issue #38 probe, rerun", "",
          f"`PYTHONPATH=$PWD python bench/probe_38.py PLAN.h5` on the 2-core CPU machine, {time.strftime('%Y-%m-%d')}: "
          f"every command under `timeout 300 python -m gmmloco_cli`, in a scratch folder with fixtures made by the "
          f"script. **{ok_count + sig_ok} of {n}** listed instances give the expected outcome (a one-line `error:` "
          "with the expected exit code, no traceback, no raw control character, inputs unchanged; the `info` "
          "of an ESC-laden manifest exits 0 with the ESC escaped; Ctrl-C exits 130 within the grace period). "
          "PLAN.h5: `gmmloco plan --scenario two_goal --iterations 3 --out PLAN.h5`.", "",
          "| # | class | probe instance | command | exit (expected) | ok | last line of output |",
          "| --- | --- | --- | --- | --- | --- | --- |"]
    for i, (cls, what, cmd, code, want, ok, why, line, _) in enumerate(rows, 1):
        cell = line.replace("|", "\\|")
        md.append(f"| {i} | {cls} | {what} | `{cmd}` | {code} ({want}) | {'yes' if ok else 'NO: ' + why} | {cell} |")
    if sig:
        detail = "; ".join(f"exit {code} {secs:.1f} s after SIGINT" for code, secs, _ in sig)
        at = ", ".join(f"{SIGINT_DELAYS[i % len(SIGINT_DELAYS)]:g}" for i in range(len(sig)))
        md.append(f"| {len(rows) + 1} | 4 | SIGINT {at} s into a cold-cache compile of `execute --mpc` | "
                  f"`gmmloco execute --mpc --scenario two_goal_mpc` + SIGINT | {detail} (130, < 10 s grace) | "
                  f"{'yes' if sig_ok else 'NO'} | {sig[-1][2].replace('|', chr(92) + '|')} |")
    args.out.write_text("\n".join(md) + "\n")
    print(f"{ok_count + sig_ok} of {n} ok; wrote {args.out}")
    return 0 if ok_count + sig_ok == n else 1


if __name__ == "__main__":
    sys.exit(main())
