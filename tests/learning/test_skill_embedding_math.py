"""The mathematics of the skill-embedding learner (spec ch. 8 §3.2, §3.3, §5.2, §5.3;
component checks A1–A4): Theorem 2 and the policy-entropy bound (8.2) on discrete joints,
the Retrace recursion against an independent closed form, reparameterised (SVG) against
score-function gradients for the Gaussian and binary-Concrete embeddings, the Concrete
density, closed-form entropies and KLs, and the named errors of bad settings."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst

from perceptjax.estimation import information as info
from perceptjax.io.config import ConfigError, parse_config
from perceptjax.learning import embedding_dists as dist
from perceptjax.learning.embedding_study import PointMassStudyConfig
from perceptjax.learning.skill_embedding import (
    EmbeddingConfig,
    embedding_distribution,
    embedding_kl,
    retrace_targets,
    skill_embedding_learner,
)

M = 200_000  # Monte-Carlo samples of the A3/A4 estimates
Z_TOL = 4.0  # standard errors


def _softmax_rows(x):
    e = np.exp(x - x.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def _mc(samples):
    """Mean and standard error over the leading axis."""
    s = np.asarray(samples)
    return s.mean(axis=0), s.std(axis=0, ddof=1) / math.sqrt(s.shape[0])


def _assert_within(est, se, want, what):
    est, se, want = np.asarray(est), np.asarray(se), np.asarray(want)
    assert np.all(np.abs(est - want) <= Z_TOL * se + 1e-12), (what, est, want, se)


# ---------------------------------------------------------------------------------------
# A1: Theorem 2 (A.2) and the policy-entropy bound (8.2)


def _theorem2_terms(p, q):
    """H(p(x)), the bound Σ p(x,z) log(q(z|x)/p(x,z)) and E_x KL(p(z|x) ‖ q(z|x))."""
    px = p.sum(axis=1)
    h = float(info.discrete_entropy(jnp.asarray(px)))
    bound = float(np.sum(p * np.log(q / p)))
    post = p / px[:, None]
    gap = sum(
        px[x] * float(info.kl_divergence(jnp.asarray(post[x]), jnp.asarray(q[x])))
        for x in range(p.shape[0])
    )
    return h, bound, gap


def test_theorem2_bound_holds_and_gap_is_expected_kl():
    rng = np.random.default_rng(10)
    for _ in range(20):
        p = rng.dirichlet(np.full(20, 0.7)).reshape(5, 4) + 1e-12
        p = p / p.sum()
        q = _softmax_rows(rng.normal(scale=2.0, size=(5, 4)))
        h, bound, gap = _theorem2_terms(p, q)
        assert bound <= h + 1e-12
        assert gap > 1e-6  # a random q is not the posterior
        np.testing.assert_allclose(h - bound, gap, rtol=1e-9, atol=1e-12)


def test_theorem2_is_tight_at_the_posterior():
    rng = np.random.default_rng(11)
    for _ in range(10):
        p = rng.dirichlet(np.ones(20)).reshape(5, 4)
        q = p / p.sum(axis=1, keepdims=True)
        h, bound, gap = _theorem2_terms(p, q)
        assert abs(h - bound) < 1e-6
        assert abs(gap) < 1e-9


def _policy_bound(pi, pz, q_post):
    """(8.2) on π(a|z) [Z, A], p(z) [Z], q(z|a) [A, Z]: (H[π(a)], −CE + H[p(z)] + E_z H[π])."""
    joint = pz[:, None] * pi  # p(z, a) [Z, A]
    h_marg = float(info.discrete_entropy(jnp.asarray(joint.sum(axis=0))))
    neg_ce = float(np.sum(joint * np.log(q_post.T)))  # E_{π(a,z)} log q(z|a)
    h_z = float(info.discrete_entropy(jnp.asarray(pz)))
    e_h_pi = sum(pz[k] * float(info.discrete_entropy(jnp.asarray(pi[k]))) for k in range(len(pz)))
    return h_marg, neg_ce + h_z + e_h_pi


def test_policy_entropy_bound_8_2():
    rng = np.random.default_rng(12)
    for _ in range(20):
        n_z, n_a = 4, 6
        pi = _softmax_rows(rng.normal(scale=1.5, size=(n_z, n_a)))
        pz = rng.dirichlet(np.ones(n_z))
        q_rand = _softmax_rows(rng.normal(size=(n_a, n_z)))
        h, rhs = _policy_bound(pi, pz, q_rand)
        assert rhs < h - 1e-6
        # it is Theorem 2 with x = a: the same bound, term by term
        joint_az = (pz[:, None] * pi).T  # p(a, z) [A, Z]
        _, bound, gap = _theorem2_terms(joint_az, q_rand)
        np.testing.assert_allclose(rhs, bound, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(h - rhs, gap, rtol=1e-9, atol=1e-12)
        posterior = joint_az / joint_az.sum(axis=1, keepdims=True)  # p(z | a)
        h2, rhs_post = _policy_bound(pi, pz, posterior)
        assert abs(h2 - rhs_post) < 1e-6


# ---------------------------------------------------------------------------------------
# A2: Retrace (8.5)


def _retrace_closed_form(r, q, v, c, disc, cut=None):
    """G_i = Q'_i + Σ_{j≥i} (Π_{k=i}^{j−1} γ_k c_{k+1} [no cut at k]) δ_j, loop by loop."""
    r, q, v, c, disc = (np.asarray(x, np.float64) for x in (r, q, v, c, disc))
    cut = np.zeros(r.shape, bool) if cut is None else np.asarray(cut)
    out = np.zeros_like(r)
    n = r.shape[-1]
    for idx in np.ndindex(r.shape[:-1]):
        delta = r[idx] + disc[idx] * v[idx] - q[idx]
        for i in range(n):
            g, w = q[idx][i], 1.0
            for j in range(i, n):
                g += w * delta[j]
                w *= disc[idx][j] * c[idx][j + 1] * (not cut[idx][j]) if j + 1 < n else 0.0
            out[idx + (i,)] = g
    return out


