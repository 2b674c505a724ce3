"""The shipped default artifacts under ``artifacts/`` and how command-line names resolve to them.

A shipped path is looked up relative to the working directory first (so a checkout's own
``artifacts/`` wins when run from there), then relative to the installed source tree.
"""

from __future__ import annotations

from pathlib import Path

from stages.errors import ArtifactError
from stages.paths import what_is

REPO_ROOT = Path(__file__).resolve().parents[1]
DATASET = "artifacts/dataset.h5"
POLICY = "artifacts/policy.h5"
#: --vae names -> shipped files, and the train-vae options that make each
VAES: dict[str, tuple[str, str]] = {
    "autoregressive": ("artifacts/vae-ar.h5", "--model autoregressive"),
    "autoregressive-nocontact": ("artifacts/vae-ar-nocontact.h5", "--model autoregressive --no-contact-context"),
    "spline": ("artifacts/vae-spline.h5", "--model spline"),
}


def shipped(rel: str) -> Path:
    """A shipped artifact path: relative to the working directory if it exists there, else the source tree."""
    p = Path(rel)
    if p.exists() or not (REPO_ROOT / rel).exists():
        return p
    return REPO_ROOT / rel


def vae_file(vae: str) -> Path:
    """The path ``--vae NAME|PATH`` names (whether or not it exists)."""
    return shipped(VAES[vae][0]) if vae in VAES else Path(vae)


def vae_path(vae: str) -> tuple[Path, str]:
    """``autoregressive``, ``autoregressive-nocontact``, ``spline`` or a file path -> (path, label)."""
    if vae in VAES:
        rel, opts = VAES[vae]
        p = vae_file(vae)
        if what_is(p) == "does not exist":
            raise ArtifactError(f"the shipped {vae} VAE {rel} does not exist; train it with `gmmloco train-vae {opts} "
                                f"--dataset {DATASET} --out {rel}` or pass --vae PATH")
        return p, vae
    p = Path(vae)
    if what_is(p) == "does not exist":  # a FIFO, a device or a link loop is named as such when it is opened
        raise ArtifactError(f"VAE artifact {p} does not exist (--vae takes {', '.join(VAES)} or a path)")
    return p, str(p)


def policy_path(path: str | Path | None = None) -> Path:
    p = Path(path) if path is not None else shipped(POLICY)
    if what_is(p) == "does not exist":
        raise ArtifactError(f"policy artifact {p} does not exist; train one with `gmmloco train-policy --dataset "
                            f"{DATASET} --out {POLICY}` or pass --policy PATH")
    return p
