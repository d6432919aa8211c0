import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.core.belief import GaussianBelief
from perceptjax.estimation import (
    ImuGpsFilterConfig,
    ekf_update,
    extended_kalman_filter,
    imu_gps_error_state_ekf,
    kalman_filter,
    run_filter,
)

DT = 0.1
A = np.array([[1.0, DT, 0.0], [0.0, 1.0, DT], [0.0, 0.0, 0.95]])
B = np.array([[0.0], [0.0], [DT]])
C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
Q = 0.01 * np.eye(3)
R = np.diag([0.2, 0.5])


@pytest.fixture(scope="module")
def linear_data():
    r = np.random.default_rng(1)
    t = 40
    x = np.zeros(3)
    us, zs = r.normal(size=(t, 1)), []
    for k in range(t):
        x = A @ x + B @ us[k] + r.multivariate_normal(np.zeros(3), Q)
        zs.append(C @ x + r.multivariate_normal(np.zeros(2), R))
    masks = r.random((t, 2)) > 0.3
    return jnp.asarray(us), jnp.asarray(np.stack(zs)), jnp.asarray(masks)


def ekf_and_kf(num_iter=1):
    f = lambda x, u: jnp.asarray(A) @ x + jnp.asarray(B) @ u  # noqa: E731
    h = lambda x: jnp.asarray(C) @ x  # noqa: E731
    return extended_kalman_filter(f, h, Q, R, num_iter), kalman_filter(A, B, C, Q, R)


@pytest.mark.parametrize("use_masks", [False, True])
def test_ekf_equals_kalman_filter_on_linear_system(linear_data, use_masks, variant):
    us, zs, masks = linear_data
    masks = masks if use_masks else None
    ekf, kf = ekf_and_kf()
    b0 = ekf.init(jnp.ones(3), 2.0 * jnp.eye(3))
    run = variant(lambda f, b, u, z, m: run_filter(f, b, u, z, m), static_argnums=0)
    h_e = run(ekf, b0, us, zs, masks)
    h_k = run(kf, b0, us, zs, masks)
    chex.assert_shape((h_e.means, h_e.covs), ((40, 3), (40, 3, 3)))
    np.testing.assert_allclose(h_e.means, h_k.means, atol=1e-10)
    np.testing.assert_allclose(h_e.covs, h_k.covs, atol=1e-10)


def test_iterated_update_is_exact_on_linear_measurements(linear_data):
    _, zs, _ = linear_data
    b = GaussianBelief(jnp.zeros(3), jnp.eye(3))
    h = lambda x: jnp.asarray(C) @ x  # noqa: E731
    one = ekf_update(b, h, jnp.asarray(R), zs[0], num_iter=1)
    three = ekf_update(b, h, jnp.asarray(R), zs[0], num_iter=3)
    np.testing.assert_allclose(one.mean, three.mean, atol=1e-12)
    np.testing.assert_allclose(one.cov, three.cov, atol=1e-12)


def test_all_false_mask_leaves_the_belief_unchanged(linear_data):
    _, zs, _ = linear_data
    b = GaussianBelief(jnp.asarray([0.3, -0.1, 2.0]), jnp.diag(jnp.asarray([1.0, 2.0, 3.0])))
    out = jax.jit(
        lambda b, z: ekf_update(
            b, lambda x: jnp.asarray(C) @ x, jnp.asarray(R), z, jnp.zeros(2, bool)
        )
    )(b, zs[0])
    np.testing.assert_allclose(out.mean, b.mean, atol=1e-14)
    np.testing.assert_allclose(out.cov, b.cov, atol=1e-14)


def test_iterated_ekf_improves_on_a_nonlinear_range_measurement():
    """Iterating the linearisation reaches the MAP of a range measurement more closely:
    the posterior-mode residual of the Gauss-Newton objective decreases."""
    prior = GaussianBelief(jnp.asarray([1.0, 0.2]), jnp.diag(jnp.asarray([0.05, 1.0])))
    r = jnp.asarray([[0.01]])
    h = lambda x: jnp.linalg.norm(x)[None]  # noqa: E731
    z = jnp.asarray([2.5])

    def neg_log_post(x):
        d = x - prior.mean
        e = z - h(x)
        return d @ jnp.linalg.solve(prior.cov, d) + e @ jnp.linalg.solve(r, e)

    costs = [float(neg_log_post(ekf_update(prior, h, r, z, num_iter=n).mean)) for n in (1, 5)]
    assert costs[1] < costs[0]


