"""Time-varying linear-Gaussian (TVLG) policies and dynamics (dissertation ch. 6, spec §2–§3.4).

Notation (one condition, horizon T, state x [n], control u [m]):

- policy ``p(u_t | x_t) = N(K_t x_t + k_t, Σ_t)`` with ``Σ_t = L_t L_tᵀ``; sampling uses stored
  noise, ``u_t = K_t x_t + k_t + L_t ε_t`` (6.7);
- fitted dynamics ``p(x_{t+1} | x_t, u_t) = N(f_{xu,t} [x_t; u_t] + f_{c,t}, F_t)`` for
  t = 1..T-1, and an initial state ``N(μ_{x,1}, Σ_{x,1})``.

Everything here is for one condition; vmap over conditions at the call site. The TVLG
algebra is meant to run in float64 (``jax_enable_x64``): LQR-FLM's multipliers range over
[1e-8, 1e16].
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from perceptjax.core.checks import check_positive, check_shape
from perceptjax.core.linalg import symmetrize


class TVLGPolicy(NamedTuple):
    """``N(K_t x + k_t, Σ_t)`` for t = 1..T.

    Attributes:
      K: [T, m, n] feedback gains.
      k: [T, m] feed-forward terms.
      cov: [T, m, m] covariances Σ_t.
      chol: [T, m, m] lower Cholesky factors L_t of Σ_t.
    """

    K: jax.Array
    k: jax.Array
    cov: jax.Array
    chol: jax.Array


class TVLGDynamics(NamedTuple):
    """Fitted linear-Gaussian dynamics of one condition.

    Attributes:
      fxu: [T-1, n, n+m] ``[f_x f_u]``.
      fc: [T-1, n] bias.
      cov: [T-1, n, n] process covariance F_t.
      x0_mean: [n] μ_{x,1}.
      x0_cov: [n, n] Σ_{x,1}.
    """

    fxu: jax.Array
    fc: jax.Array
    cov: jax.Array
    x0_mean: jax.Array
    x0_cov: jax.Array


class Samples(NamedTuple):
    """N rollouts of one condition (leaves gain a leading [M] axis when stacked over
    conditions).

    Attributes:
      x: [N, T, n] states; u: [N, T, m] controls; eps: [N, T, m] the standard-normal noise
      that generated u; c: [N, T] per-step costs.
    """

    x: jax.Array
    u: jax.Array
    eps: jax.Array
    c: jax.Array


class StateMarginals(NamedTuple):
    """Gaussian marginals of a TVLG policy under TVLG dynamics (spec §3.4).

    Attributes:
      x_mean: [T, n]; x_cov: [T, n, n]; u_mean: [T, m]; xu_cov: [T, n+m, n+m].
    """

    x_mean: jax.Array
    x_cov: jax.Array
    u_mean: jax.Array
    xu_cov: jax.Array


def make_policy(K: jax.Array, k: jax.Array, cov: jax.Array) -> TVLGPolicy:
    """Builds a :class:`TVLGPolicy`, symmetrising ``cov`` and computing its factor.

    Raises ``ValueError`` for mis-shaped inputs; a non-positive-definite ``cov`` yields a
    factor with NaNs, detected by :func:`check_policy_finite`.
    """
    if K.ndim != 3:
        raise ValueError(f"`K` must have shape (T, m, n); got shape {K.shape}.")
    T, m, _ = K.shape
    check_shape("k", k, (T, m))
    check_shape("cov", cov, (T, m, m))
    cov = symmetrize(cov)
    return TVLGPolicy(K=K, k=k, cov=cov, chol=jnp.linalg.cholesky(cov))


def init_policy(horizon: int, state_dim: int, action_dim: int, sigma0: float = 0.5, dtype=None):
    """The zero-mean initial policy ``K = 0, k = 0, Σ = σ₀² I`` (spec §3.9)."""
    check_positive("sigma0", sigma0)
    dtype = dtype or jnp.zeros(()).dtype
    T, n, m = int(horizon), int(state_dim), int(action_dim)
    eye = jnp.broadcast_to(jnp.eye(m, dtype=dtype), (T, m, m))
    return TVLGPolicy(
        K=jnp.zeros((T, m, n), dtype),
        k=jnp.zeros((T, m), dtype),
        cov=sigma0**2 * eye,
        chol=sigma0 * eye,
    )


def pd_policy(
    horizon: int,
    x0: jax.Array,
    action_dim: int,
    pos_gain: float = 10.0,
    vel_gain: float = 0.1,
    sigma: float = 1.0,
) -> TVLGPolicy:
    """The public GPS code's PD initial controller (``init_pd``): the joint positions held at
    the start, ``u_t = −k_p (q_t − q_0) − k_v q̇_t + σ ε_t``, the same at every step.

    The TVLG state must start with the m actuated joint positions and then their m
    velocities (``x[:m]``, ``x[m:2m]``), as in the reacher, pusher and door states.
    GPS's defaults are ``k_p = 10`` and ``k_v = 0.01 k_p``, with a large exploration
    variance (``init_var = 10``): the noise saturates the torque limits.

    Arguments:
      horizon: T; x0: [n] the condition's initial TVLG state; action_dim: m.
      pos_gain, vel_gain: k_p, k_v (action units per rad and per rad/s).
      sigma: exploration std (actions are clipped to [-1, 1] by the environments).

    Returns:
      a :class:`TVLGPolicy` with K [T, m, n], k [T, m], cov and chol [T, m, m].
    """
    check_positive("sigma", sigma)
    x0 = jnp.asarray(x0)
    T, n, m = int(horizon), int(x0.shape[-1]), int(action_dim)
    if x0.ndim != 1 or n < 2 * m:
        raise ValueError(
            f"`x0` must be one TVLG state [n] with n >= 2 * action_dim = {2 * m} (positions "
            f"then velocities of the joints); got shape {x0.shape}."
        )
    dtype = x0.dtype
    eye = jnp.eye(m, dtype=dtype)
    K = -jnp.concatenate([pos_gain * eye, vel_gain * eye, jnp.zeros((m, n - 2 * m), dtype)], axis=1)
    k = -K @ x0
    cov = jnp.broadcast_to(sigma**2 * eye, (T, m, m))
    return TVLGPolicy(
        K=jnp.broadcast_to(K, (T, m, n)),
        k=jnp.broadcast_to(k, (T, m)),
        cov=cov,
        chol=jnp.broadcast_to(sigma * eye, (T, m, m)),
    )


def policy_action(policy: TVLGPolicy, t, x: jax.Array, eps: jax.Array) -> jax.Array:
    """``u_t = K_t x + k_t + L_t ε`` for state ``x`` [n] and standard-normal ``eps`` [m]."""
    return policy.K[t] @ x + policy.k[t] + policy.chol[t] @ eps


def implied_noise(policy: TVLGPolicy, x: jax.Array, u: jax.Array) -> jax.Array:
    """The standard-normal noise ε [N, T, m] with which ``policy`` would have taken the
    actions ``u`` [N, T, m] at the states ``x`` [N, T, n]: ``ε = L_t⁻¹(u − K_t x − k_t)``
    (e.g. samples of another policy, re-expressed as samples of this one)."""
    mean = jnp.einsum("tmn,itn->itm", policy.K, x) + policy.k[None]
    solve = lambda L, r: jax.scipy.linalg.solve_triangular(L, r.T, lower=True).T
    return jax.vmap(solve, in_axes=(0, 1), out_axes=1)(policy.chol, u - mean)


def policy_mean(policy: TVLGPolicy, t, x: jax.Array) -> jax.Array:
    """Mean action ``K_t x + k_t`` [m]."""
    return policy.K[t] @ x + policy.k[t]


def forward_marginals(policy: TVLGPolicy, dyn: TVLGDynamics) -> StateMarginals:
    """Propagates ``policy`` through ``dyn`` from the initial state (spec §3.4)."""

    def step(carry, inputs):
        mu_x, cov_x = carry
        K, k, cov_u, fxu, fc, F = inputs
        mu_u = K @ mu_x + k
        cxk = cov_x @ K.T
        xu_cov = jnp.block([[cov_x, cxk], [cxk.T, K @ cxk + cov_u]])
        mu_xu = jnp.concatenate([mu_x, mu_u])
        nxt = (fxu @ mu_xu + fc, symmetrize(fxu @ xu_cov @ fxu.T + F))
        return nxt, (mu_x, cov_x, mu_u, symmetrize(xu_cov))

    fxu, fc, F = pad_dynamics(dyn)
    _, (x_mean, x_cov, u_mean, xu_cov) = jax.lax.scan(
        step, (dyn.x0_mean, dyn.x0_cov), (policy.K, policy.k, policy.cov, fxu, fc, F)
    )
    return StateMarginals(x_mean, x_cov, u_mean, xu_cov)


def pad_dynamics(dyn: TVLGDynamics):
    """Appends a zero transition for t = T so scans can run over all T steps."""
    return (
        jnp.concatenate([dyn.fxu, jnp.zeros_like(dyn.fxu[:1])]),
        jnp.concatenate([dyn.fc, jnp.zeros_like(dyn.fc[:1])]),
        jnp.concatenate([dyn.cov, jnp.zeros_like(dyn.cov[:1])]),
    )


def policy_kl(new: TVLGPolicy, ref: TVLGPolicy, x_mean: jax.Array, x_cov: jax.Array):
    """Per-step ``E_{x∼N(x_mean, x_cov)} KL(new(·|x) ‖ ref(·|x))`` [T] (spec §3.4), clipped ≥ 0.

    Arguments:
      new, ref: policies with the same T, m, n.
      x_mean: [T, n]; x_cov: [T, n, n] state marginals to average over.
    """

    def one(K, k, cov, Kr, kr, Lr, mu, sx):
        m = k.shape[0]
        ref_inv = jax.scipy.linalg.cho_solve((Lr, True), jnp.eye(m, dtype=k.dtype))
        dK, dk = Kr - K, kr - k
        d = dK @ mu + dk
        logdet_ref = 2.0 * jnp.sum(jnp.log(jnp.diag(Lr)))
        _, logdet_new = jnp.linalg.slogdet(cov)
        kl = 0.5 * (
            jnp.trace(ref_inv @ cov)
            - m
            + logdet_ref
            - logdet_new
            + d @ ref_inv @ d
            + jnp.trace(dK.T @ ref_inv @ dK @ sx)
        )
        return jnp.maximum(kl, 0.0)

    return jax.vmap(one)(new.K, new.k, new.cov, ref.K, ref.k, ref.chol, x_mean, x_cov)


def check_policy_finite(policy: TVLGPolicy) -> jax.Array:
    """Boolean scalar: every entry of the policy (including the factor) is finite."""
    return jnp.all(jnp.array([jnp.all(jnp.isfinite(a)) for a in policy]))
