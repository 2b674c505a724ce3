"""``gmmloco info PATH``: print an artifact's manifest (and a summary of its contents)."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from gmmloco_cli.common import _fmt, emit, flatten, out_console


def _contents(path: Path) -> dict[str, str]:
    import h5py

    out: dict[str, str] = {}
    with h5py.File(path, "r") as h5:
        for key, item in h5.items():
            if isinstance(item, h5py.Group):
                out[key] = f"group, {len(item)} members"
            else:
                out[key] = f"dataset {item.shape} {item.dtype}"
    return out


def info(
    path: Path = typer.Argument(..., help="An artifact file (dataset, vae, policy, plan or rollout)."),
    kind: str | None = typer.Option(
        None, "--kind", help="Fail (exit 3) unless the artifact is of this kind and a readable schema version."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the manifest as one JSON object."),
) -> None:
    """Show an artifact's manifest: kind, schema, provenance, config, inputs, metrics."""
    from stages.artifact import SCHEMA_VERSIONS, open_artifact, read_manifest
    from stages.errors import UsageError

    if kind is not None:
        if kind not in SCHEMA_VERSIONS:
            raise UsageError(f"--kind must be one of {', '.join(SCHEMA_VERSIONS)}, got {kind!r}")
        open_artifact(path, kind).close()
    m = read_manifest(path)
    data = {
        "path": str(path),
        "kind": m.kind,
        "schema_version": m.schema_version,
        "created_at": m.created_at,
        "package_version": m.package_version,
        "git_commit": m.git_commit,
        "git_dirty": m.git_dirty,
        "command": m.command,
        "seed": m.seed,
        "inputs": m.inputs,
        "metrics": m.metrics,
        "config": m.config,
        "environment": m.environment,
        "contents": _contents(path),
    }
    if as_json:
        emit(data, as_json=True)
        return
    table = Table(title=f"{path} ({m.kind} v{m.schema_version})", show_header=False, title_justify="left")
    table.add_column("key", style="bold")
    table.add_column("value", overflow="fold")
    for k in ("created_at", "package_version", "git_commit", "git_dirty", "command", "seed"):
        table.add_row(k, _fmt(data[k]))
    for i, inp in enumerate(m.inputs):
        table.add_row(f"input[{inp.get('role', i)}]", f"{inp.get('kind', '?')} {inp['path']} sha256:{inp['sha256'][:12]}")
    for section in ("metrics", "config", "environment", "contents"):
        for k, v in flatten(data[section]).items():
            table.add_row(f"{section}.{k}", _fmt(v))
    out_console.print(table)


def register(app: typer.Typer) -> None:
    app.command("info")(info)
