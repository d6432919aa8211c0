"""Box-constrained projected Newton method with exact autodiff derivatives, inside jit.

For ``min f(x)`` s.t. ``lower <= x <= upper`` (Bertsekas 1982). Each iteration:

1. ``g = ∇f(x)``, ``H = ∇²f(x)`` by automatic differentiation;
2. the *binding* set: variables at a bound whose gradient pushes outward;
3. a Newton direction on the free variables with the reduced Hessian made positive
   definite by eigenvalue modification (``|λ|``, floored) — the problems here are
   non-convex, so plain Newton steps can ascend;
4. an Armijo backtracking search along the projection arc ``clip(x + a d)``.

It stops on a small projected gradient ``‖clip(x − g) − x‖_∞ < tol``, when no step
decreases ``f``, or after ``max_iter`` iterations. All in one ``lax.while_loop``, so it
jits, vmaps (over problems) and differentiates nothing it should not.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from perceptjax.core.checks import check_rank
from perceptjax.core.linalg import serial_eigh


class BoxNewtonResult(NamedTuple):
    """x: [d] solution; value: f(x); iterations: iterations taken; grad_norm: final
    projected-gradient infinity norm."""

    x: jax.Array
    value: jax.Array
    iterations: jax.Array
    grad_norm: jax.Array


def _projected_grad_norm(x, g, lower, upper):
    return jnp.max(jnp.abs(jnp.clip(x - g, lower, upper) - x))


def projected_newton(
    fun: Callable[..., jax.Array],
    x0: jax.Array,
    lower: jax.Array,
    upper: jax.Array,
    *args,
    max_iter: int = 20,
    tol: float = 1e-7,
    max_backtracks: int = 16,
    min_curvature: float = 1e-6,
    armijo: float = 1e-4,
    active_eps: float = 1e-3,
    ftol: float = 0.0,
) -> BoxNewtonResult:
    """Minimises ``fun(x, *args)`` over the box ``[lower, upper]``.

    Arguments:
      fun: scalar objective, twice differentiable in ``x``.
      x0: [d] start (projected onto the box first).
      lower, upper: [d] (or scalars) bounds.
      args: extra arguments passed through to ``fun`` (not differentiated).
      max_iter: Newton iterations at most.
      tol: projected-gradient tolerance.
      max_backtracks: halvings in the line search before giving up.
      min_curvature: floor of the modified Hessian eigenvalues, relative to
        ``max(1, max |λ|)``.
      active_eps: width of the ε-active set (``min(active_eps, projected-gradient norm)``).
      ftol: also stop once an iteration decreases ``f`` by less than ``ftol · (1 + |f|)``.
    """
    check_rank("x0", x0, 1)
    x0 = jnp.asarray(x0)
    lower = jnp.broadcast_to(jnp.asarray(lower, x0.dtype), x0.shape)
    upper = jnp.broadcast_to(jnp.asarray(upper, x0.dtype), x0.shape)
    f = lambda x: fun(x, *args)  # noqa: E731
    value_and_grad = jax.value_and_grad(f)
    hess = jax.hessian(f)
    x0 = jnp.clip(x0, lower, upper)
    f0, g0 = value_and_grad(x0)

    def cond(state):
        _, _, _, it, done = state
        return (it < max_iter) & ~done

    def body(state):
        x, fx, g, it, _ = state
        h = hess(x)
        h = 0.5 * (h + h.T)
        # ε-active set (Bertsekas): variables within ε of a bound count as on it
        eps = jnp.minimum(active_eps, _projected_grad_norm(x, g, lower, upper))
        binding = ((x <= lower + eps) & (g > 0)) | ((x >= upper - eps) & (g < 0))
        free = ~binding
        ff = free[:, None] & free[None, :]
        h_red = jnp.where(ff, h, 0.0) + jnp.diag(jnp.where(free, 0.0, 1.0))
        # vmapped, one matrix after another (no batched LAPACK call: core.linalg)
        w, v = serial_eigh(h_red)
        floor = min_curvature * jnp.maximum(1.0, jnp.max(jnp.abs(w)))
        w = jnp.maximum(jnp.abs(w), floor)
        g_free = jnp.where(free, g, 0.0)
        d = -(v @ ((v.T @ g_free) / w))
        d = jnp.where(free, d, 0.0)

        def ls_cond(ls):
            a, k, _, _, ok = ls
            return (k < max_backtracks) & ~ok

        def ls_body(ls):
            a, k, _, _, _ = ls
            xa = jnp.clip(x + a * d, lower, upper)
            fa = f(xa)
            ok = jnp.isfinite(fa) & (fa <= fx + armijo * jnp.dot(g, xa - x))
            return (jnp.where(ok, a, 0.5 * a), k + 1, xa, fa, ok)

        init = (jnp.ones((), x.dtype), jnp.zeros((), jnp.int32), x, fx, jnp.zeros((), bool))
        _, _, xa, fa, ok = jax.lax.while_loop(ls_cond, ls_body, init)
        x_new = jnp.where(ok, xa, x)
        f_new, g_new = value_and_grad(x_new)
        converged = (_projected_grad_norm(x_new, g_new, lower, upper) < tol) | (
            fx - f_new < ftol * (1.0 + jnp.abs(f_new))
        )
        return (x_new, f_new, g_new, it + 1, converged | ~ok)

    done0 = _projected_grad_norm(x0, g0, lower, upper) < tol
    x, fx, g, it, _ = jax.lax.while_loop(cond, body, (x0, f0, g0, jnp.zeros((), jnp.int32), done0))
    return BoxNewtonResult(x, fx, it, _projected_grad_norm(x, g, lower, upper))
