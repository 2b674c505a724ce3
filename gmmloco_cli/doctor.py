"""``gmmloco doctor``: is this installation complete? One line per check, with the fix for each failure.

Checks: the key packages and their versions (against ``constraints.txt``, the lock the test suite passed
with, when the checkout has it), JAX's devices, MuJoCo offscreen rendering (one frame of the Go2 scene
with the ``MUJOCO_GL`` backend), where the Go2 model comes from (``MENAGERIE_ROOT`` or the
mujoco-menagerie package), the Drake import, and the shipped artifacts (present, readable and matching
their payload checksums). Exit 0 when everything needed works, 1 otherwise; a version that differs
from the lock is a warning, not a failure.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from importlib import metadata

import typer
from rich.text import Text

from gmmloco_cli.common import emit, out_console
from stages.errors import printable

#: distribution name -> why it matters (shown when it is missing)
PACKAGES: dict[str, str] = {
    "numpy": "arrays everywhere",
    "jax": "VAEs, planner, policy",
    "jaxlib": "JAX's compiled backend",
    "flax": "VAE and policy networks",
    "optax": "training",
    "h5py": "artifacts",
    "mujoco": "simulation and rendering",
    "mujoco-mjx": "policy training (MJX)",
    "brax": "PPO",
    "drake": "gen-dataset (Drake backend)",
    "osqp": "gen-dataset (MPC)",
    "typer": "the CLI",
    "rich": "the CLI",
    "pyyaml": "configs and scenarios",
    "matplotlib": "figures",
    "mediapy": "videos",
}
INSTALL_FIX = 'pip install -c constraints.txt -e ".[dev]"  (in the gmmloco checkout)'


@dataclass
class Check:
    name: str
    status: str  # "ok", "warn" or "fail"
    detail: str
    fix: str = ""


def _constraints() -> dict[str, str]:
    """Pinned versions from the checkout's constraints.txt ({} if there is none)."""
    from stages.shipped import REPO_ROOT

    path = REPO_ROOT / "constraints.txt"
    pins: dict[str, str] = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            line = line.split("#", 1)[0].strip()
            if "==" in line:
                name, version = line.split("==", 1)
                pins[name.strip().lower().replace("_", "-")] = version.strip().split(";")[0].strip()
    return pins


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def check_packages() -> list[Check]:
    pins = _constraints()
    out = []
    for name, why in PACKAGES.items():
        try:
            version = metadata.version(name)
        except metadata.PackageNotFoundError:
            out.append(Check(f"package {name}", "fail", f"not installed ({why})", INSTALL_FIX))
            continue
        pin = pins.get(name)
        if pin and pin != version:
            out.append(Check(f"package {name}", "warn", f"{version} (the lock constraints.txt has {pin}; the suite "
                             "and the shipped artifacts were made with that)", INSTALL_FIX))
        else:
            out.append(Check(f"package {name}", "ok", version + (" (as locked)" if pin else "")))
    return out


def check_jax() -> Check:
    try:
        import jax

        devices = jax.devices()
    except Exception as exc:  # noqa: BLE001 - any backend failure is the finding
        return Check("jax devices", "fail", f"{type(exc).__name__}: {exc}",
                     "reinstall jax/jaxlib, or set JAX_PLATFORMS=cpu to skip a broken GPU backend")
    kinds = sorted({d.platform for d in devices})
    return Check("jax devices", "ok", f"{len(devices)} x {'/'.join(kinds)} ({', '.join(str(d) for d in devices[:4])}"
                 f"{', ...' if len(devices) > 4 else ''})")


def check_model() -> Check:
    from stages.errors import ModelNotFoundError
    from stages.robot.model import model_dir

    root = os.environ.get("MENAGERIE_ROOT")
    try:
        folder = model_dir()
    except ModelNotFoundError as exc:
        return Check("go2 model", "fail", str(exc), "export MENAGERIE_ROOT=/path/to/menagerie (a folder holding "
                     "unitree_go2/), or pip install mujoco-menagerie on a machine with internet access")
    source = f"MENAGERIE_ROOT={root}" if root else "the mujoco-menagerie package"
    return Check("go2 model", "ok", f"{folder} (from {source})")


