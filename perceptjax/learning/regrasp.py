"""The learning pieces of self-supervised regrasping (dissertation ch. 5, spec §2.4–§2.8).

- **Features → PCA** (§2.5, §6 item 5): :func:`fit_pca`, :func:`pca_transform`; whitened
  ``φ = Λₙ^{-1/2} Uₙᵀ (F − F̄)``, from an economy SVD of the centred data.
- **Grasp-stability predictor** (§2.4, §6 items 3–4): a linear SVM (scikit-learn's
  ``LinearSVC``, liblinear) on globally scaled features, ``C`` picked by inner CV:
  :func:`fit_stability_predictor`, :func:`cross_validate_predictor`.
- **Linear regrasp policy** (§2.5, §5, §6 item 9): ``Δ = W φ`` with ``W = θ.reshape(6, n)``,
  :func:`linear_adjustment`, :func:`initial_policy_cov`, :func:`clip_adjustment`. Its
  weights are learned by REPS (:mod:`perceptjax.control.reps`).
- **General regrasp network** (§2.8, §6 item 13): ``y = W₂ tanh(W₁ u + b₁) + b₂``
  (20-20-6, 546 parameters) fitted by Levenberg–Marquardt with early stopping:
  :func:`init_network`, :func:`network_apply`, :func:`levenberg_marquardt`,
  :func:`fit_general_policy`, :func:`architecture_search`, :func:`split_stratified`.

Notation: ``F`` [N, D] ST-HMP features (D = 43 400 in the chapter), ``φ`` [n] whitened PCA
features, ``θ`` [6n] linear-policy weights, ``Δ`` [6] the adjustment
``(Δx, Δy, Δz, Δα, Δβ, Δγ)`` in metres and radians (roll, pitch, yaw), ``u`` [n_in] network
input, ``y`` [n_out] network output, ``λ`` the LM damping.
"""

import math
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from perceptjax.core.checks import as_array, check_count, check_positive, check_shape

__all__ = [
    "PCA",
    "CVResult",
    "Dense",
    "GeneralPolicy",
    "GeneralPolicyFit",
    "LMResult",
    "LMStep",
    "ArchitectureSearch",
    "Split",
    "Standardizer",
    "StabilityPredictor",
    "architecture_search",
    "clip_adjustment",
    "count_parameters",
    "cross_validate_predictor",
    "feature_scale",
    "fit_general_policy",
    "fit_pca",
    "fit_stability_predictor",
    "fit_standardizer",
    "general_policy_apply",
    "init_network",
    "initial_policy_cov",
    "levenberg_marquardt",
    "levenberg_marquardt_step",
    "linear_adjustment",
    "network_apply",
    "pca_transform",
    "split_stratified",
    "standardize",
    "unstandardize",
]

ADJUSTMENT_DIM = 6  # (Δx, Δy, Δz, Δα, Δβ, Δγ)


# ---------------------------------------------------------------------------------------
# PCA (spec §2.5)


class PCA(NamedTuple):
    """A fitted PCA ``φ = (F − mean) componentsᵀ / scale``.

    Attributes:
      mean: [D] training mean F̄.
      components: [n, D] orthonormal principal directions Uₙᵀ (rows), by decreasing
        variance; each row's largest-magnitude entry is positive.
      scale: [n] ``sqrt(explained_variance)`` if whitened, else ones.
      explained_variance: [n] variance along each component (ddof = 1, as scikit-learn).
    """

    mean: jax.Array
    components: jax.Array
    scale: jax.Array
    explained_variance: jax.Array | None = None


def fit_pca(X: jax.Array, n_components: int, whiten: bool = True) -> PCA:
    """PCA of ``X`` [N, D] from the economy SVD ``X − X̄ = U S Vᵀ`` (U [N, k], k = min(N, D)).

    Never forms the D × D covariance (D = 43 400 with N ≈ 500 in the chapter). Equals
    ``sklearn.decomposition.PCA(n_components, whiten=whiten)`` up to the sign of each
    component; the explained variance is ``S²/(N − 1)``. Whitened training data have unit
    variance (ddof = 1). A zero-variance component keeps scale 1 rather than dividing by 0.

    Arguments:
      X: [N, D] data, one row per sample.
      n_components: n ≤ min(N, D) (the chapter: 5 per object, 20 for the general policy).
      whiten: divide by the component standard deviations (spec §2.5 choice: yes).
    """
    X = as_array("X", X)
    check_shape("X", X, (None, None))
    N, D = X.shape
    n = check_count("n_components", n_components)
    if N < 2 or n > min(N, D):
        raise ValueError(
            f"`n_components` must be <= min(N, D) = {min(N, D)} (and N >= 2) for `X` of "
            f"shape {X.shape}; got {n_components}."
        )
    mean = jnp.mean(X, axis=0)
    _, S, Vt = jnp.linalg.svd(X - mean[None, :], full_matrices=False)
    S, Vt = S[:n], Vt[:n]
    pivot = jnp.argmax(jnp.abs(Vt), axis=1)
    signs = jnp.sign(jnp.take_along_axis(Vt, pivot[:, None], axis=1))
    Vt = Vt * jnp.where(signs == 0, 1.0, signs)
    var = S**2 / (N - 1)
    if whiten:
        tiny = jnp.finfo(X.dtype).eps * jnp.maximum(var[0], jnp.finfo(X.dtype).tiny)
        scale = jnp.where(var > tiny, jnp.sqrt(var), 1.0)
    else:
        scale = jnp.ones_like(var)
    return PCA(mean, Vt, scale, var)


