"""Property-based tests of every public function of :mod:`perceptjax.trajectory`.

Polynomial spaces are built from random knots (1-3 pieces), degrees, continuity orders,
output counts and boundary / waypoint constraints (NaN = free); the space's functions then
get random weights, times and targets. The flatness functions get random flat-output
derivatives, rotations and biases. Containers vary (NumPy / JAX float64 and float32,
integer arrays, lists); with some probability one argument is broken (wrong type, rank,
size, a bad scalar, NaN / inf where a finite value is required).

Property (``tests/fuzz/conftest.py``): a valid call returns finite values of the documented
shape; a broken argument raises ``ValueError`` / ``TypeError`` naming it in backticks.

Judgement calls, documented rather than changed:

* Over-determined constraints (e.g. degree 1 with a start velocity and an end position
  it cannot reach) are valid *types* but an impossible problem: ``constrained_space``
  raises a ``ValueError`` naming ``start`` / ``end`` / ``waypoints``, which is accepted.
* ``flat_state`` is singular where the thrust vanishes (free fall, ``a = -g e₃``: the
  attitude is undefined) or points along the heading; the result there is non-finite by
  construction, and a value check is impossible under ``jit``. The fuzzed accelerations
  stay within ``|a| ≤ 3 m/s²`` of hover, away from that set
  (``test_flat_state_is_singular_in_free_fall`` documents the behaviour).
* ``minimum_snap(outputs=...)`` ignores indices of outputs the space does not have (the
  default ``(0, 1, 2)`` is used with any number of outputs); only non-integer entries
  are errors.
"""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from perceptjax import trajectory as traj
from perceptjax.trajectory.flatness import GRAVITY

COVERED = {
    "FlatState",  # built by flat_state, read by imu_readings
    "PolynomialSpace",  # built by constrained_space, read by the functions below
    "coefficients",
    "constrained_space",
    "constraint_residual",
    "evaluate",
    "fit_to_samples",
    "flat_state",
    "imu_readings",
    "minimum_snap",
    "monomial_derivative_basis",
    "roll_pitch",
    "snap_cost_matrix",
}

FLOAT_KINDS = ("np64", "jax64", "np32", "list")


def test_every_public_function_is_fuzzed():
    assert set(traj.__all__) == COVERED


def targets(*names):
    """``None`` (a valid call) about half the time, else one argument to break."""
    return st.sampled_from((None,) * len(names) + names)


def call(fz, fn, *args, target, compiled=False, **kw):
    """The property with the single broken argument ``target`` (None: must succeed)."""
    return fz.assert_named_or_finite(
        fn,
        *args,
        names=(target,) if target else ("<valid input>",),
        must_raise=target is not None,
        compiled=compiled,
        **kw,
    )


def bad_count():
    return st.sampled_from([-1, 1.5, "2", None, True])


# --------------------------------------------------------------------------- basis


@settings(max_examples=20)
@given(data=st.data())
def test_monomial_derivative_basis(fz, data):
    target = data.draw(targets("tau", "degree", "order", "xp"))
    shape = data.draw(st.sampled_from([(), (1,), (3,), (2, 2)]))
    tau = data.draw(fz.arrays(shape, 2.0))
    if target == "tau":
        tau = data.draw(fz.bad_value())
    degree = data.draw(bad_count() if target == "degree" else st.integers(0, 8))
    order = data.draw(bad_count() if target == "order" else st.integers(0, 5))
    xp = data.draw(st.sampled_from(["numpy", None] if target == "xp" else [np, jnp]))
    out = call(fz, traj.monomial_derivative_basis, tau, degree, order, xp, target=target)
    if target is None:
        assert np.shape(out) == shape + (degree + 1,)
        if order > degree:
            assert not np.any(np.asarray(out))


# --------------------------------------------------------------------------- spaces


@st.composite
def knot_vectors(draw, fz, bad=False):
    if bad:
        return draw(
            st.sampled_from(
                [[0.0], [0.0, 0.0], [1.0, 0.0], [[0.0, 1.0]], "abc", None, [0.0, np.nan]]
                + [[0.0, np.inf], ["a", "b"], 3.0]
            )
        )
    q = draw(st.integers(1, 3))
    start = draw(st.floats(-3.0, 3.0))
    gaps = draw(st.lists(st.floats(0.2, 2.5), min_size=q, max_size=q))
    knots = start + np.concatenate([[0.0], np.cumsum(gaps)])
    return fz.as_kind(knots, draw(st.sampled_from(FLOAT_KINDS)))


