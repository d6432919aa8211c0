"""Regrasping's learning pieces: PCA against scikit-learn, the linear policy's layout,
the stability predictor's cross-validation, and the 546-parameter network trained by
Levenberg–Marquardt (spec ch. 5 §2.4–§2.8, acceptance C5)."""

import functools
import itertools
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree
from sklearn.decomposition import PCA as SkPCA

from perceptjax.learning import regrasp as rg

# --- PCA --------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(40, 300), (200, 12)])  # D > N (the chapter's case), N > D
@pytest.mark.parametrize("whiten", [True, False])
def test_pca_matches_sklearn_up_to_sign(shape, whiten):
    rng = np.random.default_rng(0)
    N, D = shape
    X = rng.standard_normal((N, D)) * np.linspace(3.0, 0.2, D)[None, :] + 1.5
    X = X + 0.5 * np.outer(rng.standard_normal(N), rng.standard_normal(D))
    pca = rg.fit_pca(jnp.asarray(X), 5, whiten=whiten)
    ref = SkPCA(5, whiten=whiten, svd_solver="full").fit(X)
    chex.assert_shape(pca.components, (5, D))
    signs = np.sign(np.sum(np.asarray(pca.components) * ref.components_, axis=1))
    np.testing.assert_allclose(
        np.asarray(pca.components), signs[:, None] * ref.components_, atol=1e-10
    )
    np.testing.assert_allclose(pca.explained_variance, ref.explained_variance_, rtol=1e-10)
    np.testing.assert_allclose(pca.mean, ref.mean_, atol=1e-12)
    Z = np.asarray(rg.pca_transform(pca, jnp.asarray(X)))
    np.testing.assert_allclose(Z, signs[None, :] * ref.transform(X), atol=1e-9)
    if whiten:
        np.testing.assert_allclose(Z.var(axis=0, ddof=1), 1.0, rtol=1e-10)
        np.testing.assert_allclose(np.corrcoef(Z.T), np.eye(5), atol=1e-10)
    # a single sample and a batch agree
    np.testing.assert_allclose(rg.pca_transform(pca, jnp.asarray(X[3])), Z[3], atol=1e-12)


def test_pca_is_deterministic_in_sign_and_checks_arguments():
    X = jnp.asarray(np.random.default_rng(1).standard_normal((30, 50)))
    pca = rg.fit_pca(X, 3)
    C = np.asarray(pca.components)
    pivots = C[np.arange(3), np.argmax(np.abs(C), axis=1)]
    assert np.all(pivots > 0)
    np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match="`n_components`"):
        rg.fit_pca(X, 31)
    with pytest.raises(ValueError, match="`X`"):
        rg.pca_transform(pca, jnp.zeros((4, 49)))


# --- the linear regrasp policy ------------------------------------------------------------


def test_linear_adjustment_layout():
    n = 5
    theta = jnp.arange(6.0 * n)
    for j in range(n):
        delta = rg.linear_adjustment(theta, jnp.eye(n)[j])
        np.testing.assert_allclose(delta, [k * n + j for k in range(6)])  # w_{k, j}
    phi = jnp.asarray(np.random.default_rng(2).standard_normal((7, n)))
    batch = jax.vmap(rg.linear_adjustment, (None, 0))(theta, phi)
    np.testing.assert_allclose(batch, phi @ np.arange(30.0).reshape(6, n).T, rtol=1e-12)
    with pytest.raises(ValueError, match="`theta`"):
        rg.linear_adjustment(jnp.zeros(29), jnp.zeros(5))


def test_initial_policy_cov_gives_the_output_standard_deviations():
    stds = np.array([0.01, 0.01, 0.01, math.radians(10), math.radians(10), math.radians(30)])
    cov = np.asarray(rg.initial_policy_cov(5))
    chex.assert_shape(cov, (30, 30))
    np.testing.assert_allclose(np.diag(cov), np.repeat(stds**2 / 5, 5))
    np.testing.assert_allclose(cov, np.diag(np.diag(cov)))
    # Δ = A θ with A = I₆ ⊗ φᵀ; with ‖φ‖² = n (whitened features) Cov Δ = diag(stds²)
    phi = np.random.default_rng(3).standard_normal(5)
    phi *= math.sqrt(5) / np.linalg.norm(phi)
    A = np.kron(np.eye(6), phi[None, :])
    np.testing.assert_allclose(A @ cov @ A.T, np.diag(stds**2), rtol=1e-12)


