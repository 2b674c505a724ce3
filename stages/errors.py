"""The project's error types. The CLI maps each to an exit code and prints its message as one line.

Exit codes (documented in docs/usage.md):
  0 ok, 1 runtime failure, 2 usage error (bad option, config or scenario, an existing or locked output),
  3 missing, corrupt or incompatible input artifact, 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import errno
import os
import re
from pathlib import Path
from typing import Any


class GmmlocoError(Exception):
    """Base class. The message must say what went wrong and what to do about it."""

    exit_code = 1


class UsageError(GmmlocoError):
    """Bad user input: an impossible parameter, a malformed config or scenario, NaN in a config."""

    exit_code = 2


class OutputExistsError(UsageError):
    """The output path already exists and ``--force`` was not given."""


class OutputLockedError(UsageError):
    """Another gmmloco process is writing the same output (its lock file is held)."""


class ArtifactError(GmmlocoError):
    """An input artifact is missing, unreadable, corrupt, of the wrong kind or of an unknown schema."""

    exit_code = 3


class ModelNotFoundError(GmmlocoError):
    """The Go2 model (mujoco-menagerie ``unitree_go2``) could not be found."""

    exit_code = 3


class DiskFullError(GmmlocoError):
    """Writing an output failed because its file system is full (ENOSPC) or over quota (EDQUOT)."""

    exit_code = 1


#: errno values that mean "the file system has no room for this write"
NO_SPACE_ERRNOS = frozenset({errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)})


#: C0 and C1 control characters, DEL, and the invisible format characters that reorder or hide text
#: (bidirectional overrides and isolates, zero-width characters, the byte-order mark)
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u200b-\u200f\u202a-\u202e\u2060-\u2069\ufeff]")
_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t", "\x1b": "\\e"}


def _escape(match: re.Match) -> str:
    c = match.group()
    return _NAMED.get(c) or (f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}")


def printable(text: Any, *, newlines: bool = False) -> str:
    """``str(text)`` with every control character written as an escape (``\\e``, ``\\x07``, ``\\u202e``), so a
    string from a file or an argument cannot move the cursor, clear the screen, recolour the terminal or
    fake a line when it is printed. ``newlines`` keeps line breaks (multi-line output such as help)."""
    s = str(text)
    if not _CONTROL.search(s):
        return s
    if newlines:
        return "\n".join(_CONTROL.sub(_escape, line) for line in s.split("\n"))
    return _CONTROL.sub(_escape, s)


def clip(value: Any, limit: int = 80) -> str:
    """``repr(value)`` for an error message, cut to ``limit`` characters (huge YAML scalars stay short)."""
    text = repr(value)
    if len(text) <= limit:
        return text
    size = f"{len(value)} characters" if isinstance(value, str | bytes) else f"{len(text)} characters as text"
    return f"{text[: limit - 3]}... ({size})"


def mount_point(path: str | Path) -> Path:
    """The mount point (file-system root) that holds ``path`` (or its nearest existing parent)."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    while not os.path.ismount(p) and p != p.parent:
        p = p.parent
    return p


def disk_full(path: str | Path, exc: OSError | None = None) -> DiskFullError:
    """The error for a write to ``path`` that ran out of space; says what was kept."""
    dev = mount_point(path)
    why = " (disk quota exceeded)" if exc is not None and exc.errno == getattr(errno, "EDQUOT", None) else ""
    return DiskFullError(f"no space left on {dev}{why} writing {path}; free some space (`df -h {dev}`) or write "
                         "elsewhere, then rerun (existing files were not replaced)")


def is_disk_full(exc: BaseException) -> bool:
    """True for an OSError (h5py's included) that means the device is full."""
    if isinstance(exc, OSError) and exc.errno in NO_SPACE_ERRNOS:
        return True
    # h5py reports some write failures without errno, only in the message
    text = str(exc)
    return isinstance(exc, OSError) and ("No space left on device" in text or "errno = 28" in text)
