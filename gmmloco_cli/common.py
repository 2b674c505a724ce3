"""Shared CLI plumbing: global state (-v/-q), consoles, result printing (table or --json), progress.

Results go to stdout (a Rich table, or one JSON object with ``--json``); logs, progress and errors go
to stderr, so ``gmmloco ... --json | jq`` works in pipelines. Nothing here ever prompts.

Text from users (paths, keys, scenario names, values) never goes through Rich markup: ``[/x]`` or
``[red]`` in it is printed as typed (every print here passes ``markup=False`` or a :class:`rich.text.Text`),
and never reaches the terminal raw: every line printed here goes through :func:`stages.errors.printable`,
which escapes control characters (an ESC sequence from a scenario key or a manifest prints as ``\\e[2J``).
"""

from __future__ import annotations

import json
import math
import re
import sys
import time
import unicodedata
from collections.abc import Iterator, Mapping
from contextlib import AbstractContextManager, ExitStack, contextmanager
from dataclasses import dataclass, field
from typing import Any, TypeVar

from rich.console import Console
from rich.table import Table
from rich.text import Text

from stages.errors import printable


@dataclass
class State:
    verbose: int = 0
    quiet: bool = False
    #: resources a command holds until it ends (output locks); opened and closed by ``app.main``
    resources: list[ExitStack] = field(default_factory=list)


STATE = State()
_T = TypeVar("_T")


@contextmanager
def command_resources() -> Iterator[ExitStack]:
    """What ``app.main`` wraps each command in: everything :func:`hold` enters is released at its end."""
    with ExitStack() as stack:
        STATE.resources.append(stack)
        try:
            yield stack
        finally:
            STATE.resources.remove(stack)


def hold(cm: AbstractContextManager[_T]) -> _T:
    """Enter ``cm`` (e.g. ``stages.artifact.output_lock(out)``) until the running command ends, whether it
    returns or fails; ``with`` without re-indenting the command's body."""
    if not STATE.resources:  # called outside app.main (a library user): keep it until the process ends
        import atexit

        stack = ExitStack()
        atexit.register(stack.close)
        STATE.resources.append(stack)
    return STATE.resources[-1].enter_context(cm)
err_console = Console(stderr=True, highlight=False, soft_wrap=True)
out_console = Console(highlight=False, soft_wrap=True)


def log(message: str) -> None:
    """An informational line on stderr (suppressed by -q); printed literally (no Rich markup)."""
    if not STATE.quiet:
        err_console.print(printable(message), markup=False)


def warn(message: str) -> None:
    """A ``warning:`` line on stderr (also with -q: warnings are not progress)."""
    err_console.print(Text.assemble(("warning:", "bold yellow"), " ", printable(message)))


def error_line(message: str) -> Text:
    """``error: MESSAGE`` as printed on stderr: literal (no markup), control characters escaped."""
    return Text.assemble(("error:", "bold red"), " ", printable(message))


def debug(message: str) -> None:
    if STATE.verbose and not STATE.quiet:
        err_console.print(printable(message), markup=False, style="dim")


def slug(text: str, max_len: int = 48, fallback: str = "run") -> str:
    """A file-name-safe form of user text (a scenario name): lower-case ASCII letters, digits, ``-`` and
    ``_`` only, at most ``max_len`` characters, never empty, never ``.``/``..`` or a path.

    ``slug("/tmp/x/pwned") == "tmp-x-pwned"``, ``slug("../../x") == "x"``, ``slug("2 Goal MPC") == "2-goal-mpc"``.
    """
    ascii_text = unicodedata.normalize("NFKD", str(text)).encode("ascii", "ignore").decode()
    s = re.sub(r"[^a-z0-9_]+", "-", ascii_text.lower()).strip("-_")
    s = s[:max_len].strip("-_")
    return s or fallback


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return _jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "__fspath__"):
        return str(value)
    return value


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list | tuple) and len(value) > 8:
        return json.dumps(_jsonable(list(value[:8])))[:-1] + f", ... ({len(value)} items)]"
    if isinstance(value, list | tuple | Mapping):
        return json.dumps(_jsonable(value))
    return str(value)


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def emit(result: Mapping[str, Any], *, as_json: bool, title: str | None = None) -> None:
    """Print a command's result: one JSON object on stdout with --json, else a two-column table."""
    if as_json:
        sys.stdout.write(json.dumps(_jsonable(result)) + "\n")
        sys.stdout.flush()
        return
    table = Table(title=cell(title) if title is not None else None, show_header=False, title_justify="left")
    table.add_column("key", style="bold")
    table.add_column("value")
    for k, v in flatten(result).items():
        table.add_row(cell(k), cell(_fmt(v)))
    out_console.print(table)


def cell(value: Any) -> Text:
    """A table cell (or title) of text from a file or an argument: literal, control characters escaped."""
    return Text(printable(value, newlines=True))


class ProgressTask:
    """One progress bar: a Rich bar on a terminal, a plain line every ~10 % (or 30 s) otherwise."""

    def __init__(self, description: str, total: float | None, rich_progress: Any | None):
        self.description = description = printable(description)
        self.total = total
        self.done = 0.0
        self._rich = rich_progress
        self._task = rich_progress.add_task(description, total=total, info="") if rich_progress else None
        self._last_print = time.monotonic()
        self._last_frac = 0.0
        self._start = time.monotonic()

    def advance(self, n: float = 1.0, info: str | None = None) -> None:
        self.update(self.done + n, info)

    def update(self, completed: float, info: str | None = None) -> None:
        self.done = completed
        info = printable(info) if info else info
        if self._rich is not None:
            self._rich.update(self._task, completed=completed, info=info or "")
            return
        if STATE.quiet:
            return
        now = time.monotonic()
        frac = completed / self.total if self.total else 0.0
        if frac - self._last_frac >= 0.1 or now - self._last_print >= 30.0 or (self.total and completed >= self.total):
            self._last_frac, self._last_print = frac, now
            pct = f"{100 * frac:5.1f}%" if self.total else f"{completed:g}"
            err_console.print(f"{self.description}: {pct} ({now - self._start:.0f} s){' ' + info if info else ''}",
                              markup=False)


class Progress:
    def __init__(self, rich_progress: Any | None):
        self._rich = rich_progress

    def task(self, description: str, total: float | None = None) -> ProgressTask:
        return ProgressTask(description, total, self._rich)

    def print(self, message: str) -> None:
        if STATE.quiet:
            return
        (self._rich.console if self._rich is not None else err_console).print(printable(message), markup=False)


@contextmanager
def progress() -> Iterator[Progress]:
    """Progress bars on stderr; live only on a terminal and without -q."""
    if STATE.quiet or not err_console.is_terminal:
        yield Progress(None)
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )
    from rich.progress import Progress as RichProgress

    with RichProgress(
        TextColumn("{task.description}", style="bold", markup=False),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        TextColumn("{task.fields[info]}", markup=False),
        console=err_console,
        transient=False,
    ) as rp:
        yield Progress(rp)