def test_clip_adjustment():
    big = jnp.asarray([0.1, -0.1, 0.01, 1.0, -1.0, 2.0])
    np.testing.assert_allclose(
        rg.clip_adjustment(big),
        [0.03, -0.03, 0.01, math.radians(20), -math.radians(20), math.radians(90)],
    )
    batch = jnp.stack([big, -big, 0.0 * big])
    chex.assert_shape(rg.clip_adjustment(batch), (3, 6))
    np.testing.assert_allclose(rg.clip_adjustment(batch)[1], -rg.clip_adjustment(big))
    with pytest.raises(ValueError, match="`delta`"):
        rg.clip_adjustment(jnp.zeros(5))


# --- the grasp-stability predictor ------------------------------------------------------


def _separable(N=150, D=60, seed=0):
    """Nonnegative features (like pooled sparse codes) whose classes differ by a 4.5σ shift
    on 5 of the D dimensions: linearly separable up to a few overlapping samples."""
    rng = np.random.default_rng(seed)
    y = np.where(rng.random(N) < 0.6, 1, -1)  # unbalanced classes
    F = np.abs(rng.standard_normal((N, D)))
    F[:, :5] += 2.0 * (y > 0)[:, None]
    return F, y


def test_predictor_is_accurate_on_linearly_separable_data():
    F, y = _separable()
    result = rg.cross_validate_predictor(F, y, folds=5, seed=0)
    chex.assert_shape(result.fold_accuracy, (5,))
    assert result.accuracy >= 0.9, result
    assert result.accuracy >= result.majority_rate + 0.15
    assert result.confusion.sum() == y.size
    np.testing.assert_array_equal(result.confusion.sum(axis=1), [np.sum(y < 0), np.sum(y > 0)])
    assert result.majority_rate == pytest.approx(max(np.mean(y > 0), np.mean(y < 0)))
    np.testing.assert_allclose(
        np.trace(result.confusion) / y.size, np.mean(result.predictions == y)
    )
    assert set(result.C.tolist()) <= {0.1, 1.0, 10.0}


def test_predictor_is_near_chance_on_random_labels():
    rng = np.random.default_rng(1)
    F = np.abs(rng.standard_normal((160, 200)))
    y = rng.integers(0, 2, 160)  # 0/1 labels are accepted
    result = rg.cross_validate_predictor(F, y, folds=5, seed=1)
    assert 0.3 < result.accuracy < 0.65, result


def test_featurize_hook_refits_on_each_training_fold():
    F, y = _separable(N=100, seed=2)
    raw = np.concatenate([np.arange(y.size)[:, None], F], axis=1)  # column 0: sample id
    seen = []

    def featurize(train_raw, test_raw):
        train_ids, test_ids = train_raw[:, 0].astype(int), test_raw[:, 0].astype(int)
        assert not set(train_ids) & set(test_ids)
        seen.append(test_ids)
        mean = train_raw[:, 1:].mean(axis=0)  # "fitted" on the training fold only
        return train_raw[:, 1:] - mean + 1.0, test_raw[:, 1:] - mean + 1.0

    result = rg.cross_validate_predictor(raw, y, folds=4, seed=0, featurize=featurize, Cs=(1.0,))
    assert len(seen) == 4
    np.testing.assert_array_equal(np.sort(np.concatenate(seen)), np.arange(y.size))
    assert result.accuracy >= 0.85
    # a list of variable-length sequences also works as `raw`
    seqs = [np.full((i % 3 + 1, 2), float(i)) for i in range(y.size)]
    rg.cross_validate_predictor(
        seqs,
        y,
        folds=2,
        Cs=(1.0,),
        featurize=lambda a, b: (F[[int(s[0, 0]) for s in a]], F[[int(s[0, 0]) for s in b]]),
    )


