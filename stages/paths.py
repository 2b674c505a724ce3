"""The paths a command reads and writes: what a path is, and the check every command makes before any work.

:func:`what_is` says what is at a path in words ("is a FIFO (named pipe)", "is a symbolic link loop"), so
an error never calls a device a directory. :func:`check_output` refuses an output that is not a regular
file (a device, a FIFO, a directory), whatever ``--force`` says, and an existing one without ``--force``.
:func:`check_io` is what every writing command calls once its paths are known: it resolves all inputs and
outputs (plots, summaries, lock files, the folders a command fills or deletes) and refuses, with exit 2,
an output that is also an input or another output of the same command (same resolved path or same inode,
so symbolic and hard links count), before anything is read or computed.
"""

from __future__ import annotations

import errno
import fnmatch
import os
import stat
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from stages.errors import OutputExistsError, UsageError
from stages.locks import lock_path

PathLike = str | os.PathLike


def what_is(path: PathLike) -> str | None:
    """None if ``path`` is a regular file (or a symbolic link to one); else what it is, as the end of a
    sentence about it: "does not exist", "is a directory", "is a character device", "is a FIFO (named
    pipe)", "is a socket", "is a symbolic link loop", "is a dangling symbolic link (to X)"."""
    p = os.fspath(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        if os.path.islink(p):
            return f"is a dangling symbolic link (to {os.readlink(p)})"
        return "does not exist"
    except NotADirectoryError:
        return "does not exist (a folder on its path is a file)"
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "is a symbolic link loop" if os.path.islink(p) else "goes through a symbolic link loop"
        return f"cannot be inspected ({exc.strerror or exc})"
    mode = st.st_mode
    if stat.S_ISREG(mode):
        return None
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return f"is {name}"
    return "is not a regular file"


def output_problem(path: PathLike) -> str | None:
    """Why ``path`` cannot be written (replaced) as a file: None if nothing is there (a dangling symbolic
    link counts as nothing: the link is replaced) or a regular file is; else :func:`what_is`'s words."""
    problem = what_is(path)
    if problem is None or problem.startswith(("does not exist", "is a dangling")):
        return None
    return problem


def check_output(path: PathLike, force: bool) -> Path:
    """Fail early (before any work) if ``path`` is not a regular file or absent (never replaced, whatever
    ``force``), exists without ``force``, or cannot be written (its folder)."""
    p = Path(path)
    problem = output_problem(p)
    if problem == "is a directory":
        raise UsageError(f"{p} is a directory; give a file path for the output (for example {p / 'out.h5'})")
    if problem is not None:
        raise UsageError(f"cannot write {p}: it {problem}, not a regular file; give the path of a file to write")
    if p.exists() and not force:
        raise OutputExistsError(f"{p} already exists; pass --force to overwrite it")
    parent = p.parent if str(p.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise UsageError(f"cannot write {p}: {parent} is not a directory")
    if parent.exists() and not os.access(parent, os.W_OK):
        raise UsageError(f"cannot write {p}: no write permission in {parent}")
    return p


# ----------------------------------------------------------------------------------------------
# one command's inputs and outputs
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Folder:
    """A folder a command writes files into (``patterns``: the names it writes or deletes there; ``("*",)``
    for a folder it removes as a whole, such as eval's ``<out>.runs``)."""

    path: PathLike
    patterns: tuple[str, ...] = ("*",)


def _identities(path: PathLike) -> set[tuple]:
    """What makes two paths the same file: its resolved path, and (device, inode) if it exists (hard links)."""
    keys = {("path", os.path.realpath(os.path.abspath(os.fspath(path))))}
    try:
        st = os.stat(path)
        keys.add(("inode", st.st_dev, st.st_ino))
    except OSError:
        pass
    return keys


def _inside(path: PathLike, folder: Folder) -> bool:
    """Whether ``path`` is a file the command writes or deletes in ``folder``."""
    real = Path(os.path.realpath(os.path.abspath(os.fspath(path))))
    base = Path(os.path.realpath(os.path.abspath(os.fspath(folder.path))))
    if real.parent != base and base not in real.parents:
        return False
    if folder.patterns == ("*",):
        return True
    return real.parent == base and any(fnmatch.fnmatch(real.name, pat) for pat in folder.patterns)


def _given(items: Mapping[str, PathLike | Iterable[PathLike] | None]) -> list[tuple[str, Path]]:
    out = []
    for label, value in items.items():
        if value is None:
            continue
        values = [value] if isinstance(value, str | os.PathLike) else list(value)
        out += [(label, Path(v)) for v in values]
    return out


def check_io(*, inputs: Mapping[str, PathLike | Iterable[PathLike] | None] | None = None,
             outputs: Mapping[str, PathLike | None] | None = None,
             folders: Mapping[str, Folder | None] | None = None, force: bool | None = None,
             locks: bool = True, same: Sequence[tuple[str, str]] = ()) -> None:
    """Refuse (UsageError, exit 2) before any work when a command's outputs collide with each other or
    with its inputs. Keys are how the command names each path ("--out", "the summary (--out with .md)");
    ``None`` values are skipped; an input may be a list (``--references``).

    - every output must be absent or a regular file (:func:`check_output`); with ``force`` given (a bool)
      an existing one also needs it (``None``: the command checks existence itself, e.g. for --resume);
    - no output may be the same file as an input or as another output (same resolved path or inode), nor
      the lock file (``.<name>.lock``, with ``locks``) of one;
    - a folder must not be a file, and no input or file output may be a file the command writes or
      deletes in it.

    ``same`` lists (input, output) keys that may name one file: the command updates it in place
    (train-policy --resume P --out P).
    """
    ins = _given(inputs or {})
    outs = _given(outputs or {})
    dirs = [(label, f) for label, f in (folders or {}).items() if f is not None]
    allowed = {frozenset(pair) for pair in same}
    for label, p in outs:
        try:
            check_output(p, force=True if force is None else force)
        except UsageError as exc:
            raise type(exc)(f"{label}: {exc}") from None
    written: list[tuple[str, Path]] = list(outs)
    if locks:
        written += [(f"the lock file of {label}", lock_path(p)) for label, p in outs]
    seen: dict[tuple, tuple[str, Path]] = {}
    for label, p in written:
        keys = _identities(p)
        if hit := next((seen[k] for k in keys if k in seen), None):
            other, q = hit
            options = [x.removeprefix("the lock file of ") for x in (label, other)]
            given = [x for x in options if x.startswith("--")] or options
            raise UsageError(f"{other} {q} and {label} {p} are the same file: the command would write one over "
                             f"the other; give {given[0]} another path")
        seen.update(dict.fromkeys(keys, (label, p)))
    for label, p in ins:
        for other, q in dict.fromkeys(seen[k] for k in _identities(p) if k in seen):
            if frozenset((label, other)) in allowed:
                continue
            raise UsageError(f"{other} {q} is also the input {label} {p}: writing it would replace the input; "
                             f"give {other.removeprefix('the lock file of ')} another path")
    for flabel, folder in dirs:
        problem = what_is(folder.path)
        if problem not in ("is a directory", "does not exist"):
            raise UsageError(f"{flabel} {folder.path} {problem or 'is a file'}; give a folder")
        for label, p in [*ins, *outs]:
            if _inside(p, folder):
                what = "the input" if (label, p) in ins else "the output"
                raise UsageError(f"{what} {label} {p} lies in {flabel} {folder.path}, which the command writes "
                                 f"or clears; move it or choose another path")
