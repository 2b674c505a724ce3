"""Loading the Go2 model from mujoco-menagerie (robot ``unitree_go2``).

Entry points: ``go2`` / ``scene`` (torque motors; Drake and CPU MuJoCo) and ``go2_mjx`` / ``scene_mjx``
(position actuators, primitive collision geoms; MJX). ``MENAGERIE_ROOT`` (a folder holding
``unitree_go2/``) is honoured first, which is how offline machines find the model; otherwise the
``mujoco_menagerie`` package resolves (and if needed downloads) it; it is imported only then.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco

from stages.errors import ModelNotFoundError
from stages.robot.constants import ROBOT

ENTRIES = ("go2", "scene", "go2_mjx", "scene_mjx")


def _check_entry(entry: str) -> None:
    if entry not in ENTRIES:
        raise ValueError(f"unknown Go2 model entry {entry!r}; choose one of {', '.join(ENTRIES)}")


def model_dir() -> Path:
    """The ``unitree_go2`` folder (holding go2.xml, scene.xml, assets/...)."""
    root = os.environ.get("MENAGERIE_ROOT")
    if root:
        folder = Path(root) / ROBOT
        if not (folder / "go2.xml").is_file():
            raise ModelNotFoundError(
                f"MENAGERIE_ROOT={root} has no {ROBOT}/go2.xml; point MENAGERIE_ROOT at a folder holding "
                f"{ROBOT}/ (for example ../shared/menagerie)"
            )
        return folder
    try:
        import mujoco_menagerie
    except ImportError as exc:
        raise ModelNotFoundError(
            "the Go2 model was not found: install mujoco-menagerie or set MENAGERIE_ROOT to a folder "
            f"holding {ROBOT}/"
        ) from exc
    try:
        return Path(mujoco_menagerie.get(ROBOT).path(progress=None))
    except Exception as exc:  # noqa: BLE001 - download or cache errors of any kind
        raise ModelNotFoundError(
            f"the Go2 model could not be found or downloaded ({type(exc).__name__}: {exc}); "
            f"set MENAGERIE_ROOT to a folder holding {ROBOT}/ (for example ../shared/menagerie)"
        ) from exc


def xml_path(entry: str = "scene") -> Path:
    _check_entry(entry)
    path = model_dir() / f"{entry}.xml"
    if not path.is_file():
        raise ModelNotFoundError(f"{path} is missing; check MENAGERIE_ROOT or the mujoco-menagerie install")
    return path


def load_mj_model(entry: str = "scene") -> mujoco.MjModel:
    """Compile a Go2 entry point into a ``mujoco.MjModel``."""
    return mujoco.MjModel.from_xml_path(str(xml_path(entry)))


def load_mj_spec(entry: str = "scene") -> mujoco.MjSpec:
    """The entry as an editable ``mujoco.MjSpec`` (add obstacles, markers, ... then ``.compile()``)."""
    return mujoco.MjSpec.from_file(str(xml_path(entry)))
