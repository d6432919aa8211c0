"""Episodic relative entropy policy search (REPS; Peters, Mülling and Altun 2010), the
policy search of the regrasping chapter (dissertation ch. 5, spec §2.6, §6 item 9).

Notation: ``θ`` [N, d] parameter samples drawn from the old policy ``q = N(μ, Σ)``,
``R`` [N] their rewards, ``η > 0`` the temperature, ``ε`` the KL bound (nats).

The update solves ``max_π ∫ π R  s.t.  KL(π ‖ q) ≤ ε``. Its solution is
``π(θ) ∝ q(θ) exp(R(θ)/η)``, with η the minimiser of the convex dual evaluated on the
samples,

    g(η) = η ε + η log (1/N) Σᵢ exp(Rᵢ/η),                                            (§2.6)
    g'(η) = ε + log (1/N) Σᵢ exp(Rᵢ/η) − Σᵢ exp(Rᵢ/η) Rᵢ / (η Σᵢ exp(Rᵢ/η))
          = ε − Σᵢ w̃ᵢ log(N w̃ᵢ),          w̃ᵢ = exp(Rᵢ/η) / Σⱼ exp(Rⱼ/η).

So g'(η) is ε minus the sample KL of the normalised weights from uniform; the KL falls
monotonically as η grows, and the minimiser is the root of ``KL(η) = ε``. It is found by
bisection on log η, with ``max R`` subtracted inside every exponential. The policy then
moves by weighted maximum likelihood (Deisenroth, Neumann and Peters 2013),

    μ' = Σᵢ w̃ᵢ θᵢ,    Σ' = Σᵢ w̃ᵢ (θᵢ − μ')(θᵢ − μ')ᵀ + ρ diag(Σ₀),

where the last term (ρ = 10⁻⁴, spec §6 item 9) keeps Σ' from collapsing with 100 samples
in 30 dimensions. Σ' is the maximum-likelihood (1/N-weighted) covariance of the spec, not
the unbiased one, so uniform weights (η → ∞) reproduce ``np.cov(θ, bias=True)``.

Departures from the spec, both for robustness: the bisection bracket ``[lo, hi]`` is on
``log(η / ΔR)`` with ``ΔR = max R − min R`` (the KL depends on R only through R/η, so this
makes the solve invariant to the reward scale; for the chapter's rewards in [0, 1] with
ΔR = 1 it is the spec's ``log η ∈ [−12, 6]``), and the two edge cases of the bracket are
resolved as documented in :func:`solve_temperature`.
"""

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import (
    check_count,
    check_covariance,
    check_positive,
    check_shape,
    is_concrete,
)
from perceptjax.core.learner import Learner
from perceptjax.core.linalg import symmetrize

__all__ = [
    "REPSState",
    "reps_dual",
    "reps_dual_grad",
    "reps_learner",
    "reps_weights",
    "sample_kl",
    "sample_parameters",
    "solve_temperature",
    "weighted_ml_update",
]


class REPSState(NamedTuple):
    """The search distribution ``π(θ) = N(mu, cov)`` of episodic REPS.

    Attributes:
      mu: [d] mean of the parameter distribution.
      cov: [d, d] covariance of the parameter distribution.
      iteration: [] number of updates applied so far (int32).
    """

    mu: jax.Array
    cov: jax.Array
    iteration: jax.Array


def _check_rewards(R) -> None:
    check_shape("R", R, (None,))
    if np.shape(R)[0] < 2:
        raise ValueError(f"`R` must hold at least 2 rewards; got shape {tuple(np.shape(R))}.")


def _check_epsilon(epsilon) -> None:
    if is_concrete(epsilon):
        check_positive("epsilon", epsilon)


def reps_dual(log_eta: jax.Array, R: jax.Array, epsilon: float) -> jax.Array:
    """The sample dual ``g(η) = η ε + η log (1/N) Σᵢ exp(Rᵢ/η)`` at ``η = exp(log_eta)``.

    Evaluated as ``η ε + max R + η log mean exp((R − max R)/η)``, which is exact and does not
    overflow for small η.

    Arguments:
      log_eta: [] log temperature.
      R: [N] rewards.
      epsilon: KL bound ε > 0.
    """
    _check_rewards(R)
    _check_epsilon(epsilon)
    eta = jnp.exp(log_eta)
    r_max = jnp.max(R)
    lse = jax.nn.logsumexp((R - r_max) / eta) - jnp.log(R.shape[0])
    return eta * epsilon + r_max + eta * lse


def reps_dual_grad(log_eta: jax.Array, R: jax.Array, epsilon: float) -> jax.Array:
    """``∂g/∂ log η = η g'(η) = η (ε − Σᵢ w̃ᵢ log(N w̃ᵢ))``, the analytic gradient of
    :func:`reps_dual` with respect to its argument ``log_eta``.

    Its sign is the sign of the spec's ``g'(η)``; it vanishes where the sample KL equals ε.
    """
    _check_rewards(R)
    _check_epsilon(epsilon)
    eta = jnp.exp(log_eta)
    return eta * (epsilon - sample_kl(reps_weights(R, eta)))


