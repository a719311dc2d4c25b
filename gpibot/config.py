"""Typed, validated configuration from YAML.

Every configuration section is a frozen dataclass. `build(cls, data, where)` turns a mapping
(parsed YAML) into that dataclass, checking every key, type and range, and raising a
`ConfigError` that names the file and the dotted key (``configs/bench.yaml: robot.wheel_radius_m:
expected a number > 0, got -1``). Ranges live next to the fields as metadata, so the schema is
the dataclass itself and the defaults are documented where they are declared::

    @dataclass(frozen=True)
    class Wheel:
        radius_m: float = field(default=0.033, metadata=bounds(gt=0))
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from gpibot.errors import GpibotError

T = TypeVar("T")


class ConfigError(GpibotError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


def bounds(
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[Any, ...] | None = None,
    doc: str = "",
) -> dict[str, Any]:
    """Field metadata: numeric limits, allowed choices and a one-line description."""
    return {"gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices, "doc": doc}


MAX_DEPTH = 32
"""Deepest nesting of mappings and lists accepted in a YAML file (gpibot's configs nest 4
deep); PyYAML composes recursively, and hundreds of levels would exhaust Python's stack."""


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing nesting deeper than `MAX_DEPTH`."""

    _depth = 0

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node | None:
        if self._depth >= MAX_DEPTH:
            raise yaml.composer.ComposerError(
                None, None, f"nested deeper than {MAX_DEPTH} levels",
                self.peek_event().start_mark)
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def parse_yaml(text: str, where: str) -> Any:
    """Parse YAML `text` with PyYAML's safe loader, refusing a key given twice in one mapping
    and nesting deeper than `MAX_DEPTH`; errors start with `where` (a file name) and give
    the line and column."""
    loader = _BoundedLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _refuse_duplicate_keys(node)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise _yaml_error(exc, where) from None
    finally:
        loader.dispose()


def check_opencv_yaml_keys(path: str | Path) -> None:
    """Refuse duplicate keys in an OpenCV FileStorage YAML file (``%YAML:1.0``; OpenCV keeps
    the first of two keys silently). OpenCV parses it: files PyYAML cannot read, XML files
    and unreadable ones are left to OpenCV's own errors."""
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return
    header, _, body = text.partition("\n")
    if not header.startswith("%YAML:"):
        return
    try:  # the blank line stands for the header, which PyYAML refuses, to keep line numbers
        node = yaml.compose("\n" + body, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return
    try:
        if node is not None:
            _refuse_duplicate_keys(node)
    except yaml.YAMLError as exc:
        raise _yaml_error(exc, str(path)) from None


def _refuse_duplicate_keys(root: yaml.Node) -> None:
    """YAML forbids a key twice in one mapping, but PyYAML keeps the last silently: a second
    `camera:` block would drop the first without a word."""
    done: set[int] = set()
    todo = [root]
    while todo:
        node = todo.pop()
        if id(node) in done:
            continue  # an alias of a node already checked
        done.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            todo.extend(node.value)
        elif isinstance(node, yaml.MappingNode):
            first: dict[tuple[str, str], yaml.Mark] = {}
            for key, value in node.value:
                todo.append(value)
                if not isinstance(key, yaml.ScalarNode):
                    todo.append(key)
                elif key.tag != "tag:yaml.org,2002:merge":  # `<<:` is overridden by design
                    mark = first.setdefault((key.tag, key.value), key.start_mark)
                    if mark is not key.start_mark:
                        raise yaml.constructor.ConstructorError(
                            None, None, f"duplicate key {key.value!r} (first on line "
                            f"{mark.line + 1})", key.start_mark)


def _yaml_error(exc: yaml.YAMLError, where: str) -> ConfigError:
    mark = getattr(exc, "problem_mark", None)
    at = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
    problem = getattr(exc, "problem", None) or str(exc)
    return ConfigError(f"{where}:{at}: invalid YAML: {problem}")


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping from `path`; errors name the file and the line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    data = parse_yaml(text, str(path))
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of keys at the top level, "
                          f"got {type(data).__name__}")
    return data


def load(cls: type[T], path: str | Path, section: str | None = None) -> T:
    """Load `cls` from a YAML file, optionally from one top-level `section` of it."""
    data: Any = load_yaml(path)
    where = str(path)
    if section is not None:
        if section not in data:
            raise ConfigError(f"{path}: no {section} section")
        data = data[section]
        where = f"{path}: {section}"
    return build(cls, data, where)


def build(cls: type[T], data: Any, where: str = "config") -> T:
    """Validate `data` against the dataclass `cls` and return an instance.

    `where` prefixes every error (a file name, a section). Unknown keys are errors, so a typo
    never silently falls back to a default.
    """
    return _build(cls, data, where, "")


def replace_path(obj: T, dotted: str, raw: str, where: str = "--set", _done: str = "") -> T:
    """Return a copy of the config `obj` with the field at `dotted` set from the string `raw`.

    The string is parsed as YAML (so ``3``, ``0.5``, ``true`` and ``[1, 2]`` all work) and
    validated like a file value. Used for ``--set key=value`` overrides.
    """
    head, _, rest = dotted.partition(".")
    key = _done + head
    names = {f.name: f for f in dataclasses.fields(obj)}  # type: ignore[arg-type]
    if head not in names:
        raise ConfigError(f"{where}: {key}: {unknown_key(head, names)}")
    current = getattr(obj, head)
    if rest:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"{where}: {key}: has no sub-keys")
        new = replace_path(current, rest, raw, where, key + ".")
    else:
        try:
            value = parse_yaml(raw, where)
        except ConfigError:
            value = raw
        hints = typing.get_type_hints(type(obj))
        new = _convert(hints[head], value, names[head], where, key)
    return dataclasses.replace(obj, **{head: new})  # type: ignore[type-var]