def _random_snippet(rng, shape):
    r = rng.normal(size=shape)
    q = rng.normal(size=shape)
    v = rng.normal(size=shape)
    c = rng.uniform(0.0, 1.0, size=shape)
    return r, q, v, c


def test_retrace_without_trace_is_one_step_target():
    rng = np.random.default_rng(20)
    r, q, v, _ = _random_snippet(rng, (4, 6))
    disc = np.full((4, 6), 0.9)
    g = retrace_targets(*map(jnp.asarray, (r, q, v, np.zeros((4, 6)), disc)))
    np.testing.assert_allclose(np.asarray(g), r + 0.9 * v, rtol=1e-12, atol=1e-12)


def test_retrace_full_trace_zero_critic_is_discounted_reward_sum():
    rng = np.random.default_rng(21)
    n, gamma = 7, 0.95
    r = rng.normal(size=(3, n))
    zeros = np.zeros((3, n))
    g = retrace_targets(
        jnp.asarray(r),
        jnp.asarray(zeros),
        jnp.asarray(zeros),
        jnp.ones((3, n)),
        jnp.full((3, n), gamma),
    )
    want = np.stack(
        [sum(gamma ** (j - i) * r[:, j] for j in range(i, n)) for i in range(n)], axis=-1
    )
    np.testing.assert_allclose(np.asarray(g), want, rtol=1e-12, atol=1e-12)


def test_retrace_recursion_matches_closed_form():
    rng = np.random.default_rng(22)
    shape = (4, 6)
    r, q, v, c = _random_snippet(rng, shape)
    g = retrace_targets(*map(jnp.asarray, (r, q, v, c, np.full(shape, 0.97))))
    np.testing.assert_allclose(
        np.asarray(g), _retrace_closed_form(r, q, v, c, np.full(shape, 0.97)), atol=1e-6
    )
    # per-step discounts (terminals inside the snippet: γ_j = 0) and episode cuts
    disc = 0.97 * (rng.uniform(size=shape) > 0.2)
    cut = rng.uniform(size=shape) < 0.25
    g = retrace_targets(*map(jnp.asarray, (r, q, v, c, disc, cut)))
    np.testing.assert_allclose(
        np.asarray(g), _retrace_closed_form(r, q, v, c, disc, cut), atol=1e-6
    )
    # c_0 is never used
    c2 = c.copy()
    c2[..., 0] = rng.uniform(size=shape[:-1])
    g2 = retrace_targets(*map(jnp.asarray, (r, q, v, c2, disc, cut)))
    np.testing.assert_array_equal(np.asarray(g2), np.asarray(g))