def test_predictor_scale_and_labels():
    F, y = _separable(seed=3)
    predictor = rg.fit_stability_predictor(F, y)
    assert predictor.scale == pytest.approx(np.percentile(np.abs(F), 99))
    assert predictor.C in (0.1, 1.0, 10.0)
    assert np.mean(predictor.predict(F) == y) >= 0.95
    np.testing.assert_array_equal(
        predictor.predict(F), np.where(predictor.decision_function(F) >= 0, 1, -1)
    )
    # one global constant: scaling all features by 10 changes nothing
    scaled = rg.fit_stability_predictor(10 * F, y)
    np.testing.assert_allclose(
        scaled.decision_function(10 * F), predictor.decision_function(F), rtol=1e-6, atol=1e-8
    )
    sparse = np.zeros((10, 100))
    sparse[0, 0] = 3.0
    assert rg.feature_scale(sparse) == 3.0  # > 99% zeros: falls back to max |F|
    with pytest.raises(ValueError, match="`labels`"):
        rg.fit_stability_predictor(F, np.arange(y.size))
    with pytest.raises(ValueError, match="`labels`"):
        rg.fit_stability_predictor(F, y[:-1])


# --- the general regrasp network --------------------------------------------------------


def test_general_policy_network_has_546_parameters():
    key = jax.random.key(0)
    params = rg.init_network(key)
    assert rg.count_parameters(params) == 546
    assert [layer.W.shape for layer in params] == [(20, 20), (6, 20)]
    for depth, width in itertools.product((1, 2), (5, 10, 20, 40)):  # the search grid
        shapes = jax.eval_shape(functools.partial(rg.init_network, hidden=(width,) * depth), key)
        expected = 20 * width + width + (depth - 1) * (width * width + width) + width * 6 + 6
        assert rg.count_parameters(shapes) == expected
    u = jnp.ones(20)
    chex.assert_shape(rg.network_apply(params, u), (6,))
    W1, b1 = params[0]
    W2, b2 = params[1]
    np.testing.assert_allclose(rg.network_apply(params, u), W2 @ np.tanh(W1 @ u + b1) + b2)
    with pytest.raises(ValueError, match="`hidden`"):
        rg.init_network(jax.random.key(0), hidden=(20, 0))


def _numpy_net(p, X, sizes):
    """The tanh MLP on flat parameters in numpy (the ravel order of (W, b) per layer)."""
    h, i = X, 0
    for k, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        W = p[i : i + a * b].reshape(b, a)
        i += a * b
        c = p[i : i + b]
        i += b
        h = h @ W.T + c[None, :]
        if k < len(sizes) - 2:
            h = np.tanh(h)
    return h


