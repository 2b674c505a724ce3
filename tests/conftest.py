import os
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_shared = ROOT.parent / "shared" / "menagerie"
if "MENAGERIE_ROOT" not in os.environ and (_shared / "unitree_go2").is_dir():
    os.environ["MENAGERIE_ROOT"] = str(_shared)
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering; must be set before mujoco is imported
# One JAX persistent compilation cache for the whole run (every xdist worker and every CLI subprocess the
# tests start inherit it): the suite compiles the same planners and policies many times over.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or str(os.getpid())
    os.environ["JAX_COMPILATION_CACHE_DIR"] = os.path.join(tempfile.gettempdir(), "gmmloco-test-jax-cache", _run)
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")


@pytest.fixture
def run_cli(capsys):
    """Run the gmmloco CLI in-process. Returns (exit_code, stdout, stderr)."""
    from gmmloco_cli.app import main
    from gmmloco_cli.common import STATE

    def run(*args: str):
        STATE.verbose, STATE.quiet = 0, False
        code = main([str(a) for a in args])
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run


@pytest.fixture
def run_subprocess():
    """Run ``python -m gmmloco_cli`` in a subprocess (real exit codes, no shared state)."""
    import subprocess

    def run(*args: str, cwd=None, timeout=600):
        proc = subprocess.run(
            [sys.executable, "-m", "gmmloco_cli", *map(str, args)],
            capture_output=True, text=True, cwd=cwd, timeout=timeout, env={**os.environ},
        )
        return proc.returncode, proc.stdout, proc.stderr

    return run


@pytest.fixture(scope="session")
def synthetic_dataset(tmp_path_factory):
    """Path of a small *synthetic* kinematic-trot dataset artifact (see tests/synthetic.py)."""
    from tests.synthetic import write_synthetic_dataset

    return write_synthetic_dataset(tmp_path_factory.mktemp("data") / "synthetic.h5")


#: the longest test files (minutes on a 2-core CPU), started first so that `-n 2 --dist loadfile`
#: does not leave one of them to run alone at the end
_LONG_FIRST = ("test_examples.py", "test_policy_train.py", "test_eval_runner.py", "test_dataset_gen.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(_LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: the rest keep their order
