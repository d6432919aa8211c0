"""LQR with fitted linear models under a per-step KL trust region (spec §3.3–§3.5, A.1.1).

For multipliers η [T], the backward pass solves, at every step t,

    min E_{p(x_t)} E_{u∼p̂}[Q(x, u)]  s.t.  E_{p(x_t)} KL(p̂(·|x) ‖ p̄(·|x)) ≤ ε_t        (6.1)

in closed form: ``Σ̂ = (Q_uu/η + Σ̄⁻¹)⁻¹``, ``K̂ = −Σ̂ (Q_ux/η − Σ̄⁻¹ K̄)``,
``k̂ = −Σ̂ (Q_u/η − Σ̄⁻¹ k̄)``, and propagates the value of the *new* policy with the
unscaled Q (Tassa et al. 2012). η → ∞ returns p̄, η → 0 the iLQR solution. When the factor
of ``Q_uu/η + Σ̄⁻¹`` fails, η_t is raised by δ (1e-4, doubling) and the step redone; since a
rerun of the pass would repeat steps T..t+1 exactly, the retry happens inside the step.

:func:`lqr_flm` then runs dual gradient descent on η: a log-space bracketing phase (≤ 20
passes), and, if some step is still outside ``|KL_t − ε_t| < 0.1 ε_t``, Adam ascent on
log η (≤ 200 passes), each pass one backward and one forward sweep over all T.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from perceptjax.control.cost import CostExpansion
from perceptjax.control.tvlg import (
    TVLGDynamics,
    TVLGPolicy,
    forward_marginals,
    pad_dynamics,
    policy_kl,
)
from perceptjax.core.linalg import symmetrize

ETA_MIN = 1e-8
ETA_MAX = 1e16


class BackwardResult(NamedTuple):
    """Output of one backward pass.

    Attributes:
      policy: the new policy p̂.
      eta: [T] multipliers actually used (raised where a factorisation failed).
      Vx: [T, n]; Vxx: [T, n, n] value function of p̂ (absolute coordinates).
    """

    policy: TVLGPolicy
    eta: jax.Array
    Vx: jax.Array
    Vxx: jax.Array


class LQRFLMResult(NamedTuple):
    """Output of :func:`lqr_flm`.

    Attributes:
      policy: p̂.
      eta: [T] final multipliers (warm start for the next iteration).
      kl: [T] KL_t of p̂ against p̄ under p̂'s own state marginals.
      converged: bool scalar, ``|KL_t − ε_t| < tol ε_t`` wherever η_t is not at a bound.
      iterations: number of backward/forward passes.
    """

    policy: TVLGPolicy
    eta: jax.Array
    kl: jax.Array
    converged: jax.Array
    iterations: jax.Array


GRAD_CLIP = 1e3  # nats: bounds the dual gradient KL_t − ε_t (an overflowed KL is +inf)


def backward_pass(
    dyn: TVLGDynamics, cexp: CostExpansion, ref: TVLGPolicy, eta: jax.Array
) -> BackwardResult:
    """One LQR-FLM backward pass against the reference policy ``ref`` (= p̄), spec §3.3.

    Arguments:
      dyn: fitted dynamics (n, m from its shapes).
      cexp: quadratic cost, C [T, n+m, n+m].
      ref: p̄, the KL reference (previous policy, or the linearised global policy).
      eta: [T] positive multipliers.
    """
    n = dyn.x0_mean.shape[0]
    T, m, _ = ref.K.shape
    fxu, fc, _ = pad_dynamics(dyn)
    eye_m = jnp.eye(m, dtype=ref.k.dtype)
    ref_inv = jax.vmap(lambda L: jax.scipy.linalg.cho_solve((L, True), eye_m))(ref.chol)

    def step(carry, inputs):
        Vx_n, Vxx_n = carry
        C, c, F, f, Kb, kb, Pinv, eta_t = inputs
        fx, fu = F[:, :n], F[:, n:]
        Qxx = symmetrize(C[:n, :n] + fx.T @ Vxx_n @ fx)
        Quu = symmetrize(C[n:, n:] + fu.T @ Vxx_n @ fu)
        Qxu = C[:n, n:] + fx.T @ Vxx_n @ fu
        v = Vx_n + Vxx_n @ f
        Qx = c[:n] + fx.T @ v
        Qu = c[n:] + fu.T @ v

        def factor(e):
            return jnp.linalg.cholesky(symmetrize(Quu / e + Pinv))

        def failed(L):
            return ~jnp.all(jnp.isfinite(L))

        def retry(state):
            e, delta, _ = state
            e = e + delta
            return e, 2.0 * delta, factor(e)

        def keep_going(state):
            e, _, L = state
            return failed(L) & (e < ETA_MAX)

        eta_t, _, L = jax.lax.while_loop(
            keep_going, retry, (eta_t, jnp.asarray(1e-4, eta_t.dtype), factor(eta_t))
        )
        solve = lambda b: jax.scipy.linalg.cho_solve((L, True), b)
        cov = symmetrize(solve(eye_m))
        K = -solve(Qxu.T / eta_t - Pinv @ Kb)
        k = -solve(Qu / eta_t - Pinv @ kb)
        Vx = Qx + K.T @ Quu @ k + K.T @ Qu + Qxu @ k
        Vxx = symmetrize(Qxx + K.T @ Quu @ K + Qxu @ K + K.T @ Qxu.T)
        return (Vx, Vxx), (K, k, cov, eta_t, Vx, Vxx)

    zeros = (jnp.zeros(n, ref.k.dtype), jnp.zeros((n, n), ref.k.dtype))
    _, (K, k, cov, eta_used, Vx, Vxx) = jax.lax.scan(
        step, zeros, (cexp.C, cexp.c, fxu, fc, ref.K, ref.k, ref_inv, eta), reverse=True
    )
    policy = TVLGPolicy(K=K, k=k, cov=cov, chol=jnp.linalg.cholesky(cov))
    return BackwardResult(policy=policy, eta=eta_used, Vx=Vx, Vxx=Vxx)


def kl_of(policy: TVLGPolicy, ref: TVLGPolicy, dyn: TVLGDynamics) -> jax.Array:
    """KL_t [T] of ``policy`` against ``ref`` under ``policy``'s own marginals (spec §3.4)."""
    marg = forward_marginals(policy, dyn)
    return policy_kl(policy, ref, marg.x_mean, marg.x_cov)


