"""Result tables generated from evaluation artifacts, never typed: the README's results table and the
detailed table of ``docs/eval.md``.

An evaluation artifact (``gmmloco eval --out``) holds every run's scene and base path, hundreds of kB for
20 MPC runs; what a table needs is kept in a compact *summary* (JSON, a few kB, committed under
``docs/results/``): the artifact's provenance (command, creation time, git commit, package version, the
machine: CPU count and model from the manifest, the JAX device of every run), its settings and aggregate,
and one short entry per run (seed, success, why not, goals). :func:`summary` makes one from an artifact,
:func:`load` reads either. A table's success counts and 95 % intervals are computed from the per-run
entries (and checked against the stored aggregate), so a row can only say what its runs say.

Markdown files include a table between marker comments (``<!-- results:begin -->`` ...
``<!-- results:end -->`` for the short table, ``results-detail`` for the detailed one);
:func:`update_blocks` rewrites them from a folder of summaries, :func:`stale_blocks` says which differ
(the CI check). ``python bench/results_table.py`` is the command line.
"""

from __future__ import annotations

import json
import os
import re
import shlex
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from stages import artifact
from stages.errors import ArtifactError, UsageError
from stages.eval.aggregate import wilson_interval
from stages.eval.report import _f, _pct
from stages.eval.store import read_evaluation
from stages.execute.metrics import goals_text

FORMAT = "gmmloco-eval-summary/1"
#: per-run metrics a summary keeps
RUN_KEYS = ("goals_visited", "goals_total", "laps", "wrap_around_goals", "goals_reached", "time_all_goals_s",
            "final_goal_error_m", "fell", "collision_steps", "step_obstacle_contacts", "reference_hole_steps")
#: command-line options that choose where outputs go or how they are printed, not what is measured:
#: left out of the tables' command column (the summary keeps the whole command)
_OUTPUT_OPTIONS = {"--out": 1, "--rollouts": 1, "--write-scene": 1, "--json": 0, "--force": 0, "--resume": 0,
                   "-q": 0, "--quiet": 0, "-v": 0, "--verbose": 0}
VAE_LABELS = {"vae-ar": "AR", "vae-ar-nocontact": "AR (no contact)", "vae-spline": "spline"}
MODE_ORDER = {"mpc": 0, "open_loop": 1}


def seeds_text(seeds: Iterable[int]) -> str:
    """[0, 1, 2, 3, 7] -> '0-3,7'."""
    out: list[str] = []
    run: list[int] = []
    for s in sorted(seeds):
        if run and s == run[-1] + 1:
            run.append(s)
            continue
        if run:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
        run = [s]
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
    return ",".join(out)


# ----------------------------------------------------------------------------------------------
# summaries
# ----------------------------------------------------------------------------------------------


def summary(path: str | Path) -> dict[str, Any]:
    """The compact summary of an evaluation artifact (see the module docstring)."""
    path = Path(path)
    ev = read_evaluation(path)
    m, recs = ev["manifest"], ev["records"]
    env = m.environment or {}
    vaes = sorted({Path(r.get("inputs", {}).get("vae", "")).stem for r in recs} - {""})
    target = dict(ev["target"])
    if isinstance(target.get("scenario"), Mapping):  # a scenario target: its name, not the whole mapping
        target["scenario"] = target["scenario"].get("name")
    return {
        "format": FORMAT,
        "source": {"file": path.name, "sha256": artifact.sha256_file(path)},
        "command": m.command,
        "created_at": m.created_at,
        "git_commit": m.git_commit,
        "git_dirty": m.git_dirty,
        "package_version": m.package_version,
        "machine": {"cpus": env.get("cpus"), "cpu_model": env.get("cpu_model"), "arch": env.get("machine"),
                    "jax_devices": env.get("jax_devices"),
                    "run_devices": sorted({r["device"] for r in recs if r.get("device")})},
        "inputs": [{k: i.get(k) for k in ("role", "path", "sha256")} for i in m.inputs],
        "target": target,
        "settings": ev["settings"],
        "vae": vaes,
        "hole_count": "touching" if all("step_obstacle_near_contacts" in r["metrics"] for r in recs) else "label",
        "aggregate": ev["aggregate"],
        "runs": [{"seed": r["seed"], "start": r.get("start"), "success": bool(r["success"]), "failures": list(r["failures"]),
                  "goals": goals_text(r["metrics"]), **{k: r["metrics"].get(k) for k in RUN_KEYS}, "device": r.get("device")}
                 for r in sorted(recs, key=lambda r: r["seed"])],
    }


