"""What ``gmmloco eval`` runs: ``--scenario NAME|FILE|FAMILY`` x seeds -> one job per seed.

A job is the concrete scene of one seed (a scenario mapping without sample sections), its start spec
(``standing`` or ``dataset:NAME:STEP``) and the seed (also the planner's and the pushes' seed):

- a family: the generated scene of the seed (:func:`stages.eval.families.generate`), started standing
  (with ``start="dataset"`` from a random dataset state drawn with ``default_rng(seed)``);
- a scenario with ``start.sample`` / ``goals.sample``: one draw per seed from ``numpy.random.default_rng(seed)``
  through :func:`stages.plan.start.sample_cases`, the draw ``plan --eval 1 --eval-goals 1 --seed SEED``
  makes first (with ``start="dataset"`` also a random dataset start state, as ``plan --eval``);
- any other scenario: the file's scene for every seed (the seeds vary the planner).

A job's ``key`` hashes its scene, start and seed: a finished run is reused on ``--resume`` only if its
key matches.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from stages import limits
from stages.errors import UsageError
from stages.eval import families as F
from stages.plan.scenario import Scenario, builtin_paths, check_scene, load_scenario, parse_scenario
from stages.plan.start import random_dataset_starts, sample_cases

DEFAULT_SEEDS = "0-9"
MAX_SEEDS = limits.MAX_SEEDS


@dataclasses.dataclass(frozen=True)
class Target:
    """What ``--scenario`` named: a family (with resolved parameters) or a scenario."""

    kind: str  # family | scenario
    name: str  # the family name, or the scenario's name
    stem: str  # for default file names
    params: dict | None = None  # family parameters
    scenario: Scenario | None = None

    def identity(self) -> dict[str, Any]:
        """What identifies the target in the eval fingerprint."""
        if self.kind == "family":
            return {"family": self.name, "params": self.params}
        return {"scenario": self.scenario.raw}


@dataclasses.dataclass(frozen=True)
class Job:
    seed: int
    scenario: dict  # the seed's scene: a scenario mapping (no sample sections)
    start: str  # standing | dataset:NAME:STEP
    key: str

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def parse_seeds(seeds: str | None, num: int | None) -> list[int]:
    """``--seeds 0-19`` / ``3`` / ``0-4,10,12-13`` or ``--num N`` (seeds 0..N-1) -> sorted distinct seeds."""
    if seeds is not None and num is not None:
        raise UsageError("give either --seeds or --num, not both")
    if num is not None:
        if num < 1:
            raise UsageError(f"--num must be at least 1, got {num}")
        seeds = f"0-{num - 1}"
    text = DEFAULT_SEEDS if seeds is None else seeds
    out: set[int] = set()
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise UsageError(f"--seeds takes ranges like 0-19, 3 or 0-4,10 (integers >= 0), got {text!r}")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi > limits.MAX_SEED:
            raise UsageError(f"--seeds {part.strip()}: seeds are integers in [0, {limits.MAX_SEED}]")
        if hi < lo:
            raise UsageError(f"--seeds {part.strip()} is an empty range (the end is below the start); e.g. 0-19")
        if hi - lo + 1 + len(out) > MAX_SEEDS:
            raise UsageError(f"--seeds {text}: more than {MAX_SEEDS} seeds")
        out.update(range(lo, hi + 1))
    return sorted(out)


def resolve_target(text: str, family_sets: list[str] | None = None) -> Target:
    """A family name, a built-in scenario (stem or name) or a scenario file. UsageError if none."""
    given = F.parse_family_sets(family_sets)
    if text in F.FAMILIES:
        return Target("family", text, text, params=F.resolve_params(text, given))
    if given:
        raise UsageError(f"--family-set applies to the families ({', '.join(F.FAMILIES)}), not to scenario {text!r}")
    try:
        sc = load_scenario(text)
    except UsageError as exc:
        if Path(text).suffix or Path(text).exists():
            raise
        raise UsageError(f"unknown scenario or family {text!r}; families: {', '.join(F.FAMILIES)}; built-in scenarios: "
                         f"{', '.join(builtin_paths())}; or give a scenario file") from exc
    if Path(text).suffix or text not in builtin_paths():
        stem = Path(text).stem if Path(text).suffix else re.sub(r"[^a-z0-9]+", "_", sc.name.lower()).strip("_")
    else:
        stem = text
    return Target("scenario", sc.name, stem, scenario=sc)


def concrete_raw(sc: Scenario) -> dict[str, Any]:
    """The scenario mapping of a (drawn) Scenario: its start and goals written out, sample sections dropped."""
    raw = copy.deepcopy(sc.raw)
    start = dict(raw.get("start") or {})
    start.pop("sample", None)
    start["xy"] = [float(v) for v in sc.start_xy]
    start["yaw"] = float(sc.start_yaw)
    raw["start"] = start
    goals = {k: v for k, v in (raw.get("goals") or {}).items() if k not in ("sample", "end", "mid", "sequence")}
    if sc.goal_sequence:
        goals["sequence"] = [[float(x), float(y)] for x, y in sc.goal_sequence]
    for k, g in (("end", sc.goal_end), ("mid", sc.goal_mid)):
        if g is not None:
            goals[k] = [float(g[0]), float(g[1])]
    raw["goals"] = goals
    return raw


def job_key(scenario: dict, start: str, seed: int) -> str:
    text = json.dumps({"scenario": scenario, "start": start, "seed": seed}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def expand(target: Target, seeds: list[int], *, mode: str, start: str = "standing",
           dataset: str | Path | None = None) -> list[Job]:
    """One job per seed. ``start``: standing, or dataset (a random dataset state per seed, like plan --eval)."""
    if not seeds:
        raise UsageError("the seed range is empty; e.g. --seeds 0-19 or --num 10")
    if start not in ("standing", "dataset"):
        raise UsageError(f"--start must be standing or dataset, got {start!r}")
    jobs = []
    for seed in seeds:
        if target.kind == "family":
            raw, spec = F.generate(target.name, seed, target.params, mode=mode), "standing"
            if start == "dataset":  # a dataset state placed at the scene's start, drawn as plan --eval draws them
                [spec] = random_dataset_starts(dataset, 1, np.random.default_rng(seed))
        else:
            rng = np.random.default_rng(seed)
            [(spec, sc)] = sample_cases(target.scenario, rng, starts=1, goals=1,
                                        dataset_path=dataset if start == "dataset" else None)
            raw = concrete_raw(sc)
        check_scene(parse_scenario(raw, f"{target.name} seed {seed}"))  # every job's scene is valid, before any run
        jobs.append(Job(seed, raw, spec, job_key(raw, spec, seed)))
    return jobs


def write_scene(job: Job, folder: str | Path, stem: str, *, mode: str, replay_args: str = "", force: bool = False) -> Path:
    """The job's scene as a scenario YAML ``<folder>/<stem>-seed<N>.yaml`` with the replay command on top
    (``replay_args``: the eval's execute options, e.g. ``--delay 15 --vae spline``)."""
    from stages.artifact import atomic_path

    path = Path(folder) / f"{stem}-seed{job.seed:03d}.yaml"
    cmd = f"gmmloco execute{' --mpc' if mode == 'mpc' else ''} --scenario {path} --seed {job.seed}"
    if job.start != "standing":
        cmd += f" --start {job.start}"
    if replay_args:
        cmd += f" {replay_args}"
    text = (f"# scene of seed {job.seed} from gmmloco eval --scenario {stem} ({mode}); replay:\n#   {cmd}\n"
            + yaml.safe_dump(job.scenario, sort_keys=False, default_flow_style=None, width=120))
    with atomic_path(path, force=force) as tmp:
        tmp.write_text(text)
    return path