def reps_weights(R: jax.Array, eta: jax.Array) -> jax.Array:
    """Normalised weights ``w̃ᵢ = exp(Rᵢ/η) / Σⱼ exp(Rⱼ/η)`` [N] (max R subtracted first).

    Arguments:
      R: [N] rewards.
      eta: [] temperature η > 0.
    """
    _check_rewards(R)
    return jax.nn.softmax((R - jnp.max(R)) / eta)


def sample_kl(weights: jax.Array) -> jax.Array:
    """``Σᵢ w̃ᵢ log(N w̃ᵢ)``, the KL of normalised weights [N] from uniform (0 log 0 = 0).

    It is the sample estimate of KL(π ‖ q) of the reweighted policy (spec C4); it lies in
    ``[0, log N]``.
    """
    check_shape("weights", weights, (None,))
    N = weights.shape[0]
    return jnp.sum(jax.scipy.special.xlogy(weights, N * weights))


def solve_temperature(
    R: jax.Array, epsilon: float, lo: float = -12.0, hi: float = 6.0, iters: int = 60
) -> jax.Array:
    """The temperature η minimising the sample dual :func:`reps_dual`, by bisection.

    Bisects ``s = log(η / ΔR)`` on ``[lo, hi]`` for the root of ``g'(η) = ε − KL(η)``
    (ΔR = max R − min R; for rewards in [0, 1] that span the range this is the spec's
    ``log η ∈ [−12, 6]``). Works under ``jit`` and ``vmap``.

    Edge cases (g is convex, so the clipped root is the constrained minimiser):
      - constraint inactive: if the KL at the lower end is already ≤ ε (ε ≥ log(N/k)
        when k samples share the best reward), the dual decreases all the way to η → 0;
        the greedy ``η = ΔR·e^lo`` is returned, which puts the weight on the best sample(s)
        with KL < ε.
      - all rewards equal (ΔR = 0): every η gives uniform weights and KL = 0; the
        returned η is ``e^hi`` (the update then reproduces the sample mean and covariance).
      - the KL at the upper end still exceeds ε (cannot happen for ε > 10⁻⁶ at the
        default ``hi``): ``η = ΔR·e^hi`` is returned and the KL exceeds ε.

    Arguments:
      R: [N] rewards (higher is better).
      epsilon: KL bound ε > 0 (nats).
      lo, hi: bisection bracket for ``log(η / ΔR)``.
      iters: bisection steps; 60 halvings of an 18-wide bracket reach machine precision.

    Returns:
      [] the temperature η.
    """
    R = jnp.asarray(R)
    _check_rewards(R)
    _check_epsilon(epsilon)
    if not float(lo) < float(hi):
        raise ValueError(f"`lo` must be < `hi`; got lo={lo}, hi={hi}.")
    return _solve_temperature(R, epsilon, lo=float(lo), hi=float(hi), iters=int(iters))


@partial(jax.jit, static_argnames=("lo", "hi", "iters"))
def _solve_temperature(R, epsilon, lo, hi, iters):
    spread = jnp.max(R) - jnp.min(R)
    scale = jnp.where(spread > 0, spread, jnp.ones_like(spread))

    def kl_at(s):
        return sample_kl(reps_weights(R, scale * jnp.exp(s)))

    def body(_, bounds):
        a, b = bounds
        mid = 0.5 * (a + b)
        too_sharp = kl_at(mid) > epsilon  # g'(η) < 0: η must grow
        return jnp.where(too_sharp, mid, a), jnp.where(too_sharp, b, mid)

    lo_arr = jnp.asarray(lo, dtype=scale.dtype)
    hi_arr = jnp.asarray(hi, dtype=scale.dtype)
    a, b = jax.lax.fori_loop(0, iters, body, (lo_arr, hi_arr))
    s = 0.5 * (a + b)
    s = jnp.where(kl_at(lo_arr) <= epsilon, lo_arr, s)  # inactive: greedy
    s = jnp.where(spread > 0, s, hi_arr)  # equal rewards: uniform weights
    return scale * jnp.exp(s)


