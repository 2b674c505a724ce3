"""The project's error types. The CLI maps each to an exit code and prints its message as one line.

Exit codes (documented in the README):
  0 ok, 1 runtime failure, 2 usage error (bad option, config, scenario or output path),
  3 missing, corrupt or incompatible input artifact.
"""

from __future__ import annotations


class GmmlocoError(Exception):
    """Base class. The message must say what went wrong and what to do about it."""

    exit_code = 1


class UsageError(GmmlocoError):
    """Bad user input: an impossible parameter, a malformed config or scenario, NaN in a config."""

    exit_code = 2


class OutputExistsError(UsageError):
    """The output path already exists and ``--force`` was not given."""


class ArtifactError(GmmlocoError):
    """An input artifact is missing, unreadable, corrupt, of the wrong kind or of an unknown schema."""

    exit_code = 3


class ModelNotFoundError(GmmlocoError):
    """The Go2 model (mujoco-menagerie ``unitree_go2``) could not be found."""

    exit_code = 3