def test_retrace_cut_isolates_the_earlier_steps():
    rng = np.random.default_rng(23)
    n, j = 8, 3
    r, q, v, c = _random_snippet(rng, (2, n))
    disc = np.full((2, n), 0.9)
    cut = np.zeros((2, n), bool)
    cut[:, j] = True
    g = np.asarray(retrace_targets(*map(jnp.asarray, (r, q, v, c, disc, cut))))
    # everything after step j changes (V_j, the bootstrap at the cut, is kept)
    r2, q2, v2, c2, d2 = r.copy(), q.copy(), v.copy(), c.copy(), disc.copy()
    tail = (2, n - j - 1)
    for x in (r2, q2, v2):
        x[:, j + 1 :] = rng.normal(size=tail)
    c2[:, j + 1 :] = rng.uniform(size=tail)
    d2[:, j + 1 :] = 0.5
    g2 = np.asarray(retrace_targets(*map(jnp.asarray, (r2, q2, v2, c2, d2, cut))))
    np.testing.assert_allclose(g2[:, : j + 1], g[:, : j + 1], rtol=0, atol=1e-13)
    assert np.all(np.abs(g2[:, j + 1 :] - g[:, j + 1 :]) > 1e-6)
    np.testing.assert_allclose(g[:, j], r[:, j] + 0.9 * v[:, j], atol=1e-13)


def test_retrace_batch_dims(variant):
    rng = np.random.default_rng(24)
    shape = (3, 2, 5)
    r, q, v, c = _random_snippet(rng, shape)
    disc = 0.9 * (rng.uniform(size=shape) > 0.1)
    cut = rng.uniform(size=shape) < 0.2
    g = variant(retrace_targets)(*map(jnp.asarray, (r, q, v, c, disc, cut)))
    assert g.shape == shape
    np.testing.assert_allclose(
        np.asarray(g), _retrace_closed_form(r, q, v, c, disc, cut), atol=1e-6
    )
    flat = retrace_targets(*(jnp.asarray(x).reshape(6, 5) for x in (r, q, v, c, disc, cut)))
    np.testing.assert_allclose(np.asarray(g).reshape(6, 5), np.asarray(flat), atol=1e-12)


def _truncated_weight(log_ratio):
    """c_k as the learner forms it (skill_embedding_learner.grad_step)."""
    return jnp.minimum(1.0, jnp.exp(jnp.minimum(log_ratio, 0.0)))


@settings(max_examples=50, deadline=None)
@given(hst.lists(hst.floats(-1e4, 1e4, allow_nan=False), min_size=1, max_size=16))
def test_truncated_weights_lie_in_unit_interval(log_ratios):
    lr = jnp.asarray(log_ratios, jnp.float32)
    c = np.asarray(_truncated_weight(lr))
    assert np.all(np.isfinite(c)) and np.all(c >= 0.0) and np.all(c <= 1.0)
    np.testing.assert_allclose(
        c,
        np.minimum(1.0, np.exp(np.minimum(np.asarray(lr, np.float64), 0.0))),
        rtol=1e-5,  # float32 exp, compared on the same float32-rounded inputs
        atol=1e-37,
    )


def test_truncated_weights_from_real_log_densities():
    """c_k from the learner's own densities (policy Gaussian × Concrete embedding) against
    a random behaviour: in [0, 1], and exactly 1 when the behaviour is the current policy."""
    rng = np.random.default_rng(25)
    shape = (64, 2)
    mu, ls, mu_b, ls_b = (jnp.asarray(rng.normal(scale=0.7, size=shape)) for _ in range(4))
    logits, logits_b = (jnp.asarray(rng.normal(size=(64, 3))) for _ in range(2))

    @jax.jit
    def log_densities():
        a = dist.gaussian_sample(jax.random.PRNGKey(1), mu_b, ls_b)
        z = dist.concrete_sample(jax.random.PRNGKey(2), logits_b, 0.5)
        log_b = dist.gaussian_log_prob(a, mu_b, ls_b) + dist.concrete_log_prob(z, logits_b, 0.5)
        log_p = dist.gaussian_log_prob(a, mu, ls) + dist.concrete_log_prob(z, logits, 0.5)
        return log_p, log_b

    log_p, log_b = log_densities()
    c = np.asarray(_truncated_weight(log_p - log_b))
    assert np.all(np.isfinite(c)) and np.all((c >= 0.0) & (c <= 1.0))
    assert np.any((c > 0.0) & (c < 1.0)) and np.any(c == 1.0)  # both regimes occur
    np.testing.assert_array_equal(np.asarray(_truncated_weight(log_b - log_b)), 1.0)


