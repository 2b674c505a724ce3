"""One resumable GPU job: train a VAE with the thesis settings, then benchmark it; copy everything to --out-dir.

  python3 bench/vae_gpu_job.py --variant ar|ar-nocontact|spline [--dataset artifacts/dataset.h5]
                               [--work /tmp/vae] [--out-dir $OUT] [--time-budget 420] [--skip-bench]

Runs ``gmmloco train-vae`` (thesis defaults: AR 400 epochs, first 100 trajectories, batch 1024; spline
14 000 iterations, batch 16) with ``--out <work>/<name>.h5`` and ``--time-budget``; if a checkpoint of
an earlier call is in <work> (same warm machine) it adds ``--resume``. When training is complete it
runs bench/vae_bench.py on the trained model. Everything in <work> (artifact, PNGs, metrics.json,
train-vae JSON, bench JSON, checkpoint if unfinished) is copied to --out-dir. Exit code: train-vae's.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

VARIANTS = {
    "ar": ("vae-ar", ["--model", "autoregressive"]),
    "ar-nocontact": ("vae-ar-nocontact", ["--model", "autoregressive", "--no-contact-context"]),
    "spline": ("vae-spline", ["--model", "spline"]),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", choices=sorted(VARIANTS), required=True)
    ap.add_argument("--dataset", default="artifacts/dataset.h5")
    ap.add_argument("--work", default="/tmp/vae")
    ap.add_argument("--out-dir", default=None)
    ap.add_argument("--time-budget", type=float, default=420.0)
    ap.add_argument("--skip-bench", action="store_true")
    ap.add_argument("extra", nargs="*", help="more train-vae options after --, e.g. -- --epochs 10")
    a = ap.parse_args()
    from gmmloco_cli.app import main as gmmloco

    name, opts = VARIANTS[a.variant]
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    out = work / f"{name}.h5"
    args = ["train-vae", *opts, "--dataset", a.dataset, "--out", str(out), "--time-budget", str(a.time_budget),
            "--set", "checkpoint_every_s=60", "--json", *a.extra]
    if (work / f"{name}.h5.ckpt.h5").exists():
        args.append("--resume")
    t0 = time.time()
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = gmmloco(args)
    (work / f"{name}.train.json").write_text(buf.getvalue())
    print(f"train-vae rc={rc} in {time.time() - t0:.0f} s: {buf.getvalue()[:400]}", file=sys.stderr)
    complete = False
    with contextlib.suppress(ValueError):
        complete = bool(json.loads(buf.getvalue().strip().splitlines()[-1]).get("complete"))
    if rc == 0 and complete and not a.skip_bench:
        model = "spline" if a.variant == "spline" else "autoregressive"
        bench = subprocess.run([sys.executable, str(ROOT / "bench" / "vae_bench.py"), "--model", model, "--dataset",
                                a.dataset, "--vae", str(out), "--batches", "20", "--train-reps", "3"],
                               capture_output=True, text=True)
        (work / f"{name}.bench.json").write_text(bench.stdout or bench.stderr[-4000:])
    if a.out_dir:
        dest = Path(a.out_dir)
        dest.mkdir(parents=True, exist_ok=True)
        for p in work.iterdir():
            if p.name.startswith(name):
                if p.is_dir():
                    shutil.copytree(p, dest / p.name, dirs_exist_ok=True)
                else:
                    shutil.copy2(p, dest / p.name)
    return rc


if __name__ == "__main__":
    sys.exit(main())
