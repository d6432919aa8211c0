"""Property-based tests of every public function of :mod:`perceptjax.observability`.

Each test draws a model (linear ``A x + B u`` with random dimensions, a pendulum, a
unicycle, a direction on the sphere with a 2-D error state through ``retract``), states and
arguments in random containers (NumPy / JAX float64 and float32, integer arrays, lists),
and with some probability breaks one argument: a wrong type (string, None, ragged list,
complex array), a wrong rank, a wrong size, an empty array, a bad scalar, or a model whose
``h`` returns the wrong rank / ``f`` the wrong shape / ``retract`` the wrong size.

The property (see ``tests/fuzz/conftest.py``): a valid call returns finite values of the
documented shape; a call with a broken argument raises ``ValueError`` / ``TypeError``
naming that argument in backticks. An argument broken in its *size* only (``x`` of the
wrong length) may be blamed on the model that cannot take it (``f``, ``h``, ``retract``)
and need not fail at all when the model never reads it (``order=0`` never calls ``f``).

NaN / inf entries in array arguments (``test_nonfinite_entries``): the checks read static
shapes only (they cost nothing under ``jit``), so a NaN propagates into the output; either
that or a ``ValueError`` naming the argument is accepted. Scalar arguments (``dt``, ``eps``,
``horizon``, ``rtol``) are Python numbers, checked eagerly: NaN / inf there is an error.
"""

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perceptjax import observability as obs
from perceptjax.observability.gramians import MEASURES

COVERED = {
    "empirical_observability_gramian",
    "lie_derivatives",
    "local_observability_gramian",
    "observability_matrix",
    "observability_measure",
    "observability_rank",
    "simulate",
    "taylor_observability_gramian",
    "taylor_sensitivity",
}


def test_every_public_function_is_fuzzed():
    assert set(obs.__all__) == COVERED


class Case(types.SimpleNamespace):
    """Arguments of one call, the names a failure may be blamed on (``blame``) and those
    whose breakage must make the call fail (``musts``)."""

    def __init__(self, **kw):
        super().__init__(**{"blame": set(), "musts": set(), **kw})

    def blame_on(self, *names, must=True):
        self.blame |= set(names)
        if must:
            self.musts |= set(names)

    def only(self, *names):
        """A copy restricted to the arguments ``names`` of one function."""
        keep = set(names)
        return Case(**{**vars(self), "blame": self.blame & keep, "musts": self.musts & keep})


def check(fz, fn, case, *args, allow_nonfinite=False, **kw):
    """``fz.assert_named_or_finite`` with the case's blame: a valid case must succeed.
    The call is compiled as one program (``compiled=True``, see conftest): the arguments
    reach the function exactly as in an eager call."""
    return fz.assert_named_or_finite(
        fn,
        *args,
        names=tuple(sorted(case.blame)) or ("<valid input>",),
        must_raise=bool(case.musts),
        allow_nonfinite=allow_nonfinite,
        compiled=True,
        **kw,
    )


def identity_retract(x, dx):
    return x + dx


@st.composite
def model_case(draw, fz, target=None, calls_f=True, calls_h=True):
    """A model with its ``retract`` / ``error_dim`` arguments; ``target="model"`` breaks
    the model (``h`` of the wrong rank, ``f`` of the wrong shape …), ``"error_dim"`` the
    ``retract`` / ``error_dim`` pair; any other target leaves them valid. ``calls_f`` /
    ``calls_h``: whether the function under test evaluates them (a broken ``f`` then must
    be reported)."""
    case = Case()
    if target == "model":
        model = draw(fz.bad_models())
        case.blame_on(model.bad, must=calls_f if model.bad == "f" else calls_h)
    else:
        model = draw(fz.models())
    case.model = model
    retract, error_dim = model.retract, model.error_dim
    if target == "error_dim":
        if draw(st.booleans()):
            if retract is None:
                error_dim = draw(st.sampled_from([model.n + 1, "3", -1, [model.n]]))
            else:
                error_dim = draw(st.sampled_from([None, 0, -1, "2", 2.5, True]))
            case.blame_on("error_dim")
        else:
            error_dim = model.n_err
            retract = draw(
                st.sampled_from(
                    [
                        "retract",
                        3.0,
                        lambda x, dx: jnp.concatenate([x, x[:1]]),
                        lambda x, dx: jnp.sum(x),
                    ]
                )
            )
            case.blame_on("retract")
    else:
        choice = draw(st.sampled_from(["model", "n", "identity"]))
        if choice != "model" and retract is not None:
            retract, error_dim = None, None  # the sphere model in ambient coordinates
        elif choice == "n":
            error_dim = model.n
        elif choice == "identity":
            retract, error_dim = identity_retract, model.n
    case.retract, case.error_dim = retract, error_dim
    case.n_err = model.n if error_dim is None or retract is None else error_dim
    return case