def lqr_flm(
    dyn: TVLGDynamics,
    cexp: CostExpansion,
    ref: TVLGPolicy,
    epsilon: jax.Array,
    eta_init: jax.Array | None = None,
    bracket_iters: int = 20,
    adam_iters: int = 200,
    adam_lr: float = 0.05,
    tol: float = 0.1,
) -> LQRFLMResult:
    """LQR-FLM with a separate KL bound per step and dual descent on η (spec §3.5).

    Arguments:
      dyn, cexp, ref: as in :func:`backward_pass`.
      epsilon: [T] KL bounds ε_t (nats), or a scalar.
      eta_init: [T] warm start (default 1.0).
      bracket_iters, adam_iters: pass budgets of the two phases.
      adam_lr: Adam step on log η (β₁ 0.9, β₂ 0.999, ε 1e-8). The spec's public-GPS
        choice steps η itself by 0.005; for the small η of weakly constrained steps that
        overshoots to the 1e-8 bound, where Σ̂ ≈ η Q_uu⁻¹ collapses, so the step is taken
        in log space (a relative change of about 5 % per pass).
      tol: relative tolerance on ``|KL_t − ε_t|``.
    """
    T = ref.K.shape[0]
    dtype = ref.k.dtype
    epsilon = jnp.broadcast_to(jnp.asarray(epsilon, dtype), (T,))
    eta = jnp.ones(T, dtype) if eta_init is None else jnp.clip(eta_init, ETA_MIN, ETA_MAX)

    def evaluate(eta):
        res = backward_pass(dyn, cexp, ref, eta)
        # Where the fitted dynamics are unstable the forward marginals can overflow and the
        # KL turn NaN; counting it as +inf makes the dual raise η there (towards p̄).
        kl = kl_of(res.policy, ref, dyn)
        return res, jnp.where(jnp.isnan(kl), jnp.inf, kl)

    def ok(eta, kl):
        inside = jnp.abs(kl - epsilon) < tol * epsilon
        at_low = (eta <= ETA_MIN * (1 + 1e-9)) & (kl < epsilon)
        at_high = (eta >= ETA_MAX * (1 - 1e-9)) & (kl > epsilon)
        return inside | at_low | at_high

    # Phase A: log-space bracketing, all steps at once.
    def a_cond(s):
        i, eta, lo, hi, kl = s
        return (i < bracket_iters) & ~jnp.all(ok(eta, kl))

    def a_body(s):
        i, eta, lo, hi, kl = s
        done = ok(eta, kl)
        below = kl < epsilon
        hi_n = jnp.where(below, eta, hi)
        lo_n = jnp.where(below, lo, eta)
        eta_dn = jnp.maximum(jnp.sqrt(lo_n * hi_n), 0.1 * hi_n)
        eta_up = jnp.minimum(jnp.sqrt(lo_n * hi_n), 10.0 * lo_n)
        eta_n = jnp.where(done, eta, jnp.where(below, eta_dn, eta_up))
        lo = jnp.where(done, lo, lo_n)
        hi = jnp.where(done, hi, hi_n)
        res, kl = evaluate(eta_n)
        return i + 1, res.eta, lo, hi, kl

    res0, kl0 = evaluate(eta)
    eta = res0.eta
    lo = jnp.full(T, ETA_MIN, dtype)
    hi = jnp.full(T, ETA_MAX, dtype)
    ia, eta, lo, hi, kl = jax.lax.while_loop(a_cond, a_body, (0, eta, lo, hi, kl0))

    # Phase B: Adam ascent on η with gradient KL_t − ε_t.
    b1, b2, eps_adam = 0.9, 0.999, 1e-8

    def b_cond(s):
        j, eta, mom, vel, kl = s
        return (j < adam_iters) & ~jnp.all(ok(eta, kl))

    def b_body(s):
        j, eta, mom, vel, kl = s
        g = jnp.where(ok(eta, kl), 0.0, jnp.clip(kl - epsilon, -GRAD_CLIP, GRAD_CLIP))
        mom = b1 * mom + (1 - b1) * g
        vel = b2 * vel + (1 - b2) * g * g
        mhat = mom / (1 - b1 ** (j + 1.0))
        vhat = vel / (1 - b2 ** (j + 1.0))
        log_eta = jnp.log(eta) + adam_lr * mhat / (jnp.sqrt(vhat) + eps_adam)
        eta = jnp.clip(jnp.exp(log_eta), ETA_MIN, ETA_MAX)
        res, kl = evaluate(eta)
        return j + 1, res.eta, mom, vel, kl

    zeros = jnp.zeros(T, dtype)
    ib, eta, _, _, kl = jax.lax.while_loop(b_cond, b_body, (0, eta, zeros, zeros, kl))
    res, kl = evaluate(eta)
    return LQRFLMResult(
        policy=res.policy,
        eta=res.eta,
        kl=kl,
        converged=jnp.all(ok(res.eta, kl)),
        iterations=ia + ib + 2,
    )