def load(path: str | Path) -> dict[str, Any]:
    """A summary from a ``.json`` summary file or an evaluation artifact (ArtifactError if it is neither)."""
    path = Path(path)
    if path.suffix != ".json":
        return summary(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ArtifactError(f"{path}: cannot read an eval summary ({exc}); write it with "
                            "`python bench/results_table.py export EVAL.h5`") from exc
    missing = [k for k in ("command", "created_at", "machine", "settings", "aggregate", "runs") if k not in doc]
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or missing:
        raise ArtifactError(f"{path} is not an eval summary of format {FORMAT}"
                            + (f" (it lacks {', '.join(missing)})" if isinstance(doc, dict) and missing else "")
                            + "; write it with `python bench/results_table.py export EVAL.h5`")
    return doc


def write_summary(doc: Mapping[str, Any], path: str | Path, *, force: bool = False) -> Path:
    with artifact.atomic_path(path, force=force) as tmp:
        tmp.write_text(json.dumps(doc, indent=1) + "\n")
    return Path(path)


def summaries(paths: Sequence[str | Path]) -> list[tuple[Path, dict[str, Any]]]:
    """(file, summary) of every ``*.json`` / ``*.h5`` in ``paths`` (files as given, folders' files sorted),
    in table order (MPC first, then scenario, VAE, delay, first seed)."""
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files += sorted(f for f in p.iterdir() if f.suffix in (".json", ".h5"))
        elif p.is_file():
            files.append(p)
        else:
            raise UsageError(f"{p}: no such file or folder (give eval summaries, artifacts or folders of them)")
    out = [(f, load(f)) for f in files]
    return sorted(out, key=lambda fs: (MODE_ORDER.get(fs[1]["settings"].get("mode"), 9), scenario_id(fs[1]),
                                       vae_label(fs[1]), str(fs[1]["settings"].get("delay")),
                                       min((r["seed"] for r in fs[1]["runs"]), default=0)))


# ----------------------------------------------------------------------------------------------
# the cells
# ----------------------------------------------------------------------------------------------


def _argv(doc: Mapping[str, Any]) -> list[str]:
    try:
        return shlex.split(doc["command"])
    except ValueError:
        return doc["command"].split()


def scenario_id(doc: Mapping[str, Any]) -> str:
    """What ``--scenario`` named (a file: its stem), else the family's or scenario's name."""
    argv = _argv(doc)
    for i, a in enumerate(argv):
        if a == "--scenario" and i + 1 < len(argv):
            return Path(argv[i + 1]).stem if argv[i + 1].endswith((".yaml", ".yml", ".json")) else argv[i + 1]
        if a.startswith("--scenario="):
            return a.split("=", 1)[1]
    t = doc.get("target", {})
    return str(t.get("family") or t.get("scenario") or "?")


def command_text(doc: Mapping[str, Any]) -> str:
    """The eval's command without the options that only place or print its outputs."""
    argv, out, skip = _argv(doc), [], 0
    for a in argv:
        if skip:
            skip -= 1
            continue
        name = a.split("=", 1)[0]
        if name in _OUTPUT_OPTIONS:
            skip = 0 if "=" in a else _OUTPUT_OPTIONS[name]
            continue
        out.append(a)
    return " ".join(shlex.quote(a) for a in out)


def mode_text(doc: Mapping[str, Any]) -> str:
    st = doc["settings"]
    if st.get("mode") != "mpc":
        return "open loop"
    delay = str(st.get("delay"))
    return "MPC, realtime" if delay == "realtime" else f"MPC, delay {delay}"


def vae_label(doc: Mapping[str, Any]) -> str:
    return ", ".join(VAE_LABELS.get(v, v) for v in doc.get("vae") or []) or "-"


def machine_text(doc: Mapping[str, Any]) -> str:
    """``2-core CPU (AMD EPYC)`` or ``NVIDIA H100 80GB HBM3, 16-core CPU``: the runs' device and the CPU."""
    mc = doc["machine"]
    cpu = (f"{mc['cpus']}-core CPU" if mc.get("cpus") else "CPU") + (f" ({mc['cpu_model']})" if mc.get("cpu_model") else "")
    gpus = [d for d in mc.get("run_devices") or [] if d != "cpu"]
    return ", ".join([*gpus, cpu])


def success(doc: Mapping[str, Any]) -> tuple[int, int, float, float]:
    """(successes, runs, 95 % interval) from the per-run entries; ArtifactError if they disagree with the
    stored aggregate."""
    runs = doc["runs"]
    k, n = sum(bool(r["success"]) for r in runs), len(runs)
    agg = doc["aggregate"]
    if (agg.get("successes"), agg.get("runs")) != (k, n):
        raise ArtifactError(f"eval summary of {doc.get('source', {}).get('file', '?')}: its runs give {k}/{n} successes, "
                            f"its aggregate {agg.get('successes')}/{agg.get('runs')}; export it again from the artifact")
    return (k, n, *wilson_interval(k, n))


# ----------------------------------------------------------------------------------------------
# tables
# ----------------------------------------------------------------------------------------------

SHORT_HEADER = "| scenario | mode | VAE | success (95 % interval) | seeds | machine | date | command |"
DETAIL_HEADER = ("| scenario | mode | VAE | seeds | success | 95 % interval | goals visited (of) | collision runs | "
                 "hole-contact runs (reference) | falls | plan p50 / p95 | RTF | hole count | --set |")
#: MPC rows of the detailed table give the replans' times (each run's first, full plan left out),
#: open-loop rows the one plan's; RTF is simulated over wall time of the runs


def _rule(header: str) -> str:
    return "|" + " --- |" * header.count(" | ") + " --- |"


def _link(file: Path, relative_to: Path | None) -> str:
    return Path(os.path.relpath(file, relative_to)).as_posix() if relative_to is not None else file.as_posix()


def short_row(doc: Mapping[str, Any], file: Path | None = None, relative_to: Path | None = None) -> str:
    k, n, lo, hi = success(doc)
    cell = f"**{k}/{n}** ({100 * lo:.0f}-{100 * hi:.0f} %)"
    if file is not None:
        cell = f"[{cell}]({_link(file, relative_to)})"
    return (f"| {scenario_id(doc)} | {mode_text(doc)} | {vae_label(doc)} | {cell} | {seeds_text(r['seed'] for r in doc['runs'])} | "
            f"{machine_text(doc)} | {doc['created_at'][:10]} | `{command_text(doc)}` |")


def detail_row(doc: Mapping[str, Any]) -> str:
    k, n, lo, hi = success(doc)
    agg, st = doc["aggregate"], doc["settings"]
    key = "replan_seconds" if st.get("mode") == "mpc" and agg.get("replan_seconds_p50") is not None else "plan_seconds"
    return (f"| {scenario_id(doc)} | {mode_text(doc)} | {vae_label(doc)} | {seeds_text(r['seed'] for r in doc['runs'])} | "
            f"{k}/{n} ({_pct(k / n if n else None)}) | {_pct(lo)} - {_pct(hi)} | "
            f"{_f(agg['mean_goals_visited'])} ({_f(agg['goals_total'])}) | {_pct(agg['collision_rate'])} | "
            f"{_pct(agg['hole_contact_rate'])} ({_pct(agg.get('reference_hole_rate'))}) | {_pct(agg['fall_rate'])} | "
            f"{_f(agg[key + '_p50'], '{:.3g} s')} / {_f(agg[key + '_p95'], '{:.3g} s')} | "
            f"{_f(agg.get('realtime_factor_total'), '{:.2f}')} | {doc.get('hole_count', '-')} | "
            f"{' '.join(st.get('sets') or []) or '-'} |")


def short_table(docs: Sequence[tuple[Path, Mapping[str, Any]]], relative_to: Path | None = None) -> str:
    """The README's table: one row per eval (success with its Wilson interval, seeds, machine, date,
    command), the success cell linking to the eval's summary."""
    if not docs:
        return "No evaluation summaries yet (`python bench/results_table.py export EVAL.h5`)."
    return "\n".join([SHORT_HEADER, _rule(SHORT_HEADER), *(short_row(d, f, relative_to) for f, d in docs)])


def detail_table(docs: Sequence[tuple[Path, Mapping[str, Any]]], relative_to: Path | None = None) -> str:
    """The detailed table (docs/eval.md): rates, plan times, real-time factor, --set options."""
    if not docs:
        return "No evaluation summaries yet."
    return "\n".join([DETAIL_HEADER, _rule(DETAIL_HEADER), *(detail_row(d) for _, d in docs)])


TABLES = {"results": short_table, "results-detail": detail_table}


def _block(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- {name}:begin[^>]*-->\n)(.*?)(<!-- {name}:end -->)", re.S)


def render_blocks(text: str, md_path: Path, docs: Sequence[tuple[Path, Mapping[str, Any]]]) -> str:
    """``text`` (the file at ``md_path``) with every table block regenerated from ``docs``."""
    for name, make in TABLES.items():
        table = make(docs, relative_to=md_path.resolve().parent)
        text = _block(name).sub(lambda mt, t=table: mt.group(1) + t + "\n" + mt.group(3), text)
    return text


def has_blocks(text: str) -> bool:
    return any(_block(name).search(text) for name in TABLES)


def stale_blocks(md_paths: Sequence[Path], docs: Sequence[tuple[Path, Mapping[str, Any]]]) -> list[Path]:
    """The markdown files whose table blocks differ from what ``docs`` give."""
    return [p for p in md_paths if render_blocks(p.read_text(), p, docs) != p.read_text()]


def update_blocks(md_paths: Sequence[Path], docs: Sequence[tuple[Path, Mapping[str, Any]]]) -> list[Path]:
    """Rewrite the table blocks of ``md_paths`` (atomically); returns the files that changed."""
    changed = []
    for p in md_paths:
        text = p.read_text()
        new = render_blocks(text, p, docs)
        if new != text:
            with artifact.atomic_path(p, force=True) as tmp:
                tmp.write_text(new)
            changed.append(p)
    return changed
