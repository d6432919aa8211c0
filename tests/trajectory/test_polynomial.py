import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.trajectory import (
    coefficients,
    constrained_space,
    constraint_residual,
    evaluate,
    fit_to_samples,
    minimum_snap,
    snap_cost_matrix,
)

KNOTS = np.array([0.0, 1.5, 3.0, 4.0, 6.0])  # pieces longer than 1 s -> time scaling


def rest_to_rest(k=2, degree=7, continuity=4, waypoints=None, knots=KNOTS):
    start = np.zeros((k, 3))
    end = np.zeros((k, 3))
    end[:, 0] = 1.0
    return constrained_space(knots, degree, k, continuity, start, end, waypoints)


def test_null_space_dimension_and_orthonormal_basis():
    sp = rest_to_rest()
    q, d, r = 4, 7, 4
    expected = q * (d + 1) - (q - 1) * (r + 1) - 2 * 3
    assert sp.param_sizes == (expected, expected)
    assert sp.alpha == 2.0
    for b in sp.bases:
        np.testing.assert_allclose(b.T @ b, np.eye(b.shape[1]), atol=1e-12)


def test_constraints_hold_for_any_weights(rng, variant):
    sp = rest_to_rest(waypoints={2: np.array([0.3, -0.7])})
    for _ in range(3):
        lam = jnp.asarray(rng.normal(size=sp.num_params) * 10.0)
        assert constraint_residual(sp, lam) < 1e-8
    c = variant(lambda lam: coefficients(sp, lam))(lam)
    chex.assert_shape(c, (2, 4, 8))
    y = evaluate(sp, c, np.array([0.0, 3.0, 6.0]), 2)
    chex.assert_shape(y, (3, 3, 2))
    np.testing.assert_allclose(y[0, 1], [0.3, -0.7], atol=1e-9)  # waypoint at knot 2
    np.testing.assert_allclose(y[:, 0], np.zeros((3, 2)), atol=1e-9)  # rest at start
    np.testing.assert_allclose(y[0, 2], [1.0, 1.0], atol=1e-9)


def test_evaluate_derivatives_match_finite_differences(rng):
    sp = rest_to_rest()
    c = coefficients(sp, jnp.asarray(rng.normal(size=sp.num_params)))
    t = np.array([0.4, 2.2, 3.7, 5.1])
    h = 1e-5
    y = evaluate(sp, c, t, 3)
    yp, ym = evaluate(sp, c, t + h, 3), evaluate(sp, c, t - h, 3)
    np.testing.assert_allclose((yp[:-1] - ym[:-1]) / (2 * h), y[1:], rtol=1e-6, atol=1e-6)


def test_continuity_at_knots(rng):
    sp = rest_to_rest(continuity=3)
    c = coefficients(sp, jnp.asarray(rng.normal(size=sp.num_params)))
    for tk in sp.knots[1:-1]:
        left = evaluate(sp, c, np.array([tk - 1e-9]), 4)[:4, 0]
        right = evaluate(sp, c, np.array([tk]), 4)[:4, 0]
        np.testing.assert_allclose(left, right, atol=1e-6)


def test_snap_cost_matrix_matches_quadrature(rng):
    sp = rest_to_rest(k=1)
    lam = rng.normal(size=sp.num_params)
    coeffs = np.asarray(coefficients(sp, jnp.asarray(lam)))[0].reshape(-1)
    t = np.linspace(0.0, 6.0, 60001)
    snap = np.asarray(evaluate(sp, jnp.asarray(coeffs.reshape(1, 4, 8)), t, 4))[4, :, 0]
    quad = np.trapezoid(snap**2, t)
    np.testing.assert_allclose(coeffs @ snap_cost_matrix(sp) @ coeffs, quad, rtol=1e-4)


def test_minimum_snap_is_optimal_and_feasible(rng):
    sp = rest_to_rest(waypoints={1: np.array([0.5, 0.2]), 3: np.array([0.1, 0.9])})
    lam = minimum_snap(sp, outputs=(0, 1))
    assert constraint_residual(sp, jnp.asarray(lam)) < 1e-8
    qm = snap_cost_matrix(sp)
    full = np.asarray(sp.block_basis)

    def cost(lam):
        c = full @ lam + sp.particular.reshape(-1)
        n = qm.shape[0]
        return sum(c[i * n : (i + 1) * n] @ qm @ c[i * n : (i + 1) * n] for i in range(2))

    base = cost(lam)
    for _ in range(5):
        assert cost(lam + 1e-2 * rng.normal(size=lam.size)) > base


def test_fit_to_samples_reproduces_a_member_of_the_space(rng):
    sp = rest_to_rest()
    lam = rng.normal(size=sp.num_params)
    t = np.linspace(0.0, 6.0, 200)
    y = np.asarray(evaluate(sp, coefficients(sp, jnp.asarray(lam)), t, 0))[0]
    np.testing.assert_allclose(fit_to_samples(sp, t, y), lam, atol=1e-8)


def test_vmap_over_weights(rng):
    sp = rest_to_rest()
    lams = jnp.asarray(rng.normal(size=(5, sp.num_params)))
    out = jax.jit(jax.vmap(lambda lam: evaluate(sp, coefficients(sp, lam), KNOTS, 1)))(lams)
    chex.assert_shape(out, (5, 2, KNOTS.size, 2))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(knots=[0.0, 1.0, 1.0]), "knots"),
        (dict(degree=-1), "degree"),
        (dict(continuity=7), "continuity"),
        (dict(start=np.zeros((3, 2))), "start"),
        (dict(waypoints={0: np.zeros(2)}), "waypoints"),
        (dict(waypoints={1: np.zeros(3)}), "waypoints"),
    ],
)
def test_bad_input_names_the_argument(kwargs, match):
    args = dict(knots=KNOTS, degree=7, num_outputs=2, continuity=4)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        constrained_space(**args)


def test_bad_weights_shape():
    sp = rest_to_rest()
    with pytest.raises(ValueError, match="lam"):
        coefficients(sp, jnp.zeros(sp.num_params + 1))
