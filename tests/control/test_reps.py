"""Episodic REPS: the temperature meets the KL bound, the dual and its gradient, the
weighted ML update's reductions, and end-to-end learning (spec ch. 5 §2.6, acceptance C4)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.control import reps

N = 100


def _rewards(kind: str, seed: int) -> jax.Array:
    rng = np.random.default_rng(seed)
    if kind == "gaussian":
        r = rng.standard_normal(N)
    elif kind == "uniform":
        r = rng.uniform(0.0, 1.0, N)
    elif kind == "heavy":
        r = rng.standard_cauchy(N)  # a few huge rewards
    else:  # the chapter's rewards {0, 0.5, 1}
        r = rng.choice([0.0, 0.5, 1.0], N, p=[0.5, 0.3, 0.2])
    return jnp.asarray(r)


def _greedy_kl(R) -> float:
    """KL of the weights as η → 0: uniform over the k best samples, log(N/k)."""
    R = np.asarray(R)
    return float(np.log(R.size / np.sum(R == R.max())))


@pytest.mark.parametrize("kind", ["gaussian", "uniform", "heavy", "discrete"])
@pytest.mark.parametrize("epsilon", [0.1, 0.25, 0.5, 1.0, 2.0])
def test_temperature_meets_the_kl_bound_when_active(kind, epsilon, variant):
    R = _rewards(kind, seed=int(epsilon * 100))
    eta = variant(reps.solve_temperature)(R, epsilon)
    w = reps.reps_weights(R, eta)
    kl = float(reps.sample_kl(w))
    np.testing.assert_allclose(float(jnp.sum(w)), 1.0, atol=1e-12)
    if epsilon < _greedy_kl(R):  # the constraint is active
        assert abs(kl - epsilon) < 1e-3
    else:  # inactive: greedy weights, KL below the bound
        assert kl <= epsilon + 1e-12
        np.testing.assert_allclose(kl, _greedy_kl(R), atol=1e-9)


def test_temperature_minimises_the_dual():
    for kind in ("gaussian", "discrete"):
        R = _rewards(kind, 1)
        log_eta = float(jnp.log(reps.solve_temperature(R, 0.5)))
        g0 = float(reps.reps_dual(log_eta, R, 0.5))
        for step in (-0.05, 0.05, -0.5, 0.5):
            assert float(reps.reps_dual(log_eta + step, R, 0.5)) >= g0 - 1e-12
        assert abs(float(reps.reps_dual_grad(log_eta, R, 0.5))) < 1e-6


def test_dual_is_stable_and_matches_the_naive_formula():
    R = _rewards("gaussian", 2)
    for log_eta in (-1.0, 0.0, 1.5):
        eta = np.exp(log_eta)
        naive = eta * 0.5 + eta * np.log(np.mean(np.exp(np.asarray(R) / eta)))
        np.testing.assert_allclose(float(reps.reps_dual(log_eta, R, 0.5)), naive, rtol=1e-12)
    big = R + 1e6  # exp(R/η) would overflow without subtracting max R
    g = reps.reps_dual(-3.0, big, 0.5)
    assert np.isfinite(float(g))
    np.testing.assert_allclose(float(g) - 1e6, float(reps.reps_dual(-3.0, R, 0.5)), atol=1e-6)


@pytest.mark.parametrize("log_eta", [-3.0, -0.7, 0.4, 2.0])
def test_dual_gradient_matches_autodiff_and_finite_differences(log_eta):
    R = _rewards("uniform", 3)
    analytic = float(reps.reps_dual_grad(log_eta, R, 0.5))
    auto = float(jax.grad(reps.reps_dual)(log_eta, R, 0.5))
    h = 1e-5
    fd = float(reps.reps_dual(log_eta + h, R, 0.5) - reps.reps_dual(log_eta - h, R, 0.5)) / (2 * h)
    np.testing.assert_allclose(analytic, auto, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(analytic, fd, rtol=1e-6, atol=1e-9)
    # the spec's g'(η) has the same sign: g'(η) = ε − KL
    eta = np.exp(log_eta)
    kl = float(reps.sample_kl(reps.reps_weights(R, eta)))
    np.testing.assert_allclose(analytic, eta * (0.5 - kl), rtol=1e-12)


def test_temperature_scales_with_the_rewards():
    R = _rewards("gaussian", 4)
    eta = float(reps.solve_temperature(R, 0.5))
    np.testing.assert_allclose(float(reps.solve_temperature(37.0 * R - 5.0, 0.5)), 37 * eta, 1e-9)


def test_inactive_constraint_puts_the_weight_on_the_best_samples():
    R = jnp.asarray([0.0] * 60 + [0.5] * 20 + [1.0] * 20)  # greedy KL = log 5 ≈ 1.61
    eta = reps.solve_temperature(R, 2.0)
    w = np.asarray(reps.reps_weights(R, eta))
    np.testing.assert_allclose(w[80:], 1 / 20, atol=1e-12)
    np.testing.assert_allclose(w[:80], 0.0, atol=1e-12)
    # just below log 5 the constraint binds again
    eta = reps.solve_temperature(R, 1.5)
    np.testing.assert_allclose(float(reps.sample_kl(reps.reps_weights(R, eta))), 1.5, atol=1e-6)


def test_equal_rewards_give_uniform_weights_and_the_sample_moments():
    theta = jnp.asarray(np.random.default_rng(5).standard_normal((N, 4)))
    R = jnp.full((N,), 0.5)
    eta = reps.solve_temperature(R, 0.5)
    w = reps.reps_weights(R, eta)
    assert np.isfinite(float(eta)) and float(eta) > 0
    np.testing.assert_allclose(w, 1 / N, rtol=1e-12)
    assert float(reps.sample_kl(w)) == pytest.approx(0.0, abs=1e-12)
    mu, cov = reps.weighted_ml_update(theta, w)
    np.testing.assert_allclose(mu, np.mean(theta, 0), atol=1e-12)
    np.testing.assert_allclose(cov, np.cov(np.asarray(theta).T, bias=True), atol=1e-12)


def test_large_temperature_reproduces_the_sample_mean_and_covariance():
    rng = np.random.default_rng(6)
    theta = rng.standard_normal((N, 5)) @ rng.standard_normal((5, 5)) + 3.0
    R = jnp.asarray(rng.standard_normal(N))
    w = reps.reps_weights(R, jnp.asarray(1e12))
    mu, cov = reps.weighted_ml_update(jnp.asarray(theta), w)
    np.testing.assert_allclose(mu, theta.mean(0), rtol=1e-9)
    np.testing.assert_allclose(cov, np.cov(theta.T, bias=True), rtol=1e-8, atol=1e-10)


def test_weighted_ml_update_matches_numpy_and_adds_the_floor():
    rng = np.random.default_rng(7)
    theta = rng.standard_normal((30, 3))
    w = rng.uniform(0, 2, 30)
    floor = np.array([1e-4, 2e-4, 3e-4])
    mu, cov = reps.weighted_ml_update(jnp.asarray(theta), jnp.asarray(w), jnp.asarray(floor))
    p = w / w.sum()
    np.testing.assert_allclose(mu, p @ theta, rtol=1e-12)
    ref = np.cov(theta.T, aweights=w, bias=True) + np.diag(floor)
    np.testing.assert_allclose(cov, ref, rtol=1e-10)
    # one-hot weights: the floor is all that is left, so the covariance stays definite
    _, cov1 = reps.weighted_ml_update(jnp.asarray(theta), jnp.eye(30)[4], jnp.asarray(floor))
    np.testing.assert_allclose(cov1, np.diag(floor), atol=1e-15)


def test_sample_kl_bounds():
    assert float(reps.sample_kl(jnp.full((8,), 1 / 8))) == pytest.approx(0.0, abs=1e-15)
    assert float(reps.sample_kl(jnp.eye(8)[2])) == pytest.approx(np.log(8), rel=1e-12)


# --- the learner ------------------------------------------------------------------------

D, BATCH, UPDATES = 30, 100, 10
TARGET = jnp.asarray(np.random.default_rng(8).uniform(-0.6, 0.6, D))
SIGMA0 = 0.25 * jnp.eye(D)


def _reward(theta):  # a quadratic reward over θ ∈ R^30, maximal at TARGET
    return -jnp.sum((theta - TARGET[None, :]) ** 2, axis=1)


def _expected_reward(state):
    return -(jnp.sum((state.mu - TARGET) ** 2) + jnp.trace(state.cov))


def _run(learner, key):
    def step(state, k):
        theta = reps.sample_parameters(state, k, BATCH)
        return learner.update(state, (theta, _reward(theta)), k)

    return jax.lax.scan(step, learner.init(key), jax.random.split(key, UPDATES))


@pytest.fixture(scope="module")
def learner():
    return reps.reps_learner(jnp.zeros(D), SIGMA0, epsilon=0.5)


@pytest.fixture(scope="module")
def runs(learner):
    """Four seeds, vmapped, of 10 jitted REPS updates with 100 samples each."""
    keys = jax.random.split(jax.random.key(0), 4)
    return jax.jit(jax.vmap(lambda k: _run(learner, k)))(keys)


def test_learner_improves_a_quadratic_reward_within_ten_updates(learner, runs):
    states, metrics = runs
    chex.assert_shape(states.mu, (4, D))
    chex.assert_shape(metrics["mean_reward"], (4, UPDATES))
    start = float(_expected_reward(learner.init(None)))  # −(‖μ* ‖² + tr Σ₀) ≈ −11
    final = np.asarray(jax.vmap(_expected_reward)(states))
    assert np.all(final > 0.3 * start), (start, final)  # ≥ 70% of the gap closed
    mean_reward = np.asarray(metrics["mean_reward"])
    assert np.all(mean_reward[:, -1] > mean_reward[:, 0] + 5.0)
    assert np.all(np.asarray(states.iteration) == UPDATES)


def test_learner_metrics_and_invariants(runs):
    states, metrics = runs
    assert set(metrics) >= {"eta", "kl", "mean_reward", "max_reward", "entropy"}
    assert np.all(np.asarray(metrics["kl"]) <= 0.5 + 1e-3)
    np.testing.assert_allclose(metrics["kl"], 0.5, atol=1e-3)  # continuous rewards: active
    assert np.all(np.asarray(metrics["eta"]) > 0)
    assert np.all(np.diff(np.asarray(metrics["entropy"]), axis=1) < 0)  # exploration shrinks
    for cov in np.asarray(states.cov):
        np.testing.assert_allclose(cov, cov.T, atol=1e-14)
        # the floor 1e-4 · diag(Σ₀) bounds every eigenvalue from below
        assert np.linalg.eigvalsh(cov).min() >= 1e-4 * 0.25 * (1 - 1e-9)


def test_jitted_update_matches_the_vmapped_run_and_does_not_retrace(learner, runs):
    """The first update of seed i in the vmapped scan, repeated unbatched under jit."""
    _, metrics = runs
    update = jax.jit(chex.assert_max_traces(learner.update, n=1))
    for i, key in enumerate(jax.random.split(jax.random.key(0), 4)):
        state = learner.init(key)
        k = jax.random.split(key, UPDATES)[0]
        theta = reps.sample_parameters(state, k, BATCH)
        _, m = update(state, (theta, _reward(theta)), k)
        for name in ("eta", "kl", "mean_reward", "entropy"):
            np.testing.assert_allclose(m[name], metrics[name][i, 0], rtol=1e-9)


def test_sample_parameters_moments():
    cov = jnp.asarray([[2.0, 0.3], [0.3, 0.5]])
    state = reps.REPSState(jnp.asarray([1.0, -1.0]), cov, jnp.zeros((), jnp.int32))
    theta = np.asarray(reps.sample_parameters(state, jax.random.key(0), 20_000))
    np.testing.assert_allclose(theta.mean(0), [1.0, -1.0], atol=0.03)
    np.testing.assert_allclose(np.cov(theta.T), cov, atol=0.05)


def test_bad_inputs_raise_value_errors(learner):
    with pytest.raises(ValueError, match="`epsilon`"):
        reps.reps_learner(jnp.zeros(3), jnp.eye(3), epsilon=0.0)
    with pytest.raises(ValueError, match="`epsilon`"):
        reps.solve_temperature(jnp.ones(5), -1.0)
    with pytest.raises(ValueError, match="`regularization`"):
        reps.reps_learner(jnp.zeros(3), jnp.eye(3), regularization=-1.0)
    with pytest.raises(ValueError, match="`mu0`"):
        reps.reps_learner(jnp.zeros((3, 1)), jnp.eye(3))
    with pytest.raises(ValueError, match="`Sigma0`"):
        reps.reps_learner(jnp.zeros(3), jnp.eye(4))
    with pytest.raises(ValueError, match="`Sigma0`"):
        reps.reps_learner(jnp.zeros(2), jnp.asarray([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.raises(ValueError, match="`R`"):
        reps.solve_temperature(jnp.ones((5, 2)), 0.5)
    with pytest.raises(ValueError, match="`weights`"):
        reps.weighted_ml_update(jnp.ones((5, 2)), jnp.ones(4))
    state = learner.init(None)
    theta = jnp.zeros((BATCH, D))
    with pytest.raises(ValueError, match="`theta`"):
        learner.update(state, (jnp.zeros((BATCH, D + 1)), jnp.zeros(BATCH)), None)
    with pytest.raises(ValueError, match="`reward`"):
        learner.update(state, (theta, jnp.zeros(BATCH - 1)), None)
    with pytest.raises(ValueError, match="`reward`"):  # also at trace time under jit
        jax.jit(learner.update)(state, (theta, jnp.zeros((BATCH, 1))), None)
    with pytest.raises(ValueError, match="`batch`"):
        learner.update(state, theta, None)
    with pytest.raises(ValueError, match="`n`"):
        reps.sample_parameters(state, jax.random.key(0), 0)
