"""Property-based tests of :func:`perceptjax.io.config.parse_config` on the four experiment
schemas.

Raw configs are random nested mappings: some of the schema's real (dotted) keys with a value
drawn for the key's annotation (in and out of its range, ``"3e-4"`` strings for floats,
lists of the wrong length …) or a random junk value (None, bools, ints of any size, floats
including NaN / inf, short strings, lists, nested mappings); random junk keys at the root,
inside sections and below leaves; and now and then a whole section replaced by a
non-mapping.

Property: ``parse_config`` returns an instance of the schema (which parses again, from
``to_dict``, to an equal object), or raises :class:`perceptjax.io.ConfigError` whose message
is a single line and whose ``.key`` is

* a dotted key present in the raw input (``scene.dt``, ``steps[1]``, a junk key), or
* the root (``"<root>"`` or the schema's name), or
* a key of the schema the input did not set: ``validate()`` checks relations between fields
  and names the field it blames (``steps`` must give one length per entry of ``targets``:
  raising on ``targets`` alone with the default ``steps`` names ``steps``). That field is
  the one to change, so it is accepted, but it must be a real key of the schema.

Never another exception type.
"""

import re
import string
import types
import typing

import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st
from hypothesis.errors import InvalidArgument

from perceptjax.control.pilqr_study import PILQRExperiment
from perceptjax.core.checks import Range
from perceptjax.io import ConfigError
from perceptjax.io.config import config_leaves, is_schema, parse_config, schema_fields, to_dict
from perceptjax.planning.articulation_study import ArticulationStudyConfig
from perceptjax.planning.selfcal_study import SelfCalStudyConfig
from perceptjax.planning.tracking_study import TrackingStudyConfig

SCHEMAS = (TrackingStudyConfig, ArticulationStudyConfig, SelfCalStudyConfig, PILQRExperiment)

KEY_CHARS = string.ascii_lowercase + "_"


def junk_values():
    """Any plain YAML-ish value."""
    scalars = st.one_of(
        st.none(),
        st.booleans(),
        st.integers(),
        st.floats(),
        st.text(max_size=5),
        st.sampled_from(["", "nan", "1e-3", "true", "null", "-1"]),
    )
    return st.recursive(
        scalars,
        lambda inner: st.one_of(
            st.lists(inner, max_size=3),
            st.dictionaries(st.text(KEY_CHARS, min_size=1, max_size=4), inner, max_size=3),
        ),
        max_leaves=6,
    )


def _bounds(rng: Range):
    lo = next((v for v in (rng.ge, rng.gt) if v is not None), None)
    hi = next((v for v in (rng.le, rng.lt) if v is not None), None)
    return lo, hi


def _split(tp):
    """``(base, Range)`` of an annotation (``Range()`` if none)."""
    if typing.get_origin(tp) is typing.Annotated:
        base, *extras = typing.get_args(tp)
        return base, next((e for e in extras if isinstance(e, Range)), Range())
    return tp, None


def good_values(tp, default):
    """Values valid for the annotation ``tp`` whose schema default is ``default``:
    in range, and for strings and lists the default or a part of it (names must be real
    names; lists of per-entry values keep their length)."""
    base, rng = _split(tp)
    origin = typing.get_origin(base)
    if rng is not None and base in (int, float):
        lo, hi = _bounds(rng)
        if base is int:
            lo = int(lo if lo is not None else 0) + (1 if rng.gt is not None else 0)
            return st.integers(lo, lo + 6)
        lo = lo if lo is not None else -5.0
        hi = hi if hi is not None else lo + 10.0
        inner = st.floats(lo, hi, exclude_min=rng.ge is None, exclude_max=rng.le is None)
        return st.one_of(inner, inner.map(repr))  # YAML 1.1 reads 3e-4 as a string
    if origin is typing.Literal:
        return st.sampled_from(typing.get_args(base))
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(base) if a is not type(None)]
        inner = good_values(members[0], default) if default is not None else st.nothing()
        return st.one_of(st.none(), inner) if type(None) in typing.get_args(base) else inner
    if origin is tuple and isinstance(default, list | tuple):
        args = typing.get_args(base)
        if len(args) == 2 and args[1] is Ellipsis and default and isinstance(default[0], str):
            return st.lists(st.sampled_from(list(default)), min_size=1, unique=True)
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(
                good_values(args[0], None), min_size=len(default), max_size=len(default)
            )
        return st.tuples(*[good_values(a, d) for a, d in zip(args, default, strict=True)]).map(list)
    if base is bool:
        return st.booleans()
    return st.just(default)


def bad_values(tp):
    """Values of the wrong type or out of range for ``tp`` (some may happen to be valid)."""
    base, rng = _split(tp)
    out = [junk_values()]
    if rng is not None and base in (int, float):
        lo, hi = _bounds(rng)
        edges = [v for v in (lo, hi) if v is not None] or [0.0]
        out.append(st.sampled_from([e + d for e in edges for d in (-1.0, -1e-9, 0.5)]))
        out.append(st.sampled_from([float("nan"), float("inf"), "abc", True, 2.5]))
    if typing.get_origin(base) is tuple:
        args = typing.get_args(base)
        out.append(st.lists(junk_values(), max_size=len(args) + 1))
    return st.one_of(*out)


def _set(raw: dict, path: list[str], value) -> None:
    node = raw
    for part in path[:-1]:
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            return  # the section was replaced by a non-mapping
        node = nxt
    node[path[-1]] = value