def weighted_ml_update(
    theta: jax.Array, weights: jax.Array, cov_floor: jax.Array | None = None
) -> tuple[jax.Array, jax.Array]:
    """Weighted maximum-likelihood Gaussian fit ``(μ', Σ')`` of samples ``theta``.

    ``μ' = Σᵢ w̃ᵢ θᵢ``, ``Σ' = Σᵢ w̃ᵢ (θᵢ − μ')(θᵢ − μ')ᵀ + diag(cov_floor)`` with the weights
    renormalised to sum to one (spec §2.6; the floor is spec §6 item 9's
    ``10⁻⁴ diag(Σ₀)``).

    Arguments:
      theta: [N, d] samples.
      weights: [N] nonnegative weights (normalised here).
      cov_floor: optional [d] added to the diagonal of Σ'.

    Returns:
      ``(mu [d], cov [d, d])``.
    """
    check_shape("theta", theta, (None, None))
    N, d = theta.shape
    check_shape("weights", weights, (N,))
    if cov_floor is not None:
        check_shape("cov_floor", cov_floor, (d,))
    w = weights / jnp.sum(weights)
    mu = w @ theta
    centred = theta - mu[None, :]
    cov = symmetrize((centred * w[:, None]).T @ centred)
    if cov_floor is not None:
        cov = cov + jnp.diag(cov_floor)
    return mu, cov


def sample_parameters(state: REPSState, key: jax.Array, n: int) -> jax.Array:
    """``n`` samples ``θ ~ N(state.mu, state.cov)`` [n, d] (``n`` static)."""
    n = check_count("n", n)
    check_shape("state.mu", state.mu, (None,))
    d = state.mu.shape[0]
    check_shape("state.cov", state.cov, (d, d))
    chol = jnp.linalg.cholesky(state.cov)
    eps = jax.random.normal(key, (n, d), dtype=state.mu.dtype)
    return state.mu[None, :] + eps @ chol.T


def _gaussian_entropy(cov: jax.Array) -> jax.Array:
    d = cov.shape[0]
    _, logdet = jnp.linalg.slogdet(cov)
    return 0.5 * (d * (1.0 + jnp.log(2.0 * jnp.pi)) + logdet)


def reps_learner(
    mu0: jax.Array, Sigma0: jax.Array, epsilon: float = 0.5, regularization: float = 1e-4
) -> Learner:
    """Episodic REPS as a :class:`~perceptjax.core.learner.Learner`.

    ``init(key) -> REPSState(mu0, Sigma0, 0)``; ``update(state, (theta [N, d], reward [N]),
    key) -> (state, metrics)`` solves the temperature for the batch (drawn from ``state``'s
    distribution by the caller, e.g. with :func:`sample_parameters`) and applies the
    weighted ML update with floor ``regularization · diag(Sigma0)``. ``key`` is unused (the
    update is deterministic); it is part of the learner interface.

    Metrics (scalars): ``eta``; ``kl`` (sample KL of the weights, ≤ ε); ``effective_samples``
    (1/Σ w̃²); ``mean_reward``, ``max_reward``, ``min_reward`` of the batch; ``entropy`` of
    the updated Gaussian (nats).

    Arguments:
      mu0: [d] initial mean (the chapter: 0).
      Sigma0: [d, d] initial covariance (the chapter: :func:`~perceptjax.learning.regrasp.
        initial_policy_cov`).
      epsilon: KL bound ε > 0 (the chapter: 0.5; sweep 0.25 / 0.5 / 1.0).
      regularization: ρ ≥ 0 of the covariance floor ρ diag(Σ₀).
    """
    mu0 = jnp.asarray(mu0)
    Sigma0 = jnp.asarray(Sigma0)
    check_shape("mu0", mu0, (None,))
    d = mu0.shape[0]
    check_covariance("Sigma0", Sigma0, size=d, definite=True)
    epsilon = check_positive("epsilon", epsilon)
    regularization = float(regularization)
    if not np.isfinite(regularization) or regularization < 0:
        raise ValueError(f"`regularization` must be a number >= 0; got {regularization!r}.")
    floor = regularization * jnp.diag(Sigma0)

    def init(key=None) -> REPSState:
        del key
        return REPSState(mu0, Sigma0, jnp.zeros((), jnp.int32))

    def update(state: REPSState, batch, key=None):
        del key
        if not isinstance(batch, tuple | list) or len(batch) != 2:
            raise ValueError("`batch` must be a pair (theta [N, d], reward [N]).")
        theta, reward = (jnp.asarray(b) for b in batch)
        check_shape("theta", theta, (None, d))
        check_shape("reward", reward, (theta.shape[0],))
        if theta.shape[0] < 2:
            raise ValueError(f"`theta` must hold at least 2 samples; got shape {theta.shape}.")
        eta = solve_temperature(reward, epsilon)
        w = reps_weights(reward, eta)
        mu, cov = weighted_ml_update(theta, w, floor.astype(theta.dtype))
        new = REPSState(mu, cov, state.iteration + 1)
        metrics = {
            "eta": eta,
            "kl": sample_kl(w),
            "effective_samples": 1.0 / jnp.sum(w**2),
            "mean_reward": jnp.mean(reward),
            "max_reward": jnp.max(reward),
            "min_reward": jnp.min(reward),
            "entropy": _gaussian_entropy(cov),
        }
        return new, metrics

    return Learner(init=init, update=update)
