"""Component checks of chapter 7 (spec §11 A1–A3): the entropy identity (7.7), the InfoGAN
bound (7.11) and the reward assembly (7.9), on our intention log-probabilities."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.estimation.information import discrete_entropy
from perceptjax.learning.gail import gail_reward, intention_log_prob

S, A, I = 4, 3, 3  # states, actions, intentions of the tabular problem


def _tabular(seed):
    """A tabular problem: p(s) [S], p(i) [I], π(a | s, i) [S, I, A]."""
    r = np.random.default_rng(seed)
    p_s = r.dirichlet(np.ones(S))
    p_i = r.dirichlet(np.ones(I))
    pi = r.dirichlet(np.ones(A), size=(S, I))
    return jnp.asarray(p_s), jnp.asarray(p_i), jnp.asarray(pi)


def _joint(p_s, p_i, pi):
    """p(s, i, a) [S, I, A], the posterior p(i | s, a) [S, A, I] and π(a | s) [S, A]."""
    joint = p_s[:, None, None] * p_i[None, :, None] * pi
    marg = jnp.einsum("i,sia->sa", p_i, pi)  # π(a | s)
    post = jnp.transpose(p_i[None, :, None] * pi, (0, 2, 1)) / marg[:, :, None]
    return joint, post, marg


def _expected_log_p(joint, log_q):
    """E_{s,i,a} log q(i | s, a) through our categorical ``intention_log_prob``: the
    logits are log q, the code the one-hot of i."""
    codes = jnp.eye(I)  # [I, I]
    lp = jax.vmap(  # [S, A, I]: log q(i | s, a) for each code i
        lambda c: intention_log_prob("categorical", log_q, jnp.broadcast_to(c, log_q.shape)),
        out_axes=-1,
    )(codes)
    return jnp.sum(jnp.transpose(joint, (0, 2, 1)) * lp)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a1_entropy_identity(seed):
    """(7.7): H(π(a|s,i)) = −E log p(i|s,a) + H(π(a|s)) − H(i), to 1e-6."""
    p_s, p_i, pi = _tabular(seed)
    joint, post, marg = _joint(p_s, p_i, pi)
    h_cond = -jnp.sum(joint * jnp.log(pi))
    h_marg = -jnp.sum(p_s[:, None] * marg * jnp.log(marg))
    rhs = -_expected_log_p(joint, jnp.log(post)) + h_marg - discrete_entropy(p_i)
    np.testing.assert_allclose(float(h_cond), float(rhs), atol=1e-6)
    # the identity is not vacuous: a wrong posterior breaks it
    wrong = -_expected_log_p(joint, jnp.log(jnp.flip(post, -1))) + h_marg - discrete_entropy(p_i)
    assert abs(float(h_cond) - float(wrong)) > 1e-3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a2_infogan_bound_and_tightness(seed):
    """(7.11): E log Q(c|s,a) + H(c) ≤ I(c; (s,a)) for any Q, with equality at Q = the
    posterior; the gap is E_{s,a} KL(P(·|s,a) ‖ Q(·|s,a))."""
    p_s, p_i, pi = _tabular(seed)
    joint, post, marg = _joint(p_s, p_i, pi)
    p_sa = p_s[:, None] * marg  # [S, A]
    mi = jnp.sum(jnp.transpose(joint, (0, 2, 1)) * jnp.log(post / p_i[None, None, :]))
    h_c = discrete_entropy(p_i)
    tight = _expected_log_p(joint, jnp.log(post)) + h_c
    np.testing.assert_allclose(float(tight), float(mi), atol=1e-10)
    r = np.random.default_rng(10 + seed)
    for _ in range(5):
        logits = jnp.asarray(r.normal(size=(S, A, I)) * 2.0)
        bound = _expected_log_p(joint, logits) + h_c
        q = jax.nn.softmax(logits, -1)
        gap = jnp.sum(p_sa[..., None] * post * (jnp.log(post) - jnp.log(q)))
        assert float(bound) <= float(mi) + 1e-12
        np.testing.assert_allclose(float(mi - bound), float(gap), atol=1e-10)


def test_continuous_predictor_is_a_density():
    """The continuous intention's log-density integrates to 1 over the code, and its
    log σ stays in [−4, 1] whatever the raw output."""
    grid = jnp.linspace(-25.0, 25.0, 400_001)[:, None]
    for mean, raw in ((0.3, -0.7), (-0.5, 3.0), (0.0, -9.0)):
        out = jnp.broadcast_to(jnp.asarray([mean, raw]), (grid.shape[0], 2))
        dens = jnp.exp(intention_log_prob("continuous", out, grid))
        np.testing.assert_allclose(float(jnp.trapezoid(dens, grid[:, 0])), 1.0, atol=1e-6)
    # log σ range: the density at the mean is within [N(0; 0, e^1), N(0; 0, e^-4)]
    for raw in (-50.0, 50.0):
        lp = intention_log_prob("continuous", jnp.asarray([0.0, raw]), jnp.zeros(1))
        assert -1.0 - 0.5 * math.log(2 * math.pi) - 1e-9 <= float(lp)
        assert float(lp) <= 4.0 - 0.5 * math.log(2 * math.pi) + 1e-9


def test_a3_reward_assembly():
    """r = log σ(f) + λ_I log p element-wise; λ_I = 0 is GAIL's log D; the positive form
    is −log(1 − D) + λ_I (log p + log K)."""
    r = np.random.default_rng(0)
    f = jnp.asarray(r.normal(size=(7, 5)) * 3)
    logits = jnp.asarray(r.normal(size=(7, 5, 4)))
    code = jax.nn.one_hot(jnp.asarray(r.integers(0, 4, size=(7, 5))), 4)
    log_p = intention_log_prob("categorical", logits, code)
    d = 1.0 / (1.0 + np.exp(-np.asarray(f)))
    p = np.take_along_axis(
        np.exp(np.asarray(logits)) / np.exp(np.asarray(logits)).sum(-1, keepdims=True),
        np.asarray(code).argmax(-1)[..., None],
        -1,
    )[..., 0]
    for lam in (0.0, 0.3, 1.0):
        np.testing.assert_allclose(
            np.asarray(gail_reward(f, log_p, lam)), np.log(d) + lam * np.log(p), rtol=1e-10
        )
        np.testing.assert_allclose(
            np.asarray(gail_reward(f, log_p, lam, "positive", 4)),
            -np.log(1 - d) + lam * (np.log(p) + math.log(4)),
            rtol=1e-10,
        )
    np.testing.assert_array_equal(np.asarray(gail_reward(f, log_p, 0.0)), jax.nn.log_sigmoid(f))
    # numerically safe where D saturates (no -inf, no NaN)
    big = jnp.asarray([-80.0, 80.0])
    assert np.all(np.isfinite(np.asarray(gail_reward(big, jnp.zeros(2), 1.0))))
    assert np.all(np.isfinite(np.asarray(gail_reward(big, jnp.zeros(2), 1.0, "positive", 2))))


def test_reward_bad_input():
    with pytest.raises(ValueError, match="`form`"):
        gail_reward(jnp.zeros(2), jnp.zeros(2), 1.0, "negative")
    with pytest.raises(ValueError, match="`kind`"):
        intention_log_prob("gaussian", jnp.zeros(2), jnp.zeros(1))