def pca_transform(pca: PCA, X: jax.Array) -> jax.Array:
    """``φ = (X − mean) componentsᵀ / scale`` for ``X`` [..., D] → [..., n]."""
    X = as_array("X", X)
    D = pca.mean.shape[0]
    if X.ndim < 1 or X.shape[-1] != D:
        raise ValueError(f"`X` must have shape (..., {D}); got shape {X.shape}.")
    mean = jnp.broadcast_to(pca.mean, X.shape)
    Z = (X - mean) @ pca.components.T
    return Z / jnp.broadcast_to(pca.scale, Z.shape)


# ---------------------------------------------------------------------------------------
# Linear regrasp policy (spec §2.5, §5, §6 item 9)


def linear_adjustment(theta: jax.Array, phi: jax.Array) -> jax.Array:
    """``Δ = W φ`` [6] with ``W = theta.reshape(6, n)``: no bias (spec §2.5).

    ``theta = (w_x1..w_xn, w_y1..w_yn, w_z.., w_α.., w_β.., w_γ1..w_γn)`` [6n], so row k of W
    (x, y, z, roll, pitch, yaw) is ``theta[k n : (k + 1) n]``.

    Arguments:
      theta: [6n] policy weights.
      phi: [n] whitened PCA features of the failed grasp.
    """
    check_shape("phi", phi, (None,))
    n = phi.shape[0]
    check_shape("theta", theta, (ADJUSTMENT_DIM * n,))
    return theta.reshape(ADJUSTMENT_DIM, n) @ phi


_DEFAULT_STDS = (0.01, 0.01, 0.01, math.radians(10.0), math.radians(10.0), math.radians(30.0))


def initial_policy_cov(n: int = 5, stds: Sequence[float] = _DEFAULT_STDS) -> jax.Array:
    """REPS's initial Σ₀ [6n, 6n]: diagonal, variance ``(stds[k]/√n)²`` for the n weights of
    row k (spec §6 item 9).

    With whitened (unit-variance, uncorrelated) φ each output then starts with standard
    deviation ``stds[k]``: 1 cm per translation, 10°/10°/30° roll/pitch/yaw (in radians).
    """
    n = check_count("n", n)
    stds = np.asarray(stds, dtype=float)
    if stds.shape != (ADJUSTMENT_DIM,) or not np.all(stds > 0):
        raise ValueError(f"`stds` must be 6 positive numbers; got {stds.tolist()}.")
    var = np.repeat((stds / math.sqrt(n)) ** 2, n)
    return jnp.diag(jnp.asarray(var))


def clip_adjustment(
    delta: jax.Array,
    max_translation: float = 0.03,
    max_tilt: float = math.radians(20.0),
    max_yaw: float = math.radians(90.0),
) -> jax.Array:
    """Clips ``delta`` [..., 6] to ``|Δp_i| ≤ max_translation`` (m), ``|Δα|, |Δβ| ≤ max_tilt``
    and ``|Δγ| ≤ max_yaw`` (rad) (spec §5: 3 cm, 20°, 90°)."""
    if np.ndim(delta) < 1 or np.shape(delta)[-1] != ADJUSTMENT_DIM:
        raise ValueError(f"`delta` must have shape (..., 6); got shape {np.shape(delta)}.")
    for name, v in (("max_translation", max_translation), ("max_tilt", max_tilt)):
        check_positive(name, v)
    check_positive("max_yaw", max_yaw)
    bound = jnp.asarray([max_translation] * 3 + [max_tilt] * 2 + [max_yaw], dtype=delta.dtype)
    bound = jnp.broadcast_to(bound, delta.shape)
    return jnp.clip(delta, -bound, bound)


# ---------------------------------------------------------------------------------------
# Grasp-stability predictor (spec §2.4, §6 items 3-4)


def feature_scale(features) -> float:
    """The one global scaling constant of the features: the 99th percentile of the
    training entries' magnitudes (spec §6 item 3). Falls back to max |F|, then 1, when
    the percentile is 0 (features that are more than 99% zeros)."""
    a = np.abs(np.asarray(features, dtype=float))
    for s in (np.percentile(a, 99.0), a.max(initial=0.0)):
        if s > 0 and np.isfinite(s):
            return float(s)
    return 1.0


def _as_pm1(labels) -> np.ndarray:
    y = np.asarray(labels)
    if y.ndim != 1:
        raise ValueError(f"`labels` must be a rank-1 array; got shape {y.shape}.")
    values = set(np.unique(y).tolist())
    if not values <= {-1, 1} and not values <= {0, 1}:
        raise ValueError(
            f"`labels` must hold two classes, ±1 or 0/1 (or booleans); got values "
            f"{sorted(values)[:5]}."
        )
    return np.where(y > 0, 1, -1)


