"""Nested-dict configs: defaults from each stage's ``default_config()``, overridden by a config file
(YAML or JSON), then by ``--set key.sub=value`` pairs, then by explicit CLI options.

Overrides are checked against the defaults: unknown keys, wrong types and non-finite numbers are
rejected with a :class:`~stages.errors.UsageError` that names the key and says what is allowed.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from stages.errors import UsageError

Config = dict[str, Any]


def _type_name(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list | tuple):
        return "a list"
    if isinstance(value, Mapping):
        return "a mapping"
    if value is None:
        return "null"
    return type(value).__name__


def _coerce(key: str, default: Any, value: Any) -> Any:
    """Return ``value`` converted to the type of ``default`` or raise UsageError."""
    if default is None or value is None:
        return value
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        raise UsageError(f"config key '{key}' must be true or false, got {value!r}")
    if isinstance(default, int | float) and not isinstance(value, bool) and isinstance(value, int | float):
        if isinstance(default, int) and not isinstance(default, bool) and isinstance(value, float):
            if not value.is_integer():
                raise UsageError(f"config key '{key}' must be an integer, got {value!r}")
            value = int(value)
        if isinstance(value, float) and not math.isfinite(value):
            raise UsageError(f"config key '{key}' must be a finite number, got {value!r}")
        return float(value) if isinstance(default, float) else value
    if isinstance(default, str) and isinstance(value, str):
        return value
    if isinstance(default, list | tuple) and isinstance(value, list | tuple):
        check_finite(value, key)
        return list(value)
    if isinstance(default, Mapping) and isinstance(value, Mapping):
        return value
    raise UsageError(f"config key '{key}' must be {_type_name(default)}, got {value!r}")


def merge(base: Mapping[str, Any], override: Mapping[str, Any] | None, *, prefix: str = "") -> Config:
    """Deep-merge ``override`` into a copy of ``base``; keys must exist in ``base``.

    A key whose default is an empty dict (``{}``) is open: any sub-keys are accepted.
    """
    out = copy.deepcopy(dict(base))
    if not override:
        return out
    if not isinstance(override, Mapping):
        raise UsageError(f"config section '{prefix or '<root>'}' must be a mapping, got {override!r}")
    for k, v in override.items():
        key = f"{prefix}{k}"
        if k not in out:
            allowed = ", ".join(sorted(out)) or "(none)"
            raise UsageError(f"unknown config key '{key}'; allowed here: {allowed}")
        default = out[k]
        if isinstance(default, Mapping) and default and isinstance(v, Mapping):
            out[k] = merge(default, v, prefix=f"{key}.")
        else:
            out[k] = _coerce(key, default, v)
    return out


def check_finite(value: Any, key: str = "config") -> None:
    """Raise UsageError if any number inside ``value`` is NaN or infinite."""
    if isinstance(value, float) and not math.isfinite(value):
        raise UsageError(f"'{key}' must be finite, got {value!r}")
    if isinstance(value, Mapping):
        for k, v in value.items():
            check_finite(v, f"{key}.{k}" if key != "config" else str(k))
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            check_finite(v, f"{key}[{i}]")


def load_file(path: str | Path) -> Config:
    """Read a YAML or JSON config file into a dict."""
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"config file {p} does not exist")
    try:
        text = p.read_text()
        data = json.loads(text) if p.suffix == ".json" else yaml.safe_load(text)
    except (OSError, ValueError, yaml.YAMLError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"config file {p} is not valid {'JSON' if p.suffix == '.json' else 'YAML'}: {first}") from exc
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise UsageError(f"config file {p} must hold a mapping at the top level")
    check_finite(data)
    return dict(data)


def parse_set(pairs: Iterable[str] | None) -> Config:
    """Turn ``["a.b=1", "c=[1, 2]"]`` into ``{"a": {"b": 1}, "c": [1, 2]}`` (values parsed as YAML)."""
    out: Config = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise UsageError(f"--set takes KEY=VALUE, got {pair!r}")
        key, raw = pair.split("=", 1)
        key = key.strip()
        if not key:
            raise UsageError(f"--set takes KEY=VALUE, got {pair!r}")
        try:
            value = yaml.safe_load(raw) if raw.strip() else ""
        except yaml.YAMLError as exc:
            raise UsageError(f"--set {key}: cannot parse value {raw!r}") from exc
        if isinstance(value, str) and value.lower() in {"nan", "+nan", "-nan", "inf", "+inf", "-inf", ".nan", ".inf"}:
            raise UsageError(f"--set {key}: value must be finite, got {raw!r}")
        check_finite(value, key)
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise UsageError(f"--set {key}: '{part}' is set both as a value and as a section")
        node[parts[-1]] = value
    return out


def resolve(
    defaults: Mapping[str, Any],
    *,
    config_file: str | Path | None = None,
    sets: Iterable[str] | None = None,
    options: Mapping[str, Any] | None = None,
) -> Config:
    """defaults <- config file <- ``--set`` pairs <- explicit options (dotted keys; ``None`` values skipped)."""
    cfg = merge(defaults, load_file(config_file) if config_file else None)
    cfg = merge(cfg, parse_set(sets))
    if options:
        given: Config = {}
        for dotted, value in options.items():
            if value is None:
                continue
            node = given
            parts = dotted.split(".")
            for part in parts[:-1]:
                node = node.setdefault(part, {})
            node[parts[-1]] = value
        cfg = merge(cfg, given)
    check_finite(cfg)
    return cfg


def require(condition: bool, message: str) -> None:
    """Raise UsageError(message) unless ``condition``; for 'impossible parameter' checks in stages."""
    if not condition:
        raise UsageError(message)
