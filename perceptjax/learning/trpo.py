"""Trust-region policy optimisation (Schulman et al. 2015), the generator update of the
dissertation's GAIL experiments (ch. 7, spec §5 item 5).

One step maximises a surrogate ``L(θ)`` subject to a bound on the mean KL divergence from
the sampling policy:

    max_θ  L(θ)   s.t.  KL̄(π_θ_old ‖ π_θ) <= δ.

With ``g = ∇L(θ_old)`` and ``F`` the Hessian of ``KL̄`` at ``θ_old`` (the Fisher matrix),
the step direction ``d ≈ (F + c I)⁻¹ g`` comes from ``cg_iterations`` of conjugate
gradient on Fisher-vector products (a forward-over-reverse derivative of ``KL̄``, never the
matrix); the full step ``β d`` with ``β = sqrt(δ / (½ dᵀ(F + c I)d))`` has quadratic-model
KL ``δ``; a backtracking line search over ``β d · shrinkᵏ`` takes the first step whose
actual KL is within ``accept_kl × δ`` and whose surrogate improved, and otherwise keeps
``θ_old``. The constants default to GAIL's (max KL 0.01, 10 CG iterations, damping 0.1).

All functions are pure and jittable over a parameter pytree.
"""

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from perceptjax.learning.embedding_dists import gaussian_kl as embedding_kl

__all__ = ["TrpoInfo", "conjugate_gradient", "gaussian_kl", "trpo_step"]


def conjugate_gradient(
    matvec: Callable[[jax.Array], jax.Array], b: jax.Array, iterations: int, tol: float = 1e-10
) -> jax.Array:
    """``iterations`` of conjugate gradient on ``A x = b`` from ``x = 0``.

    Args:
      matvec: ``v [P] -> A v [P]`` for a symmetric positive-definite ``A``.
      b: right-hand side [P].
      iterations: CG iterations (>= 1); ``P`` of them solve the system exactly in exact
        arithmetic.
      tol: once the squared residual norm falls below ``tol`` the iterate is kept (no
        division by a vanishing curvature).

    Returns:
      ``x`` [P].
    """
    if int(iterations) < 1:
        raise ValueError(f"`iterations` must be >= 1; got {iterations!r}.")

    def body(_, carry):
        x, r, p, rr = carry
        live = rr > tol
        ap = matvec(p)
        pap = jnp.vdot(p, ap)
        alpha = jnp.where(live, rr / jnp.where(live, pap, 1.0), 0.0)
        x = x + alpha * p
        r = r - alpha * ap
        rr_new = jnp.vdot(r, r)
        beta = jnp.where(live, rr_new / jnp.where(live, rr, 1.0), 0.0)
        return x, r, r + beta * p, jnp.where(live, rr_new, rr)

    x0 = jnp.zeros_like(b)
    x, *_ = jax.lax.fori_loop(0, int(iterations), body, (x0, b, b, jnp.vdot(b, b)))
    return x


def gaussian_kl(loc_p, scale_p, loc_q, scale_q) -> jax.Array:
    """``KL(N(loc_p, diag scale_p²) ‖ N(loc_q, diag scale_q²))`` over the last axis:
    inputs ``[..., d]``, output ``[...]``. Invariant under a shared bijection of the
    action (a tanh squashing leaves it unchanged). The scale form of
    :func:`perceptjax.learning.embedding_dists.gaussian_kl`."""
    return embedding_kl(loc_p, jnp.log(scale_p), loc_q, jnp.log(scale_q))


class TrpoInfo(NamedTuple):
    """One step's diagnostics (scalars): ``kl`` the accepted step's mean KL (0 when
    rejected), ``gain`` its surrogate improvement, ``expected_gain`` the linear model's
    improvement ``g · β d`` of the full step, ``step_fraction`` the accepted share of the
    full step (0: every candidate was rejected and θ is unchanged), ``grad_norm`` ``|g|``."""

    kl: jax.Array
    gain: jax.Array
    expected_gain: jax.Array
    step_fraction: jax.Array
    grad_norm: jax.Array


def trpo_step(
    surrogate: Callable,
    kl: Callable,
    params,
    max_kl: float = 0.01,
    cg_iterations: int = 10,
    damping: float = 0.1,
    backtracks: int = 10,
    shrink: float = 0.5,
    accept_kl: float = 1.5,
):
    """One TRPO step from ``params``.

    Args:
      surrogate: ``params -> scalar`` to maximise (e.g. the mean importance-weighted
        advantage under the sampling policy).
      kl: ``params -> scalar``, the mean KL from the sampling policy; 0, with zero
        gradient, at ``params``.
      params: the sampling policy's parameters (a pytree).
      max_kl: δ, the trust region's size.
      cg_iterations, damping: conjugate-gradient iterations and the damping ``c`` added to
        the Fisher-vector products.
      backtracks, shrink: line-search candidates ``shrinkᵏ``, k = 0 … backtracks − 1, of
        the full step; all are evaluated at once (a vmap) and the first acceptable taken.
      accept_kl: a candidate is acceptable when its KL <= ``accept_kl × max_kl``, its
        surrogate rose, and both are finite.

    Returns:
      ``(new_params, TrpoInfo)``.
    """
    for name, value in (("max_kl", max_kl), ("damping", damping), ("shrink", shrink)):
        if not float(value) > 0.0:
            raise ValueError(f"`{name}` must be > 0; got {value!r}.")
    if int(backtracks) < 1:
        raise ValueError(f"`backtracks` must be >= 1; got {backtracks!r}.")
    flat, unravel = ravel_pytree(params)

    def f_surrogate(x):
        return surrogate(unravel(x))

    def f_kl(x):
        return kl(unravel(x))

    s0, g = jax.value_and_grad(f_surrogate)(flat)
    kl_grad = jax.grad(f_kl)

    def fvp(v):
        return jax.jvp(kl_grad, (flat,), (v,))[1] + float(damping) * v

    d = conjugate_gradient(fvp, g, int(cg_iterations))
    shs = 0.5 * jnp.vdot(d, fvp(d))
    beta = jnp.sqrt(float(max_kl) / jnp.maximum(shs, jnp.finfo(flat.dtype).tiny))
    full = jnp.where(shs > 0, beta, 0.0) * d
    fractions = float(shrink) ** jnp.arange(int(backtracks), dtype=flat.dtype)
    candidates = flat[None, :] + fractions[:, None] * full[None, :]  # [n, P]
    gains = jax.vmap(f_surrogate)(candidates) - s0
    kls = jax.vmap(f_kl)(candidates)
    ok = jnp.isfinite(gains) & jnp.isfinite(kls) & (kls <= float(accept_kl) * float(max_kl))
    ok = ok & (gains > 0)
    first = jnp.argmax(ok)
    accepted = jnp.any(ok)
    new = jnp.where(accepted, candidates[first], flat)
    info = TrpoInfo(
        kl=jnp.where(accepted, kls[first], 0.0),
        gain=jnp.where(accepted, gains[first], 0.0),
        expected_gain=jnp.vdot(g, full),
        step_fraction=jnp.where(accepted, fractions[first], 0.0),
        grad_norm=jnp.linalg.norm(g),
    )
    return unravel(new), info