def overrides_from(options: Mapping[str, Any]) -> tuple[str, ...]:
    """The ``KEY=VALUE`` overrides, for `replace_path`, of the `options` given (those not
    None): each value as YAML text, strings quoted so that ``0`` stays a string."""
    def text(value: Any) -> str:
        if isinstance(value, str):
            return "'" + value.replace("'", "''") + "'"
        return str(value).lower() if isinstance(value, bool) else repr(value)

    return tuple(f"{key}={text(value)}" for key, value in options.items() if value is not None)


LIST_AT_MOST = 12
"""An unknown key's message lists the known keys in full up to this many, else the first
few; it always names the close matches."""


def unknown_key(name: Any, known: Collection[str]) -> str:
    """The end of an error message for the unknown key `name` among the `known` keys:
    ``unknown key; did you mean field_of_view_m?`` when some are close (by spelling, by
    containing `name`, or by initials: fov -> field_of_view_m), the keys otherwise."""
    text = str(name)
    close = [k for k in known if len(text) >= 3 and (
        text in k or "".join(w[:1] for w in k.split("_")).startswith(text))]
    close += [k for k in difflib.get_close_matches(text, known, n=3) if k not in close]
    if close:
        return f"unknown key; did you mean {' or '.join(close[:3])}?"
    keys = list(known)
    if len(keys) <= LIST_AT_MOST:
        return f"unknown key; expected one of: {', '.join(keys)}"
    return (f"unknown key; expected one of {len(keys)} keys: "
            f"{', '.join(keys[:LIST_AT_MOST // 2])}, ...")


def to_dict(obj: Any) -> Any:
    """A plain, YAML- and JSON-ready copy of a config dataclass."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [to_dict(v) for v in obj]
    return obj


def _build(cls: type[T], data: Any, where: str, prefix: str) -> T:
    label = prefix.rstrip(".") or "(top level)"
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: {label}: expected a mapping, got {_describe(data)}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(f"{where}: {prefix}{unknown[0]}: {unknown_key(unknown[0], fields)}")
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for name, f in fields.items():
        key = prefix + name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{where}: {key}: required key is missing")
            continue
        values[name] = _convert(hints[name], data[name], f, where, key)
    return cls(**values)


def _convert(tp: Any, value: Any, f: dataclasses.Field[Any], where: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        words = f.metadata.get("choices") or ()
        if str in inner and isinstance(value, str):  # a word among numbers (latency_s: auto)
            if value in words:
                return value
            try:
                return _convert(inner[0], value, f, where, key)
            except ConfigError:
                raise ConfigError(f"{where}: {key}: expected a number or "
                                  f"{' or '.join(words)}, got {value!r}") from None
        return _convert(inner[0], value, f, where, key)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _build(tp, value, where, key + ".")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: {key}: expected a list, got {_describe(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f, where, f"{key}[{i}]")
                         for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: {key}: expected a list of {len(args)} values, "
                              f"got {len(value)}")
        return tuple(_scalar(a, v, f, where, f"{key}[{i}]") for i, (a, v) in
                     enumerate(zip(args, value, strict=True)))
    return _scalar(tp, value, f, where, key)


def _scalar(tp: Any, value: Any, f: dataclasses.Field[Any], where: str, key: str) -> Any:
    meta = f.metadata
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {key}: expected true or false, got {_describe(value)}")
        return value
    if tp in (int, float):
        if isinstance(value, str):
            # YAML 1.1 reads 1e-3 (no dot) as a string; a number is what was meant.
            try:
                value = float(value)
            except ValueError:
                raise ConfigError(f"{where}: {key}: expected a number, got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: {key}: expected a number, got {_describe(value)}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: {key}: expected a finite number, got {value!r}")
        if tp is int and not float(value).is_integer():
            raise ConfigError(f"{where}: {key}: expected a whole number, got {value!r}")
        value = tp(value)
        _check_range(value, meta, where, key)
    elif tp is str and not isinstance(value, str):
        raise ConfigError(f"{where}: {key}: expected a string, got {_describe(value)}")
    choices = meta.get("choices")
    if choices is not None and isinstance(value, str) and value not in choices:
        raise ConfigError(f"{where}: {key}: expected one of {', '.join(map(str, choices))}, "
                          f"got {value!r}")
    return value


def _check_range(value: float, meta: Mapping[str, Any], where: str, key: str) -> None:
    tests = (("gt", lambda a, b: a > b, ">"), ("ge", lambda a, b: a >= b, ">="),
             ("lt", lambda a, b: a < b, "<"), ("le", lambda a, b: a <= b, "<="))
    for name, ok, sign in tests:
        limit = meta.get(name)
        if limit is not None and not ok(value, limit):
            raise ConfigError(f"{where}: {key}: expected a number {sign} {limit}, got {value!r}")


def _describe(value: Any) -> str:
    if isinstance(value, (dict, list)):
        return f"a {type(value).__name__}"
    return f"{value!r}"