@st.composite
def conditions(draw, fz, k, degree, bad=False):
    """Boundary derivatives [k, J] with NaN = free, or None."""
    if bad:
        how = draw(st.sampled_from(["shape", "order", "type", "inf"]))
        if how == "shape":
            return np.zeros(draw(st.sampled_from([(k + 1, 1), (k,), (1, k, 1)])))
        if how == "order":
            return np.zeros((k, degree + 2))
        if how == "type":
            return draw(st.sampled_from(["free", [["a"] * 2] * k, {"v": 0.0}]))
        vals = np.zeros((k, 1))
        vals[0, 0] = draw(st.sampled_from([np.inf, -np.inf]))
        return vals
    if draw(st.booleans()):
        return None
    j = draw(st.integers(0, min(3, degree + 1)))
    vals = draw(fz.float_values((k, j), 2.0))
    free = draw(fz.float_values((k, j), 1.0)) > 0.3
    vals[free] = np.nan
    return fz.as_kind(vals, draw(st.sampled_from(("np64", "list", "np32"))))


@st.composite
def waypoint_maps(draw, fz, k, q, bad=False):
    if bad:
        how = draw(st.sampled_from(["key", "shape", "type", "inf", "mapping"]))
        if how == "key":
            return {draw(st.sampled_from([0, q, -1, "1", 1.5, None])): np.zeros(k)}
        if how == "shape":
            return {1: np.zeros(k + 1)} if q > 1 else {0: np.zeros(k)}
        if how == "type":
            return {1: ["a"] * k} if q > 1 else {q: np.zeros(k)}
        if how == "inf":
            return {1: np.full(k, np.inf)} if q > 1 else {"x": np.zeros(k)}
        return draw(st.sampled_from(["waypoints", 3, [1, 2]]))  # not a mapping
    if q < 2 or draw(st.booleans()):
        return draw(st.sampled_from([None, {}]))
    idx = draw(st.lists(st.integers(1, q - 1), min_size=1, max_size=q - 1, unique=True))
    out = {}
    for i in idx:
        v = draw(fz.float_values((k,), 2.0))
        if draw(st.booleans()):
            v[0] = np.nan
        out[i] = v if draw(st.booleans()) else v.tolist()
    return out


@st.composite
def spaces(draw, fz, max_degree=7):
    """A valid space (drawn until the constraints are consistent)."""
    knots = draw(knot_vectors(fz))
    degree = draw(st.integers(1, max_degree))
    k = draw(st.integers(1, 3))
    continuity = draw(st.integers(0, degree - 1))
    q = len(np.asarray(knots)) - 1
    start = draw(conditions(fz, k, degree))
    end = draw(conditions(fz, k, degree))
    wps = draw(waypoint_maps(fz, k, q))
    try:
        return traj.constrained_space(knots, degree, k, continuity, start, end, wps)
    except ValueError as err:  # an over-determined problem
        assert "inconsistent" in str(err)
        return traj.constrained_space(knots, degree, k, continuity)


@settings(max_examples=25)
@given(data=st.data())
def test_constrained_space(fz, data):
    names = ("knots", "degree", "num_outputs", "continuity", "start", "end", "waypoints")
    target = data.draw(targets(*names))
    knots = data.draw(knot_vectors(fz, bad=target == "knots"))
    degree = data.draw(bad_count() if target == "degree" else st.integers(1, 7))
    ok_degree = degree if isinstance(degree, int) and not isinstance(degree, bool) else 3
    if target == "continuity":
        continuity = data.draw(st.sampled_from([ok_degree, ok_degree + 1, -1, 0.5, "0", None]))
    else:
        continuity = data.draw(st.integers(0, max(ok_degree - 1, 0)))
    k = data.draw(
        st.sampled_from([0, -1, 1.5, "2", None, True])
        if target == "num_outputs"
        else st.integers(1, 3)
    )
    ok_k = k if isinstance(k, int) and not isinstance(k, bool) and k > 0 else 1
    q = len(np.asarray(knots)) - 1 if target != "knots" else 1
    start = data.draw(conditions(fz, ok_k, ok_degree, bad=target == "start"))
    end = data.draw(conditions(fz, ok_k, ok_degree, bad=target == "end"))
    wps = data.draw(waypoint_maps(fz, ok_k, q, bad=target == "waypoints"))
    names_ok = (target,) if target else ("start", "end", "waypoints")  # see module doc
    out = fz.assert_named_or_finite(
        traj.constrained_space,
        knots,
        degree,
        k,
        continuity,
        start,
        end,
        wps,
        names=names_ok,
        must_raise=target is not None,
    )
    if fz.raised(out):
        assert target is not None or "inconsistent" in str(out)
        return
    assert isinstance(out, traj.PolynomialSpace)
    assert out.num_outputs == k and out.num_pieces == q and out.degree == degree
    assert out.particular.shape == (k, q * (degree + 1))
    for b in out.bases:
        np.testing.assert_allclose(b.T @ b, np.eye(b.shape[1]), atol=1e-9)
    # the particular solution satisfies the constraints
    assert traj.constraint_residual(out, np.zeros(out.num_params)) < 1e-6