class StabilityPredictor(NamedTuple):
    """A fitted linear grasp-stability SVM; predicts "stable" (+1) iff ``wᵀ(F/scale) + b ≥ 0``.

    Attributes:
      svm: the fitted ``sklearn.svm.LinearSVC``.
      scale: the global feature scale (training-set 99th percentile).
      C: the regularisation constant chosen by inner cross-validation.
    """

    svm: Any
    scale: float
    C: float

    def decision_function(self, features) -> np.ndarray:
        """``wᵀ(F/scale) + b`` [N] for features [N, D]."""
        return self.svm.decision_function(np.asarray(features, dtype=float) / self.scale)

    def predict(self, features) -> np.ndarray:
        """+1 (stable) where the decision function is ≥ 0, else −1, [N]."""
        return np.where(self.decision_function(features) >= 0.0, 1, -1)


def fit_stability_predictor(
    features,
    labels,
    Cs: Sequence[float] = (0.1, 1.0, 10.0),
    inner_folds: int = 3,
    seed: int = 0,
    dual: bool = True,
    max_iter: int = 10_000,
    tol: float = 1e-4,
) -> StabilityPredictor:
    """Fits the linear SVM of spec §2.4 with ``C`` from ``Cs`` by inner stratified k-fold CV.

    The loss is liblinear's L2-regularised squared hinge,
    ``min ½‖w‖² + C Σᵢ max(0, 1 − yᵢ(wᵀFᵢ + b))²`` — the ST-HMP reference implementation's
    classifier — so ``LinearSVC(loss="squared_hinge", penalty="l2")`` is the reference
    itself rather than a reimplementation. As in liblinear, b is the weight of a constant
    feature and is regularised with w. Features are divided by one global constant
    (:func:`feature_scale` of the training features).

    ``dual=True`` by default: with D = 43 400 ≫ N = 400 the dual coordinate descent works
    in the N-dimensional dual. Measured on 2 CPU cores with N = 400, D = 43 400 dense
    nonnegative ST-HMP-like features (``max_iter=1000, tol=1e-4``): dual 1.05 / 1.11 / 1.21 s
    for C = 0.1 / 1 / 10, primal (trust-region Newton) 8.1 / 16.9 / 0.6 s; both reach the
    same w (relative difference 2·10⁻⁷ at ``tol=1e-6``).

    Arguments:
      features: [N, D] training features.
      labels: [N] ±1 (or 0/1, booleans): +1 = the object stayed in the hand.
      Cs: candidate C values (spec: {0.1, 1, 10}); one value skips the inner CV.
      inner_folds: folds of the inner CV (spec: 3).
      seed: seed of the inner fold shuffle and of liblinear's coordinate order.
      dual, max_iter, tol: passed to ``LinearSVC``.
    """
    from sklearn.model_selection import GridSearchCV, StratifiedKFold
    from sklearn.svm import LinearSVC

    F = np.asarray(features, dtype=float)
    if F.ndim != 2:
        raise ValueError(f"`features` must have shape (N, D); got shape {F.shape}.")
    y = _as_pm1(labels)
    if y.shape[0] != F.shape[0]:
        raise ValueError(f"`labels` must have shape ({F.shape[0]},); got shape {y.shape}.")
    if np.unique(y).size != 2:
        raise ValueError("`labels` must contain both classes.")
    Cs = [check_positive("Cs", c) for c in Cs]
    if not Cs:
        raise ValueError("`Cs` must not be empty.")
    scale = feature_scale(F)
    Fs = F / scale
    svm = LinearSVC(
        loss="squared_hinge",
        penalty="l2",
        dual=dual,
        max_iter=max_iter,
        tol=tol,
        random_state=seed,  # liblinear's dual coordinate descent shuffles
    )
    if len(Cs) == 1:
        svm.set_params(C=Cs[0]).fit(Fs, y)
        return StabilityPredictor(svm, scale, Cs[0])
    inner = StratifiedKFold(
        check_count("inner_folds", inner_folds), shuffle=True, random_state=seed
    )
    search = GridSearchCV(svm, {"C": Cs}, cv=inner, scoring="accuracy", refit=True, n_jobs=1)
    search.fit(Fs, y)
    return StabilityPredictor(search.best_estimator_, scale, float(search.best_params_["C"]))


class CVResult(NamedTuple):
    """Outer cross-validation of the stability predictor.

    Attributes:
      fold_accuracy: [folds] test accuracy of each outer fold.
      accuracy: mean of ``fold_accuracy``.
      accuracy_std: standard deviation (ddof = 1) of ``fold_accuracy``.
      confusion: [2, 2] counts summed over folds; rows true (−1 fail, +1 stable), columns
        predicted.
      majority_rate: fraction of the majority class in ``labels`` (the chance baseline).
      C: [folds] the C chosen in each fold.
      predictions: [N] out-of-fold predictions (±1).
    """

    fold_accuracy: np.ndarray
    accuracy: float
    accuracy_std: float
    confusion: np.ndarray
    majority_rate: float
    C: np.ndarray
    predictions: np.ndarray


