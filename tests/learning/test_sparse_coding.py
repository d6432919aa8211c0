"""OMP and K-SVD (spec ch. 5 §2.2; acceptance checks C1 and C2): exact support recovery,
residual orthogonality, agreement with scikit-learn's ``orthogonal_mp``, monotone K-SVD
with unit-norm atoms, planted-dictionary recovery, the one-atom reduction to the leading
singular vector, dead-atom resets, jit/vmap and named input errors.

Each distinct (shape, static argument) pair costs an XLA compilation of about a second on
a two-core machine, so the tests share shapes where they can."""

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.linear_model import orthogonal_mp

from perceptjax.learning.sparse_coding import KSVDResult, OMPResult, ksvd, omp, omp_batch


def _unit_columns(a):
    return a / np.linalg.norm(a, axis=0, keepdims=True)


def _sparse_codes(rng, n, M, K):
    """n codes [n, M] with K non-zeros of magnitude U[0.5, 1.5] and random signs."""
    X = np.zeros((n, M))
    supports = []
    for i in range(n):
        s = rng.choice(M, K, replace=False)
        X[i, s] = rng.uniform(0.5, 1.5, K) * rng.choice([-1.0, 1.0], K)
        supports.append(frozenset(s.tolist()))
    return X, supports


@pytest.fixture(scope="module")
def c1_problem():
    """C1: 1000 signals y = D x* with a column-normalised Gaussian D (H=64, M=128)."""
    rng = np.random.default_rng(1)
    D = _unit_columns(rng.normal(size=(64, 128)))
    X, supports = _sparse_codes(rng, 1000, 128, 4)
    return D, X @ D.T, X, supports


# OMP written for one signal, vmapped at the call site
omp_vmapped = jax.vmap(functools.partial(omp, sparsity=4, return_support=True), in_axes=(None, 0))


# ---------------------------------------------------------------------------------------
# C1: OMP


def test_c1_support_recovered_in_98_percent_of_1000_trials(c1_problem):
    D, Y, X, supports = c1_problem
    res = omp_vmapped(jnp.asarray(D), jnp.asarray(Y))
    chex.assert_shape([res.codes, res.support], [(1000, 128), (1000, 4)])
    ok = np.array(
        [frozenset(s.tolist()) == t for s, t in zip(np.asarray(res.support), supports, strict=True)]
    )
    assert ok.mean() >= 0.98, ok.mean()  # a reference computation gives 99.9%
    # where the support is right, so are the coefficients (an exact fit)
    np.testing.assert_allclose(np.asarray(res.codes)[ok], X[ok], atol=1e-10)


def test_c1_residual_orthogonal_to_selected_atoms(c1_problem):
    """|D_Sᵀ r| < 1e-8, float64: on the C1 signals and on generic ones (non-zero r)."""
    D, Y_c1, _, _ = c1_problem
    Y_generic = np.random.default_rng(2).normal(size=Y_c1.shape)
    for Y in (Y_c1, Y_generic):
        res = omp_vmapped(jnp.asarray(D), jnp.asarray(Y))
        codes, support = np.asarray(res.codes), np.asarray(res.support)
        assert (support >= 0).all()
        R = Y - codes @ D.T
        worst = np.abs(np.einsum("nkh,nh->nk", D.T[support], R)).max()  # D_S: [N, K, H]
        assert worst < 1e-8, worst
    assert np.linalg.norm(R, axis=1).min() > 1e-2  # the generic residuals are not zero


