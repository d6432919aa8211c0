"""Config parsing shared by every experiment: a Hydra / plain mapping → frozen config objects.

A schema is a frozen ``dataclass`` or a ``NamedTuple`` whose fields are annotated. Nested
schemas (a field annotated with another schema, or ``Schema | None``) are parsed from nested
mappings, so a Hydra group ``local/`` maps one-to-one onto the library config in the field
``local`` and an override ``local.kl_step=0.2`` reaches it without a copy. Each leaf is
checked against its annotation (``int``, ``float``, ``bool``, ``str``, ``Literal[...]``,
``tuple[...]``, ``X | None``) and a config object's own ``validate()`` runs once, here,
where it is built. A numeric leaf annotated ``Annotated[int, Range(ge=1)]`` (or an alias of
:mod:`perceptjax.core.checks`: ``Count``, ``Positive``, ``Fraction`` …) has its range checked,
list elements included. Every error is a :class:`ConfigError` (a ``ValueError``) whose
message reads ``<dotted key>: <what was wrong>, expected <what>``.
"""

import dataclasses
import difflib
import re
import types
import typing
from collections.abc import Iterator, Mapping
from typing import Annotated, Any, Literal, TypeVar, Union

from perceptjax.core.checks import Range

T = TypeVar("T")

__all__ = [
    "ConfigError",
    "closest_keys",
    "config_leaves",
    "is_schema",
    "key_dict",
    "key_neutral",
    "parse_config",
    "schema_fields",
    "to_dict",
]


class ConfigError(ValueError):
    """A bad config key or value.

    Attributes:
      key: the dotted config key (``"sensor.gamma"``).
      problem: what was wrong (``"got -3.0"``).
      expected: what a valid value is (``"a number > 0"``), or None.

    ``str(err)`` is ``"<key>: <problem>, expected <expected>"``.
    """

    def __init__(self, key: str, problem: str, expected: str | None = None):
        self.key, self.problem, self.expected = key, problem, expected
        super().__init__(f"{key}: {problem}" + (f", expected {expected}" if expected else ""))

    def __reduce__(self):
        return type(self), (self.key, self.problem, self.expected)


def is_schema(tp) -> bool:
    """Whether ``tp`` is a config schema (a dataclass type or a NamedTuple type)."""
    return isinstance(tp, type) and (
        dataclasses.is_dataclass(tp) or (issubclass(tp, tuple) and hasattr(tp, "_fields"))
    )


def schema_fields(schema) -> dict[str, tuple[Any, Any]]:
    """``{name: (annotation, default)}`` of a schema (``dataclasses.MISSING`` if none)."""
    hints = typing.get_type_hints(schema, include_extras=True)
    if dataclasses.is_dataclass(schema):
        out = {}
        for f in dataclasses.fields(schema):
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                default = dataclasses.MISSING
            out[f.name] = (hints.get(f.name, Any), default)
        return out
    defaults = getattr(schema, "_field_defaults", {})
    return {n: (hints.get(n, Any), defaults.get(n, dataclasses.MISSING)) for n in schema._fields}


def _split_annotated(tp):
    """``(base type, Range or None)`` of an annotation."""
    if typing.get_origin(tp) is Annotated:
        base, *extras = typing.get_args(tp)
        ranges = [e for e in extras if isinstance(e, Range)]
        return base, (ranges[0] if ranges else None)
    return tp, None