MODEL_NAMES = ("f", "h", "retract", "error_dim")


def break_array(draw, fz, case, name, shape):
    """A broken value for the array argument ``name`` of ``shape`` (whose last axis the
    model reads: a wrong *size* there may be blamed on the model), blame recorded."""
    how = draw(st.sampled_from(["bad", "rank", "size"]))
    if how == "bad":
        case.blame_on(name)
        return draw(fz.bad_value())
    if how == "rank":
        case.blame_on(name)
        rank = draw(st.sampled_from([r for r in range(4) if r != len(shape)]))
        return np.ones(shape[:rank] + (2,) * max(rank - len(shape), 0))
    size = shape[-1] + draw(st.sampled_from([-1, 1])) if shape[-1] else 1
    case.blame_on(name, *MODEL_NAMES, must=False)
    if size == 0 and name in ("x", "x0", "xs"):
        case.blame_on(name)  # an empty state
    return np.full(shape[:-1] + (size,), 0.5)


@st.composite
def xu_case(draw, fz, target=None, calls_f=True, calls_h=True):
    """A model case with a state ``x`` [n] and an input ``u`` [m]; ``target`` one of
    ``"model"``, ``"error_dim"``, ``"x"``, ``"u"`` or None."""
    case = draw(model_case(fz, target, calls_f, calls_h))
    model = case.model
    case.x, case.u = draw(fz.states(model))
    if target in ("x", "u"):
        size = model.n if target == "x" else model.m
        setattr(case, target, break_array(draw, fz, case, target, (size,)))
    return case


@st.composite
def traj_case(draw, fz, target=None, xname="x0", calls_f=True):
    """A model case with a state argument (``x0`` [n], or ``xs`` [T, n] for
    ``xname="xs"``) and inputs ``us`` [T, m]; ``target`` one of ``"model"``, ``"error_dim"``,
    ``xname``, ``"us"``, ``"T"`` (no samples, or one state more than inputs) or None."""
    case = draw(model_case(fz, target, calls_f, True))
    model = case.model
    case.t = t = draw(st.integers(1, 4))
    x, _ = draw(fz.states(model))
    if xname == "xs":
        kind = draw(st.sampled_from(fz.KINDS))
        x = np.asarray(x, np.float64)[None] + draw(fz.float_values((t, model.n), 0.2))
        x = np.rint(x) if kind == "int" else x
        x = fz.as_kind(x if model.fix is None else model.fix(x), kind)
    case.x = x
    case.us = draw(fz.arrays((t, model.m), 1.0))
    if target == "T":
        if xname != "xs" or draw(st.booleans()):
            case.us = np.zeros((0, model.m))
            case.blame_on("us")
        else:
            case.x = np.concatenate([np.asarray(case.x), np.asarray(case.x)[:1]])
            case.blame_on("xs", "us")
    elif target == xname:
        case.x = break_array(draw, fz, case, xname, (t, model.n) if xname == "xs" else (model.n,))
    elif target == "us":
        case.us = break_array(draw, fz, case, "us", (t, model.m))
    return case


def targets(*names):
    """``None`` (a valid call) about half the time, else one argument to break."""
    return st.sampled_from((None,) * len(names) + names)


def orders(bad=False):
    if bad:
        return st.sampled_from([-1, 1.5, 2.0, "2", None, True])
    return st.one_of(st.integers(0, 3), st.just(np.int64(2)))


def horizons(bad=False):
    if bad:
        return st.sampled_from(["0.1", None, np.nan, np.inf, [0.1, 0.2], jnp.ones(2), 1j])
    return st.one_of(
        st.floats(-1.0, 2.0, allow_nan=False),
        st.sampled_from([0, 1, np.float32(0.1), jnp.asarray(0.25)]),
    )