# ---------------------------------------------------------------------------------------
# A3: SVG (A.8, A.9) against score-function gradients


def _quad(x, target, w):
    """−(x − x*)ᵀ W (x − x*) [...] for x [..., d]."""
    diff = x - jnp.broadcast_to(target, x.shape)
    return -jnp.einsum("...i,ij,...j->...", diff, w, diff)


def _spd(rng, d):
    a = rng.normal(size=(d, d))
    return jnp.asarray(a @ a.T / d + 0.5 * np.eye(d))


def _compare_gradients(rep, score, analytic, what):
    """Per-sample reparameterised and score-function gradients [M, ...] vs the analytic."""
    r_mean, r_se = _mc(rep)
    s_mean, s_se = _mc(score)
    analytic = np.asarray(analytic)
    # the estimates are informative: the errors are small against the gradient
    assert np.max(s_se) < 0.05 * np.max(np.abs(analytic)), what
    _assert_within(r_mean, r_se, analytic, f"{what}: reparameterised vs analytic")
    _assert_within(s_mean, s_se, analytic, f"{what}: score function vs analytic")
    _assert_within(r_mean, np.hypot(r_se, s_se), s_mean, f"{what}: reparam vs score")


def test_svg_gaussian_action_matches_score_function():
    rng = np.random.default_rng(30)
    d = 3
    mean = jnp.asarray(rng.normal(size=d))
    log_std = jnp.asarray(rng.uniform(-1.0, 0.3, size=d))
    target, w = jnp.asarray(rng.normal(size=d)), _spd(rng, d)
    var = jnp.exp(2.0 * log_std)
    expected_q = _quad(mean, target, w) - jnp.sum(jnp.diag(w) * var)

    @jax.jit
    def estimators(k1, k2):
        mean_b, ls_b = jnp.broadcast_to(mean, (M, d)), jnp.broadcast_to(log_std, (M, d))

        def reparam(mb, lb):
            return jnp.sum(_quad(dist.gaussian_sample(k1, mb, lb), target, w))

        a = dist.gaussian_sample(k2, mean_b, ls_b)
        weight = jax.lax.stop_gradient(_quad(a, target, w) - expected_q)  # constant baseline

        def score(mb, lb):
            return jnp.sum(weight * dist.gaussian_log_prob(a, mb, lb))

        # gradients w.r.t. the broadcast parameters are the per-sample gradients [M, d]
        return (
            jax.grad(reparam, argnums=(0, 1))(mean_b, ls_b),
            jax.grad(score, argnums=(0, 1))(mean_b, ls_b),
        )

    rep, sco = estimators(*jax.random.split(jax.random.PRNGKey(30)))
    g_mean = -2.0 * w @ (mean - target)
    g_log_std = -2.0 * jnp.diag(w) * var
    _compare_gradients(rep[0], sco[0], g_mean, "mean")
    _compare_gradients(rep[1], sco[1], g_log_std, "log_std")