def bad_space():
    return st.sampled_from([None, "space", {"knots": [0.0, 1.0]}, 3])


@settings(max_examples=20)
@given(data=st.data())
def test_coefficients_evaluate_residual(fz, data):
    space = data.draw(spaces(fz))
    k, q, d1 = space.num_outputs, space.num_pieces, space.degree + 1
    target = data.draw(targets("space", "lam", "coeffs", "t", "max_order"))
    lam = data.draw(fz.arrays((space.num_params,), 3.0))
    if target == "lam":
        how = data.draw(st.sampled_from(["bad", "size", "rank"]))
        lam = (
            data.draw(fz.bad_value())
            if how == "bad"
            else np.zeros((space.num_params + 1,))
            if how == "size"
            else np.zeros((space.num_params, 1))
        )
    sp = data.draw(bad_space()) if target == "space" else space
    coeffs = call(
        fz, traj.coefficients, sp, lam, target=target if target in ("space", "lam") else None
    )
    res = call(
        fz, traj.constraint_residual, sp, lam, target=target if target in ("space", "lam") else None
    )
    if target in ("space", "lam"):
        return
    assert coeffs.shape == (k, q, d1)
    # the constraints hold for any weights, to the precision of the weights' dtype
    scale = 1.0 + np.max(np.abs(np.asarray(lam, float)), initial=0.0)
    scale *= 1.0 + np.max(np.abs(space.particular), initial=0.0)
    tol = 1e-3 if np.asarray(coeffs).dtype == np.float32 else 1e-7
    assert 0.0 <= res < tol * scale
    lo, hi = space.knots[0], space.knots[-1]
    times = data.draw(fz.float_values((data.draw(st.integers(0, 4)),), 1.0))
    t = fz.as_kind(lo + (times + 1.0) / 2.0 * (hi - lo), data.draw(st.sampled_from(FLOAT_KINDS)))
    max_order = data.draw(st.integers(0, 4))
    if target == "coeffs":
        coeffs = data.draw(st.sampled_from([np.zeros((k, q, d1 + 1)), np.zeros((k, q)), "c", None]))
    elif target == "t":
        t = data.draw(st.sampled_from([np.zeros((2, 2)), "t", None, [["a"]], 0.5]))
    elif target == "max_order":
        max_order = data.draw(bad_count())
    y = call(fz, traj.evaluate, space, coeffs, t, max_order, target=target)
    if target is None:
        assert y.shape == (max_order + 1, np.size(t), k)


@settings(max_examples=20)
@given(data=st.data())
def test_snap_minimum_snap_fit(fz, data):
    space = data.draw(spaces(fz))
    target = data.draw(targets("space", "order", "outputs", "t", "targets"))
    sp = data.draw(bad_space()) if target == "space" else space
    order = data.draw(bad_count() if target == "order" else st.integers(0, 5))
    n = space.num_pieces * (space.degree + 1)
    qmat = call(
        fz,
        traj.snap_cost_matrix,
        sp,
        order,
        target=target if target in ("space", "order") else None,
    )
    if target is None:
        assert qmat.shape == (n, n)
        np.testing.assert_allclose(qmat, qmat.T, atol=1e-12)
    if target == "outputs":
        outputs = data.draw(st.sampled_from([3, "abc", None, [0.5], [[0]]]))
    else:
        outputs = data.draw(st.lists(st.integers(0, 4), max_size=4, unique=True))
    lam = call(
        fz,
        traj.minimum_snap,
        sp,
        outputs,
        order,
        target=target if target in ("space", "order", "outputs") else None,
    )
    if target is None:
        assert lam.shape == (space.num_params,)
    # least-squares fit to samples
    s = data.draw(st.integers(0, 5))
    lo, hi = space.knots[0], space.knots[-1]
    t = lo + (data.draw(fz.float_values((s,), 1.0)) + 1.0) / 2.0 * (hi - lo)
    # (an empty list would lose the [0, k] shape)
    tgt = data.draw(fz.arrays((s, space.num_outputs), 2.0, fz.KINDS if s else ("np64",)))
    if target == "t":
        t = data.draw(st.sampled_from([np.zeros((s, 1)), "t", None, [np.nan] * s or [np.nan]]))
    elif target == "targets":
        how = data.draw(st.sampled_from(["shape", "type", "nonfinite"]))
        if how == "shape":
            tgt = np.zeros((s + 1, space.num_outputs))
        elif how == "type":
            tgt = data.draw(fz.bad_value())
        else:
            tgt = np.full((max(s, 1), space.num_outputs), np.nan)
            t = np.linspace(lo, hi, max(s, 1))
    fit = call(
        fz,
        traj.fit_to_samples,
        sp,
        t,
        tgt,
        target=target if target in ("space", "t", "targets") else None,
    )
    if target is None:
        assert fit.shape == (space.num_params,)


