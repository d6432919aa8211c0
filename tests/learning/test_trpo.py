"""TRPO's pieces (perceptjax.learning.trpo): conjugate gradient against a dense solve, the
Fisher-vector products against the dense Hessian of the KL, the step's KL against its
closed form for a Gaussian mean, the line search, and bad input."""

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.learning.trpo import conjugate_gradient, gaussian_kl, trpo_step


def test_conjugate_gradient_solves_an_spd_system(rng):
    m = rng.normal(size=(6, 6))
    a = jnp.asarray(m @ m.T + 0.5 * np.eye(6))
    b = jnp.asarray(rng.normal(size=6))
    x = jax.jit(lambda b: conjugate_gradient(lambda v: a @ v, b, 6))(b)
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-8, atol=1e-10)
    # from a zero right-hand side: zero, not NaN (the vanishing-residual guard)
    np.testing.assert_array_equal(conjugate_gradient(lambda v: a @ v, jnp.zeros(6), 6), 0.0)


def test_gaussian_kl_matches_sampling(rng):
    lp, lq = jnp.asarray([0.3, -1.0]), jnp.asarray([0.0, 0.5])
    sp, sq = jnp.asarray([0.5, 1.2]), jnp.asarray([0.8, 0.7])
    x = lp[None] + sp[None] * jnp.asarray(rng.normal(size=(200_000, 2)))

    def log_n(x, m, s):
        return jnp.sum(-0.5 * ((x - m[None]) / s[None]) ** 2 - jnp.log(s)[None] - 0.9189385, -1)

    mc = jnp.mean(log_n(x, lp, sp) - log_n(x, lq, sq))
    np.testing.assert_allclose(gaussian_kl(lp, sp, lq, sq), mc, atol=0.02)
    np.testing.assert_allclose(gaussian_kl(lp, sp, lp, sp), 0.0, atol=1e-12)


def _mean_policy(sigma=0.5, d=3):
    """A Gaussian policy over a mean μ [d] with fixed σ: KL(μ₀ ‖ μ) = |μ − μ₀|² / 2σ², so
    the Fisher matrix is I / σ²."""
    mu0 = jnp.asarray(np.linspace(-0.5, 0.5, d))

    def kl(mu):
        return gaussian_kl(mu0, jnp.full(d, sigma), mu, jnp.full(d, sigma))

    return mu0, kl


def test_step_is_the_natural_gradient_with_the_closed_form_kl():
    sigma, delta, c = 0.5, 0.01, 0.1
    mu0, kl = _mean_policy(sigma)
    g = jnp.asarray([1.0, -2.0, 0.5])
    new, info = jax.jit(lambda p: trpo_step(lambda m: g @ m, kl, p, delta, 10, c))(mu0)
    step = new - mu0
    # direction (F + cI)⁻¹ g ∝ g; KL of the full step a δ / (a + c) with a = 1 / σ²
    np.testing.assert_allclose(step / jnp.linalg.norm(step), g / jnp.linalg.norm(g), atol=1e-10)
    a = 1.0 / sigma**2
    np.testing.assert_allclose(info.kl, a * delta / (a + c), rtol=1e-8)
    np.testing.assert_allclose(kl(new), info.kl, rtol=1e-12)
    assert info.step_fraction == 1.0
    np.testing.assert_allclose(info.gain, g @ step, rtol=1e-10)
    np.testing.assert_allclose(info.expected_gain, info.gain, rtol=1e-10)


def test_fisher_products_match_the_dense_kl_hessian(rng):
    """A linear-Gaussian policy (mean W x, log σ per action) over 20 states: the CG
    direction with P iterations equals (H + cI)⁻¹ g for H the dense Hessian of the KL."""
    x = jnp.asarray(rng.normal(size=(20, 3)))
    w0 = jnp.asarray(rng.normal(size=(2, 3)) * 0.3)
    p0 = {"w": w0, "log_std": jnp.asarray([-0.3, 0.2])}
    adv = jnp.asarray(rng.normal(size=20))
    act = jnp.asarray(rng.normal(size=(20, 2)))

    def dist(p):
        return x @ p["w"].T, jnp.broadcast_to(jnp.exp(p["log_std"]), (20, 2))

    m0, s0 = dist(p0)

    def kl(p):
        m, s = dist(p)
        return jnp.mean(gaussian_kl(m0, s0, m, s))

    def log_prob(p):
        m, s = dist(p)
        return jnp.sum(-0.5 * ((act - m) / s) ** 2 - jnp.log(s), -1)

    def surrogate(p):
        return jnp.mean(jnp.exp(log_prob(p) - log_prob(p0)) * adv)

    flat, unravel = jax.flatten_util.ravel_pytree(p0)
    n = flat.shape[0]
    c, delta = 0.1, 0.01
    h = jax.hessian(lambda f: kl(unravel(f)))(flat)
    g = jax.grad(lambda f: surrogate(unravel(f)))(flat)
    d = np.linalg.solve(h + c * np.eye(n), g)
    full = d * np.sqrt(delta / (0.5 * d @ (h + c * np.eye(n)) @ d))
    new, info = jax.jit(lambda p: trpo_step(surrogate, kl, p, delta, cg_iterations=n, damping=c))(
        p0
    )
    step = jax.flatten_util.ravel_pytree(new)[0] - flat
    # n CG iterations solve the n x n system exactly in exact arithmetic; in float64 the
    # residual leaves norm-wise errors up to a few 1e-5 on some draws
    ref = full * info.step_fraction
    assert np.linalg.norm(step - ref) <= 1e-4 * np.linalg.norm(ref)
    assert info.step_fraction > 0 and info.gain > 0
    assert info.kl <= 1.5 * delta


def test_line_search_backtracks_and_rejects():
    mu0, kl = _mean_policy()
    g = jnp.asarray([1.0, 0.0, 0.0])
    # a surrogate that falls beyond a short distance along g: the full step is refused and
    # a shorter one taken
    curved = lambda m: g @ (m - mu0) - 200.0 * jnp.sum((m - mu0) ** 2)  # noqa: E731
    new, info = trpo_step(curved, kl, mu0, 0.01)
    assert 0.0 < info.step_fraction < 1.0
    assert info.gain > 0 and curved(new) > curved(mu0)
    # no ascent direction at all: the old parameters, exactly, and finite diagnostics
    flat = lambda m: -jnp.sum((m - mu0) ** 2)  # noqa: E731
    new, info = trpo_step(flat, kl, mu0, 0.01)
    np.testing.assert_array_equal(new, mu0)
    assert info.step_fraction == 0.0 and info.kl == 0.0
    assert all(np.isfinite(np.asarray(v)) for v in info)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"max_kl": 0.0}, "max_kl"),
        ({"damping": -1.0}, "damping"),
        ({"backtracks": 0}, "backtracks"),
    ],
)
def test_bad_input(kwargs, name):
    mu0, kl = _mean_policy()
    with pytest.raises(ValueError, match=name):
        trpo_step(lambda m: jnp.sum(m), kl, mu0, **kwargs)
    with pytest.raises(ValueError, match="iterations"):
        conjugate_gradient(lambda v: v, mu0, 0)
