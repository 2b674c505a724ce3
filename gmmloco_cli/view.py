"""``gmmloco view RUN.h5``: the rollout as one self-contained HTML page (an interactive 3D replay).

Wiring only: read the rollout, write the page (``stages.execute.replay``), print where it went.
"""

from __future__ import annotations

from pathlib import Path

import typer

from gmmloco_cli.common import emit, hold, log
from stages import artifact
from stages.errors import UsageError


def view(
    run: Path = typer.Argument(..., help="Rollout artifact (gmmloco execute --out)."),
    out: Path | None = typer.Option(None, "--out", help="HTML file [RUN with .html]."),
    title: str | None = typer.Option(None, "--title", help="Page title [the scenario's name]."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing page."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
) -> None:
    """Write an interactive 3D replay of a rollout: the Go2 at every control step, the scene, the plan being
    followed and the replans, with play/pause, a time slider, speed and an orbiting camera. One HTML file
    that works offline (three.js is inlined); open it in a browser."""
    from stages.execute.replay import write_replay
    from stages.execute.store import read_rollout

    out = out or run.with_suffix(".html")
    if out.resolve() == run.resolve():
        raise UsageError(f"--out {out} is the rollout itself; give the page another name (for example {run.stem}-view.html)")
    hold(artifact.output_lock(out))
    artifact.check_output(out, force)
    rollout = read_rollout(run)
    log(f"view: {run} ({len(rollout['robot']['time'])} steps) -> {out}")
    write_replay(out, rollout, title=title or "", force=force)
    emit({"run": str(run), "out": str(out), "steps": len(rollout["robot"]["time"]), "bytes": out.stat().st_size},
         as_json=as_json, title="view")


def register(app: typer.Typer) -> None:
    app.command("view")(view)
