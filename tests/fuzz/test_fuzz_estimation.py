"""Fuzzing ``perceptjax.estimation``: random shapes, dtypes and values into every public
function. Each call returns finite results or raises ``ValueError`` / ``TypeError`` naming
the argument (the ``fz`` fixture of ``tests/fuzz/conftest.py``).

Values computed inside a compiled loop are not checked eagerly: a NaN measurement or input
makes the posterior NaN unless ``checked=True`` (tests/estimation/test_bad_input.py), so
for NaN/inf in ``z`` or ``u`` either a named error or a non-finite belief is accepted."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from perceptjax import estimation as est

CORRUPT = ("none", "shape", "value", "indefinite", "nonfinite")


@st.composite
def spd(draw, fz, n, lim=1.0):
    a = draw(fz.float_values((n, n), lim))
    return a @ a.T + 0.5 * np.eye(n)


def _corrupt(draw, fz, name, value, how, square=False):
    if how == "shape":
        shape = draw(fz.wrong_shapes(np.shape(value)))
        return np.ones(shape) if not square else np.eye(max(shape[0], 1) if shape else 1)[:, :0]
    if how == "value":
        return draw(fz.bad_value())
    if how == "indefinite":
        v = np.array(value, dtype=np.float64, copy=True)
        v[0, 0] = -abs(v[0, 0]) - 1.0
        return v
    return draw(fz.with_nonfinite(value))


@given(data=st.data())
def test_linear_filters(fz, data):
    """``kalman_filter`` and ``extended_kalman_filter`` on a random LTI system, one
    argument corrupted at a time (or none: then both agree and are finite)."""
    draw = data.draw
    n, m, p = draw(st.integers(1, 3)), draw(st.integers(1, 2)), draw(st.integers(1, 3))
    a, b, c = (draw(fz.float_values(s, 1.0)) for s in ((n, n), (n, m), (p, n)))
    q, r, cov = draw(spd(fz, n, 0.3)), draw(spd(fz, p, 0.3)), draw(spd(fz, n))
    mean, u, z = (draw(fz.float_values((k,), 2.0)) for k in (n, m, p))
    target = draw(st.sampled_from(("q", "r", "cov", "mean", "z", "u")))
    how = draw(st.sampled_from(CORRUPT))
    args = dict(q=q, r=r, cov=cov, mean=mean, z=z, u=u)
    if how != "none":
        if how == "indefinite" and target not in ("q", "r", "cov"):
            how = "nonfinite"
        args[target] = _corrupt(draw, fz, target, args[target], how)
    kind = draw(st.sampled_from(fz.KINDS[:4]))
    for k in ("q", "r", "cov"):
        if not isinstance(args[k], str | dict | type(None) | object().__class__) or (
            isinstance(args[k], np.ndarray) and args[k].dtype.kind == "f"
        ):
            args[k] = fz.as_kind(args[k], kind) if np.ndim(args[k]) == 2 else args[k]
    bad_array = how in ("shape", "value", "indefinite") or (
        how == "nonfinite" and target in ("q", "r", "cov", "mean")
    )
    names = (target, "q", "r", "cov", "mean", "z", "z_t", "u", "u_t", "f", "h", "belief.mean")

    def one_step(build):
        filt = build()
        belief = filt.init(args["mean"], args["cov"])
        return filt.update(belief, args["u"], args["z"])

    def kf():
        return est.kalman_filter(a, b, c, args["q"], args["r"])

    def ekf():
        return est.extended_kalman_filter(
            lambda x, u_: jnp.asarray(a) @ x + jnp.asarray(b) @ u_,
            lambda x: jnp.asarray(c) @ x,
            args["q"],
            args["r"],
        )

    allow = how == "nonfinite" and target in ("z", "u")
    outs = [
        fz.assert_named_or_finite(
            one_step, build, names=names, must_raise=bad_array, allow_nonfinite=allow
        )
        for build in (kf, ekf)
    ]
    if how == "none":
        np.testing.assert_allclose(outs[0].mean, outs[1].mean, rtol=1e-4, atol=1e-6)


@given(data=st.data())
def test_update_functions(fz, data):
    """``ekf_predict``, ``ekf_update``, ``availability_update`` and ``sequential_update``
    with random dims and one corrupted argument."""
    draw = data.draw
    n, p = draw(st.integers(1, 3)), draw(st.integers(1, 3))
    c = jnp.asarray(draw(fz.float_values((p, n), 1.0)))
    belief = est.extended_kalman_filter(lambda x, u: x, lambda x: x, np.eye(n), np.eye(n)).init(
        draw(fz.float_values((n,))), draw(spd(fz, n))
    )
    r, z = draw(spd(fz, p, 0.3)), draw(fz.float_values((p,)))
    delta = np.abs(draw(fz.float_values((p,), 1.0)))
    target = draw(st.sampled_from(("r", "z", "delta", "q", "none")))
    how = draw(st.sampled_from(("shape", "value", "indefinite")))
    q = np.eye(n)
    vals = dict(r=r, z=z, delta=delta, q=q)
    if target != "none":
        if how == "indefinite" and target not in ("r", "q"):
            how = "shape"
        vals[target] = _corrupt(draw, fz, target, vals[target], how)
    bad = target != "none"
    names = (target, "r", "z", "delta", "q", "f(x, u)")
    fn = draw(st.sampled_from(("predict", "update", "availability", "sequential")))
    if fn == "predict":
        if target not in ("q", "none"):
            bad = False
        fz.assert_named_or_finite(
            est.ekf_predict,
            belief,
            lambda x, u: x,
            vals["q"],
            jnp.zeros(1),
            names=names,
            must_raise=bad,
        )
    elif fn == "update":
        if target in ("delta", "q"):
            bad = False
        fz.assert_named_or_finite(
            est.ekf_update,
            belief,
            lambda x: c @ x,
            vals["r"],
            vals["z"],
            names=names,
            must_raise=bad,
        )
    else:
        if target == "q":
            bad = False
        h = lambda x: c @ x  # noqa: E731
        if fn == "availability":
            call = lambda: est.availability_update(belief, h, vals["r"], vals["z"], vals["delta"])  # noqa: E731
        else:
            call = lambda: est.sequential_update(  # noqa: E731
                belief, [(h, vals["r"], vals["z"], vals["delta"])]
            )
        fz.assert_named_or_finite(call, names=names, must_raise=bad)


@pytest.mark.slow  # CI-path time; the full suite runs it
@given(data=st.data())
def test_particle_filter_and_resampling(fz, data):
    draw = data.draw
    n = draw(st.integers(1, 6))
    lw = draw(fz.float_values((n,), 4.0))
    how = draw(st.sampled_from(("none", "shape", "nan", "posinf", "allneginf", "int", "value")))
    if how == "shape":
        lw = np.zeros(draw(fz.wrong_shapes((n,))))
    elif how == "nan":
        lw[0] = np.nan
    elif how == "posinf":
        lw[-1] = np.inf
    elif how == "allneginf":
        lw[:] = -np.inf
    elif how == "int":
        lw = np.rint(lw).astype(np.int64)
    elif how == "value":
        lw = draw(fz.bad_value())
    bad = how not in ("none", "int")
    scheme = draw(st.sampled_from((*est.particle.SCHEMES, "bogus")))
    key = jax.random.PRNGKey(draw(st.integers(0, 3)))
    names = ("log_weights", "scheme")

    def resample():
        idx = est.resample(key, lw, scheme)
        size = np.shape(lw)[0]
        assert np.asarray(idx).shape == (size,) and np.all((0 <= idx) & (idx < size))
        return idx

    one_d = how == "shape" and np.ndim(lw) == 1 and np.size(lw) > 0  # a valid [N'] vector
    fz.assert_named_or_finite(
        resample, names=names, must_raise=(bad and not one_d) or scheme == "bogus"
    )

    pf = est.particle_filter(lambda k, x, u: x + u, lambda x, z: -jnp.sum((x - z) ** 2))
    particles = jnp.asarray(draw(fz.float_values((n, 2))))
    init_bad = how not in ("none", "int")  # integer log-weights are read as floats
    belief = fz.assert_named_or_finite(
        pf.init, particles, lw if how != "none" else None, names=names, must_raise=init_bad
    )
    if not fz.raised(belief):
        out = pf.update(belief, jnp.zeros(2), jnp.zeros(2), key)
        fz.assert_finite(est.weighted_mean(out))
        ess = est.effective_sample_size(out.log_weights)
        assert 1.0 - 1e-9 <= float(ess) <= n + 1e-9


@given(data=st.data())
def test_information_measures(fz, data):
    draw = data.draw
    n, d = draw(st.integers(1, 5)), draw(st.integers(1, 3))
    w = draw(fz.arrays((n,), 1.0, fix=lambda v: np.abs(v) + 0.1))
    fn = draw(st.sampled_from(("discrete", "kl", "gauss", "gkl", "kde", "binary", "mixed")))
    how = draw(st.sampled_from(("none", "shape", "value", "negative")))

    def maybe(name, value):
        if how == "shape":
            return np.ones(draw(fz.wrong_shapes(np.shape(value))))
        if how == "value":
            return draw(fz.bad_value())
        if how == "negative":
            v = np.array(np.asarray(value, dtype=np.float64), copy=True)
            v.reshape(-1)[0] = -1.0
            return v
        return value

    bad = how != "none"
    if fn == "discrete":
        bad_w = maybe("w", w)
        if how == "shape":  # any non-empty vector is a valid distribution
            bad = not (np.ndim(bad_w) == 1 and np.size(bad_w) > 0)
        fz.assert_named_or_finite(est.discrete_entropy, bad_w, names="weights", must_raise=bad)
    elif fn == "kl":
        fz.assert_named_or_finite(
            est.kl_divergence, w, maybe("q", w), names=("p", "q"), must_raise=bad
        )
    elif fn == "gauss":
        fz.assert_named_or_finite(
            est.gaussian_entropy, maybe("cov", draw(spd(fz, d))), names="cov", must_raise=bad
        )
    elif fn == "gkl":
        m = draw(fz.float_values((d,)))
        fz.assert_named_or_finite(
            est.gaussian_kl,
            m,
            draw(spd(fz, d)),
            maybe("mean1", m),
            draw(spd(fz, d)),
            names=("mean1", "cov0", "cov1"),
            must_raise=bad and how != "negative",
        )
    elif fn == "kde":
        x = draw(fz.float_values((n + 1, d)))
        x[0] += 0.5  # distinct points
        fz.assert_named_or_finite(
            est.kde_entropy, x, None, maybe("bandwidth", 0.5), names="bandwidth", must_raise=bad
        )
    elif fn == "binary":
        p = np.abs(draw(fz.float_values((n,), 1.0)))
        fz.assert_named_or_finite(est.binary_entropy, p, names="p")
    else:
        dims = (0, d)
        x = draw(fz.float_values((n, d)))
        labels = np.asarray(draw(st.lists(st.integers(0, 1), min_size=n, max_size=n)))
        fz.assert_named_or_finite(
            est.mixed_kde_entropy,
            x,
            labels,
            maybe("weights", w),
            dims,
            names="weights",
            must_raise=bad,
        )


@pytest.mark.parametrize("num_iter", [0, -1, 1.5, "3"])
def test_error_state_filter_settings(num_iter):
    with pytest.raises(ValueError, match="`cfg.num_iter`"):
        est.imu_gps_error_state_ekf(est.ImuGpsFilterConfig(num_iter=num_iter))