@st.composite
def index_sets(draw, size, bad=False):
    """State indices for a state of dimension ``size`` (None = all)."""
    if bad:
        return draw(st.sampled_from([[], [size], [-1], [0, 0], "a", [0.5], [True]]))
    if draw(st.booleans()):
        return None
    sub = draw(st.lists(st.integers(0, size - 1), min_size=1, max_size=size, unique=True))
    return draw(st.sampled_from([tuple, list, np.asarray]))(sub)


def time_steps(bad=False):
    if bad:
        return st.sampled_from([0, 0.0, -0.1, np.nan, np.inf, "0.1", None, [0.1]])
    return st.sampled_from([0.05, 0.1, 0.3, np.float32(0.2), 1])


def substep_values(bad=False):
    return st.sampled_from([0, -1, 1.5, "2", None, True] if bad else [1, 2])


def normalizers(bad=False):
    if bad:
        return st.sampled_from(["normalize", lambda x: x[:-1], lambda x: jnp.sum(x)])
    return st.sampled_from([None, lambda x: x / jnp.maximum(1.0, jnp.linalg.norm(x))])


def is_int_order(order):
    return isinstance(order, int | np.integer) and not isinstance(order, bool) and order >= 0


@settings(max_examples=20)
@given(data=st.data())
def test_lie_derivatives(fz, data):
    target = data.draw(targets("model", "x", "u", "order"))
    order = data.draw(orders(bad=target == "order"))
    case = data.draw(xu_case(fz, target, calls_f=False, calls_h=False))
    model = case.model
    out = fz.assert_named_or_finite(
        obs.lie_derivatives,
        model.f,
        model.h,
        order,
        names=("order", "f", "h"),
        must_raise=target == "order",
    )
    if fz.raised(out):
        assert target in ("order", "model")
        return
    assert len(out) == int(order) + 1 and all(callable(d) for d in out)
    for i, deriv in enumerate(out):
        sub = case.only("x", "u", "h", *(("f",) if i >= 1 else ()))
        if model.bad == "h" or (model.bad == "f" and i >= 1):
            sub.blame_on(model.bad)
        z = check(fz, deriv, sub, case.x, case.u)
        if not fz.raised(z):
            assert np.shape(z) == (model.p,)


@settings(max_examples=20)
@given(data=st.data())
def test_observability_matrix_and_rank(fz, data):
    target = data.draw(targets("model", "error_dim", "x", "u", "rtol"))
    order = data.draw(orders())
    case = data.draw(xu_case(fz, target, calls_f=order >= 1))
    args = (case.model.f, case.model.h, case.x, case.u, order, case.retract, case.error_dim)
    o = check(fz, obs.observability_matrix, case, *args)
    if not fz.raised(o):
        assert o.shape == ((order + 1) * case.model.p, case.n_err)
    rtol = data.draw(st.sampled_from([None, 0.0, 1e-8, 0.5]))
    if target == "rtol":
        rtol = data.draw(st.sampled_from(["a", -1.0, np.nan, [1e-3], 1j]))
        case.blame_on("rtol")
    r = check(fz, obs.observability_rank, case, *args, rtol=rtol)
    if not fz.raised(r):
        assert 0 <= int(r) <= min(o.shape)


@settings(max_examples=20)
@given(data=st.data())
def test_taylor_sensitivity(fz, data):
    target = data.draw(targets("model", "error_dim", "x", "u", "order", "horizon", "indices"))
    order = data.draw(orders(bad=target == "order"))
    case = data.draw(xu_case(fz, target, calls_f=is_int_order(order) and order >= 1))
    horizon = data.draw(horizons(bad=target == "horizon"))
    indices = data.draw(index_sets(max(case.n_err, 1), bad=target == "indices"))
    if target in ("order", "horizon", "indices"):
        case.blame_on(target)
    k = check(
        fz,
        obs.taylor_sensitivity,
        case,
        case.model.f,
        case.model.h,
        case.x,
        case.u,
        horizon,
        order,
        case.retract,
        case.error_dim,
        indices,
    )
    if not fz.raised(k):
        cols = case.n_err if indices is None else len(indices)
        assert k.shape == (case.model.p, cols)


# --------------------------------------------------------------------------- trajectories