# --------------------------------------------------------------------------- flatness


@st.composite
def flat_outputs(draw, fz):
    """Flat-output derivatives [5, 3] and yaw derivatives [3] away from the singular set
    (|a| <= 3 m/s², so the thrust ‖a + g e₃‖ >= g - 3 > 0 points upwards)."""
    pos = draw(fz.float_values((5, 3), 3.0))
    pos[2] = np.clip(pos[2], -3.0 / np.sqrt(3.0), 3.0 / np.sqrt(3.0))
    yaw = draw(fz.float_values((3,), 3.0))
    kinds = fz.KINDS
    return (
        fz.as_kind(pos, draw(st.sampled_from(kinds))),
        fz.as_kind(yaw, draw(st.sampled_from(kinds))),
    )


@settings(max_examples=20)
@given(data=st.data())
def test_flat_state_roll_pitch_imu(fz, data):
    target = data.draw(targets("pos_derivs", "yaw_derivs"))
    pos, yaw = data.draw(flat_outputs(fz))
    if target:
        how = data.draw(st.sampled_from(["bad", "shape"]))
        shape = (5, 3) if target == "pos_derivs" else (3,)
        bad = (
            data.draw(fz.bad_value())
            if how == "bad"
            else np.ones(data.draw(fz.wrong_shapes(shape)))
        )
        pos, yaw = (bad, yaw) if target == "pos_derivs" else (pos, bad)
    fs = call(fz, traj.flat_state, pos, yaw, target=target, compiled=True)
    if target:
        return
    assert isinstance(fs, traj.FlatState)
    r = np.asarray(fs.rotation, np.float64)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-4)
    phi, theta = call(fz, traj.roll_pitch, fs.rotation, target=None, compiled=True)
    assert np.shape(phi) == np.shape(theta) == ()
    target = data.draw(targets("state", "b_a", "b_omega"))
    state = fs
    b_a = data.draw(fz.arrays((3,), 0.5))
    b_w = data.draw(fz.arrays((3,), 0.5))
    if target == "state":
        state = data.draw(st.sampled_from([None, tuple(fs), {"thrust": 1.0}, "state"]))
    elif target:
        bad = data.draw(
            st.one_of(fz.bad_value(), st.sampled_from([np.zeros(1), np.zeros(4), np.zeros((3, 1))]))
        )
        b_a, b_w = (bad, b_w) if target == "b_a" else (b_a, bad)
    u = call(fz, traj.imu_readings, state, b_a, b_w, target=target, compiled=True)
    if target is None:
        assert u.shape == (6,)


@settings(max_examples=15)
@given(data=st.data())
def test_roll_pitch(fz, data):
    target = data.draw(targets("rotation"))
    batch = data.draw(st.sampled_from([(), (2,), (2, 1)]))
    rot = data.draw(fz.arrays(batch + (3, 3), 2.0))
    if target:
        rot = data.draw(
            st.one_of(
                fz.bad_value(),
                st.sampled_from([np.eye(2), np.ones(3), np.ones((3, 4)), np.ones((4, 3))]),
            )
        )
    out = call(fz, traj.roll_pitch, rot, target=target, compiled=True)
    if target is None:
        assert np.shape(out[0]) == np.shape(out[1]) == batch


def test_flat_state_is_singular_in_free_fall():
    """Free fall (``a = -g e₃``) has zero thrust and no defined attitude: the result is
    non-finite by construction. It cannot be an error: under ``jit`` (the way selfcal
    evaluates trajectories) the acceleration is a traced value. Planning constraints keep
    the thrust positive (``min_thrust_to_weight``)."""
    pos = np.zeros((5, 3))
    pos[2, 2] = -GRAVITY
    fs = jax.jit(traj.flat_state)(jnp.asarray(pos), jnp.zeros(3))
    assert float(fs.thrust) == 0.0
    assert not np.all(np.isfinite(np.asarray(fs.rotation)))
