"""Output locks: one process at a time writes an output path.

:func:`output_lock` holds ``.<name>.lock`` next to an output for a whole stage. It uses ``flock``, so a
killed process never leaves a stale lock (its lock file stays, but the next run takes it); a second
process writing the same output gets an :class:`~stages.errors.OutputLockedError` naming the holder's
pid (and host). Where ``fcntl`` is missing (Windows) an ``O_EXCL`` lock file is used instead.
"""

from __future__ import annotations

import contextlib
import os
import socket
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from stages.errors import OutputLockedError, UsageError, disk_full, is_disk_full

try:  # POSIX advisory locks; elsewhere an O_EXCL lock file (a killed run then leaves it behind)
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

_HELD_LOCKS: dict[str, list[Any]] = {}  # lock path -> [fd, count] (re-entrant within one process)


def lock_path(output: str | Path) -> Path:
    p = Path(output)
    return p.with_name(f".{p.name}.lock")


def _lock_holder(fd: int) -> str:
    with contextlib.suppress(OSError):
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 200).decode(errors="replace").split()
        if text:
            host = f" on {text[1]}" if len(text) > 1 and text[1] != socket.gethostname() else ""
            return f"pid {text[0]}{host}"
    return "an unknown pid"


def _acquire(lock: Path, output: Path) -> int:
    locked_msg = (f"{output} is being written by another gmmloco process ({{holder}}; lock file {lock}); wait "
                  "for it to finish, or choose another output path")
    for _ in range(20):
        if fcntl is None:  # pragma: no cover - Windows
            try:
                fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                with open(lock, "rb") as f:
                    pid = f.read(50).decode(errors="replace").split()[:1] or ["?"]
                raise OutputLockedError(locked_msg.format(holder=f"pid {pid[0]}") + " (delete the lock file "
                                        "if that process is gone)") from None
            break
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = _lock_holder(fd)
            os.close(fd)
            raise OutputLockedError(locked_msg.format(holder=holder)) from None
        try:  # the holder before us may have removed the file after we opened it: lock the current one
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    else:  # pragma: no cover - needs a pathological race
        raise OutputLockedError(locked_msg.format(holder="a process that keeps replacing the lock"))
    with contextlib.suppress(OSError):  # best effort: the lock holds even if the pid cannot be written
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {socket.gethostname()} {' '.join(sys.argv[:3])}\n".encode())
    return fd


@contextlib.contextmanager
def output_lock(*outputs: str | Path | None) -> Iterator[None]:
    """Hold the lock of each output path (``None`` skipped) while the block runs.

    The lock file ``.<name>.lock`` sits next to the output (its folder is created if needed) and is removed
    on release. Raises OutputLockedError, naming the holder's pid, if another process holds one of them.
    Re-entrant within a process (a command and the stage it calls may both lock the same output).
    """
    taken: list[str] = []
    created: list[Path] = []
    try:
        for out in dict.fromkeys(Path(o) for o in outputs if o is not None):
            lock = lock_path(out)
            key = str(lock.resolve()) if lock.parent.exists() else os.path.abspath(lock)
            if key in _HELD_LOCKS:
                _HELD_LOCKS[key][1] += 1
                taken.append(key)
                continue
            parent = lock.parent
            missing = []
            while not parent.exists() and parent != parent.parent:
                missing.append(parent)
                parent = parent.parent
            if parent.exists() and not parent.is_dir():
                raise UsageError(f"cannot write {out}: {parent} is not a directory")
            try:
                lock.parent.mkdir(parents=True, exist_ok=True)
                created += missing
                fd = _acquire(lock, out)
            except OSError as exc:
                if is_disk_full(exc):
                    raise disk_full(lock, exc) from exc
                raise UsageError(f"cannot write next to {out}: {exc.strerror or exc}") from exc
            _HELD_LOCKS[key] = [fd, 1]
            taken.append(key)
        yield
    finally:
        for key in reversed(taken):
            entry = _HELD_LOCKS[key]
            entry[1] -= 1
            if entry[1] == 0:
                del _HELD_LOCKS[key]
                with contextlib.suppress(OSError):
                    os.unlink(key)
                os.close(entry[0])
        for folder in created:  # folders made only for the lock, if the stage wrote nothing there
            with contextlib.suppress(OSError):
                folder.rmdir()