def test_svg_gaussian_embedding_total_derivative_matches_score_function():
    """(A.9): z ~ p_φ(z|t) from the params dict, a = A z + b + σ_a ε_a, Q(a, z) quadratic in
    both; the gradient w.r.t. the task's mean and raw log σ (through the squash)."""
    rng = np.random.default_rng(31)
    num_tasks, d, da, t = 2, 3, 2, 1
    params = {
        "mean": jnp.asarray(rng.normal(size=(num_tasks, d))),
        "raw_log_std": jnp.asarray(rng.uniform(0.2, 0.6, size=(num_tasks, d))),
    }
    amat, bvec = jnp.asarray(rng.normal(size=(da, d))), jnp.asarray(rng.normal(size=da))
    log_std_a = jnp.asarray(rng.uniform(-1.0, -0.2, size=da))
    a_star, z_star = jnp.asarray(rng.normal(size=da)), jnp.asarray(rng.normal(size=d))
    w, v = _spd(rng, da), _spd(rng, d)

    # analytic E[Q] and its gradient in (μ_t, log σ_t), chained through the squash
    mu, log_std = embedding_distribution(params, t)
    var = jnp.exp(2.0 * log_std)
    h = amat.T @ w @ amat + v
    m_a = amat @ mu + bvec - a_star
    expected_q = (
        -(m_a @ w @ m_a)
        - (mu - z_star) @ v @ (mu - z_star)
        - jnp.sum(jnp.diag(h) * var)
        - jnp.sum(jnp.diag(w) * jnp.exp(2.0 * log_std_a))
    )
    g_mu = -2.0 * amat.T @ w @ m_a - 2.0 * v @ (mu - z_star)
    g_log_std = -2.0 * jnp.diag(h) * var
    dls_draw = 3.0 * (1.0 - jnp.tanh(params["raw_log_std"][t]) ** 2)  # lo = −5, hi = 1
    g_raw = g_log_std * dls_draw

    def q_mean(p, key, reparameterised):
        """Mean over M samples of Q (reparameterised) or of (Q − E Q) log p_φ(z|t)."""
        kz, ka = jax.random.split(key)
        tasks = jnp.full((M,), t)
        m_t, ls_t = embedding_distribution(p, tasks)  # [M, d]
        if reparameterised:
            z = dist.gaussian_sample(kz, m_t, ls_t)
        else:
            z = jax.lax.stop_gradient(dist.gaussian_sample(kz, m_t, ls_t))
        a = dist.gaussian_sample(ka, z @ amat.T + bvec[None], jnp.broadcast_to(log_std_a, (M, da)))
        q = _quad(a, a_star, w) + _quad(z, z_star, v)
        if reparameterised:
            return jnp.mean(q), z
        weight = jax.lax.stop_gradient(q - expected_q)
        return jnp.mean(weight * dist.gaussian_log_prob(z, m_t, ls_t)), z

    @jax.jit
    def estimators(p, k1, k2):
        # the learner's estimate: the gradient of the sample mean w.r.t. the params dict
        g_rep = jax.grad(lambda pp: q_mean(pp, k1, True)[0])(p)
        g_sco = jax.grad(lambda pp: q_mean(pp, k2, False)[0])(p)
        # per-sample gradients in (μ_t, log σ_t) for the standard errors
        kz1, ka1 = jax.random.split(k1)
        kz2, ka2 = jax.random.split(k2)
        mb, lb = jnp.broadcast_to(mu, (M, d)), jnp.broadcast_to(log_std, (M, d))

        def q_of(z, ka):
            a = dist.gaussian_sample(
                ka, z @ amat.T + bvec[None], jnp.broadcast_to(log_std_a, (M, da))
            )
            return _quad(a, a_star, w) + _quad(z, z_star, v)

        rep = jax.grad(
            lambda m_, l_: jnp.sum(q_of(dist.gaussian_sample(kz1, m_, l_), ka1)), argnums=(0, 1)
        )(mb, lb)
        z2 = dist.gaussian_sample(kz2, mb, lb)
        weight = q_of(z2, ka2) - expected_q
        sco = jax.grad(
            lambda m_, l_: jnp.sum(weight * dist.gaussian_log_prob(z2, m_, l_)), argnums=(0, 1)
        )(mb, lb)
        return g_rep, g_sco, rep, sco

    g_rep, g_sco, rep, sco = estimators(params, *jax.random.split(jax.random.PRNGKey(31)))
    for g in (g_rep, g_sco):  # the other task's row gets no gradient
        assert float(jnp.max(jnp.abs(g["mean"][0]))) == 0.0
        assert float(jnp.max(jnp.abs(g["raw_log_std"][0]))) == 0.0
    # the per-sample estimates (same noise) average to the params-dict gradients
    for g, per in ((g_rep, rep), (g_sco, sco)):
        np.testing.assert_allclose(np.asarray(g["mean"][t]), np.mean(per[0], 0), rtol=1e-8)
        np.testing.assert_allclose(
            np.asarray(g["raw_log_std"][t]), np.mean(per[1], 0) * dls_draw, rtol=1e-8
        )
    _compare_gradients(rep[0], sco[0], g_mu, "embedding mean")
    _compare_gradients(rep[1] * dls_draw[None], sco[1] * dls_draw[None], g_raw, "raw log σ")


