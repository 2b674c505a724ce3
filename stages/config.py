"""Nested-dict configs: defaults from each stage's ``default_config()``, overridden by a config file
(YAML or JSON), then by ``--set key.sub=value`` pairs, then by explicit CLI options.

Overrides are checked against the defaults: unknown keys, wrong types and non-finite numbers are
rejected with a :class:`~stages.errors.UsageError` that names the key and says what is allowed.
Stages check value ranges of the resolved config with :func:`check_ranges` (a table of
``{"mpc.horizon": ">= 1", ...}``), and the CLI checks numeric options with :func:`check_option`.

Error messages never echo a whole value or file: values are cut (:func:`stages.errors.clip`), YAML
syntax errors give the line and column only, and a file that is not a YAML/JSON mapping is described
(its type and size), not quoted.
"""

from __future__ import annotations

import copy
import json
import math
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from stages.errors import UsageError, clip
from stages.limits import MAX_FILE_DEPTH, MAX_FILE_NODES
from stages.paths import what_is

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
        raise UsageError(f"config key '{key}' must be true or false, got {clip(value)}")
    if isinstance(default, int | float) and not isinstance(value, bool) and isinstance(value, int | float):
        if isinstance(default, int) and not isinstance(default, bool) and isinstance(value, float):
            if not value.is_integer():
                raise UsageError(f"config key '{key}' must be an integer, got {clip(value)}")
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
    raise UsageError(f"config key '{key}' must be {_type_name(default)}, got {clip(value)}")


def merge(base: Mapping[str, Any], override: Mapping[str, Any] | None, *, prefix: str = "") -> Config:
    """Deep-merge ``override`` into a copy of ``base``; keys must exist in ``base``.

    A key whose default is an empty dict (``{}``) is open: any sub-keys are accepted.
    """
    out = copy.deepcopy(dict(base))
    if not override:
        return out
    if not isinstance(override, Mapping):
        raise UsageError(f"config section '{prefix or '<root>'}' must be a mapping, got {clip(override)}")
    for k, v in override.items():
        key = f"{prefix}{k}"
        if k not in out:
            allowed = ", ".join(sorted(out)) or "(none)"
            raise UsageError(f"unknown config key {clip(key)}; allowed here: {allowed}")
        default = out[k]
        if isinstance(default, Mapping) and default and isinstance(v, Mapping):
            out[k] = merge(default, v, prefix=f"{key}.")
        else:
            out[k] = _coerce(key, default, v)
    return out


def check_finite(value: Any, key: str = "config") -> None:
    """Raise UsageError if any number inside ``value`` is NaN or infinite."""
    if isinstance(value, float) and not math.isfinite(value):
        raise UsageError(f"{clip(key)} must be finite, got {value!r}")
    if isinstance(value, Mapping):
        for k, v in value.items():
            check_finite(v, f"{key}.{k}" if key != "config" else str(k))
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            check_finite(v, f"{key}[{i}]")


def _yaml_error(exc: yaml.YAMLError) -> str:
    """'line L, column C: problem' of a YAML error, without the quoted source line PyYAML appends."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or getattr(exc, "context", None) or type(exc).__name__
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    context = getattr(exc, "context", None)
    extra = f" ({context})" if context and context != problem else ""
    return f"{where}{problem}{extra}"


def _describe(data: Any) -> str:
    """What a parsed file holds, without quoting it: 'a string of 57 characters', 'a list of 3 items'."""
    if isinstance(data, str):
        return f"a string of {len(data)} characters"
    if isinstance(data, list):
        return f"a list of {len(data)} items"
    return _type_name(data)


#: libyaml's safe loader where PyYAML has it (50x faster on a large file), else the Python one
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def nesting_depth(value: Any, limit: int) -> int:
    """How deeply lists and mappings nest in ``value`` (iterative, so never a RecursionError); stops
    counting once past ``limit``."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, Mapping | list | tuple) and d > deepest:
            deepest = d
            if deepest > limit:
                return deepest
        if isinstance(v, Mapping):
            stack += [(x, d + 1) for x in v.values()]
        elif isinstance(v, list | tuple):
            stack += [(x, d + 1) for x in v]
    return deepest


