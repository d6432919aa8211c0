"""Task costs and their averaged quadratic approximation ĉ (spec §3.2, §3.11).

A cost is any object with ``value(x, u, t) -> scalar`` and
``expand(x, u, t) -> (c, g, H)``, the value, gradient [n+m] and Hessian [n+m, n+m] with
respect to ``y = [x; u]`` at one point. Two are provided:

- :class:`RobustCost`: a weighted sum of robust losses ``w_t ℓ_{α,β}(z(x, u, t))`` (A.1)
  plus a torque penalty ``½ w_u ‖u‖²``, expanded with Gauss–Newton Hessians
  ``Jᵀ ∇²ℓ J`` so that ``H ⪰ 0`` (spec §3.2 choice);
- :class:`ExactCost`: any twice-differentiable ``fn(x, u, t)``, expanded with autodiff's
  exact Hessian (used for quadratic costs, where it is exact).

:func:`quadratize` converts the per-sample expansions to absolute coordinates and averages
them over samples, giving ``ĉ_t(x, u) = ½ yᵀ C_t y + yᵀ c_t + cc_t``.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from perceptjax.core.linalg import symmetrize
from perceptjax.core.losses import robust_loss, robust_loss_derivatives


@dataclass(frozen=True)
class RobustTerm:
    """One term ``w_t ℓ_{α,β}(z(x, u, t))``.

    Attributes:
      z_fn: ``(x [n], u [m], t) -> z [d]``, differentiable in x and u.
      alpha, beta: loss parameters of (A.1).
      weight: a constant, or a callable ``t -> w_t`` (t is the 0-based step index).
      name: label for diagnostics.
    """

    z_fn: Callable
    alpha: float
    beta: float
    weight: float | Callable = 1.0
    name: str = ""

    def w(self, t):
        return self.weight(t) if callable(self.weight) else self.weight


@dataclass(frozen=True)
class RobustCost:
    """``c(x, u, t) = Σ_j w_{j,t} ℓ_{α_j,β_j}(z_j) + ½ w_u ‖u‖²`` (spec §3.11)."""

    terms: Sequence[RobustTerm]
    torque_weight: float = 0.0

    def value(self, x, u, t):
        total = 0.5 * self.torque_weight * jnp.sum(u * u)
        for term in self.terms:
            total = total + term.w(t) * robust_loss(term.z_fn(x, u, t), term.alpha, term.beta)
        return total

    def expand(self, x, u, t):
        n, m = x.shape[0], u.shape[0]
        c = 0.5 * self.torque_weight * jnp.sum(u * u)
        g = jnp.concatenate([jnp.zeros(n, x.dtype), self.torque_weight * u])
        H = (
            jnp.zeros((n + m, n + m), x.dtype)
            .at[n:, n:]
            .set(self.torque_weight * jnp.eye(m, dtype=x.dtype))
        )
        y = jnp.concatenate([x, u])
        for term in self.terms:
            zf = lambda yy, term=term: term.z_fn(yy[:n], yy[n:], t)
            z = zf(y)
            J = jax.jacfwd(zf)(y)
            v, gz, hz = robust_loss_derivatives(z, term.alpha, term.beta)
            w = term.w(t)
            c = c + w * v
            g = g + w * (J.T @ gz)
            H = H + w * (J.T @ hz @ J)
        return c, g, symmetrize(H)


@dataclass(frozen=True)
class ExactCost:
    """A general cost ``fn(x, u, t)`` expanded with exact autodiff derivatives."""

    fn: Callable

    def value(self, x, u, t):
        return self.fn(x, u, t)

    def expand(self, x, u, t):
        n = x.shape[0]
        f = lambda y: self.fn(y[:n], y[n:], t)
        y = jnp.concatenate([x, u])
        return f(y), jax.grad(f)(y), symmetrize(jax.hessian(f)(y))


class CostExpansion(NamedTuple):
    """Quadratic cost ``ĉ_t(y) = ½ yᵀ C_t y + yᵀ c_t + cc_t``, ``y = [x; u]``.

    Attributes:
      C: [T, n+m, n+m]; c: [T, n+m]; cc: [T].
    """

    C: jax.Array
    c: jax.Array
    cc: jax.Array


def trajectory_costs(cost, x: jax.Array, u: jax.Array) -> jax.Array:
    """Per-step costs [T] of one trajectory ``x`` [T, n], ``u`` [T, m]."""
    t = jnp.arange(x.shape[0])
    return jax.vmap(cost.value)(x, u, t)


def quadratize(cost, x: jax.Array, u: jax.Array) -> CostExpansion:
    """Averaged absolute-coordinate quadratic approximation over samples (spec §3.2).

    Arguments:
      cost: an object with ``expand`` (see module docstring).
      x: [N, T, n] sampled states; u: [N, T, m] sampled controls.
    """
    if x.ndim != 3 or u.ndim != 3 or x.shape[:2] != u.shape[:2]:
        raise ValueError(
            f"`x` and `u` must have shapes (N, T, n) and (N, T, m); got {x.shape} and {u.shape}."
        )
    t = jnp.arange(x.shape[1])

    def one(xi, ui):
        return jax.vmap(cost.expand)(xi, ui, t)

    c0, g, H = jax.vmap(one)(x, u)  # [N,T], [N,T,d], [N,T,d,d]
    y = jnp.concatenate([x, u], axis=-1)
    Hy = jnp.einsum("ntij,ntj->nti", H, y)
    C = jnp.mean(H, axis=0)
    c = jnp.mean(g - Hy, axis=0)
    cc = jnp.mean(c0 - jnp.sum(g * y, -1) + 0.5 * jnp.sum(y * Hy, -1), axis=0)
    return CostExpansion(C=symmetrize(C), c=c, cc=cc)


def eval_quadratic(cexp: CostExpansion, x: jax.Array, u: jax.Array) -> jax.Array:
    """``ĉ_t(x_t, u_t)`` for a trajectory ``x`` [T, n], ``u`` [T, m]; returns [T]."""
    y = jnp.concatenate([x, u], axis=-1)
    return 0.5 * jnp.einsum("ti,tij,tj->t", y, cexp.C, y) + jnp.sum(y * cexp.c, -1) + cexp.cc


def expected_quadratic_cost(cexp: CostExpansion, xu_mean: jax.Array, xu_cov: jax.Array):
    """Laplace estimate ``E ĉ_t = ĉ_t(μ) + ½ tr(C_t Σ_{xu,t})`` per step [T] (spec §3.8)."""
    quad = 0.5 * jnp.einsum("ti,tij,tj->t", xu_mean, cexp.C, xu_mean)
    return (
        quad
        + jnp.sum(xu_mean * cexp.c, -1)
        + cexp.cc
        + 0.5 * jnp.einsum("tij,tji->t", cexp.C, xu_cov)
    )
