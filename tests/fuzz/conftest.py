"""Shared strategies and checks for the property-based (fuzz) tests of ``tests/fuzz``.

The property every fuzz test checks (issue "bad input gets one clear error"): a call either
returns finite results, or raises ``ValueError`` / ``TypeError`` whose message names the
offending argument in backticks (``"`x` must be a rank-1 array; got shape (3, 1)."``). Any
other exception type (``IndexError``, ``ZeroDivisionError``, an XLA runtime error …), an
error that names no argument, or a NaN/inf in the output of a finite valid input fails.

Test modules cannot import this file (several ``conftest.py`` share the module name), so the
helpers reach them through the session fixture ``fz`` (a namespace) and the test draws with
``hypothesis.strategies.data()``: ``x = data.draw(fz.arrays((3,)))``.

Settings: the profile ``fuzz`` (loaded here) keeps the suite bounded and reproducible:
few examples per test, no deadline (XLA compiles per new shape), ``derandomize=True`` and no
example database, so CI runs the same examples every time (the profile is global to the
pytest session; no other test uses hypothesis). Tests that compile a lot lower
``max_examples`` with ``@settings``. ``PERCEPTJAX_FUZZ_PROFILE=fuzz-random`` draws fresh
random examples each run (a wider search, for local use).
"""

import dataclasses
import os
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

_SUPPRESS = (HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much)
settings.register_profile(
    "fuzz",
    max_examples=15,
    deadline=None,
    derandomize=True,
    database=None,
    print_blob=False,
    suppress_health_check=_SUPPRESS,
)
# the same search with fresh random examples each run (PERCEPTJAX_FUZZ_PROFILE=fuzz-random)
settings.register_profile("fuzz-random", settings.get_profile("fuzz"), derandomize=False)
settings.load_profile(os.environ.get("PERCEPTJAX_FUZZ_PROFILE", "fuzz"))


# --------------------------------------------------------------------------- checks


def note(label: str) -> None:
    """``hypothesis.event`` (shown by ``--hypothesis-show-statistics``) when inside a
    hypothesis test, else nothing."""
    import hypothesis
    from hypothesis.errors import InvalidArgument

    try:
        hypothesis.event(label)
    except InvalidArgument:
        pass


def named(err: BaseException, names) -> bool:
    """Whether ``str(err)`` names one of ``names`` in backticks (``"`x`"``, or an entry of
    it: ``"`waypoints[2]`"``)."""
    return any(f"`{n}`" in str(err) or f"`{n}[" in str(err) for n in names)


def assert_finite(tree, what="result") -> None:
    """Every floating (or complex) leaf of ``tree`` is finite; dataclasses are walked."""
    if dataclasses.is_dataclass(tree) and not isinstance(tree, type):
        for f in dataclasses.fields(tree):
            assert_finite(getattr(tree, f.name), f"{what}.{f.name}")
        return
    for path, leaf in jax.tree_util.tree_leaves_with_path(tree):
        if callable(leaf) or isinstance(leaf, str | bool | type(None)):
            continue
        arr = np.asarray(leaf)
        if np.issubdtype(arr.dtype, np.inexact):
            assert np.all(np.isfinite(arr)), (
                f"non-finite {what}{jax.tree_util.keystr(path)} for finite input: {arr}"
            )


def assert_named_or_finite(
    fn, *args, names, must_raise=False, allow_nonfinite=False, compiled=False, **kw
):
    """Calls ``fn(*args, **kw)``.

    On an exception: it must be a ``ValueError`` or ``TypeError`` whose message names one
    of ``names`` in backticks (anything else propagates and fails the test). On success:
    every floating leaf of the result pytree must be finite (unless ``allow_nonfinite``),
    and ``must_raise`` (the input was known to be bad) fails the test.

    ``compiled=True`` makes the call inside a zero-argument ``jax.jit`` that closes over
    the arguments: they reach ``fn`` unchanged (lists stay lists, nothing is traced), so
    the checks see exactly what an eager call sees, but XLA compiles one fused program
    (~0.1 s) instead of one per primitive and shape (~1 s for a Lie-derivative Jacobian of
    a new shape, eagerly). Only for functions that return arrays.

    Returns the result, or the caught exception.
    """
    names = (names,) if isinstance(names, str) else tuple(names)
    try:
        out = jax.jit(lambda: fn(*args, **kw))() if compiled else fn(*args, **kw)
    except (ValueError, TypeError) as err:
        note(f"{getattr(fn, '__name__', 'fn')}: raised")
        assert named(err, names), (
            f"{type(err).__name__} from {getattr(fn, '__name__', fn)} names none of "
            f"{names} in backticks: {err}"
        )
        return err
    note(f"{getattr(fn, '__name__', 'fn')}: returned")
    assert not must_raise, (
        f"{getattr(fn, '__name__', fn)} accepted a bad input (expected an error naming one "
        f"of {names}); returned {out!r}"
    )
    if not allow_nonfinite:
        assert_finite(out)
    return out