def _check_node_graph(root: yaml.Node) -> None:
    """Refuse a YAML document whose aliases form a cycle (``a: &x [*x]``), that nests deeper than
    MAX_FILE_DEPTH, or that holds more than MAX_FILE_NODES values with every alias counted in full
    (a "billion laughs" file): one walk of the composed node graph, before anything is constructed."""
    on_path: set[int] = set()
    count, stack = 0, [(root, 0, False)]
    while stack:
        node, depth, leaving = stack.pop()
        if leaving:
            on_path.discard(id(node))
            continue
        count += 1
        if count > MAX_FILE_NODES:
            raise yaml.constructor.ConstructorError(
                None, None, f"it holds more than {MAX_FILE_NODES:,} values (aliases counted in full)", node.start_mark)
        if depth > MAX_FILE_DEPTH:
            raise yaml.constructor.ConstructorError(
                None, None, f"it nests more than {MAX_FILE_DEPTH} levels deep", node.start_mark)
        if isinstance(node, yaml.SequenceNode | yaml.MappingNode):
            if id(node) in on_path:
                raise yaml.constructor.ConstructorError(
                    None, None, "an alias refers to a node that contains it (a cycle)", node.start_mark)
            on_path.add(id(node))
            stack.append((node, depth, True))
            children = node.value if isinstance(node, yaml.SequenceNode) else [c for kv in node.value for c in kv]
            stack.extend((c, depth + 1, False) for c in children)


class StrictLoader(_SAFE_LOADER):  # type: ignore[misc, valid-type]
    """The safe loader (libyaml's where present) that also refuses duplicate keys (which YAML would
    silently resolve to the last one), alias cycles, too deep nesting and alias bombs."""

    def construct_document(self, node: yaml.Node) -> Any:
        _check_node_graph(node)
        return super().construct_document(node)

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:  # an unhashable key: the base class says so
                break
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    "while constructing a mapping", node.start_mark, f"duplicate key {clip(key)}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def _json_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"duplicate key {clip(k)}")
        out[k] = v
    return out

#: a number in exponent form without a dot ("1e-3"), which YAML 1.1 (PyYAML) reads as a string, YAML 1.2
#: and JSON as a number
_EXP_NUMBER = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+")