def check_render() -> Check:
    backend = os.environ.get("MUJOCO_GL", "(unset: MuJoCo's default)")
    fix = ("install EGL (Debian/Ubuntu: apt-get install libegl1 libgl1), or set MUJOCO_GL=osmesa with "
           "libosmesa6 installed; only --video needs rendering")
    try:
        import mujoco
        import numpy as np

        from stages.robot.model import load_mj_model

        model = load_mj_model("scene")
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        t0 = time.perf_counter()
        with mujoco.Renderer(model, 48, 64) as renderer:
            renderer.update_scene(data)
            frame = renderer.render()
        seconds = time.perf_counter() - t0
    except Exception as exc:  # noqa: BLE001 - a missing GL library shows up as any of several errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return Check("mujoco rendering", "fail", f"MUJOCO_GL={backend}: {type(exc).__name__}: {first}", fix)
    if frame.shape != (48, 64, 3) or int(np.ptp(frame)) == 0:
        return Check("mujoco rendering", "fail", f"MUJOCO_GL={backend}: the frame is blank", fix)
    return Check("mujoco rendering", "ok", f"MUJOCO_GL={backend}: one 64x48 frame of the Go2 scene in {seconds:.2f} s")


def check_drake() -> Check:
    try:
        import pydrake
        from pydrake.multibody.plant import MultibodyPlant  # noqa: F401 - the part gen-dataset needs
    except Exception as exc:  # noqa: BLE001
        return Check("drake", "fail", f"cannot import pydrake ({type(exc).__name__}: {exc})",
                     "pip install drake (or use gen-dataset --backend mujoco)")
    version = getattr(pydrake, "__version__", None) or metadata.version("drake")
    return Check("drake", "ok", f"pydrake {version} imports")


def check_artifacts() -> list[Check]:
    from gmmloco_cli.info import verify
    from stages.artifact import read_manifest
    from stages.errors import GmmlocoError
    from stages.shipped import DATASET, POLICY, VAES, shipped

    expected = {DATASET: "dataset", POLICY: "policy", **{rel: "vae" for rel, _ in VAES.values()}}
    out = []
    for rel, kind in expected.items():
        path = shipped(rel)
        name = f"artifact {rel}"
        if not path.exists():
            out.append(Check(name, "fail", "missing", "restore artifacts/ from the gmmloco checkout (git checkout -- "
                             "artifacts) or pass explicit artifact paths to each command"))
            continue
        t0 = time.perf_counter()
        try:
            r = verify(path, kind)
        except GmmlocoError as exc:
            out.append(Check(name, "fail", str(exc), "git checkout -- artifacts (restores the shipped files)"))
            continue
        if r["verified"]:
            out.append(Check(name, "ok", f"{kind}, {r['datasets']} datasets verified in {time.perf_counter() - t0:.1f} s"))
            made_with = read_manifest(path).environment.get("mujoco")
            if kind == "policy" and made_with and made_with != _version("mujoco"):
                out.append(Check(f"{name} mujoco", "warn", f"trained with mujoco {made_with}, {_version('mujoco')} "
                                 "is installed (simulation results may differ slightly)",
                                 f"pip install mujoco=={made_with} mujoco-mjx=={made_with} to match it exactly"))
        else:
            out.append(Check(name, "warn", f"{kind}, readable, but it has no payload checksums to verify",
                             "update the checkout (git pull): newer shipped artifacts carry checksums"))
    return out


CHECKS: tuple[Callable[[], Check | list[Check]], ...] = (
    check_packages, check_jax, check_model, check_render, check_drake, check_artifacts,
)


def _line(c: Check) -> Text:
    style = {"ok": "green", "warn": "yellow", "fail": "bold red"}[c.status]
    text = Text.assemble((f"{c.status:<4}", style), printable(f" {c.name}: {c.detail}"))
    if c.fix and c.status != "ok":
        text.append(printable(f"  -> fix: {c.fix}"))
    return text


def doctor(as_json: bool = typer.Option(False, "--json", help="Print the checks as one JSON object.")) -> None:
    """Check the installation: packages, JAX devices, MuJoCo rendering, the Go2 model, Drake, shipped artifacts."""
    checks: list[Check] = []
    for fn in CHECKS:
        try:
            result = fn()
        except Exception as exc:  # noqa: BLE001 - a check that crashes is a failed check, not a crashed doctor
            result = Check(fn.__name__.removeprefix("check_"), "fail", f"{type(exc).__name__}: {exc}",
                           "rerun with -v and report it")
        for c in result if isinstance(result, list) else [result]:
            checks.append(c)
            if not as_json:
                out_console.print(_line(c))
    failed = [c for c in checks if c.status == "fail"]
    if as_json:
        emit({"ok": not failed, "checks": [asdict(c) for c in checks]}, as_json=True)
    elif failed:
        out_console.print(Text(f"{len(failed)} check(s) failed; see the fixes above"), style="bold red")
    else:
        warned = sum(c.status == "warn" for c in checks)
        out_console.print(Text(f"all {len(checks)} checks passed" + (f" ({warned} warnings)" if warned else "")))
    if failed:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("doctor")(doctor)

