"""Typed, frozen configuration trees loaded from TOML.

Every stage's config is a frozen dataclass whose fields are declared with
:func:`param`, which records the allowed range or choices and a short doc with
the value's source. :func:`from_dict` builds a tree from parsed TOML and rejects
unknown keys, wrong types and out-of-range values with a :class:`ConfigError`
naming the dotted key (``camera.fov_deg``) and what is allowed; nothing runs
before the whole tree is valid. :func:`dumps_toml` writes the resolved tree back
(next to every output), and :func:`replace_path` applies a dotted override
(``"sun.elevation_deg"``) with the same validation, which is what sweeps use.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, Mapping

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["ConfigError", "InputError", "param", "configclass", "check_fields", "from_dict", "to_dict", "load_toml", "loads_toml", "dumps_toml", "replace_path", "get_path"]


class ConfigError(ValueError):
    """A configuration value is unknown, of the wrong type or out of range.

    ``key`` is the dotted path of the offending entry (``""`` for the root).
    """

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"{key or '<root>'}: {message}" if key else message)


class InputError(ValueError):
    """Bad input data that the user gave: a file that is not what it should be (an
    unreadable image, a corrupt manifest line, a dataset of a newer format), a frame whose
    record does not match, a value on the command line. The message names the file,
    frame or value. The CLI prints it as one line (exit 2); any other exception is a bug
    and shows its traceback."""


def param(default: Any = dataclasses.MISSING, *, doc: str = "", gt=None, ge=None, lt=None, le=None,
          choices=None, default_factory: Any = dataclasses.MISSING, min_len: int | None = None):
    """A dataclass field with validation metadata.

    ``gt``/``ge``/``lt``/``le`` bound numbers (for tuples: every element);
    ``choices`` lists allowed values; ``doc`` says what the value is and where it
    came from.
    """
    meta = {"doc": doc, "gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices, "min_len": min_len}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _range_text(meta) -> str:
    lo = f"> {meta['gt']}" if meta.get("gt") is not None else (f">= {meta['ge']}" if meta.get("ge") is not None else "")
    hi = f"< {meta['lt']}" if meta.get("lt") is not None else (f"<= {meta['le']}" if meta.get("le") is not None else "")
    return " and ".join(t for t in (lo, hi) if t)


def _check_range(key: str, value, meta) -> None:
    if meta is None:
        return
    if meta.get("choices") is not None and value not in meta["choices"]:
        raise ConfigError(key, f"{value!r} is not one of {list(meta['choices'])}")
    nums = value if isinstance(value, tuple) else (value,)
    for v in nums:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            continue
        if isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(key, f"{v!r} is not a finite number")
        bad = (
            (meta.get("gt") is not None and not v > meta["gt"])
            or (meta.get("ge") is not None and not v >= meta["ge"])
            or (meta.get("lt") is not None and not v < meta["lt"])
            or (meta.get("le") is not None and not v <= meta["le"])
        )
        if bad:
            raise ConfigError(key, f"{v!r} is out of range (allowed: {_range_text(meta)})")
    if meta.get("min_len") is not None and isinstance(value, tuple) and len(value) < meta["min_len"]:
        raise ConfigError(key, f"needs at least {meta['min_len']} entries, got {len(value)}")


def check_fields(obj) -> None:
    """Range/choice-check every field of a config dataclass instance (for ``__post_init__``,
    so that constructing a config in code is checked like loading it from TOML)."""
    for f in dataclasses.fields(obj):
        _check_range(f.name, getattr(obj, f.name), f.metadata)


def configclass(cls):
    """Class decorator for a config node: a frozen dataclass whose every field is
    range- and choice-checked (:func:`check_fields`) whenever an instance is built,
    in code as from TOML, before the class's own ``__post_init__`` (cross-field
    checks) runs. ``CameraConfig(fov_deg=0)`` raises a :class:`ConfigError` naming
    ``fov_deg`` like a TOML file would. Subclasses inherit the check once.
    """
    own = cls.__dict__.get("__post_init__")
    if own is not None or not getattr(getattr(cls, "__post_init__", None), "_checks_fields", False):
        def __post_init__(self, _own=own):
            check_fields(self)
            if _own is not None:
                _own(self)

        __post_init__._checks_fields = True
        __post_init__.__doc__ = own.__doc__ if own is not None else None
        cls.__post_init__ = __post_init__
    return dataclasses.dataclass(frozen=True)(cls)


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(key: str, tp, value):
    """Convert parsed TOML ``value`` to annotation ``tp`` or raise ConfigError."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(key, a, value)
            except ConfigError:
                pass
        raise ConfigError(key, f"{value!r} does not fit {' | '.join(_type_name(a) for a in args)}")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(key, f"expected a table, got {type(value).__name__}")
        return from_dict(tp, value, key)
    if origin is tuple:
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            raise ConfigError(key, f"expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(f"{key}[{i}]", args[0], v) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(key, f"expected {len(args)} entries, got {len(value)}")
        return tuple(_convert(f"{key}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value)))
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(key, f"{value!r} is not one of {list(args)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(key, f"expected a number, got {type(value).__name__} {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(key, f"expected an integer, got {type(value).__name__} {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"expected a string, got {type(value).__name__} {value!r}")
        return value
    if tp is Any:
        return value
    raise ConfigError(key, f"unsupported type {tp!r}")  # pragma: no cover - programming error


def from_dict(cls, data: Mapping[str, Any] | None, where: str = ""):
    """Build dataclass ``cls`` from a mapping, validating every key (see module doc)."""
    data = dict(data or {})
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - names)
    if unknown:
        k = f"{where}.{unknown[0]}" if where else unknown[0]
        raise ConfigError(k, f"unknown key (allowed keys here: {', '.join(sorted(names))})")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        key = f"{where}.{f.name}" if where else f.name
        if f.name in data:
            value = _convert(key, hints[f.name], data[f.name])
            _check_range(key, value, f.metadata)
            kwargs[f.name] = value
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(key, "required key is missing")
    try:
        obj = cls(**kwargs)
    except ConfigError as e:
        if where and e.key and not e.key.startswith(where + "."):
            raise ConfigError(f"{where}.{e.key}", str(e)[len(e.key) + 2:]) from e
        raise
    except (ValueError, TypeError) as e:
        # A cross-field check in __post_init__: when its message starts with a field
        # name ("variant 'x' is not ..."), name that key in full.
        msg = str(e)
        head = msg.split(" ", 1)[0].rstrip(":")
        if head in names:
            key = f"{where}.{head}" if where else head
            raise ConfigError(key, msg[len(head):].lstrip(": ") or msg) from e
        raise ConfigError(where, msg) from e
    return obj


def to_dict(obj) -> dict:
    """Plain nested dict of a config tree (tuples become lists), JSON/TOML-ready."""
    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (tuple, list)):
            return [conv(x) for x in v]
        return v
    return conv(obj)


def loads_toml(cls, text: str, source: str = "<string>"):
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("", f"{source}: not valid TOML: {e}") from e
    return from_dict(cls, data)


def load_toml(cls, path):
    """Load and validate ``cls`` from a TOML file; errors name the file and key."""
    from pathlib import Path

    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ConfigError("", f"cannot read config file {p}: {e}") from e
    try:
        return loads_toml(cls, text, str(p))
    except ConfigError as e:
        msg = str(e)
        if e.key and msg.startswith(f"{e.key}: "):
            msg = msg[len(e.key) + 2:]
        if msg.startswith(f"{p}: "):
            raise ConfigError(e.key, msg) from e  # the source is already named
        raise ConfigError(e.key, f"{p}: {msg}") from e


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if v is None:
        raise ValueError("TOML has no null")
    raise TypeError(f"cannot write {type(v)} to TOML")


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else _toml_value(k)


def dumps_toml(obj) -> str:
    """Write a config tree (dataclass or nested dict) as TOML that :func:`loads_toml` reads back.

    ``None`` values are omitted (TOML has no null): they must be the field's default.
    """
    d = to_dict(obj) if dataclasses.is_dataclass(obj) else obj
    lines: list[str] = []

    def emit(table: dict, prefix: str):
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)
                   and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))}
        for k, v in scalars.items():
            if v is None:
                continue
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in table.items():
            name = f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k)
            if isinstance(v, dict):
                lines.append("")
                lines.append(f"[{name}]")
                emit(v, name)
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                for item in v:
                    lines.append("")
                    lines.append(f"[[{name}]]")
                    emit(item, name)

    emit(d, "")
    return "\n".join(lines).lstrip("\n") + "\n"


def get_path(obj, path: str):
    cur = obj
    for part in path.split("."):
        if not dataclasses.is_dataclass(cur) or part not in {f.name for f in dataclasses.fields(cur)}:
            raise ConfigError(path, "no such key")
        cur = getattr(cur, part)
    return cur


def replace_path(obj, path: str, value):
    """Copy of ``obj`` with the dotted ``path`` set to ``value``, validated like TOML input."""
    head, _, rest = path.partition(".")
    if not dataclasses.is_dataclass(obj):
        raise ConfigError(path, "no such key")
    fields = {f.name: f for f in dataclasses.fields(obj)}
    if head not in fields:
        raise ConfigError(path, f"no such key (allowed here: {', '.join(sorted(fields))})")
    if rest:
        try:
            new = replace_path(getattr(obj, head), rest, value)
        except ConfigError as e:
            raise ConfigError(path, str(e).split(": ", 1)[-1]) from e
    else:
        hints = typing.get_type_hints(type(obj))
        new = _convert(path, hints[head], value)
        _check_range(path, new, fields[head].metadata)
    try:
        return dataclasses.replace(obj, **{head: new})
    except (ValueError, TypeError) as e:
        raise ConfigError(path, str(e)) from e