def _take(raw, idx: np.ndarray):
    if hasattr(raw, "shape"):
        return raw[idx]
    return [raw[i] for i in idx]


def cross_validate_predictor(
    raw,
    labels,
    folds: int = 5,
    seed: int = 0,
    featurize: Callable | None = None,
    **fit_kwargs,
) -> CVResult:
    """Stratified ``folds``-fold CV of :func:`fit_stability_predictor` (spec §3: 5 folds).

    ``featurize(train_raw, test_raw) -> (train_F, test_F)`` is called once per fold, so
    everything fitted to data — the K-SVD dictionary, the feature scale — sees only that
    fold's training part (spec §6 item 5). The default is the identity (``raw`` are
    already features). ``raw`` is an array indexed along its first axis, or a sequence.

    Arguments:
      raw: [N, ...] per-grasp inputs (features, or tactile sequences with ``featurize``).
      labels: [N] ±1 or 0/1.
      folds: outer folds.
      seed: seed of the outer and inner fold shuffles.
      featurize: optional per-fold feature pipeline.
      **fit_kwargs: passed to :func:`fit_stability_predictor` (``Cs``, ``dual`` …).
    """
    from sklearn.model_selection import StratifiedKFold

    y = _as_pm1(labels)
    N = y.shape[0]
    if len(raw) != N:
        raise ValueError(f"`raw` must have {N} entries (one per label); got {len(raw)}.")
    folds = check_count("folds", folds)
    outer = StratifiedKFold(folds, shuffle=True, random_state=seed)
    acc, Cs = [], []
    confusion = np.zeros((2, 2), dtype=np.int64)
    predictions = np.zeros(N, dtype=np.int64)
    for train, test in outer.split(np.zeros(N), y):
        train_raw, test_raw = _take(raw, train), _take(raw, test)
        if featurize is None:
            F_tr, F_te = train_raw, test_raw
        else:
            F_tr, F_te = featurize(train_raw, test_raw)
        predictor = fit_stability_predictor(F_tr, y[train], seed=seed, **fit_kwargs)
        pred = predictor.predict(F_te)
        predictions[test] = pred
        acc.append(float(np.mean(pred == y[test])))
        Cs.append(predictor.C)
        for i, t in enumerate((-1, 1)):
            for j, p in enumerate((-1, 1)):
                confusion[i, j] += int(np.sum((y[test] == t) & (pred == p)))
    acc = np.asarray(acc)
    majority = float(max(np.mean(y == 1), np.mean(y == -1)))
    std = float(np.std(acc, ddof=1)) if folds > 1 else 0.0
    return CVResult(acc, float(acc.mean()), std, confusion, majority, np.asarray(Cs), predictions)


# ---------------------------------------------------------------------------------------
# General regrasp network (spec §2.8, §6 item 13)


class Dense(NamedTuple):
    """One layer ``W h + b``.

    Attributes:
      W: [out, in] weights.
      b: [out] biases.
    """

    W: jax.Array
    b: jax.Array


def _widths(hidden) -> tuple[int, ...]:
    if isinstance(hidden, int | np.integer):
        hidden = (hidden,)
    try:
        widths = tuple(check_count("hidden", h) for h in hidden)
    except TypeError as err:
        raise ValueError(f"`hidden` must be an int or a sequence of ints; got {hidden!r}.") from err
    return widths


def init_network(
    key: jax.Array, n_in: int = 20, hidden: int | Sequence[int] = 20, n_out: int = 6
) -> tuple[Dense, ...]:
    """Parameters of the tanh MLP ``n_in → hidden… (tanh) → n_out (linear)``.

    The chapter's general policy is ``init_network(key)``: 20 → 20 → 6, with
    ``20·20 + 20 + 20·6 + 6 = 546`` parameters. ``hidden`` is one width or a sequence of
    widths (the architecture search: depths 1–2, widths {5, 10, 20, 40}). Weights are
    Glorot-uniform, biases zero (MATLAB's LM default, Nguyen–Widrow, is a variant of the
    same scale for standardised inputs).

    Returns:
      a tuple of :class:`Dense` layers (a pytree).
    """
    sizes = (check_count("n_in", n_in), *_widths(hidden), check_count("n_out", n_out))
    return _init_network(key, sizes)


@partial(jax.jit, static_argnames="sizes")
def _init_network(key, sizes):
    keys = jax.random.split(key, len(sizes) - 1)
    layers = []
    for k, fan_in, fan_out in zip(keys, sizes[:-1], sizes[1:], strict=True):
        limit = math.sqrt(6.0 / (fan_in + fan_out))
        W = jax.random.uniform(k, (fan_out, fan_in), minval=-limit, maxval=limit)
        layers.append(Dense(W, jnp.zeros((fan_out,), W.dtype)))
    return tuple(layers)


def network_apply(params: Sequence[Dense], u: jax.Array) -> jax.Array:
    """``y = W_L tanh(… tanh(W₁ u + b₁) …) + b_L`` for one input ``u`` [n_in] → [n_out].

    Batch with ``jax.vmap(network_apply, (None, 0))``. (``2/(1 + e^{−2x}) − 1 = tanh x``,
    the chapter's activation.)
    """
    h = u
    for layer in params[:-1]:
        h = jnp.tanh(layer.W @ h + layer.b)
    return params[-1].W @ h + params[-1].b