def test_bad_inputs_name_the_argument():
    ekf, _ = ekf_and_kf()
    b = ekf.init(jnp.zeros(3), jnp.eye(3))
    with pytest.raises(ValueError, match="z_t"):
        ekf.update(b, jnp.zeros(1), jnp.zeros(3))
    with pytest.raises(ValueError, match="num_iter"):
        ekf_update(b, lambda x: x, jnp.eye(3), jnp.zeros(3), num_iter=0)
    with pytest.raises(ValueError, match="q"):
        extended_kalman_filter(lambda x, u: x, lambda x: x, jnp.zeros((3, 2)), jnp.eye(3))
    with pytest.raises(ValueError, match="us"):
        run_filter(ekf, b, jnp.zeros((4, 1)), jnp.zeros((5, 2)))
    filt = imu_gps_error_state_ekf(ImuGpsFilterConfig())
    with pytest.raises(ValueError, match="belief.cov"):
        filt.update(GaussianBelief(jnp.zeros(19), jnp.eye(19)), jnp.zeros((2, 6)), jnp.zeros(3))
    with pytest.raises(ValueError, match="u_t"):
        filt.update(GaussianBelief(jnp.zeros(19), jnp.eye(18)), jnp.zeros(6), jnp.zeros(3))
    with pytest.raises(ValueError, match="num_iter"):
        imu_gps_error_state_ekf(ImuGpsFilterConfig(num_iter=0))


def test_vmap_over_monte_carlo_runs_matches_a_loop(linear_data):
    us, zs, _ = linear_data
    ekf, _ = ekf_and_kf()
    b0 = ekf.init(jnp.zeros(3), jnp.eye(3))
    zs_batch = jnp.stack([zs, zs + 0.1, zs - 0.3])
    batched = jax.jit(jax.vmap(lambda z: run_filter(ekf, b0, us, z).means))(zs_batch)
    chex.assert_shape(batched, (3, 40, 3))
    for i in range(3):
        np.testing.assert_allclose(
            batched[i], run_filter(ekf, b0, us, zs_batch[i]).means, atol=1e-12
        )


@pytest.mark.parametrize("num_iter", [1, 3])
def test_state_space_gain_equals_the_textbook_update(num_iter):
    # p = 7 rows > n = 3 states with a constant diagonal R: the update forms the gain in
    # state space; passing R as a traced argument takes the textbook p × p path instead
    r_ = np.random.default_rng(4)
    a = r_.normal(size=(7, 3))

    def h(x):
        return a @ x + 0.1 * jnp.sin(x).sum() * jnp.ones(7)

    cov = jnp.asarray(np.cov(r_.normal(size=(3, 10))))
    belief = GaussianBelief(jnp.asarray(r_.normal(size=3)), cov)
    r = jnp.diag(jnp.asarray(r_.uniform(0.1, 2.0, 7)))
    z = jnp.asarray(r_.normal(size=7))
    mask = jnp.asarray([True, False, True, True, False, True, True])
    for m in (None, mask):
        fast = ekf_update(belief, h, r, z, m, num_iter)
        slow = jax.jit(lambda r, m=m: ekf_update(belief, h, r, z, m, num_iter))(r)
        np.testing.assert_allclose(fast.mean, slow.mean, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(fast.cov, slow.cov, rtol=1e-10, atol=1e-12)
    # an absent row changes nothing: dropping rows 1 and 4 equals masking them
    keep = np.flatnonzero(np.asarray(mask))
    dropped = ekf_update(belief, lambda x: h(x)[keep], r[np.ix_(keep, keep)], z[keep],
                         None, num_iter)  # fmt: skip
    masked = ekf_update(belief, h, r, z, mask, num_iter)
    np.testing.assert_allclose(masked.mean, dropped.mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(masked.cov, dropped.cov, rtol=1e-10, atol=1e-12)


def test_float32_inputs_give_a_float32_filter_that_agrees_with_float64(linear_data):
    # the filter follows its inputs' dtype (x64 is on in the tests): float32 noises, belief
    # and data run in float32 and match the float64 run to float32 precision
    us, zs, masks = linear_data
    f32 = jnp.float32
    cast = lambda a: jnp.asarray(a, f32)  # noqa: E731
    ekf32 = extended_kalman_filter(
        lambda x, u: cast(A) @ x + cast(B) @ u, lambda x: cast(C) @ x, cast(Q), cast(R)
    )
    ekf64, _ = ekf_and_kf()
    h32 = jax.jit(run_filter, static_argnums=0)(
        ekf32, ekf32.init(jnp.ones(3, f32), 2.0 * jnp.eye(3, dtype=f32)), cast(us), cast(zs),
        masks,
    )  # fmt: skip
    h64 = run_filter(ekf64, ekf64.init(jnp.ones(3), 2.0 * jnp.eye(3)), us, zs, masks)
    assert h32.means.dtype == f32 and h32.covs.dtype == f32
    np.testing.assert_allclose(h32.means, h64.means, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(h32.covs, h64.covs, rtol=1e-4, atol=1e-6)
