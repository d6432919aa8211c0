"""LQR-FLM: reduction to discrete LQR, the η → ∞ limit, KL satisfaction (spec A1, A2)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.control import cost as cst
from perceptjax.control import lqr_flm as lf
from perceptjax.control import tvlg


def _samples_expansion(lq, N=8):
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.standard_normal((N, lq.T, lq.n)))
    u = jnp.asarray(rng.standard_normal((N, lq.T, lq.m)))
    return cst.quadratize(lq.cost, x, u)


def test_small_eta_gives_discrete_lqr_gains(lq, variant):
    cexp = _samples_expansion(lq)
    ref = tvlg.init_policy(lq.T, lq.n, lq.m, sigma0=1.0)
    res = variant(lf.backward_pass)(lq.dynamics(), cexp, ref, jnp.full(lq.T, 1e-8))
    expected = lq.lqr_gains()
    chex.assert_shape(res.policy.K, (lq.T, lq.m, lq.n))
    rel = np.linalg.norm(np.asarray(res.policy.K) - expected) / np.linalg.norm(expected)
    assert rel < 1e-6
    # Quadratic cost without linear terms and no bias: the feed-forward term vanishes.
    np.testing.assert_allclose(res.policy.k, 0.0, atol=1e-7)


def test_huge_eta_returns_reference_policy(lq):
    cexp = _samples_expansion(lq)
    rng = np.random.default_rng(1)
    ref = tvlg.make_policy(
        jnp.asarray(0.3 * rng.standard_normal((lq.T, lq.m, lq.n))),
        jnp.asarray(rng.standard_normal((lq.T, lq.m))),
        jnp.broadcast_to(jnp.diag(jnp.array([0.4, 0.9])), (lq.T, lq.m, lq.m)),
    )
    res = lf.backward_pass(lq.dynamics(), cexp, ref, jnp.full(lq.T, 1e16))
    np.testing.assert_allclose(res.policy.K, ref.K, atol=1e-9)
    np.testing.assert_allclose(res.policy.k, ref.k, atol=1e-9)
    np.testing.assert_allclose(res.policy.cov, ref.cov, atol=1e-9)


def test_non_pd_factor_raises_eta_instead_of_nan(lq):
    # A concave cost in u makes Q_uu/η + Σ̄⁻¹ indefinite for small η.
    concave = cst.ExactCost(lambda x, u, t: 0.5 * x @ x - 5.0 * u @ u)
    cexp = cst.quadratize(concave, jnp.zeros((2, lq.T, lq.n)), jnp.zeros((2, lq.T, lq.m)))
    ref = tvlg.init_policy(lq.T, lq.n, lq.m, sigma0=1.0)
    res = lf.backward_pass(lq.dynamics(), cexp, ref, jnp.full(lq.T, 1e-3))
    assert np.all(np.isfinite(np.asarray(res.policy.chol)))
    assert np.all(np.asarray(res.eta) > 1e-3)


def test_dual_descent_meets_every_kl_bound(lq):
    cexp = _samples_expansion(lq)
    ref = tvlg.init_policy(lq.T, lq.n, lq.m, sigma0=0.5)
    eps = jnp.linspace(0.4, 0.2, lq.T)
    res = jax.jit(lf.lqr_flm)(lq.dynamics(), cexp, ref, eps)
    assert bool(res.converged)
    kl = np.asarray(res.kl)
    eta = np.asarray(res.eta)
    interior = (eta > lf.ETA_MIN * 1.01) & (eta < lf.ETA_MAX * 0.99)
    assert interior.any()
    assert np.all(np.abs(kl - eps)[interior] <= 0.1 * np.asarray(eps)[interior])
    for S in (res.policy.cov,):
        np.testing.assert_allclose(S, np.swapaxes(S, -1, -2), atol=1e-12)
        assert np.all(np.linalg.eigvalsh(np.asarray(S)) > 0)
    # The KL the dual reports is the one the forward pass computes.
    np.testing.assert_allclose(kl, lf.kl_of(res.policy, ref, lq.dynamics()), rtol=1e-10)


def test_vmap_over_conditions(lq):
    cexp = _samples_expansion(lq)
    ref = tvlg.init_policy(lq.T, lq.n, lq.m, sigma0=0.5)
    dyn = lq.dynamics()
    dyns = jax.tree.map(lambda a: jnp.stack([a, a]), dyn)
    dyns = dyns._replace(x0_mean=jnp.stack([dyn.x0_mean, -dyn.x0_mean]))
    out = jax.vmap(lambda d: lf.lqr_flm(d, cexp, ref, 0.3))(dyns)
    chex.assert_shape(out.policy.K, (2, lq.T, lq.m, lq.n))
    assert np.all(np.asarray(out.converged))


def test_policy_shape_errors():
    with pytest.raises(ValueError, match="`k` must have shape"):
        tvlg.make_policy(jnp.zeros((4, 2, 3)), jnp.zeros((4, 3)), jnp.zeros((4, 2, 2)))
    with pytest.raises(ValueError, match="sigma0"):
        tvlg.init_policy(4, 3, 2, sigma0=-1.0)


def test_exploding_fitted_dynamics_give_a_finite_policy_not_nan(lq):
    # A fitted model that multiplies the state by 1e40 per step from t = 6 on (where the
    # cost is zero, so the backward pass stays finite) makes the forward state marginals
    # overflow: there K_t = K̄_t and the KL's (K − K̄) Σ_x (K − K̄)ᵀ term is 0 · inf = NaN for
    # every η. The dual must read that as "too far" (η up, towards p̄), not propagate NaN.
    dyn = lq.dynamics()
    late = jnp.arange(lq.T - 1)[:, None, None] >= 6
    dyn = dyn._replace(fxu=dyn.fxu.at[:, :, : lq.n].multiply(jnp.where(late, 1e40, 1.0)))
    early = cst.ExactCost(lambda x, u, t: jnp.where(t < 6, 0.5, 0.0) * (x @ x + u @ u))
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.standard_normal((8, lq.T, lq.n)))
    u = jnp.asarray(rng.standard_normal((8, lq.T, lq.m)))
    cexp = cst.quadratize(early, x, u)
    ref = tvlg.init_policy(lq.T, lq.n, lq.m, sigma0=0.5)
    kl = lf.kl_of(lf.backward_pass(dyn, cexp, ref, jnp.ones(lq.T)).policy, ref, dyn)
    assert np.isnan(np.asarray(kl)).any()  # the case is real
    res = jax.jit(lf.lqr_flm)(dyn, cexp, ref, jnp.full(lq.T, 0.2))
    for a in (res.policy.K, res.policy.k, res.policy.chol, res.eta):
        assert np.all(np.isfinite(np.asarray(a)))
    assert not np.isnan(np.asarray(res.kl)).any()
    # Where the model is sound (t < 6) the step still meets its bound.
    ok = np.abs(np.asarray(res.kl)[:6] - 0.2) <= 0.02
    assert ok.all()