def _concrete_moments(logits, lam, n=40_001):
    """E[z], E[z²] [d] of the binary Concrete by quadrature over the logistic noise."""
    x = jnp.linspace(-40.0, 40.0, n)
    h = x[1] - x[0]
    pdf = jax.nn.sigmoid(x) * jax.nn.sigmoid(-x)  # logistic density
    y = jax.nn.sigmoid((logits[:, None] + x[None, :]) / lam)  # [d, n]
    wts = jnp.full((n,), h).at[0].set(0.5 * h).at[-1].set(0.5 * h) * pdf
    return y @ wts, (y * y) @ wts


def test_svg_concrete_embedding_matches_score_function():
    rng = np.random.default_rng(33)
    d, lam = 3, 0.5
    logits = jnp.asarray(rng.normal(size=d))
    z_star, v = jnp.asarray(rng.uniform(0.0, 1.0, size=d)), _spd(rng, d)

    def expected_q(lg):
        m, s = _concrete_moments(lg, lam)
        return _quad(m, z_star, v) - jnp.sum(jnp.diag(v) * (s - m * m))

    g_analytic = jax.grad(expected_q)(logits)

    @jax.jit
    def estimators(k1, k2):
        logits_b = jnp.broadcast_to(logits, (M, d))

        def reparam(lb):
            return jnp.sum(_quad(dist.concrete_sample(k1, lb, lam), z_star, v))

        z = dist.concrete_sample(k2, logits_b, lam)
        weight = jax.lax.stop_gradient(_quad(z, z_star, v) - expected_q(logits))

        def score(lb):
            return jnp.sum(weight * dist.concrete_log_prob(z, lb, lam))

        return jax.grad(reparam)(logits_b), jax.grad(score)(logits_b)

    rep, sco = estimators(*jax.random.split(jax.random.PRNGKey(33)))
    _compare_gradients(rep, sco, g_analytic, "concrete logits")


def _concrete_cdf(y, logit, lam):
    """Closed-form binary-Concrete CDF P(Y ≤ y) = σ(λ logit(y) − ℓ)."""
    return jax.nn.sigmoid(lam * (jnp.log(y) - jnp.log1p(-y)) - logit)


def _density_on_logit_grid(logit, lam, n=200_001):
    """x = logit(y) over the kept range [eps, 1 − eps], and p(y) dy/dx there."""
    eps = dist.CONCRETE_EPS
    x = jnp.linspace(math.log(eps / (1 - eps)), math.log((1 - eps) / eps), n)
    y = jax.nn.sigmoid(x)
    logits = jnp.full((n, 1), logit)
    dens = jnp.exp(dist.concrete_log_prob(y[:, None], logits, lam)) * y * (1.0 - y)
    return x, dens


@pytest.mark.parametrize("logit", [-1.3, 0.0, 0.7])
def test_concrete_density_integrates_to_one(logit):
    lam, eps = 0.5, dist.CONCRETE_EPS
    x, dens = _density_on_logit_grid(logit, lam)
    h = float(x[1] - x[0])
    mass = float(jnp.sum(dens) * h - 0.5 * h * (dens[0] + dens[-1]))
    # the sampler clips the (tiny) mass outside [eps, 1 − eps]; add it back in closed form
    lower = float(_concrete_cdf(jnp.asarray(eps), logit, lam))
    upper = 1.0 - float(_concrete_cdf(jnp.asarray(1.0 - eps), logit, lam))
    assert 0.0 < lower + upper < 1e-2
    np.testing.assert_allclose(mass + lower + upper, 1.0, atol=1e-6)
    # the cumulative integral of the density is the closed-form CDF
    cum = lower + np.concatenate([[0.0], np.cumsum(0.5 * h * np.asarray(dens[1:] + dens[:-1]))])
    np.testing.assert_allclose(
        cum, np.asarray(_concrete_cdf(jax.nn.sigmoid(x), logit, lam)), atol=1e-6
    )