@pytest.mark.parametrize("H, M, K", [(20, 60, 6), (12, 12, 12)])
def test_omp_matches_sklearn_and_never_selects_an_atom_twice(H, M, K):
    """Against ``sklearn.linear_model.orthogonal_mp`` on a coherent dictionary (a third
    of the atoms are perturbed copies of another third); K = H = M is a full pursuit:
    every atom once and an exact fit."""
    rng = np.random.default_rng(H + M + K)
    base = rng.normal(size=(H, M // 3))
    D = np.concatenate(
        [base, base + 0.1 * rng.normal(size=base.shape), rng.normal(size=(H, M - 2 * (M // 3)))],
        axis=1,
    )
    D = _unit_columns(D)
    Y = rng.normal(size=(25, H))
    res = omp_batch(jnp.asarray(D), jnp.asarray(Y), K, return_support=True)
    ref = orthogonal_mp(D, Y.T, n_nonzero_coefs=K).T
    np.testing.assert_allclose(np.asarray(res.codes), ref, atol=1e-9)
    assert all(len(set(s.tolist())) == K for s in np.asarray(res.support))
    assert (np.count_nonzero(np.asarray(res.codes), axis=1) == K).all()
    if K == H:
        np.testing.assert_allclose(np.asarray(res.codes) @ D.T, Y, atol=1e-9)


@pytest.fixture(scope="module")
def small():
    rng = np.random.default_rng(5)
    return _unit_columns(rng.normal(size=(9, 30))), rng.normal(size=(37, 9))


def test_early_stop_on_explained_and_zero_signals(small):
    """y in the span of 2 atoms with K = 3: two atoms, then none (a −1 slot); an exact
    duplicate of a selected atom is not picked as well; y = 0 gives the zero code."""
    D = small[0].copy()
    D[:, 7] = D[:, 3]
    x = np.zeros(30)
    x[[3, 11]] = [1.0, -0.7]
    res = omp(jnp.asarray(D), jnp.asarray(D @ x), 3, return_support=True)
    assert isinstance(res, OMPResult)
    chex.assert_shape([res.codes, res.support], [(30,), (3,)])
    support = np.asarray(res.support)
    assert sorted(support[:2].tolist()) == [3, 11] and support[2] == -1
    np.testing.assert_allclose(np.asarray(res.codes), x, atol=1e-12)
    zero = omp(jnp.asarray(D), jnp.zeros(9), 3, return_support=True)
    assert (np.asarray(zero.codes) == 0).all() and (np.asarray(zero.support) == -1).all()


def test_omp_single_and_batch_agree(small):
    """The jitted single-signal ``omp`` (vmapped at the call site in the C1 tests) and the
    chunked ``omp_batch`` (a vmap inside ``lax.map``) agree row by row."""
    D, Y = small
    single = np.stack([omp(D, y, 3, return_support=True).codes for y in Y])
    batched = np.asarray(omp_batch(jnp.asarray(D), jnp.asarray(Y), 3, chunk_size=16))
    chex.assert_shape(batched, (37, 30))  # 3 chunks of 16, the last one padded
    np.testing.assert_allclose(batched, single, atol=1e-13)
    assert (np.count_nonzero(batched, axis=1) == 3).all()


def test_omp_float32(small):
    D, Y = small
    x64 = np.asarray(omp_batch(jnp.asarray(D), jnp.asarray(Y), 3, chunk_size=16))
    x32 = omp_batch(jnp.asarray(D, jnp.float32), jnp.asarray(Y, jnp.float32), 3, chunk_size=16)
    assert x32.dtype == jnp.float32
    same = ((np.asarray(x32) != 0) == (x64 != 0)).all(axis=1)
    assert same.mean() > 0.9  # the same supports, up to near-ties
    np.testing.assert_allclose(np.asarray(x32)[same], x64[same], atol=1e-4)


@pytest.mark.parametrize(
    "args, match",
    [
        ((np.eye(4), np.ones(4), 0), "sparsity"),
        ((np.eye(4), np.ones(4), 5), "sparsity"),  # K > H
        ((np.ones((8, 3)), np.ones(8), 4), "sparsity"),  # K > M
        ((np.eye(4), np.ones(4), 2.0), "sparsity"),
        ((np.ones(4), np.ones(4), 1), "`D`"),
        ((np.eye(4), np.ones(5), 1), "`y`"),
        ((np.eye(4), np.ones((2, 4)), 1), "`y`"),
    ],
)
def test_omp_bad_inputs_are_named(args, match):
    with pytest.raises(ValueError, match=match):
        omp(*args)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"Y": np.ones((5, 3))}, "`Y`"),
        ({"Y": np.ones(4)}, "`Y`"),
        ({"sparsity": 0}, "sparsity"),
        ({"chunk_size": 0}, "chunk_size"),
    ],
)
def test_omp_batch_bad_inputs_are_named(kw, match):
    args = {"D": np.eye(4), "Y": np.ones((5, 4)), "sparsity": 2} | kw
    with pytest.raises(ValueError, match=match):
        omp_batch(**args)


# ---------------------------------------------------------------------------------------
# C2: K-SVD


@pytest.fixture(scope="module")
def planted():
    """Noise-free data from a planted 16 × 32 dictionary, K = 2."""
    rng = np.random.default_rng(7)
    D_true = _unit_columns(rng.normal(size=(16, 32)))
    X, _ = _sparse_codes(rng, 3000, 32, 2)
    return D_true, X @ D_true.T


@pytest.fixture(scope="module")
def planted_fit(planted):
    _, Y = planted
    return ksvd(jax.random.key(0), jnp.asarray(Y), 32, 2, 25)


def test_c2_rmse_non_increasing_and_atoms_unit_norm(planted_fit):
    D, rmse = planted_fit
    assert isinstance(planted_fit, KSVDResult)
    chex.assert_shape([D, rmse], [(16, 32), (26,)])
    rmse = np.asarray(rmse)
    assert np.all(np.diff(rmse) <= 1e-10), np.diff(rmse).max()
    np.testing.assert_allclose(np.linalg.norm(np.asarray(D), axis=0), 1.0, atol=1e-12)
    assert rmse[-1] < 0.5 * rmse[0]  # far better than the initial dictionary of data signals


def test_c2_recovers_planted_dictionary(planted, planted_fit):
    D_true, _ = planted
    cos = np.abs(np.asarray(planted_fit.dictionary).T @ D_true)  # [learned, true]
    matched = (cos.max(axis=0) > 0.99).mean()
    # K-SVD started from data signals settles in a local minimum here with 75-88% of the
    # atoms found (data seeds 7-9, two initialisations each; this one finds 28 of 32):
    # the misses are atoms that mix two true ones, next to rarely used near-copies
    assert matched >= 0.7, matched


def test_ksvd_one_atom_reduces_to_leading_singular_vector():
    """M = 1, K = 1: every signal uses the atom, E_m = Y, and the rank-1 update (run to
    convergence by many power steps) is Y's leading right singular vector."""
    rng = np.random.default_rng(9)
    Y = rng.normal(size=(400, 5)) @ np.diag([3.0, 1.5, 1.0, 0.5, 0.2])
    D, rmse = ksvd(jax.random.key(2), jnp.asarray(Y), 1, 1, 1, power_iterations=200)
    v1 = np.linalg.svd(Y, full_matrices=False)[2][0]
    np.testing.assert_allclose(abs(float(np.asarray(D)[:, 0] @ v1)), 1.0, atol=1e-10)
    s = np.linalg.svd(Y, compute_uv=False)
    np.testing.assert_allclose(float(rmse[-1]), np.sqrt(np.sum(s[1:] ** 2) / Y.size), rtol=1e-8)


def test_ksvd_resets_an_unused_atom_and_plain_recoding_descends():
    """An exact duplicate atom is never selected (its copy wins the argmax tie and then
    leaves it no correlation), so the sweep resets it to a normalised data signal. With
    plain OMP re-coding (monotone=False) the atoms stay unit-norm and the error drops."""
    rng = np.random.default_rng(10)
    Y = rng.normal(size=(300, 6))
    D0 = _unit_columns(rng.normal(size=(6, 8)))
    D0[:, 5] = D0[:, 2]
    D, rmse = ksvd(
        jax.random.key(3), jnp.asarray(Y), 8, 2, 1, initial_dictionary=D0, monotone=False
    )
    D = np.asarray(D)
    Yn = Y / np.linalg.norm(Y, axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs(Yn @ D[:, 5]).max(), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(D, axis=0), 1.0, atol=1e-12)
    assert float(rmse[-1]) < float(rmse[0])


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"num_atoms": 0}, "num_atoms"),
        ({"num_atoms": 200}, "num_atoms"),  # more atoms than signals
        ({"sparsity": 0}, "sparsity"),
        ({"sparsity": 5}, "sparsity"),  # > H
        ({"iterations": -1}, "iterations"),
        ({"Y": np.ones(10)}, "`Y`"),
        ({"power_iterations": 0}, "power_iterations"),
        ({"initial_dictionary": np.ones((4, 3))}, "initial_dictionary"),
    ],
)
def test_ksvd_bad_inputs_are_named(kw, match):
    args = {
        "key": jax.random.key(0),
        "Y": np.random.default_rng(0).normal(size=(50, 4)),
        "num_atoms": 8,
        "sparsity": 2,
        "iterations": 1,
    } | kw
    with pytest.raises(ValueError, match=match):
        ksvd(**args)
