"""Every script in examples/ runs (the toolchain end to end on tiny settings)."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.full  # ~8 min on 2 cores (train-policy's MJX compile); the stages' own tests cover each step
def test_pipeline_script(tmp_path):
    proc = subprocess.run(["bash", str(ROOT / "examples" / "pipeline.sh"), str(tmp_path)], capture_output=True, text=True,
                          timeout=1500, env={**os.environ})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "pipeline ok" in proc.stdout
    for name in ("dataset.h5", "vae-ar.h5", "vae-spline.h5", "policy.h5", "plan-ar.h5", "rollout-open.h5", "rollout-mpc.h5"):
        assert (tmp_path / name).stat().st_size > 0, name