def test_concrete_samples_follow_the_density():
    lam, logit, n = 0.5, 0.7, 50_000
    y = np.sort(
        np.asarray(dist.concrete_sample(jax.random.PRNGKey(34), jnp.full((n, 1), logit), lam))[:, 0]
    )
    x, dens = _density_on_logit_grid(logit, lam)
    h = float(x[1] - x[0])
    lower = float(_concrete_cdf(jnp.asarray(dist.CONCRETE_EPS), logit, lam))
    cum = lower + np.concatenate([[0.0], np.cumsum(0.5 * h * np.asarray(dens[1:] + dens[:-1]))])
    # Kolmogorov–Smirnov against the CDF integrated from concrete_log_prob
    f = np.interp(np.log(y) - np.log1p(-y), np.asarray(x), cum)
    i = np.arange(1, n + 1)
    ks = max(np.max(i / n - f), np.max(f - (i - 1) / n))
    assert ks < 1.95 / math.sqrt(n), ks  # α ≈ 0.001
    # histogram: counts per bin against the density's mass there
    edges = np.linspace(0.0, 1.0, 21)
    ex = np.log(np.clip(edges, 1e-300, None)) - np.log1p(-np.clip(edges, None, 1 - 1e-16))
    cdf_edges = np.interp(ex, np.asarray(x), cum, left=0.0, right=1.0)
    expected = n * np.diff(cdf_edges)
    counts, _ = np.histogram(y, edges)
    assert np.all(np.abs(counts - expected) <= 5.0 * np.sqrt(expected)), (counts, expected)


# ---------------------------------------------------------------------------------------
# A4: entropies and KLs


def test_gaussian_entropy_matches_monte_carlo():
    rng = np.random.default_rng(40)
    d = 4
    mean = jnp.asarray(rng.normal(size=d))
    log_std = jnp.asarray(rng.uniform(-2.0, 1.0, size=d))
    x = dist.gaussian_sample(
        jax.random.PRNGKey(40), jnp.broadcast_to(mean, (M, d)), jnp.broadcast_to(log_std, (M, d))
    )
    neg_logp = -dist.gaussian_log_prob(
        x, jnp.broadcast_to(mean, (M, d)), jnp.broadcast_to(log_std, (M, d))
    )
    est, se = _mc(neg_logp)
    h = float(dist.gaussian_entropy(log_std))
    _assert_within(est, se, h, "gaussian entropy")
    np.testing.assert_allclose(
        h, float(info.gaussian_entropy(jnp.diag(jnp.exp(2 * log_std)))), rtol=1e-12
    )
    # batched: maps over leading axes
    ls = jnp.asarray(rng.normal(size=(5, d)))
    np.testing.assert_allclose(
        np.asarray(dist.gaussian_entropy(ls)),
        [float(info.gaussian_entropy(jnp.diag(jnp.exp(2 * ls[k])))) for k in range(5)],
        rtol=1e-12,
    )


def test_bernoulli_entropy_matches_monte_carlo():
    rng = np.random.default_rng(41)
    d = 4
    logits = jnp.asarray(rng.normal(scale=2.0, size=d))
    u = jax.random.uniform(jax.random.PRNGKey(41), (M, d))
    b = (u < jnp.broadcast_to(jax.nn.sigmoid(logits), (M, d))).astype(jnp.float64)
    neg_logp = -dist.soft_bernoulli_log_prob(b, jnp.broadcast_to(logits, (M, d)))
    est, se = _mc(neg_logp)
    h = float(dist.bernoulli_entropy(logits))
    _assert_within(est, se, h, "bernoulli entropy")
    np.testing.assert_allclose(
        h, float(jnp.sum(info.binary_entropy(jax.nn.sigmoid(logits)))), rtol=1e-12
    )


def test_gaussian_kl_properties():
    rng = np.random.default_rng(42)
    shape = (50, 3)
    m0, m1 = jnp.asarray(rng.normal(size=shape)), jnp.asarray(rng.normal(size=shape))
    s0, s1 = jnp.asarray(rng.normal(size=shape)), jnp.asarray(rng.normal(size=shape))
    kl = np.asarray(dist.gaussian_kl(m0, s0, m1, s1))
    assert kl.shape == (50,) and np.all(kl > 0.0)
    np.testing.assert_allclose(np.asarray(dist.gaussian_kl(m0, s0, m0, s0)), 0.0, atol=1e-12)
    for k in range(10):
        want = info.gaussian_kl(
            m0[k], jnp.diag(jnp.exp(2 * s0[k])), m1[k], jnp.diag(jnp.exp(2 * s1[k]))
        )
        np.testing.assert_allclose(kl[k], float(want), rtol=1e-10)
    # Monte Carlo: E_{x∼N₀}[log N₀(x) − log N₁(x)]
    b = lambda a: jnp.broadcast_to(a[0], (M, 3))  # noqa: E731
    x = dist.gaussian_sample(jax.random.PRNGKey(42), b(m0), b(s0))
    est, se = _mc(dist.gaussian_log_prob(x, b(m0), b(s0)) - dist.gaussian_log_prob(x, b(m1), b(s1)))
    _assert_within(est, se, kl[0], "gaussian KL")