def test_one_lm_step_matches_a_numpy_solve():
    sizes = (3, 4, 2)
    rng = np.random.default_rng(4)
    X, Y = rng.standard_normal((20, 3)), rng.standard_normal((20, 2))
    params = rg.init_network(jax.random.key(1), 3, 4, 2)
    p0, _ = ravel_pytree(params)
    p0 = np.asarray(p0)
    residual = lambda p: (_numpy_net(p, X, sizes) - Y).reshape(-1)
    h = 1e-6
    J = np.stack(
        [(residual(p0 + h * e) - residual(p0 - h * e)) / (2 * h) for e in np.eye(p0.size)], axis=1
    )
    r = residual(p0)
    lam, tries = 1e-3, 0
    while True:  # the LM epoch by hand: λ·10 until the MSE falls
        delta = np.linalg.solve(J.T @ J + lam * np.eye(p0.size), -J.T @ r)
        tries += 1
        if np.mean(residual(p0 + delta) ** 2) < np.mean(r**2):
            break
        lam *= 10.0
    assert tries > 1  # this start rejects the plain Gauss-Newton step first
    step = rg.levenberg_marquardt_step(params, jnp.asarray(X), jnp.asarray(Y), lam=1e-3)
    assert bool(step.accepted)
    p1, _ = ravel_pytree(step.params)
    np.testing.assert_allclose(np.asarray(p1), p0 + delta, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(float(step.lam), 0.1 * lam)  # accepted: λ · 0.1
    np.testing.assert_allclose(float(step.mse), np.mean(residual(p0 + delta) ** 2), rtol=1e-6)
    # the per-sample reverse-mode Jacobian is jacfwd of the stacked residuals
    _, unravel = ravel_pytree(params)
    res, jac = rg._residual_fns(unravel, jnp.asarray(X), jnp.asarray(Y))
    J_rev = jax.jit(jac)(jnp.asarray(p0))
    np.testing.assert_allclose(J_rev, jax.jit(jax.jacfwd(res))(jnp.asarray(p0)), atol=1e-12)
    np.testing.assert_allclose(J_rev, J, atol=1e-7)


def test_lm_rejected_step_raises_the_damping():
    params = rg.init_network(jax.random.key(2), 3, 4, 2)
    X = jnp.asarray(np.random.default_rng(5).standard_normal((20, 3)))
    Y = jax.vmap(rg.network_apply, (None, 0))(params, X)  # already at the minimum: r = 0
    step = rg.levenberg_marquardt_step(params, X, Y, lam=1e-3, lambda_max=1.0)
    assert not bool(step.accepted)
    assert float(step.lam) > 1.0
    np.testing.assert_allclose(ravel_pytree(step.params)[0], ravel_pytree(params)[0])


# The LM runs below share one compiled loop (a compile costs more than a run): a 3-6-2 tanh
# network, 200 training and 50 validation rows, at most 300 epochs, patience 6.
ARCH, N_TRAIN, N_VAL, EPOCHS = (3, 6, 2), 200, 50, 300


def _lm(params, X, Y):
    end = N_TRAIN + N_VAL
    return rg.levenberg_marquardt(
        params, X[:N_TRAIN], Y[:N_TRAIN], X[N_TRAIN:end], Y[N_TRAIN:end], max_epochs=EPOCHS
    )


@pytest.fixture(scope="module")
def teacher_fit():
    """A random 3-6-2 tanh teacher and a student of the same architecture fitted by LM."""
    kt, kb, kx, ks = jax.random.split(jax.random.key(3), 4)
    teacher = rg.init_network(kt, *ARCH)
    teacher = tuple(
        rg.Dense(2.0 * layer.W, 0.5 * jax.random.normal(k, layer.b.shape))
        for layer, k in zip(teacher, jax.random.split(kb, 2), strict=True)
    )
    X = jax.random.normal(kx, (N_TRAIN + 2 * N_VAL, 3))
    Y = jax.vmap(rg.network_apply, (None, 0))(teacher, X)
    Y = (Y - Y.mean(0)[None, :]) / Y.std(0)[None, :]  # standardised outputs
    return _lm(rg.init_network(ks, *ARCH), X, Y), (X, Y)


def test_lm_decreases_the_training_mse_monotonically(teacher_fit):
    result, _ = teacher_fit
    k = int(result.epochs)
    assert k > 10
    train = np.asarray(result.train_mse)
    assert np.all(np.isfinite(train[: k + 1])) and np.all(np.isnan(train[k + 1 :]))
    assert np.all(np.diff(train[: k + 1]) < 0)


def test_lm_fits_a_teacher_network(teacher_fit):
    result, (X, Y) = teacher_fit
    pred = jax.vmap(rg.network_apply, (None, 0))(result.params, X[N_TRAIN + N_VAL :])
    test_mse = float(jnp.mean((pred - Y[N_TRAIN + N_VAL :]) ** 2))
    assert float(result.val_mse[result.best_epoch]) < 1e-4
    assert test_mse < 1e-3, test_mse  # outputs have unit variance


@pytest.mark.parametrize("seed", [0, 1])
def test_early_stopping_returns_the_best_validation_parameters(seed):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((N_TRAIN + N_VAL, 3))
    Y = np.sin(X[:, :2]) + rng.standard_normal((N_TRAIN + N_VAL, 2))  # noise σ = 1: overfits
    result = _lm(rg.init_network(jax.random.key(seed), *ARCH), X, Y)
    assert int(result.stop_reason) == rg.STOP_PATIENCE
    best, epochs = int(result.best_epoch), int(result.epochs)
    assert epochs == best + 6  # six validation rises after the best epoch
    val = np.asarray(result.val_mse)
    np.testing.assert_allclose(val[best], np.nanmin(val))
    pred = jax.vmap(rg.network_apply, (None, 0))(result.params, jnp.asarray(X[N_TRAIN:]))
    np.testing.assert_allclose(float(jnp.mean((pred - Y[N_TRAIN:]) ** 2)), val[best], rtol=1e-10)
    assert np.all(val[best + 1 : epochs + 1] > val[best])
    train = np.asarray(result.train_mse)
    assert train[epochs] < train[best]  # training went on improving past the best epoch


def test_lm_checks_its_arguments():
    params = rg.init_network(jax.random.key(0), 3, 4, 2)
    X, Y = jnp.zeros((10, 3)), jnp.zeros((10, 2))
    with pytest.raises(ValueError, match="`Y`"):
        rg.levenberg_marquardt(params, X, jnp.zeros((10, 3)))
    with pytest.raises(ValueError, match="`Y`"):
        rg.levenberg_marquardt(params, X, jnp.zeros((9, 2)))
    with pytest.raises(ValueError, match="`X_val`"):
        rg.levenberg_marquardt(params, X, Y, X_val=jnp.zeros((5, 3)))
    with pytest.raises(ValueError, match="`up`"):
        rg.levenberg_marquardt(params, X, Y, up=0.5)
    with pytest.raises(ValueError, match="`patience`"):
        rg.levenberg_marquardt(params, X, Y, patience=0)


def test_split_stratified():
    groups = np.repeat(["cylinder", "box", "ball"], [138, 103, 93])
    split = rg.split_stratified(groups, seed=0)
    everything = np.concatenate(split)
    np.testing.assert_array_equal(np.sort(everything), np.arange(groups.size))
    for g, n in (("cylinder", 138), ("box", 103), ("ball", 93)):
        counts = [np.sum(groups[part] == g) for part in split]
        assert abs(counts[0] - 0.7 * n) <= 1 and abs(counts[1] - 0.15 * n) <= 1
    again = rg.split_stratified(groups, seed=0)
    for a, b in zip(split, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(rg.split_stratified(groups, seed=1).train, split.train)
    with pytest.raises(ValueError, match="`fractions`"):
        rg.split_stratified(groups, (0.7, 0.2, 0.2))


def test_general_policy_and_architecture_search():
    # two objects of 150 examples, split 2/3, 1/6, 1/6: the shapes of the runs above
    rng = np.random.default_rng(7)
    groups = np.repeat([0, 1], 150)
    U = rng.standard_normal((300, 3)) * 3.0 + 1.0
    Y = np.stack([0.02 * np.tanh(U[:, 0] - 1), 0.3 * np.sin(U[:, 1] / 3.0)], axis=1) + 0.5
    fractions = (2 / 3, 1 / 6, 1 / 6)
    fit = rg.fit_general_policy(
        jax.random.key(0), U, Y, groups, hidden=6, fractions=fractions, max_epochs=EPOCHS
    )
    assert (fit.split.train.size, fit.split.val.size) == (N_TRAIN, N_VAL)
    assert rg.count_parameters(fit.policy.params) == 3 * 6 + 6 + 6 * 2 + 2
    assert float(fit.test_mse) < 0.01  # standardised units
    test = fit.split.test
    pred = jax.vmap(rg.general_policy_apply, (None, 0))(fit.policy, jnp.asarray(U[test]))
    raw_mse = np.mean((np.asarray(pred) - Y[test]) ** 2, axis=0)
    np.testing.assert_array_less(raw_mse, 0.01 * Y[fit.split.train].var(axis=0))
    search = rg.architecture_search(
        jax.random.key(1),
        U,
        Y,
        groups,
        widths=(6,),
        depths=(1, 2),
        fractions=fractions,
        max_epochs=EPOCHS,
    )
    assert search.hidden == [(6,), (6, 6)]
    assert search.n_params == [38, 80]
    chex.assert_shape(search.val_mse, (2, 1))
    assert search.best in search.hidden and np.all(np.isfinite(search.val_mse))