@settings(max_examples=15)
@given(data=st.data())
def test_simulate(fz, data):
    target = data.draw(targets("model", "x0", "us", "T", "dt", "substeps", "normalize"))
    case = data.draw(traj_case(fz, target)).only("f", "x0", "us")
    dt = data.draw(time_steps(bad=target == "dt"))
    substeps = data.draw(substep_values(bad=target == "substeps"))
    normalize = data.draw(normalizers(bad=target == "normalize"))
    if target in ("dt", "substeps", "normalize"):
        case.blame_on(target)
    xs = check(fz, obs.simulate, case, case.model.f, case.x, case.us, dt, substeps, normalize)
    if not fz.raised(xs):
        assert xs.shape == (case.t, case.model.n)


@settings(max_examples=12)
@given(data=st.data())
def test_local_observability_gramian(fz, data):
    target = data.draw(targets("model", "error_dim", "x0", "us", "T", "dt", "substeps"))
    case = data.draw(traj_case(fz, target))
    dt = data.draw(time_steps(bad=target == "dt"))
    substeps = data.draw(substep_values(bad=target == "substeps"))
    if target in ("dt", "substeps"):
        case.blame_on(target)
    w = check(
        fz,
        obs.local_observability_gramian,
        case,
        case.model.f,
        case.model.h,
        case.x,
        case.us,
        dt,
        case.retract,
        case.error_dim,
        substeps,
    )
    if not fz.raised(w):
        assert w.shape == (case.n_err, case.n_err)
        np.testing.assert_allclose(w, np.asarray(w).T)


@settings(max_examples=12)
@given(data=st.data())
def test_empirical_observability_gramian(fz, data):
    target = data.draw(targets("model", "error_dim", "x0", "us", "T", "dt", "eps", "substeps"))
    case = data.draw(traj_case(fz, target))
    dt = data.draw(time_steps(bad=target == "dt"))
    substeps = data.draw(substep_values(bad=target == "substeps"))
    eps = data.draw(
        st.sampled_from([0.0, -1e-3, np.nan, "1e-3", None] if target == "eps" else [1e-4, 1e-3])
    )
    if target in ("dt", "eps", "substeps"):
        case.blame_on(target)
    w = check(
        fz,
        obs.empirical_observability_gramian,
        case,
        case.model.f,
        case.model.h,
        case.x,
        case.us,
        dt,
        eps,
        data.draw(st.booleans()),  # propagate
        case.retract,
        case.error_dim,
        substeps,
    )
    if not fz.raised(w):
        assert w.shape == (case.n_err, case.n_err)


@settings(max_examples=15)
@given(data=st.data())
def test_taylor_observability_gramian(fz, data):
    target = data.draw(
        targets("model", "error_dim", "xs", "us", "T", "dt", "order", "horizon", "indices")
    )
    order = data.draw(orders(bad=target == "order"))
    case = data.draw(traj_case(fz, target, "xs", calls_f=is_int_order(order) and order >= 1))
    dt = data.draw(time_steps(bad=target == "dt"))
    horizon = data.draw(horizons(bad=target == "horizon"))
    indices = data.draw(index_sets(max(case.n_err, 1), bad=target == "indices"))
    if target in ("dt", "order", "horizon", "indices"):
        case.blame_on(target)
    w = check(
        fz,
        obs.taylor_observability_gramian,
        case,
        case.model.f,
        case.model.h,
        case.x,
        case.us,
        dt,
        horizon,
        order,
        case.retract,
        case.error_dim,
        indices,
    )
    if not fz.raised(w):
        size = case.n_err if indices is None else len(indices)
        assert w.shape == (size, size)


# --------------------------------------------------------------------------- measures


def _singular(w) -> bool:
    """Whether the symmetrised ``w`` is singular to working precision (its condition number
    and log-determinant are then inf / -inf / NaN, which is the mathematically right value,
    so they are accepted rather than turned into an error: a Gramian is data, and checking
    its values would cost a device sync under ``jit``)."""
    eps = 1e-6 if np.asarray(w).dtype == np.float32 else 1e-12
    w = np.asarray(w, dtype=np.float64)
    ev = np.linalg.eigvalsh(0.5 * (w + w.T))
    return bool(np.min(np.abs(ev)) <= eps * max(1.0, np.max(np.abs(ev))))