def _type_name(tp) -> str:
    base, rng = _split_annotated(tp)
    if rng is not None:
        what = rng.describe()
        if what in ("finite", "any number"):
            return "a finite number" if what == "finite" else "a number"
        return f"{_type_name(base)} {what}"
    tp = base
    if tp is type(None):
        return "null"
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_type_name(args[0]).removeprefix('an ').removeprefix('a ')}s"
        if args:
            return f"a list of {len(args)} values"
        return "a list"
    if is_schema(tp):
        return "a mapping"
    return {int: "an integer", float: "a number", bool: "a boolean", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _fail(key: str, tp, value) -> ConfigError:
    return ConfigError(key, f"got {value!r} ({type(value).__name__})", _type_name(tp))


def _to_tuple(value):
    if isinstance(value, list | tuple):
        return tuple(_to_tuple(v) for v in value)
    return value


def _coerce(key: str, tp, value):
    """``value`` checked (and converted: list → tuple, int → float) against ``tp``."""
    base, rng = _split_annotated(tp)
    if base is not tp:
        try:
            out = _coerce(key, base, value)
        except ConfigError as e:
            raise (_fail(key, tp, value) if e.key == key else e) from None
        if rng is not None and not rng.contains(out):
            raise ConfigError(key, f"got {value!r}", _type_name(tp))
        return out
    if tp is Any or tp is object:
        return _to_tuple(value)
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None:
            if type(None) in args:
                return None
            raise _fail(key, tp, value)
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(key, a, value)
            except ConfigError as e:
                errors.append(e)
        if len(errors) == 1:
            raise errors[0]
        raise _fail(key, tp, value)
    if origin is Literal:
        if value in typing.get_args(tp) and not isinstance(value, bool):
            return value
        raise _fail(key, tp, value)
    if is_schema(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise _fail(key, tp, value)
        return parse_config(value, tp, prefix=key + ".")
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise _fail(key, tp, value)
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise _fail(key, tp, value)
    if tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            try:
                return float(value)
            except OverflowError:
                raise ConfigError(
                    key, f"got {value!r}", "a number within the float range"
                ) from None
        if isinstance(value, str):  # YAML 1.1 reads "3e-4" as a string
            try:
                return float(value)
            except ValueError:
                pass
        raise _fail(key, tp, value)
    if tp is str:
        if isinstance(value, str):
            return value
        raise _fail(key, tp, value)
    if tp is tuple or origin is tuple:
        if not isinstance(value, list | tuple):
            raise _fail(key, tp, value)
        args = typing.get_args(tp)
        if not args:
            return _to_tuple(value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{key}[{i}]", args[0], v) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(key, f"got {value!r}", f"a list of {len(args)} values")
        return tuple(
            _coerce(f"{key}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    return _to_tuple(value)


def parse_config(raw: Mapping, schema: type[T], prefix: str = "") -> T:
    """Builds a frozen config object of type ``schema`` from a (nested) plain mapping.

    Missing keys take the schema's defaults; unknown keys, values of the wrong type and
    values the object's ``validate()`` rejects raise :class:`ConfigError` (a ``ValueError``)
    naming the dotted key, e.g. ``local.pi2_epsilon``.

    Arguments:
      raw: mapping of key → value (e.g. ``OmegaConf.to_container(cfg, resolve=True)``).
      schema: a dataclass or NamedTuple type with annotated fields.
      prefix: dotted path of ``raw`` inside the outer config (for messages).
    """
    if not isinstance(raw, Mapping):
        raise ConfigError(prefix.rstrip(".") or "<root>", f"got {raw!r}", "a mapping")
    fields = schema_fields(schema)
    for k in raw:
        if not isinstance(k, str):
            raise ConfigError(
                prefix.rstrip(".") or "<root>",
                f"has a key {k!r} ({type(k).__name__})",
                "string keys",
            )
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise unknown_key(prefix + unknown[0], schema, prefix)
    kwargs = {}
    for name, (tp, default) in fields.items():
        if name in raw:
            kwargs[name] = _coerce(prefix + name, tp, raw[name])
        elif default is dataclasses.MISSING:
            raise ConfigError(prefix + name, "missing", _type_name(tp))
    try:
        cfg = schema(**kwargs)
    except (TypeError, ValueError) as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(prefix.rstrip(".") or schema.__name__, str(e)) from e
    validate = getattr(cfg, "validate", None)
    if callable(validate):
        try:
            out = validate()
        except ConfigError:
            raise
        except ValueError as e:
            raise _qualify(str(e), fields, prefix) from e
        cfg = out if out is not None else cfg
    return cfg


def _qualify(message: str, fields, prefix: str) -> ConfigError:
    """A ``validate()`` message as a :class:`ConfigError` on the first field it names in
    backticks (the others made dotted keys too)."""
    names = [m for m in re.findall(r"`([^`]+)`", message) if m.split(".")[0] in fields]
    key = prefix + names[0] if names else prefix.rstrip(".") or "<root>"
    if names and message.startswith(f"`{names[0]}`"):
        message = message[len(names[0]) + 2 :].lstrip(" :")
    for name in dict.fromkeys(names):
        message = message.replace(f"`{name}`", f"`{prefix}{name}`")
    return ConfigError(key, message.rstrip("."))


def config_leaves(schema, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``(dotted key, annotation)`` of every leaf of a (nested) schema."""
    for name, (tp, _) in schema_fields(schema).items():
        nested = [a for a in _members(tp) if is_schema(a)]
        if nested:
            yield from config_leaves(nested[0], prefix + name + ".")
        else:
            yield prefix + name, tp


def _members(tp):
    base, _ = _split_annotated(tp)
    if typing.get_origin(base) in (Union, types.UnionType):
        return typing.get_args(base)
    return (base,)


def closest_keys(key: str, candidates, n: int = 3) -> list[str]:
    """The valid dotted keys closest to a misspelt ``key`` (by the full key and by its
    last component)."""
    candidates = list(candidates)
    tail = key.rsplit(".", 1)[-1]
    by_tail: dict[str, list[str]] = {}
    for c in candidates:
        by_tail.setdefault(c.rsplit(".", 1)[-1], []).append(c)
    near = difflib.get_close_matches(tail, list(by_tail), n=n, cutoff=0.7)
    full = difflib.get_close_matches(key, candidates, n=n, cutoff=0.85)
    return list(dict.fromkeys([c for t in near for c in by_tail[t]] + full))[:n]


def unknown_key(key: str, schema, prefix: str = "") -> ConfigError:
    """The error for a key that ``schema`` (at ``prefix``) does not have, listing the
    closest valid keys."""
    here = [prefix + k for k in schema_fields(schema)]
    near = closest_keys(key, here)
    expected = (
        (f"one of {', '.join(near)} (closest); " if near else "")
        + "valid keys: "
        + (", ".join(here))
    )
    return ConfigError(key, "no such config key", expected)


def to_dict(cfg) -> dict:
    """A (nested) config object as plain dicts and lists (for ``results.json``)."""
    return _as_dict(cfg, for_key=False)


def _as_dict(cfg, for_key: bool):
    """:func:`to_dict`; ``for_key``: :func:`key_dict`'s form (fields declared with
    :func:`key_neutral` left out at their default)."""
    if is_schema(type(cfg)):
        if hasattr(cfg, "_asdict"):
            items = cfg._asdict()
            if for_key and any(isinstance(v, dataclasses.Field) for v in items.values()):
                raise TypeError(
                    f"{type(cfg).__name__}: key_neutral() applies to dataclass fields, "
                    "not to NamedTuple fields"
                )
        else:
            items = {
                f.name: getattr(cfg, f.name)
                for f in dataclasses.fields(cfg)
                if not (
                    for_key and f.metadata.get(_KEY_NEUTRAL) and getattr(cfg, f.name) == f.default
                )
            }
        return {k: _as_dict(v, for_key) for k, v in items.items()}
    if isinstance(cfg, tuple | list):
        return [_as_dict(v, for_key) for v in cfg]
    return cfg


_KEY_NEUTRAL = "perceptjax_key_neutral"


def key_neutral(default):
    """A dataclass config field added after results were stored under checkpoint keys:
    at ``default`` it is left out of :func:`key_dict` (so out of
    :func:`perceptjax.io.unit_key`), and those results stay restorable; any other value
    enters the key as usual. Use as ``x: float = key_neutral(0.0)`` in a dataclass (not a
    ``NamedTuple``), and pass the config object itself to ``unit_key`` (a config turned
    into a dict first keeps the field in the key)."""
    return dataclasses.field(default=default, metadata={_KEY_NEUTRAL: True})


def key_dict(cfg):
    """:func:`to_dict` for checkpoint keys: fields declared with :func:`key_neutral` are
    left out where they hold their default. (Dataclass fields only: a ``NamedTuple``
    field with a :func:`key_neutral` default raises a ``TypeError``.)"""
    return _as_dict(cfg, for_key=True)