def count_parameters(params) -> int:
    """Number of trainable scalars in a parameter pytree (546 for the general policy); also
    counts ``jax.eval_shape(init_network, ...)`` shapes without allocating."""
    return int(sum(math.prod(np.shape(leaf)) for leaf in jax.tree_util.tree_leaves(params)))


class Standardizer(NamedTuple):
    """Per-column affine scaler ``z = (x − mean) / std``.

    Attributes:
      mean: [k] column means.
      std: [k] column standard deviations (ddof = 0; 1 where a column is constant).
    """

    mean: jax.Array
    std: jax.Array


def fit_standardizer(X: jax.Array) -> Standardizer:
    """Column means and standard deviations of ``X`` [N, k]."""
    X = as_array("X", X)
    check_shape("X", X, (None, None))
    std = jnp.std(X, axis=0)
    return Standardizer(jnp.mean(X, axis=0), jnp.where(std > 0, std, 1.0))


def standardize(s: Standardizer, X: jax.Array) -> jax.Array:
    """``(X − mean) / std`` for ``X`` [..., k]."""
    return (X - jnp.broadcast_to(s.mean, X.shape)) / jnp.broadcast_to(s.std, X.shape)


def unstandardize(s: Standardizer, Z: jax.Array) -> jax.Array:
    """``Z std + mean`` for ``Z`` [..., k]."""
    return Z * jnp.broadcast_to(s.std, Z.shape) + jnp.broadcast_to(s.mean, Z.shape)


# Levenberg-Marquardt ------------------------------------------------------------------

STOP_MAX_EPOCHS, STOP_PATIENCE, STOP_LAMBDA, STOP_GRADIENT = 0, 1, 2, 3
_LAMBDA_FLOOR = 1e-20


class LMStep(NamedTuple):
    """One Levenberg–Marquardt epoch.

    Attributes:
      params: the parameters after the epoch (unchanged if no step was accepted).
      lam: [] the damping for the next epoch.
      mse: [] training MSE at ``params``.
      accepted: [] whether a step that lowers the MSE was found.
      grad_norm: [] ‖∇ MSE‖ at the start of the epoch.
    """

    params: Any
    lam: jax.Array
    mse: jax.Array
    accepted: jax.Array
    grad_norm: jax.Array


class LMResult(NamedTuple):
    """A Levenberg–Marquardt run with early stopping.

    Attributes:
      params: the parameters of the lowest validation MSE.
      best_epoch: [] the epoch of ``params`` (0 = the initial parameters).
      epochs: [] accepted steps taken.
      train_mse: [max_epochs + 1] training MSE after each epoch (index 0: initial); NaN
        after the last epoch.
      val_mse: [max_epochs + 1] validation MSE, likewise.
      lam: [] the final damping.
      stop_reason: [] 0 epoch limit, 1 validation patience, 2 λ above ``lambda_max`` (no
        decreasing step), 3 gradient below ``min_grad``.
    """

    params: Any
    best_epoch: jax.Array
    epochs: jax.Array
    train_mse: jax.Array
    val_mse: jax.Array
    lam: jax.Array
    stop_reason: jax.Array


def _residual_fns(unravel, X, Y):
    def sample_residual(p, u, y):
        return network_apply(unravel(p), u) - y

    def residuals(p):  # [N · n_out], sample-major
        return jax.vmap(sample_residual, (None, 0, 0))(p, X, Y).reshape(-1)

    def jacobian(p):  # [N · n_out, P]: per-sample reverse mode, vmapped over samples
        J = jax.vmap(jax.jacrev(sample_residual), (None, 0, 0))(p, X, Y)
        return J.reshape(-1, p.shape[0])

    return residuals, jacobian


def _lm_epoch(residuals, jacobian, p, lam, mse, up, down, lambda_max, min_grad):
    """One epoch: J once, then solve ``(JᵀJ + λI) δ = −Jᵀr`` and retry with λ·up until the
    MSE falls (λ·down on acceptance) or λ exceeds ``lambda_max``."""
    r = residuals(p)
    J = jacobian(p)
    g = J.T @ r
    H = J.T @ J
    eye = jnp.eye(p.shape[0], dtype=p.dtype)
    grad_norm = 2.0 * jnp.linalg.norm(g) / r.shape[0]

    def cond(c):
        _, lam_c, _, accepted = c
        return (~accepted) & (lam_c <= lambda_max) & (grad_norm >= min_grad)

    def body(c):
        _, lam_c, _, _ = c
        factor = jax.scipy.linalg.cho_factor(H + lam_c * eye, lower=True)
        p_try = p - jax.scipy.linalg.cho_solve(factor, g)
        mse_try = jnp.mean(residuals(p_try) ** 2)
        accepted = mse_try < mse  # False for NaN (failed factorisation)
        lam_next = jnp.where(accepted, jnp.maximum(lam_c * down, _LAMBDA_FLOOR), lam_c * up)
        return p_try, lam_next, mse_try, accepted

    init = (p, lam, mse, jnp.zeros((), bool))
    p_try, lam, mse_try, accepted = jax.lax.while_loop(cond, body, init)
    return (
        jnp.where(accepted, p_try, p),
        lam,
        jnp.where(accepted, mse_try, mse),
        accepted,
        grad_norm,
    )


