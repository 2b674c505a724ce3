"""The rollout artifact (kind ``rollout``), schema version 1, and reading it without the execute stage::

    /robot      time [N], qpos [N, 19], base_pos [N, 3], base_quat [N, 4], base_rpy [N, 3],
                feet_pos [N, 4, 3], contact [N, 4]                 (what the simulated robot did)
    /reference  base_pos [N, 3], base_rpy [N, 3], feet_pos [N, 4, 3], contact [N, 4]
                                                                   (the reference step tracked at each step)
    /errors     base_pos_err_m [N], base_angle_err_rad [N], feet_err_m [N], collisions [N], goal_index [N],
                plan_index [N]
    /replans    step [R], active_step [R], delay_steps [R], plan_seconds [R], goal_index [R], best_reward [R],
                plan_base_pos [R, T, 3], plan_feet_pos [R, T, 4, 3], plan_contact [R, T, 4]
    /scene      goals [G, 2]; attrs obstacles / step_obstacles (JSON lists of {type: Circle|Rect, fields}; a
                moving obstacle also has its ``motion`` in the scenario schema's form, stages.motion)
    root attrs  scenario (JSON), mode; the manifest's metrics are the ``gmmloco execute --json`` result

The execute stage writes it (:func:`stages.execute.store.write_rollout`) and reads it back with the scene
as a ``SceneSpec`` (:func:`stages.execute.store.read_rollout`); layers below execute (the policy's planned
references, :mod:`stages.policy.planned`) read the arrays here.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from stages import artifact
from stages.errors import ArtifactError

GROUPS = ("robot", "reference", "errors", "replans")


def read_arrays(path: str | Path, groups: Sequence[str] = GROUPS) -> dict[str, Any]:
    """``groups`` of a rollout artifact as {name: {dataset: array}}, plus ``metrics``, ``mode`` and ``scene``
    ({goals [G, 2], obstacles, step_obstacles: lists of dicts with their ``type``}); ArtifactError if the
    file is not a complete rollout."""
    with artifact.open_artifact(path, "rollout") as a:
        try:
            sc = a["scene"]
            scene = {"goals": np.asarray(sc["goals"][()]), "obstacles": json.loads(sc.attrs["obstacles"]),
                     "step_obstacles": json.loads(sc.attrs["step_obstacles"])}
            return {g: {k: np.asarray(v[()]) for k, v in a[g].items()} for g in groups} | {
                "metrics": a.manifest.metrics, "mode": str(a.h5.attrs["mode"]), "scene": scene}
        except KeyError as exc:
            raise ArtifactError(f"{path} is an incomplete rollout artifact ({exc}); rerun `gmmloco execute`") from exc