def test_embedding_kl_is_gaussian_kl_of_squashed_log_stds():
    rng = np.random.default_rng(43)
    params = {
        "mean": jnp.asarray(rng.normal(size=(3, 4))),
        "raw_log_std": jnp.asarray(rng.normal(size=(3, 4))),
    }
    ls = dist.squash_log_std(params["raw_log_std"])
    for t1 in range(3):
        for t2 in range(3):
            want = dist.gaussian_kl(params["mean"][t1], ls[t1], params["mean"][t2], ls[t2])
            np.testing.assert_allclose(float(embedding_kl(params, t1, t2)), float(want), rtol=1e-12)
        assert abs(float(embedding_kl(params, t1, t1))) < 1e-12
    mean, log_std = embedding_distribution(params, jnp.asarray([2, 0]))
    np.testing.assert_allclose(np.asarray(log_std), np.asarray(ls[jnp.asarray([2, 0])]), rtol=0)
    np.testing.assert_allclose(np.asarray(mean), np.asarray(params["mean"][jnp.asarray([2, 0])]))


def test_bernoulli_embedding_kl_is_sum_of_bernoulli_kls():
    rng = np.random.default_rng(44)
    params = {"logits": jnp.asarray(rng.normal(scale=2.0, size=(3, 3)))}
    p = np.asarray(jax.nn.sigmoid(params["logits"]))
    for t1, t2 in [(0, 1), (2, 0), (1, 1)]:
        want = sum(
            float(
                info.kl_divergence(
                    jnp.asarray([p[t1, k], 1 - p[t1, k]]), jnp.asarray([p[t2, k], 1 - p[t2, k]])
                )
            )
            for k in range(3)
        )
        np.testing.assert_allclose(
            float(embedding_kl(params, t1, t2)), want, rtol=1e-10, atol=1e-14
        )


# ---------------------------------------------------------------------------------------
# bad input is named


@pytest.mark.parametrize(
    "kw, name",
    [({"dim": 0}, "dim"), ({"family": "foo"}, "family"), ({"window": 0}, "window")],
)
def test_bad_embedding_config_is_named(kw, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        EmbeddingConfig(**kw).validate()


def test_learner_validates_its_config_first():
    from perceptjax.envs.goal_point_mass import GoalPointMass

    with pytest.raises(ValueError, match="`dim`"):
        skill_embedding_learner(GoalPointMass("pm2", horizon=10), EmbeddingConfig(dim=0))


def test_bad_task_index_is_named():
    params = {"mean": jnp.zeros((2, 3)), "raw_log_std": jnp.zeros((2, 3))}
    with pytest.raises(ValueError, match="`task`"):
        embedding_distribution(params, 5)
    with pytest.raises(ValueError, match="`task`"):
        embedding_distribution(params, jnp.asarray([0, -1]))
    with pytest.raises(ValueError, match="`t2`"):
        embedding_kl(params, 0, 3)
    with pytest.raises(ValueError, match="`t1`"):
        embedding_kl(params, 2, 0)
    with pytest.raises(ValueError, match="integer"):
        embedding_distribution(params, 0.5)
    with pytest.raises(ValueError, match="`task`"):
        embedding_distribution({}, 0)  # the flat learner has no embedding


@pytest.mark.parametrize(
    "learner, key",
    [
        ({"family": "foo"}, "learner.family"),
        ({"dim": 0}, "learner.dim"),
        ({"window": 0}, "learner.window"),
    ],
)
def test_study_config_names_the_bad_learner_key(learner, key):
    with pytest.raises(ConfigError) as err:
        parse_config({"learner": learner}, PointMassStudyConfig)
    assert isinstance(err.value, ValueError)
    assert err.value.key == key
    assert str(err.value).startswith(f"{key}:")
