"""Config parsing shared by every experiment: a Hydra / plain mapping → frozen config objects.

A schema is a frozen ``dataclass`` or a ``NamedTuple`` whose fields are annotated. Nested
schemas (a field annotated with another schema, or ``Schema | None``) are parsed from nested
mappings, so a Hydra group ``local/`` maps one-to-one onto the library config in the field
``local`` and an override ``local.kl_step=0.2`` reaches it without a copy. Each leaf is
checked against its annotation (``int``, ``float``, ``bool``, ``str``, ``Literal[...]``,
``tuple[...]``, ``X | None``) and a config object's own ``validate()`` runs once, here,
where it is built. Every error is a ``ValueError`` that names the full dotted key.
"""

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, TypeVar, Union

T = TypeVar("T")

__all__ = ["ConfigError", "is_schema", "parse_config", "schema_fields", "to_dict"]


class ConfigError(ValueError):
    """A bad config key or value; the message names the dotted key."""


def is_schema(tp) -> bool:
    """Whether ``tp`` is a config schema (a dataclass type or a NamedTuple type)."""
    return isinstance(tp, type) and (
        dataclasses.is_dataclass(tp) or (issubclass(tp, tuple) and hasattr(tp, "_fields"))
    )


def schema_fields(schema) -> dict[str, tuple[Any, Any]]:
    """``{name: (annotation, default)}`` of a schema (``dataclasses.MISSING`` if none)."""
    hints = typing.get_type_hints(schema)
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


def _type_name(tp) -> str:
    if tp is type(None):
        return "null"
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is tuple:
        return "a list"
    if is_schema(tp):
        return "a mapping"
    return {int: "an integer", float: "a number", bool: "a boolean", str: "a string"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _fail(key: str, tp, value) -> ConfigError:
    return ConfigError(
        f"config key `{key}` must be {_type_name(tp)}; got {value!r} ({type(value).__name__})"
    )


def _to_tuple(value):
    if isinstance(value, list | tuple):
        return tuple(_to_tuple(v) for v in value)
    return value


def _coerce(key: str, tp, value):
    """``value`` checked (and converted: list → tuple, int → float) against ``tp``."""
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
            return float(value)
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
            raise ConfigError(
                f"config key `{key}` must be a list of {len(args)} values; got {value!r}"
            )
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
        raise ConfigError(
            f"config `{prefix.rstrip('.') or '<root>'}` must be a mapping; got {raw!r}"
        )
    fields = schema_fields(schema)
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown config key(s) {[prefix + k for k in unknown]}; expected keys: "
            f"{sorted(prefix + k for k in fields)}"
        )
    kwargs = {}
    for name, (tp, default) in fields.items():
        if name in raw:
            kwargs[name] = _coerce(prefix + name, tp, raw[name])
        elif default is dataclasses.MISSING:
            raise ConfigError(f"config key `{prefix}{name}` is required")
    try:
        cfg = schema(**kwargs)
    except (TypeError, ValueError) as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(f"config `{prefix.rstrip('.') or schema.__name__}`: {e}") from e
    validate = getattr(cfg, "validate", None)
    if callable(validate):
        try:
            out = validate()
        except ConfigError:
            raise
        except ValueError as e:
            raise ConfigError(_qualify(str(e), fields, prefix)) from e
        cfg = out if out is not None else cfg
    return cfg


def _qualify(message: str, fields, prefix: str) -> str:
    """A ``validate()`` message with its backticked field names made dotted config keys."""
    for name in fields:
        message = message.replace(f"`{name}`", f"config key `{prefix}{name}`")
    return message


def to_dict(cfg) -> dict:
    """A (nested) config object as plain dicts and lists (for ``results.json``)."""
    if is_schema(type(cfg)):
        items = (
            cfg._asdict()
            if hasattr(cfg, "_asdict")
            else {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
        )
        return {k: to_dict(v) for k, v in items.items()}
    if isinstance(cfg, tuple | list):
        return [to_dict(v) for v in cfg]
    return cfg