@settings(max_examples=25)
@given(data=st.data())
def test_observability_measure(fz, data):
    target = data.draw(targets("w", "kind", "indices"))
    case = Case()
    size = data.draw(st.integers(1, 4))
    w = data.draw(fz.arrays((size, size), 2.0, tuple(k for k in fz.KINDS if k != "list")))
    if data.draw(st.booleans()):  # a PSD Gramian
        w = np.asarray(w, np.float64) @ np.asarray(w, np.float64).T
    if data.draw(st.booleans()):
        w = np.asarray(w, np.float64).tolist()
    if target == "w":
        how = data.draw(st.sampled_from(["bad", "rank", "square", "empty"]))
        if how == "bad":
            w = data.draw(fz.bad_value())
        elif how == "rank":
            w = np.ones(data.draw(st.sampled_from([(), (size,), (size, size, 1)])))
        else:
            w = np.ones((size, size + 1)) if how == "square" else np.zeros((0, 0))
    bad_kinds = ("trace ", "det", None, 3, ["trace"], np.asarray(["trace", "det"]))
    kind = data.draw(st.sampled_from(bad_kinds if target == "kind" else MEASURES))
    indices = data.draw(index_sets(size, bad=target == "indices"))
    if target:
        case.blame_on(target)
    # a singular block has an infinite condition number / log-determinant (see _singular)
    sub = w
    if not case.blame and indices is not None:
        sub = np.asarray(w, np.float64)[np.ix_(list(indices), list(indices))]
    allow = not case.blame and kind in ("condition_number", "log_det") and _singular(sub)
    m = fz.assert_named_or_finite(
        obs.observability_measure,
        w,
        indices,
        kind,
        names=tuple(case.blame) or ("<valid input>",),
        must_raise=bool(case.musts),
        allow_nonfinite=allow,
    )
    if not fz.raised(m):
        assert np.shape(m) == ()


# --------------------------------------------------------------------------- NaN / inf


@settings(max_examples=15)
@given(data=st.data())
def test_nonfinite_entries(fz, data):
    """NaN / inf entries in array arguments: a NaN output or a ValueError naming the
    argument (the checks are static, so values are not inspected)."""
    case = data.draw(traj_case(fz))
    f, h = case.model.f, case.model.h
    which = data.draw(st.sampled_from(["x", "us", "w"]))
    if which == "w":
        w = data.draw(fz.with_nonfinite(np.eye(3)))
        fz.assert_named_or_finite(obs.observability_measure, w, names="w", allow_nonfinite=True)
        return
    x, us = case.x, case.us
    if which == "x":
        x = data.draw(fz.with_nonfinite(x))
    else:
        us = data.draw(fz.with_nonfinite(us))
    u = np.asarray(us, np.float64)[0]
    kw = {"retract": case.retract, "error_dim": case.error_dim}
    calls = [
        (obs.observability_matrix, (f, h, x, u, 2), kw),
        (obs.taylor_sensitivity, (f, h, x, u, 0.1, 2), kw),
        (obs.simulate, (f, x, us, 0.1), {}),
        (obs.local_observability_gramian, (f, h, x, us, 0.1), kw),
    ]
    fn, args, kw = calls[data.draw(st.integers(0, len(calls) - 1))]
    names = ("x", "u", "x0", "us")
    fz.assert_named_or_finite(fn, *args, names=names, allow_nonfinite=True, compiled=True, **kw)


# --------------------------------------------------------------------------- under jit


def test_checks_fire_while_tracing():
    """The same named errors come from ``jax.jit`` (the checks are trace-time)."""
    a = jnp.eye(3)
    f = lambda x, u: a @ x
    h = lambda x, u: x[:1]
    with pytest.raises(ValueError, match="`x`"):
        jax.jit(lambda x: obs.observability_matrix(f, h, x, jnp.zeros(1), 2))(jnp.ones((3, 1)))
    with pytest.raises(ValueError, match="`h`"):
        jax.jit(lambda x: obs.observability_matrix(f, lambda x, u: x[0], x, jnp.zeros(1), 1))(
            jnp.ones(3)
        )
    with pytest.raises(ValueError, match="`f`"):
        jax.jit(lambda x: obs.taylor_sensitivity(lambda x, u: x[:2], h, x, jnp.zeros(1), 0.1, 2))(
            jnp.ones(3)
        )
    with pytest.raises(ValueError, match="`xs`"):
        jax.jit(lambda xs, us: obs.taylor_observability_gramian(f, h, xs, us, 0.1))(
            jnp.ones((4, 3)), jnp.ones((5, 1))
        )
    with pytest.raises(ValueError, match="`w`"):
        jax.jit(obs.observability_measure)(jnp.ones((2, 3)))
