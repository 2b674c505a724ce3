"""Default configuration of gen-dataset (Table A.1 for the commands; controller values documented in
each controller module) and its conversion into the controller's parameter dataclasses."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

from stages.dataset.commands import CommandParams
from stages.dataset.controller import ControllerParams
from stages.dataset.gait import GaitParams
from stages.dataset.mpc import MpcParams
from stages.dataset.wbc import WbcParams

#: Config keys that do not change any trajectory (so a resumed run may change them).
RUNTIME_KEYS = ("num_trajectories", "workers", "ray_address")


def _asdict(obj: Any) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(obj).items()}


def default_config() -> dict[str, Any]:
    ctl = ControllerParams()
    controller = {k: v for k, v in _asdict(ctl).items() if k not in ("gait", "mpc", "wbc")}
    return {
        "num_trajectories": 1000,
        "duration": 15.0,  # s recorded per trajectory
        "seed": 0,
        "backend": "drake",
        "workers": 0,  # 0: one per CPU core
        "ray_address": "",
        "warmup": 2.0,  # s simulated before recording (trot in place, then ramp to the first command)
        "valid_every": 10,  # every n-th trajectory index (index % n == n - 1) goes to /mask/valid
        "sim": {"time_step": 0.001, "control_rate": 500.0},
        "record": {"fps": 50, "contact_threshold": 5.0},  # N of normal force for "in contact"
        "fall": {"min_height": 0.15, "max_tilt": 0.7},  # m, rad; body-ground contact also counts
        "storage": {"position": 4, "velocity": 3, "joint_velocity": 2, "torque": 1, "quaternion": 5},  # see store.py
        "commands": _asdict(CommandParams()),
        "controller": controller,
        "gait": _asdict(GaitParams()),
        "mpc": _asdict(MpcParams()),
        "wbc": _asdict(WbcParams()),
    }


def _tupled(d: dict[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def controller_params(cfg: dict[str, Any]) -> ControllerParams:
    return ControllerParams(
        gait=GaitParams(**_tupled(cfg["gait"])),
        mpc=MpcParams(**_tupled(cfg["mpc"])),
        wbc=WbcParams(**_tupled(cfg["wbc"])),
        **_tupled(cfg["controller"]),
    )


def command_params(cfg: dict[str, Any]) -> CommandParams:
    return CommandParams(**_tupled(cfg["commands"]))


def fingerprint(cfg: dict[str, Any]) -> str:
    """Hash of everything that determines the trajectories (the config minus :data:`RUNTIME_KEYS`)."""
    core = {k: v for k, v in cfg.items() if k not in RUNTIME_KEYS}
    return hashlib.sha256(json.dumps(core, sort_keys=True).encode()).hexdigest()[:16]