def _yaml12_numbers(data: Any) -> Any:
    """``data`` with every string like 1e-3 read as the number it is (lists and mappings recursively)."""
    if isinstance(data, str):
        return float(data) if _EXP_NUMBER.fullmatch(data) else data
    if isinstance(data, Mapping):
        return {k: _yaml12_numbers(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_yaml12_numbers(v) for v in data]
    return data


#: characters no config or scenario key has; a top-level key with one means the file is something else
#: (a line of /etc/passwd parses as a YAML key) and is not quoted back
_NOT_IN_KEYS = frozenset(":$=\t\r\n\\")


def read_mapping_file(path: str | Path, what: str) -> dict[str, Any] | None:
    """A YAML (or ``.json``) file that must hold a mapping (``None`` if empty). ``what`` names it in errors
    ("config file", "scenario"). UsageError with the line number on a syntax error; the file's content is
    never quoted (a wrong file such as /etc/shadow is described, not echoed)."""
    p = Path(path)
    problem = what_is(p)  # before opening: a FIFO would block, a device never end
    if problem is not None:
        raise UsageError(f"{what} {p} {problem}" + ("" if problem.startswith("does not") else ", not a YAML/JSON file"))
    is_json = p.suffix == ".json"
    fmt = "JSON" if is_json else "YAML"
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise UsageError(f"{what} {p} is not a text file (expected {fmt}); check the path") from exc
    except OSError as exc:
        raise UsageError(f"{what} {p} cannot be read: {exc.strerror or exc}") from exc
    try:
        data = json.loads(text, object_pairs_hook=_json_pairs) if is_json else yaml.load(text, Loader=StrictLoader)
    except json.JSONDecodeError as exc:
        raise UsageError(f"{what} {p} is not valid JSON: line {exc.lineno}, column {exc.colno}: {exc.msg}") from exc
    except yaml.YAMLError as exc:
        raise UsageError(f"{what} {p} is not valid YAML: {_yaml_error(exc)}") from exc
    except RecursionError as exc:
        raise UsageError(f"{what} {p} is not a usable {fmt} file: it nests too deeply") from exc
    except ValueError as exc:
        raise UsageError(f"{what} {p} is not valid {fmt}: {exc}") from exc
    if data is None:
        return None
    if nesting_depth(data, MAX_FILE_DEPTH) > MAX_FILE_DEPTH:
        raise UsageError(f"{what} {p} is not a usable {fmt} file: it nests more than {MAX_FILE_DEPTH} levels deep")
    if not is_json:
        data = _yaml12_numbers(data)
    if not isinstance(data, Mapping):
        raise UsageError(f"{what} {p} must hold a {fmt} mapping of keys (`key: value` lines), but it holds "
                         f"{_describe(data)}; check the path")
    if any(isinstance(k, str) and (len(k) > 100 or any(c in k for c in _NOT_IN_KEYS)) for k in data):
        raise UsageError(f"{what} {p} does not look like a gmmloco {fmt} file: its top-level keys are not "
                         "config names (expected `key: value` lines); check the path")
    return dict(data)


def load_file(path: str | Path) -> Config:
    """Read a YAML or JSON config file into a dict."""
    data = read_mapping_file(path, "config file")
    if data is None:
        return {}
    check_finite(data)
    return data


def parse_set(pairs: Iterable[str] | None) -> Config:
    """Turn ``["a.b=1", "c=[1, 2]"]`` into ``{"a": {"b": 1}, "c": [1, 2]}`` (values parsed as YAML)."""
    out: Config = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise UsageError(f"--set takes KEY=VALUE, got {clip(pair)}")
        key, raw = pair.split("=", 1)
        key = key.strip()
        if not key or any(not part for part in key.split(".")):
            raise UsageError(f"--set takes KEY=VALUE with KEY like section.name, got {clip(pair)}")
        try:
            value = _yaml12_numbers(yaml.load(raw, Loader=StrictLoader)) if raw.strip() else ""
        except yaml.YAMLError as exc:
            raise UsageError(f"--set {clip(key)}: cannot parse value {clip(raw)} ({_yaml_error(exc)})") from exc
        if isinstance(value, str) and value.lower() in {"nan", "+nan", "-nan", "inf", "+inf", "-inf", ".nan", ".inf"}:
            raise UsageError(f"--set {clip(key)}: value must be finite, got {clip(raw)}")
        check_finite(value, key)
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise UsageError(f"--set {clip(key)}: '{part}' is set both as a value and as a section")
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
        cfg = merge(cfg, nest(options))
    check_finite(cfg)
    return cfg


def nest(options: Mapping[str, Any]) -> Config:
    """Dotted keys to nested dicts, ``None`` values skipped: {"a.b": 1, "c": None} -> {"a": {"b": 1}}."""
    given: Config = {}
    for dotted, value in options.items():
        if value is None:
            continue
        node = given
        parts = dotted.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return given


def require(condition: bool, message: str) -> None:
    """Raise UsageError(message) unless ``condition``; for 'impossible parameter' checks in stages."""
    if not condition:
        raise UsageError(message)


# ----------------------------------------------------------------------------------------------
# ranges of resolved configs and of numeric options
# ----------------------------------------------------------------------------------------------

_RANGE = re.compile(r"^\s*(?:(int)\s+)?(?:(>=|>|<=|<)\s*(-?[0-9.eE+-]+)|([\[(])\s*(-?[0-9.eE+-]+)\s*,\s*(-?[0-9.eE+-]+)\s*([\])]))\s*$")


def _in_range(value: float, rule: str) -> bool:
    m = _RANGE.match(rule)
    if m is None:
        raise ValueError(f"bad range rule {rule!r}")
    if m.group(2):
        op, bound = m.group(2), float(m.group(3))
        return {">": value > bound, ">=": value >= bound, "<": value < bound, "<=": value <= bound}[op]
    lo, hi = float(m.group(5)), float(m.group(6))
    ok_lo = value > lo if m.group(4) == "(" else value >= lo
    ok_hi = value < hi if m.group(7) == ")" else value <= hi
    return ok_lo and ok_hi


def _rule_text(rule: str) -> str:
    m = _RANGE.match(rule)
    integer = "an integer " if m and m.group(1) else ""
    body = rule.replace("int ", "", 1).strip()
    if m and m.group(4):
        return f"{integer}in {body}"
    return f"{integer}{body}".strip()


def _get(cfg: Mapping[str, Any], dotted: str) -> Any:
    node: Any = cfg
    for part in dotted.split("."):
        node = node[part]
    return node


def check_ranges(cfg: Mapping[str, Any], rules: Mapping[str, str], *, what: str = "config key") -> None:
    """Check the numeric config keys of ``rules`` (dotted key -> rule such as ``"> 0"``, ``">= 1"``,
    ``"int >= 1"``, ``"(0, 1]"``); a list value must have every element in range. UsageError naming the key,
    the rule and the value otherwise. Keys absent from ``cfg`` are skipped (rules may cover variants)."""
    for key, rule in rules.items():
        try:
            value = _get(cfg, key)
        except (KeyError, TypeError):
            continue
        items = list(value) if isinstance(value, list | tuple) else [value]
        for v in items:
            if isinstance(v, bool) or not isinstance(v, int | float):
                continue  # types are checked by merge()
            ok = math.isfinite(v) and _in_range(float(v), rule)
            if rule.lstrip().startswith("int") and float(v) != int(v):
                ok = False
            if not ok:
                shown = clip(value) if isinstance(value, list | tuple) else repr(v)
                raise UsageError(f"{what} '{key}' must be {_rule_text(rule)}, got {shown}")


def check_option(name: str, value: float | int | None, rule: str = "> 0") -> None:
    """A numeric command-line option (``--time-limit``): finite and in ``rule``; ``None`` (not given) passes."""
    if value is None:
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise UsageError(f"{name} must be a finite number, got {value!r}")
    if not _in_range(float(value), rule):
        raise UsageError(f"{name} must be {_rule_text(rule)}, got {value!r}")