def _check_data(params, X, Y, name_x="X", name_y="Y"):
    check_shape(name_x, X, (None, None))
    check_shape(name_y, Y, (X.shape[0], None))
    out = jax.eval_shape(jax.vmap(network_apply, (None, 0)), params, X)
    if out.shape != Y.shape:
        raise ValueError(
            f"`params` map `{name_x}` of shape {X.shape} to outputs of shape {out.shape}; "
            f"`{name_y}` has shape {Y.shape}."
        )


def levenberg_marquardt_step(
    params,
    X: jax.Array,
    Y: jax.Array,
    lam: float = 1e-3,
    up: float = 10.0,
    down: float = 0.1,
    lambda_max: float = 1e10,
    min_grad: float = 0.0,
) -> LMStep:
    """One LM epoch on the MSE of ``network_apply(params, X) − Y`` (see
    :func:`levenberg_marquardt`); jitted."""
    X, Y = as_array("X", X), as_array("Y", Y)
    _check_data(params, X, Y)
    return _lm_step_jit(params, X, Y, lam, up, down, lambda_max, min_grad)


@jax.jit
def _lm_step_jit(params, X, Y, lam, up, down, lambda_max, min_grad):
    p, unravel = ravel_pytree(params)
    residuals, jacobian = _residual_fns(unravel, X, Y)
    mse = jnp.mean(residuals(p) ** 2)
    p, lam, mse, accepted, grad_norm = _lm_epoch(
        residuals, jacobian, p, jnp.asarray(lam, p.dtype), mse, up, down, lambda_max, min_grad
    )
    return LMStep(unravel(p), lam, mse, accepted, grad_norm)


class _LMCarry(NamedTuple):
    p: jax.Array
    lam: jax.Array
    mse: jax.Array
    best_p: jax.Array
    best_val: jax.Array
    best_epoch: jax.Array
    fails: jax.Array
    epoch: jax.Array
    reason: jax.Array
    done: jax.Array
    train_hist: jax.Array
    val_hist: jax.Array


def _lm_run(
    params, X, Y, X_val, Y_val, lambda0, up, down, lambda_max, min_grad, max_epochs, patience
):
    p0, unravel = ravel_pytree(params)
    residuals, jacobian = _residual_fns(unravel, X, Y)
    val_residuals, _ = _residual_fns(unravel, X_val, Y_val)

    def val_mse(p):
        return jnp.mean(val_residuals(p) ** 2)

    mse0, val0 = jnp.mean(residuals(p0) ** 2), val_mse(p0)
    nan = jnp.full((max_epochs + 1,), jnp.nan, p0.dtype)
    int0 = jnp.zeros((), jnp.int32)
    carry = _LMCarry(
        p0,
        jnp.asarray(lambda0, p0.dtype),
        mse0,
        p0,
        val0,
        int0,
        int0,
        int0,
        jnp.asarray(STOP_MAX_EPOCHS, jnp.int32),
        jnp.zeros((), bool),
        nan.at[0].set(mse0),
        nan.at[0].set(val0),
    )

    def cond(c):
        return (~c.done) & (c.epoch < max_epochs)

    def body(c):
        p, lam, mse, accepted, grad_norm = _lm_epoch(
            residuals, jacobian, c.p, c.lam, c.mse, up, down, lambda_max, min_grad
        )
        v = val_mse(p)
        epoch = c.epoch + accepted.astype(jnp.int32)
        better = accepted & (v < c.best_val)
        worse = accepted & (v > c.best_val)
        fails = jnp.where(better, 0, c.fails + worse.astype(jnp.int32))
        reason = jnp.where(
            grad_norm < min_grad,
            STOP_GRADIENT,
            jnp.where(
                ~accepted, STOP_LAMBDA, jnp.where(fails >= patience, STOP_PATIENCE, c.reason)
            ),
        )
        done = (~accepted) | (fails >= patience)
        return _LMCarry(
            p,
            lam,
            mse,
            jnp.where(better, p, c.best_p),
            jnp.where(better, v, c.best_val),
            jnp.where(better, epoch, c.best_epoch),
            fails,
            epoch,
            reason.astype(jnp.int32),
            done,
            jnp.where(accepted, c.train_hist.at[epoch].set(mse), c.train_hist),
            jnp.where(accepted, c.val_hist.at[epoch].set(v), c.val_hist),
        )

    c = jax.lax.while_loop(cond, body, carry)
    return LMResult(
        unravel(c.best_p), c.best_epoch, c.epoch, c.train_hist, c.val_hist, c.lam, c.reason
    )


_lm_run_jit = jax.jit(_lm_run, static_argnames=("max_epochs", "patience"))


