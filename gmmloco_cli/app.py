"""The Typer app ``gmmloco`` and its entry point.

Exit codes: 0 ok, 1 runtime failure, 2 usage error, 3 missing/corrupt/incompatible input artifact,
130 interrupted. Errors print as one line on stderr; ``-v`` adds the traceback.
"""

from __future__ import annotations

import importlib
import importlib.util
import io
import os
import select
import signal
import socket
import sys
import threading
import time
import traceback

import typer

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; MuJoCo reads this when it is first imported


from gmmloco_cli.common import STATE, command_resources, err_console, error_line
from stages import __version__
from stages.compile_cache import use_compile_cache
from stages.errors import GmmlocoError, disk_full, is_disk_full, printable

app = typer.Typer(
    name="gmmloco",
    help=(
        "GMM-based locomotion planning for the Unitree Go2 in learnt VAE latent spaces.\n\n"
        "Pipeline: gen-dataset -> train-vae / train-policy -> plan -> execute. Every stage reads and "
        "writes versioned HDF5 artifacts; `gmmloco info PATH` shows any artifact's manifest.\n\n"
        "Exit codes: 0 ok, 1 runtime failure, 2 usage error, 3 missing, corrupt or incompatible input artifact, "
        "130 interrupted (Ctrl-C)."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts show [defaults] literally (Rich markup would eat "[artifacts/x.h5]")
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"gmmloco {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Print the version and exit."
    ),
    verbose: int = typer.Option(0, "--verbose", "-v", count=True, help="More output; tracebacks on errors."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Only results and errors."),
) -> None:
    STATE.verbose = verbose
    STATE.quiet = quiet


#: Command modules, in --help order. Each has ``register(app)``; a module not yet in the tree is skipped.
COMMAND_MODULES = (
    "gen_dataset",
    "train_vae",
    "train_policy",
    "eval_policy",
    "plan",
    "execute",
    "view",
    "eval",
    "info",
    "doctor",
    "bench",
)

for _name in COMMAND_MODULES:
    _mod_name = f"gmmloco_cli.{_name}"
    if importlib.util.find_spec(_mod_name) is not None:
        importlib.import_module(_mod_name).register(app)


def _error(message: str) -> None:
    """``error: MESSAGE`` on stderr; the message is printed literally (user text may hold ``[/x]``) with
    control characters escaped (it may hold an ESC sequence from a file)."""
    err_console.print(error_line(message), highlight=False)


#: seconds a Ctrl-C may take to stop the command before the watcher ends the process (see below)
INTERRUPT_GRACE_S = 10.0
_WAKEUP: tuple[socket.socket, socket.socket] | None = None  # kept alive: the C signal handler writes to it
_CONSOLE = False  # main() runs as the console script (``gmmloco ...`` / ``python -m gmmloco_cli``)


def _exit_now(message: str, code: int = 130) -> None:
    """Print ``error: MESSAGE``, flush and end the process at once with ``code`` (``os._exit``): no
    interpreter teardown, which after a Ctrl-C in an XLA compile crashed (exit 139: Python finalised while
    XLA's compile threads still ran) or waited for them (30 s). Safe: outputs are written atomically and
    output locks (flock) end with the process. The first caller (main or watcher thread) wins."""
    with _EXIT_LOCK:  # a second caller waits here until the first one's os._exit ends the process
        _error(message)
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed pipe: nothing left to say
                pass
        os._exit(code)


_EXIT_LOCK = threading.Lock()


def _watch_interrupts() -> None:
    """Make Ctrl-C work while the main thread is inside a long native call (an XLA compile, a jitted
    planner run): Python only raises KeyboardInterrupt when that call returns, minutes later. A daemon
    thread sees the signal at once (``signal.set_wakeup_fd``) and, if the command has not stopped
    ``INTERRUPT_GRACE_S`` later, or at once on a second Ctrl-C, prints ``interrupted`` and exits with 130
    (:func:`_exit_now`)."""
    global _WAKEUP
    if _WAKEUP is not None or threading.current_thread() is not threading.main_thread():
        return
    reader, writer = socket.socketpair()
    writer.setblocking(False)
    try:
        signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    except (ValueError, OSError):  # not the main thread of the main interpreter
        return
    _WAKEUP = (reader, writer)

    def watch() -> None:
        while signal.SIGINT not in reader.recv(64):
            pass
        deadline = time.monotonic() + INTERRUPT_GRACE_S
        while (left := deadline - time.monotonic()) > 0:
            ready, _, _ = select.select([reader], [], [], left)
            if ready and signal.SIGINT in reader.recv(64):
                _exit_now("interrupted (a second Ctrl-C; no output was half-written)")
        _exit_now("interrupted (while inside a long computation; no output was half-written)")

    threading.Thread(target=watch, name="gmmloco-interrupt-watch", daemon=True).start()


def _interrupted() -> int:
    message = "interrupted (no output was half-written; gen-dataset, train-vae and train-policy continue with --resume)"
    if _CONSOLE:  # not for in-process calls (the tests'): their caller keeps its Ctrl-C and its interpreter
        try:  # a second Ctrl-C while this prints would end the process with a bare KeyboardInterrupt
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        except ValueError:  # not the main thread
            pass
        _exit_now(message)  # the command has unwound (outputs, locks, workers): skip the teardown
    _error(message)
    return 130


def _click_exception_types() -> tuple[tuple[type, ...], tuple[type, ...], tuple[type, ...]]:
    """(Exit, Abort, ClickException) classes of click and of the Click that Typer >= 0.26 vendors."""
    exits: list[type] = [typer.Exit]
    aborts: list[type] = [typer.Abort]
    errors: list[type] = []
    for mod_name in ("click.exceptions", "typer._click.exceptions"):
        try:
            mod = importlib.import_module(mod_name)
        except ImportError:
            continue
        for attr, bucket in (("Exit", exits), ("Abort", aborts), ("ClickException", errors)):
            if hasattr(mod, attr):
                bucket.append(getattr(mod, attr))
    return tuple(exits), tuple(aborts), tuple(errors)


_EXIT, _ABORT, _CLICK_ERROR = _click_exception_types()


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point; returns the exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    verbose = any(a in ("-v", "--verbose") or (a.startswith("-v") and set(a[1:]) == {"v"}) for a in args)
    if argv is None:  # the console script (not in-process calls such as the tests')
        global _CONSOLE
        _CONSOLE = True
        _watch_interrupts()
    use_compile_cache()  # compiled planners/policies are kept on disk for the next run (stages.compile_cache)
    try:
        with command_resources():  # output locks held by the command are released here, also on errors
            result = app(args=args, prog_name="gmmloco", standalone_mode=False)
        if result == 130:  # Typer >= 0.26 turns KeyboardInterrupt into a silent Exit(130)
            return _interrupted()
        return result if isinstance(result, int) else 0
    except _EXIT as exc:
        code = int(getattr(exc, "exit_code", 0) or 0)
        return _interrupted() if code == 130 else code
    except _ABORT as exc:  # older Click turns KeyboardInterrupt into Abort
        if isinstance(exc.__context__, KeyboardInterrupt) or isinstance(exc.__cause__, KeyboardInterrupt):
            return _interrupted()
        _error("aborted")
        return 1
    except _CLICK_ERROR as exc:  # bad options: exit 2 with click's usage hint (the option as typed, escaped)
        buf = io.StringIO()
        exc.show(file=buf)
        sys.stderr.write(printable(buf.getvalue(), newlines=True))
        return int(exc.exit_code)
    except GmmlocoError as exc:
        if verbose or STATE.verbose:
            traceback.print_exc()
        _error(str(exc))
        return exc.exit_code
    except KeyboardInterrupt:
        return _interrupted()
    except Exception as exc:  # noqa: BLE001 - the last line of defence: one readable line
        if verbose or STATE.verbose:
            traceback.print_exc()
        if is_disk_full(exc):  # a write that no stage wrapped: name the file if the OS did
            where = getattr(exc, "filename", None) or "an output"
            _error(str(disk_full(where, exc)) if where != "an output" else
                   "no space left on the device writing an output; free some space and rerun")
            return 1
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        _error(f"unexpected {type(exc).__name__}: {first} (rerun with -v for the traceback)")
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
