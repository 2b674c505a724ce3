"""The ``gmmloco`` command line: wiring only (parse options, build configs, call stages, save)."""