def levenberg_marquardt(
    params,
    X: jax.Array,
    Y: jax.Array,
    X_val: jax.Array | None = None,
    Y_val: jax.Array | None = None,
    lambda0: float = 1e-3,
    up: float = 10.0,
    down: float = 0.1,
    max_epochs: int = 1000,
    patience: int = 6,
    lambda_max: float = 1e10,
    min_grad: float = 1e-12,
) -> LMResult:
    """Levenberg–Marquardt on the MSE of ``network_apply(params, X) − Y``, with early stopping
    on ``(X_val, Y_val)`` (spec §2.8; the constants are MATLAB ``trainlm``'s defaults).

    Each epoch stacks the residuals ``r`` [N·n_out] and their Jacobian ``J`` [N·n_out, P]
    (per-sample ``jax.jacrev``, vmapped over samples: the same J as ``jax.jacfwd`` of the
    stacked residuals, without P forward copies of the batch), then solves
    ``(JᵀJ + λI) δ = −Jᵀr`` by Cholesky. A step that lowers the training MSE is accepted
    and λ ← down·λ; otherwise λ ← up·λ and the epoch retries (at most until λ >
    ``lambda_max``, which ends the run). So the training MSE falls strictly over accepted
    steps. After each accepted step the validation MSE is computed; ``patience``
    consecutive rises above the best stop the run, and the parameters of the best
    validation MSE are returned. The loop is one ``lax.while_loop`` (jitted; it vmaps over
    initialisations). λ is floored at 10⁻²⁰.

    Inputs and outputs should be standardised (:func:`fit_standardizer`;
    :func:`fit_general_policy` does it). Without a validation set the training set stands
    in, and the run ends by the epoch limit, λ or the gradient.

    Arguments:
      params: initial parameters (:func:`init_network`).
      X, Y: [N, n_in], [N, n_out] training data.
      X_val, Y_val: optional [N_val, n_in], [N_val, n_out] validation data.
      lambda0: initial damping (10⁻³).
      up, down: λ factors on rejection (10) and acceptance (0.1).
      max_epochs: at most this many accepted steps (1000).
      patience: validation rises that stop the run (6).
      lambda_max: the damping at which the search gives up (10¹⁰).
      min_grad: stop when ‖∇ MSE‖ falls below it.
    """
    X, Y = as_array("X", X), as_array("Y", Y)
    _check_data(params, X, Y)
    if (X_val is None) != (Y_val is None):
        raise ValueError("`X_val` and `Y_val` must be given together.")
    if X_val is None:
        X_val, Y_val = X, Y
    X_val, Y_val = as_array("X_val", X_val), as_array("Y_val", Y_val)
    _check_data(params, X_val, Y_val, "X_val", "Y_val")
    for name, v in (("lambda0", lambda0), ("up", up), ("down", down), ("lambda_max", lambda_max)):
        if not isinstance(v, jax.core.Tracer):
            check_positive(name, v)
    if not isinstance(up, jax.core.Tracer) and not (float(up) > 1.0 > float(down)):
        raise ValueError(f"`up` must be > 1 and `down` < 1; got up={up}, down={down}.")
    return _lm_run_jit(
        params,
        X,
        Y,
        X_val,
        Y_val,
        lambda0,
        up,
        down,
        lambda_max,
        min_grad,
        max_epochs=check_count("max_epochs", max_epochs),
        patience=check_count("patience", patience),
    )


# Splits, the general policy and the architecture search --------------------------------


class Split(NamedTuple):
    """Disjoint index sets (sorted int arrays) of a train/validation/test split."""

    train: np.ndarray
    val: np.ndarray
    test: np.ndarray


def split_stratified(
    groups, fractions: Sequence[float] = (0.7, 0.15, 0.15), seed: int = 0
) -> Split:
    """Random train/validation/test split with ``fractions`` of every group (spec §2.8:
    70/15/15, stratified by object).

    Within each group the cut points are ``round(cumsum(fractions)·n_g)``, so every sample
    lands in exactly one set.

    Arguments:
      groups: [N] group label per sample (e.g. the object).
      fractions: three nonnegative fractions summing to 1.
      seed: seed of the permutation.
    """
    groups = np.asarray(groups)
    if groups.ndim != 1:
        raise ValueError(f"`groups` must be a rank-1 array; got shape {groups.shape}.")
    f = np.asarray(fractions, dtype=float)
    if f.shape != (3,) or np.any(f < 0) or abs(f.sum() - 1.0) > 1e-9:
        raise ValueError(
            f"`fractions` must be 3 nonnegative numbers summing to 1; got {fractions}."
        )
    rng = np.random.default_rng(seed)
    parts = ([], [], [])
    for g in np.unique(groups):
        idx = rng.permutation(np.flatnonzero(groups == g))
        cuts = np.round(np.cumsum(f)[:2] * idx.size).astype(int)
        for part, chunk in zip(parts, np.split(idx, cuts), strict=True):
            part.append(chunk)
    return Split(*(np.sort(np.concatenate(p)).astype(np.int64) for p in parts))


class GeneralPolicy(NamedTuple):
    """The general regrasp policy ``Δ = unstd(network(std(u)))``.

    Attributes:
      params: network parameters (:func:`init_network`).
      inputs: :class:`Standardizer` of the inputs (fitted on the training split).
      outputs: :class:`Standardizer` of the outputs.
    """

    params: tuple[Dense, ...]
    inputs: Standardizer
    outputs: Standardizer


