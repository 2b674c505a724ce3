"""``gmmloco info PATH...``: print an artifact's manifest (and a summary of its contents), or with
``--verify`` check every dataset and root attribute against the manifest's payload checksums (one line
per file). Every path is reported, the valid ones too; the exit code is the worst of them (3 for a bad
artifact). Text from the file (the command line, config values) is printed with control characters
escaped."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.table import Table

from gmmloco_cli.common import _fmt, cell, emit, err_console, error_line, flatten, out_console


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


def _payload_summary(m: Any) -> dict[str, Any] | None:
    if m.payload is None:
        return None
    return {k: m.payload.get(k) for k in ("scheme", "sha256", "datasets")}


def verify(path: Path, kind: str | None = None) -> dict[str, Any]:
    """Open ``path`` (kind/schema/links checked) and verify every dataset and root attribute -> {path, kind,
    datasets, attributes, verified}. ``verified`` is False for an artifact without checksums, ``attributes``
    None where its checksums do not cover the root attributes; a VAE's model_id (which covers its
    model_config) is checked too. ArtifactError on any mismatch."""
    from stages.artifact import open_artifact, verify_attributes, verify_payload

    with open_artifact(path, kind, verify=False) as a:
        n = verify_payload(a.h5, a.manifest, path)
        attrs = verify_attributes(a.h5, a.manifest, path)
        m = a.manifest
    if m.kind == "vae":
        from stages.vae.store import read_vae

        read_vae(path)
    return {"path": str(path), "kind": m.kind, "schema_version": m.schema_version,
            "verified": n is not None, "datasets": n, "attributes": attrs, "payload": _payload_summary(m)}


def _verified_text(r: dict[str, Any]) -> str:
    if not r["verified"]:
        return "no checksums to verify (written before gmmloco stored them)"
    attrs = (f"{r['attributes']} root attributes verified" if r["attributes"] is not None else
             "root attributes not covered (written before gmmloco stored their checksums"
             + ("; its model_id, which covers model_config, checked" if r["kind"] == "vae" else "") + ")")
    return f"{r['datasets']} datasets verified, {attrs}"


def _show(path: Path, kind: str | None, as_json: bool) -> dict[str, Any]:
    from stages.artifact import open_artifact, read_manifest

    if kind is not None:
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
        "payload": _payload_summary(m),
        "contents": _contents(path),
    }
    if as_json:
        return data
    table = Table(title=cell(f"{path} ({m.kind} v{m.schema_version})"), show_header=False, title_justify="left")
    table.add_column("key", style="bold")
    table.add_column("value", overflow="fold")
    for k in ("created_at", "package_version", "git_commit", "git_dirty", "command", "seed"):
        table.add_row(k, cell(_fmt(data[k])))
    for i, inp in enumerate(m.inputs):
        table.add_row(cell(f"input[{inp.get('role', i)}]"),
                      cell(f"{inp.get('kind', '?')} {inp['path']} sha256:{inp['sha256'][:12]}"))
    p = data["payload"]
    table.add_row("payload", cell(f"{p['datasets']} datasets, sha256:{p['sha256'][:12]} (`gmmloco info --verify` "
                                  "checks them)" if p else "no checksums (written before gmmloco stored them)"))
    for section in ("metrics", "config", "environment", "contents"):
        for k, v in flatten(data[section]).items():
            table.add_row(cell(f"{section}.{k}"), cell(_fmt(v)))
    out_console.print(table)
    return data


def info(
    paths: list[Path] = typer.Argument(..., help="Artifact files (dataset, vae, policy, plan or rollout)."),
    kind: str | None = typer.Option(
        None, "--kind", help="Fail (exit 3) unless the artifact is of this kind and a readable schema version."
    ),
    verify_payload: bool = typer.Option(
        False, "--verify", help="Check every dataset against the manifest's checksums (exit 3 on a mismatch); "
        "prints one line per file instead of the manifest."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the manifest as one JSON object."),
) -> None:
    """Show an artifact's manifest: kind, schema, provenance, config, inputs, metrics; or --verify it."""
    from stages.artifact import SCHEMA_VERSIONS
    from stages.errors import ArtifactError, GmmlocoError, UsageError

    if kind is not None and kind not in SCHEMA_VERSIONS:
        raise UsageError(f"--kind must be one of {', '.join(SCHEMA_VERSIONS)}, got {kind!r}")
    results: list[dict[str, Any]] = []
    code = 0
    for path in paths:
        try:
            try:
                if verify_payload:
                    r = verify(path, kind)
                    if not as_json:
                        out_console.print(cell(f"ok {path}: {r['kind']} v{r['schema_version']}, {_verified_text(r)}"))
                else:
                    r = _show(path, kind, as_json)
            except (OSError, ValueError, TypeError, KeyError, AttributeError, RecursionError) as exc:
                # a file this gmmloco cannot make sense of is a bad artifact of this path, not a crash of info
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
                raise ArtifactError(f"{path} cannot be read as a gmmloco artifact ({type(exc).__name__}: {first}); "
                                    "restore it from a copy or make it again") from exc
            results.append(r)
        except GmmlocoError as exc:
            if len(paths) == 1:
                raise
            err_console.print(error_line(str(exc)))
            results.append({"path": str(path), "error": str(exc), "exit_code": exc.exit_code})
            code = max(code, exc.exit_code)
    if as_json:
        emit(results[0] if len(paths) == 1 else {"artifacts": results}, as_json=True)
    if code:
        raise typer.Exit(code)


def register(app: typer.Typer) -> None:
    app.command("info")(info)