def raised(out) -> bool:
    return isinstance(out, BaseException)


# --------------------------------------------------------------------------- arrays

#: containers a valid array argument may come in
KINDS = ("np64", "jax64", "jax32", "np32", "int", "list")
#: values that are not arrays of reals
BAD_VALUES = (
    "abc",
    None,
    {"a": 1.0},
    object(),
    [[1.0, 2.0], [3.0]],  # ragged
    np.array(["a", "b"]),
    np.array([1.0 + 2.0j, 0.5]),
)


def as_kind(values: np.ndarray, kind: str):
    """``values`` (float64) as the container ``kind``."""
    values = np.asarray(values, dtype=np.float64)
    if kind == "np64":
        return values
    if kind == "np32":
        return values.astype(np.float32)
    if kind == "jax64":
        return jnp.asarray(values)
    if kind == "jax32":
        return jnp.asarray(values, jnp.float32)
    if kind == "int":
        return np.rint(values).astype(np.int64)
    if kind == "list":
        return values.tolist()
    raise AssertionError(kind)


@st.composite
def float_values(draw, shape, lim=3.0, kind="np64"):
    """A float64 NumPy array of ``shape`` with entries in [-lim, lim] (integers for
    ``kind="int"``)."""
    size = int(np.prod(shape, dtype=np.int64))
    if kind == "int":
        elems = st.integers(-int(lim), int(lim)).map(float)
    else:
        elems = st.floats(-lim, lim, allow_nan=False, allow_infinity=False)
    vals = draw(st.lists(elems, min_size=size, max_size=size))
    return np.asarray(vals, dtype=np.float64).reshape(shape)


@st.composite
def arrays(draw, shape, lim=3.0, kinds=KINDS, fix=None):
    """A finite array-like of ``shape`` in one of ``kinds``; ``fix`` maps the float64
    values (already integer-valued for ``"int"``) onto a model's valid domain."""
    kind = draw(st.sampled_from(kinds))
    vals = draw(float_values(tuple(shape), lim, kind))
    if fix is not None:
        vals = fix(vals)
    return as_kind(vals, kind)


@st.composite
def with_nonfinite(draw, arr):
    """``arr`` (as float64 NumPy) with one entry set to NaN, +inf or -inf."""
    vals = np.array(np.asarray(arr, dtype=np.float64), copy=True)
    if vals.size == 0:
        return vals
    i = draw(st.integers(0, vals.size - 1))
    vals.reshape(-1)[i] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    return vals


def wrong_shapes(shape, max_dim=4):
    """Shapes that differ from ``shape`` (another rank, or one size changed)."""
    shape = tuple(shape)
    out = {shape + (1,), shape[:-1] if shape else (2,), ()}
    for i, s in enumerate(shape):
        for t in (s - 1, s + 1):
            if 0 <= t <= max_dim:
                out.add(shape[:i] + (t,) + shape[i + 1 :])
    out.discard(shape)
    return st.sampled_from(sorted(out))


def bad_value():
    return st.sampled_from(BAD_VALUES)


def bad_int():
    """Values that are not integers >= 0."""
    return st.sampled_from([-1, -3, 1.5, 2.0, "2", None, True, np.float64(1.0)])


def bad_positive():
    """Values that are not finite numbers > 0."""
    return st.sampled_from([0, 0.0, -1.0, np.nan, np.inf, "0.1", None, [0.1, 0.2]])


# --------------------------------------------------------------------------- models


@dataclasses.dataclass(frozen=True)
class Model:
    """A continuous-time model ``ẋ = f(x, u)``, ``z = h(x, u)`` with ``x`` [n], ``u`` [m],
    ``z`` [p]; with ``retract`` the error state has ``error_dim`` entries. ``bad`` names
    the argument a deliberately broken model must be blamed on (``"f"``, ``"h"``,
    ``"retract"``), or None. ``fix`` maps raw state values onto the model's domain."""

    name: str
    f: object
    h: object
    n: int
    m: int
    p: int
    retract: object = None
    error_dim: int | None = None
    bad: str | None = None
    fix: object = None

    @property
    def n_err(self) -> int:
        return self.n if self.error_dim is None else self.error_dim