def general_policy_apply(policy: GeneralPolicy, u: jax.Array) -> jax.Array:
    """The correction ``Δ`` [n_out] for one input ``u`` [n_in] (deterministic)."""
    z = network_apply(policy.params, standardize(policy.inputs, u))
    return unstandardize(policy.outputs, z)


class GeneralPolicyFit(NamedTuple):
    """Result of :func:`fit_general_policy`.

    Attributes:
      policy: the fitted :class:`GeneralPolicy`.
      lm: the :class:`LMResult` (MSEs in standardised output units).
      split: the :class:`Split` used.
      test_mse: [] test MSE in standardised output units.
    """

    policy: GeneralPolicy
    lm: LMResult
    split: Split
    test_mse: jax.Array


def _standardized_split(U, Y, split):
    U, Y = as_array("U", U), as_array("Y", Y)
    check_shape("U", U, (None, None))
    check_shape("Y", Y, (U.shape[0], None))
    sx, sy = fit_standardizer(U[split.train]), fit_standardizer(Y[split.train])
    data = {
        k: (standardize(sx, U[idx]), standardize(sy, Y[idx]))
        for k, idx in zip(("train", "val", "test"), split, strict=True)
    }
    return sx, sy, data


def fit_general_policy(
    key: jax.Array,
    U: jax.Array,
    Y: jax.Array,
    groups,
    hidden: int | Sequence[int] = 20,
    fractions: Sequence[float] = (0.7, 0.15, 0.15),
    seed: int = 0,
    **lm_kwargs,
) -> GeneralPolicyFit:
    """Trains the general regrasp network on the transfer dataset (spec §2.8, §5 S4).

    Splits stratified by ``groups``, standardises inputs and outputs on the training part,
    initialises with ``key`` and runs :func:`levenberg_marquardt` (``**lm_kwargs``) with
    early stopping on the validation part.

    Arguments:
      key: initialisation key.
      U: [N, n_in] inputs (20 whitened PCA components).
      Y: [N, n_out] targets (the linear policies' mean corrections).
      groups: [N] the object of each example.
      hidden: hidden width(s) (20).
    """
    split = split_stratified(groups, fractions, seed)
    sx, sy, data = _standardized_split(U, Y, split)
    params = init_network(key, data["train"][0].shape[1], hidden, data["train"][1].shape[1])
    params = jax.tree_util.tree_map(lambda a: a.astype(data["train"][0].dtype), params)
    lm = levenberg_marquardt(params, *data["train"], *data["val"], **lm_kwargs)
    Xt, Yt = data["test"]
    pred = jax.vmap(network_apply, (None, 0))(lm.params, Xt)
    test_mse = jnp.mean((pred - Yt) ** 2) if Xt.shape[0] else jnp.asarray(jnp.nan)
    return GeneralPolicyFit(GeneralPolicy(lm.params, sx, sy), lm, split, test_mse)


class ArchitectureSearch(NamedTuple):
    """Result of :func:`architecture_search`.

    Attributes:
      hidden: the architectures tried (tuples of hidden widths).
      n_params: parameter count of each.
      val_mse: [n_arch, restarts] best validation MSE of each run (standardised units).
      best: the architecture of the lowest mean validation MSE.
    """

    hidden: list[tuple[int, ...]]
    n_params: list[int]
    val_mse: np.ndarray
    best: tuple[int, ...]


def architecture_search(
    key: jax.Array,
    U: jax.Array,
    Y: jax.Array,
    groups,
    widths: Sequence[int] = (5, 10, 20, 40),
    depths: Sequence[int] = (1, 2),
    restarts: int = 1,
    fractions: Sequence[float] = (0.7, 0.15, 0.15),
    seed: int = 0,
    **lm_kwargs,
) -> ArchitectureSearch:
    """Validation MSE of every ``depth × width`` tanh network (equal widths per layer;
    spec §6 item 13), on one stratified split, ``restarts`` initialisations each; the
    test part is not touched. The chapter's search found nothing better than 1 × 20."""
    split = split_stratified(groups, fractions, seed)
    _, _, data = _standardized_split(U, Y, split)
    (X, Ys), (Xv, Yv) = data["train"], data["val"]
    restarts = check_count("restarts", restarts)
    archs = [(check_count("widths", w),) * check_count("depths", d) for d in depths for w in widths]
    val, counts = np.zeros((len(archs), restarts)), []
    for i, hidden in enumerate(archs):
        for j, k in enumerate(jax.random.split(jax.random.fold_in(key, i), restarts)):
            params = init_network(k, X.shape[1], hidden, Ys.shape[1])
            params = jax.tree_util.tree_map(lambda a: a.astype(X.dtype), params)
            lm = levenberg_marquardt(params, X, Ys, Xv, Yv, **lm_kwargs)
            val[i, j] = float(lm.val_mse[lm.best_epoch])
        counts.append(count_parameters(params))
    best = archs[int(np.argmin(val.mean(axis=1)))]
    return ArchitectureSearch(archs, counts, val, best)
