"""gmmloco library: one subpackage per pipeline stage plus shared pieces.

Every stage is a library function first (``stages.<name>.run(config, inputs, *, key, progress=None)``)
and a CLI command second; the ``gmmloco_cli`` package only parses options, builds configs and saves.
"""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("gmmloco")
except _metadata.PackageNotFoundError:  # running from a source tree that was not pip-installed
    __version__ = "0.1.0+src"