def _sphere_fix(vals):
    """Directions (rows) of norm >= 0.5: ``retract`` divides by the norm."""
    vals = np.array(vals, dtype=np.float64, copy=True)
    vals[..., -1] += np.where(np.linalg.norm(vals, axis=-1) < 0.5, 1.0, 0.0)
    return vals


@st.composite
def models(draw, kinds=("linear", "pendulum", "unicycle", "sphere")):
    """A valid model with random dimensions."""
    kind = draw(st.sampled_from(kinds))
    if kind == "linear":
        n, m, p = draw(st.integers(1, 4)), draw(st.integers(0, 3)), draw(st.integers(1, 3))
        a = jnp.asarray(draw(float_values((n, n), 2.0)))
        b = jnp.asarray(draw(float_values((n, m), 2.0)))
        c = jnp.asarray(draw(float_values((p, n), 2.0)))
        return Model("linear", lambda x, u: a @ x + b @ u, lambda x, u: c @ x, n, m, p)
    if kind == "pendulum":

        def f(x, u):
            return jnp.stack([x[1], -jnp.sin(x[0]) - 0.1 * x[1] + u[0]])

        return Model("pendulum", f, lambda x, u: jnp.sin(x[:1]), 2, 1, 1)
    if kind == "unicycle":

        def f(x, u):
            return jnp.stack([u[0] * jnp.cos(x[2]), u[0] * jnp.sin(x[2]), u[1]])

        def h(x, u):
            return jnp.stack([jnp.sqrt(1.0 + x[0] ** 2 + x[1] ** 2), x[1]])

        return Model("unicycle", f, h, 3, 2, 2)
    # a direction on the sphere (n = 3) with a 2-D error state through ``retract``
    e = jnp.asarray([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])

    def retract(x, dx):
        y = x + e @ dx
        return y / jnp.linalg.norm(y) * jnp.linalg.norm(x)

    return Model(
        "sphere",
        lambda x, u: jnp.cross(u, x),
        lambda x, u: x[:2],
        3,
        3,
        2,
        retract=retract,
        error_dim=2,
        fix=_sphere_fix,
    )


MUTATIONS = {
    "h_scalar": "h",
    "h_matrix": "h",
    "h_empty": "h",
    "h_index": "h",
    "h_not_callable": "h",
    "f_short": "f",
    "f_long": "f",
    "f_scalar": "f",
    "f_mismatch": "f",
    "f_complex": "f",
    "f_not_callable": "f",
}


@st.composite
def bad_models(draw, mutations=tuple(MUTATIONS), kinds=("linear", "pendulum", "unicycle")):
    """A valid model broken by one mutation; ``.bad`` names the argument to blame."""
    base = draw(models(kinds))
    mut = draw(st.sampled_from(mutations))
    f, h = base.f, base.h
    if mut == "h_scalar":
        h = lambda x, u: jnp.sum(base.h(x, u))
    elif mut == "h_matrix":
        h = lambda x, u: jnp.outer(base.h(x, u), base.h(x, u))
    elif mut == "h_empty":
        h = lambda x, u: base.h(x, u)[:0]
    elif mut == "h_index":
        h = lambda x, u: x[base.n + 3 : base.n + 4] + x[base.n + 3]
    elif mut == "h_not_callable":
        h = draw(st.sampled_from(["h", None, 3.0]))
    elif mut == "f_short":
        f = lambda x, u: base.f(x, u)[:-1]
    elif mut == "f_long":
        f = lambda x, u: jnp.concatenate([base.f(x, u), x[:1]])
    elif mut == "f_scalar":
        f = lambda x, u: jnp.sum(base.f(x, u))
    elif mut == "f_mismatch":
        a = jnp.eye(base.n + 1)
        f = lambda x, u: a @ x
    elif mut == "f_complex":
        f = lambda x, u: base.f(x, u) * (1.0 + 1.0j)
    elif mut == "f_not_callable":
        f = draw(st.sampled_from(["f", None, np.eye(2)]))
    return dataclasses.replace(base, f=f, h=h, bad=MUTATIONS[mut], name=f"{base.name}/{mut}")


@st.composite
def states(draw, model: Model, lim=2.0, kinds=KINDS):
    """A state [n] and an input [m] valid for ``model``."""
    x = draw(arrays((model.n,), lim, kinds, fix=model.fix))
    u = draw(arrays((model.m,), lim, kinds))
    return x, u


class _Namespace(types.SimpleNamespace):
    def __repr__(self):  # hypothesis prints the fixture with a falsifying example
        return "fz"


@pytest.fixture(scope="session")
def fz():
    """The helpers of this module as a namespace (test modules cannot import it)."""
    public = {k: v for k, v in globals().items() if not k.startswith("_")}
    return _Namespace(**public)