def _flat(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flat(v, prefix + k + ".")
        else:
            yield prefix + k, v


#: how a raw config is broken (None: only valid values)
BREAKS = (None, None, None, "value", "value", "junk_key", "section")


@st.composite
def raw_configs(draw, schema):
    """A raw mapping for ``schema``: some real keys with valid values, and (unless the
    draw is ``None``) one broken value, junk key or non-mapping section."""
    leaves = dict(config_leaves(schema))
    defaults = dict(_flat(to_dict(parse_config({}, schema))))
    sections = sorted({k.rsplit(".", 1)[0] for k in leaves if "." in k})
    raw: dict = {}
    chosen = draw(st.lists(st.sampled_from(sorted(leaves)), max_size=5, unique=True))
    for key in chosen:
        _set(raw, key.split("."), draw(good_values(leaves[key], defaults.get(key))))
    how = draw(st.sampled_from(BREAKS))
    if how == "value":
        key = draw(st.sampled_from(sorted(leaves)))
        _set(raw, key.split("."), draw(bad_values(leaves[key])))
    elif how == "junk_key":
        where = draw(st.sampled_from(["<root>"] + sections + chosen))
        name = draw(st.text(KEY_CHARS, min_size=1, max_size=8))
        path = ([] if where == "<root>" else where.split(".")) + [name]
        _set(raw, path, draw(junk_values()))
    elif how == "section" and sections:
        raw[draw(st.sampled_from(sections)).split(".")[0]] = draw(junk_values())
    return raw


_PART = re.compile(r"^([^\[\]]+)((?:\[\d+\])*)$")


def _resolves(key: str, raw) -> bool:
    """Whether the dotted key (with ``[i]`` indices) names something in ``raw``."""
    node = raw
    for part in key.split("."):
        m = _PART.match(part)
        if m is None or not isinstance(node, dict) or m.group(1) not in node:
            return False
        node = node[m.group(1)]
        for i in re.findall(r"\[(\d+)\]", m.group(2)):
            if not isinstance(node, list | tuple) or int(i) >= len(node):
                return False
            node = node[int(i)]
    return True


def _schema_paths(schema, prefix=""):
    """Every dotted key of a (nested) schema: sections and leaves."""
    for name, (tp, _) in schema_fields(schema).items():
        yield prefix + name
        members = (
            typing.get_args(tp)
            if typing.get_origin(tp) in (typing.Union, types.UnionType)
            else (tp,)
        )
        for m in members:
            if is_schema(m):
                yield from _schema_paths(m, prefix + name + ".")


def _note(label: str) -> None:
    try:
        event(label)  # shown by --hypothesis-show-statistics
    except InvalidArgument:  # outside a hypothesis test
        pass


def check_parse(raw, schema):
    try:
        cfg = parse_config(raw, schema)
    except ConfigError as err:
        assert "\n" not in str(err), f"multi-line ConfigError: {err!r}"
        assert isinstance(err.key, str) and err.key
        key = err.key
        ok = (
            key in ("<root>", schema.__name__)
            or _resolves(key, raw)
            or re.sub(r"\[\d+\]", "", key) in set(_schema_paths(schema))
        )
        assert ok, f"ConfigError key {key!r} is not in the input {raw!r}: {err}"
        _note("ConfigError: " + ("in input" if _resolves(key, raw) else "root/schema key"))
        _note("ConfigError: " + err.problem.split(" ")[0])
        return err
    _note("parsed")
    assert isinstance(cfg, schema)
    again = parse_config(to_dict(cfg), schema)
    assert again == cfg, (to_dict(cfg), to_dict(again))
    return cfg


@settings(max_examples=60)
@given(data=st.data())
def test_parse_config_returns_config_or_names_key(data):
    schema = data.draw(st.sampled_from(SCHEMAS))
    raw = data.draw(raw_configs(schema))
    check_parse(raw, schema)


@settings(max_examples=20)
@given(raw=junk_values(), schema=st.sampled_from(SCHEMAS))
def test_parse_config_any_value(raw, schema):
    """Not even a mapping (or a mapping of junk) at the root."""
    check_parse(raw, schema)


def test_parse_config_defaults_and_empty_sections():
    for schema in SCHEMAS:
        assert isinstance(check_parse({}, schema), schema)
        sections = {k.split(".")[0] for k, _ in config_leaves(schema) if "." in k}
        for sec in sections:
            check_parse({sec: {}}, schema)
            check_parse({sec: None}, schema)


# Found by this fuzzing, in perceptjax/io/config.py (outside this suite's remit, so not
# fixed here): the strategies above keep to string keys and floats-sized integers; these
# pin the failures until parse_config reports them as ConfigError (then drop the marks).


@pytest.mark.parametrize("raw", [{1: 2}, {1: 2, "seed": 0}, {"scene": {None: 1.0}}])
def test_non_string_keys_are_config_errors(raw):
    """YAML ``1: 2`` gives an int key; ``sorted`` / ``prefix + key`` raise TypeError."""
    check_parse(raw, TrackingStudyConfig)


@pytest.mark.parametrize("raw", [{"seed": 10**400}, {"scene": {"dt": 10**400}}])
def test_huge_integers_are_config_errors(raw):
    """An integer beyond the float range overflows in the range check / float coercion."""
    check_parse(raw, TrackingStudyConfig)
