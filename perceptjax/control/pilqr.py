"""PILQR: LQR-FLM then PI² on the residual cost (dissertation ch. 6, spec §3.7–§3.9, Alg. 1).

One iteration for one condition, from samples of the current policy p^(k-1) with their
stored noise ε:

1. fit TVLG dynamics (:func:`~perceptjax.control.dynamics.fit_dynamics`) and the averaged
   quadratic cost ĉ (:func:`~perceptjax.control.cost.quadratize`);
2. simulate every sample's deterministic controller (6.7) through the fitted mean dynamics
   to get the model cost ĉ_{i,t}, the residual ``c̃ = c − ĉ`` and its cost-to-go S̃ (6.5);
3. adjust the LQR-FLM step ``ε_t = ε^base_t μ_t`` from the residual share
   ``ρ_t = mean_i Σ_{j≥t}|c̃| / mean_i Σ_{j≥t}|c|`` (shrink above 0.2, grow below 0.05);
4. PI² temperatures η_t from the *total* cost-to-go S (6.4), raised where the residual
   weights at that temperature would exceed the KL bound (``residual_kl_cap``, below);
5. LQR-FLM against p̄ (p^(k-1), or the linearised global policy in MDGPS) → p̂;
6. PI² on S̃ with the controls re-parameterised through p̂ → p^(k) (K = K̂).

The same machinery gives the two baselines: ``algorithm="lqr_flm"`` (step 5 only, with the
classic predicted/actual-improvement step rule) and ``algorithm="pi2"`` (PI² on S with the
start policy p^(k-1)).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from perceptjax.control.cost import (
    CostExpansion,
    eval_quadratic,
    expected_quadratic_cost,
    quadratize,
)
from perceptjax.control.dynamics import GMM, fit_dynamics
from perceptjax.control.lqr_flm import lqr_flm
from perceptjax.control.pi2 import (
    cost_to_go,
    pi2_temperature,
    pi2_update,
    pi2_weights,
    weight_kl,
)
from perceptjax.control.tvlg import (
    TVLGDynamics,
    TVLGPolicy,
    forward_marginals,
    pad_dynamics,
    policy_action,
)

ALGORITHMS = ("pilqr", "lqr_flm", "pi2")


class Samples(NamedTuple):
    """N rollouts of one condition.

    Attributes:
      x: [N, T, n] states; u: [N, T, m] controls; eps: [N, T, m] the standard-normal noise
      that generated u; c: [N, T] per-step costs.
    """

    x: jax.Array
    u: jax.Array
    eps: jax.Array
    c: jax.Array


REPLAYS = ("single", "restart")


class PILQRConfig(NamedTuple):
    """Hyperparameters (spec §3.5–§3.8 defaults)."""

    algorithm: str = "pilqr"
    pi2_epsilon: float = 1.0
    pi2_eta_min: float = 1e-3
    covariance_damping: float = 2.0
    step_base: tuple = (0.4, 0.2)  # ε^base at t = 1 and t = T (nats per step)
    rho_high: float = 0.2
    rho_low: float = 0.05
    step_shrink: float = 0.5
    step_grow: float = 2.0
    mu_min: tuple = (0.01, 0.5)
    mu_max: tuple = (10.0, 5.0)
    classic_mu_bounds: tuple = (0.01, 10.0)
    gmm_strength: float = 1.0
    # The spec takes η_t from the total S and applies it to S̃. Where the model replay is
    # poor, S̃ spreads wider than S and those weights collapse onto one sample (KL = log N,
    # Σ shrinks by orders of magnitude in one step). With the cap, η_t is the larger of the
    # two duals' solutions, so the PI² step stays within its ε also on S̃. [departure]
    residual_kl_cap: bool = True
    # Clip the model replay to the samples' per-step range widened by this factor (None:
    # unclipped, as in the spec). A fitted model that is unstable in some direction
    # otherwise carries the open-loop replay far outside the data (ρ ≈ 1e3 seen on the
    # pusher). [departure]
    replay_margin: float | None = None
    # How Ŝ is simulated (spec §3.7): "single" replays each sample once from μ_{x,1} (public
    # GPS); "restart" starts a model replay at every real state x_{i,t} (the dissertation's
    # description, T replays per sample), so Ŝ_{i,t} carries no drift from before t and ρ_t
    # measures the model's error from t on. [choice: both allowed by the spec]
    replay: str = "single"

    def validate(self) -> "PILQRConfig":
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"`algorithm` must be one of {ALGORITHMS}; got {self.algorithm!r}.")
        if self.pi2_epsilon <= 0:
            raise ValueError(f"`pi2_epsilon` must be > 0; got {self.pi2_epsilon}.")
        if self.replay not in REPLAYS:
            raise ValueError(f"`replay` must be one of {REPLAYS}; got {self.replay!r}.")
        if self.replay_margin is not None and self.replay_margin < 0:
            raise ValueError(f"`replay_margin` must be >= 0 or None; got {self.replay_margin}.")
        if self.covariance_damping < 0:
            raise ValueError(f"`covariance_damping` must be >= 0; got {self.covariance_damping}.")
        if len(self.step_base) != 2 or min(self.step_base) <= 0:
            raise ValueError(
                "`step_base` must be two positive KL steps (at t = 1, at t = T); "
                f"got {tuple(self.step_base)}."
            )
        return self


class ConditionState(NamedTuple):
    """Learner state of one condition.

    Attributes:
      policy: p^(k-1), the policy the next samples come from.
      lqr_eta: [T] LQR-FLM multipliers (warm start).
      step_mult: [T] μ_t of the step rule.
      iteration: int scalar k-1.
      prev_policy: p^(k-2) (classic step rule).
      prev_dyn, prev_cexp: model and cost of the previous iteration (classic step rule).
    """

    policy: TVLGPolicy
    lqr_eta: jax.Array
    step_mult: jax.Array
    iteration: jax.Array
    prev_policy: TVLGPolicy
    prev_dyn: TVLGDynamics
    prev_cexp: CostExpansion


def init_state(policy: TVLGPolicy) -> ConditionState:
    """Initial learner state for a start policy (placeholders for the previous model)."""
    T, m, n = policy.K.shape
    dt = policy.k.dtype
    dyn = TVLGDynamics(
        fxu=jnp.zeros((T - 1, n, n + m), dt),
        fc=jnp.zeros((T - 1, n), dt),
        cov=jnp.broadcast_to(jnp.eye(n, dtype=dt), (T - 1, n, n)),
        x0_mean=jnp.zeros(n, dt),
        x0_cov=jnp.eye(n, dtype=dt),
    )
    cexp = CostExpansion(
        C=jnp.zeros((T, n + m, n + m), dt), c=jnp.zeros((T, n + m), dt), cc=jnp.zeros(T, dt)
    )
    return ConditionState(
        policy=policy,
        lqr_eta=jnp.ones(T, dt),
        step_mult=jnp.ones(T, dt),
        iteration=jnp.zeros((), jnp.int32),
        prev_policy=policy,
        prev_dyn=dyn,
        prev_cexp=cexp,
    )


def _ramp(a, b, T, dtype):
    return jnp.linspace(a, b, T, dtype=dtype)


def model_costs(
    dyn: TVLGDynamics,
    cexp: CostExpansion,
    policy: TVLGPolicy,
    eps: jax.Array,
    bounds: tuple[jax.Array, jax.Array] | None = None,
) -> jax.Array:
    """ĉ_{i,t} [N, T]: each sample's noise replayed through the fitted mean dynamics (§3.7).

    Arguments:
      dyn: fitted dynamics; cexp: quadratic cost; policy: the sampling policy p^old.
      eps: [N, T, m] stored noise.
      bounds: optional ``(lo, hi)`` [T, n]; the replayed states are clipped to them, so an
        unstable fitted model cannot carry the replay arbitrarily far from the data.
    """
    T = policy.K.shape[0]
    fxu, fc, _ = pad_dynamics(dyn)
    n = dyn.x0_mean.shape[-1]
    if bounds is None:
        inf = jnp.full((T, n), jnp.inf, dyn.x0_mean.dtype)
        bounds = (-inf, inf)
    lo, hi = bounds
    lo, hi = jnp.broadcast_to(lo, (T, n)), jnp.broadcast_to(hi, (T, n))

    def one(e):
        def step(x, inp):
            t, e_t, F, f, lo_t, hi_t = inp
            x = jnp.clip(x, lo_t, hi_t)
            u = policy_action(policy, t, x, e_t)
            return F @ jnp.concatenate([x, u]) + f, (x, u)

        _, (xs, us) = jax.lax.scan(step, dyn.x0_mean, (jnp.arange(T), e, fxu, fc, lo, hi))
        return eval_quadratic(cexp, xs, us)

    return jax.vmap(one)(eps)


def restart_costs_to_go(
    dyn: TVLGDynamics,
    cexp: CostExpansion,
    policy: TVLGPolicy,
    x: jax.Array,
    eps: jax.Array,
    c: jax.Array,
    bounds: tuple[jax.Array, jax.Array] | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Model costs-to-go with a replay restarted at every real state (spec §3.7 alternative).

    For each sample ``i`` and start ``t`` the sampling policy, with the sample's stored
    noise, is simulated through the fitted mean dynamics from ``x̂ = x_{i,t}``; ``ĉ^{(t)}``
    is the quadratic cost along that replay.

    Arguments:
      x: [N, T, n] real states; eps: [N, T, m] stored noise; c: [N, T] real costs;
      dyn, cexp, policy, bounds: as in :func:`model_costs`.

    Returns:
      ``(S_hat, A)`` [N, T]: ``Ŝ_{i,t} = Σ_{j≥t} ĉ^{(t)}_{i,j}`` and
      ``A_{i,t} = Σ_{j≥t} |c_{i,j} − ĉ^{(t)}_{i,j}|`` (the numerator of ρ_t).
    """
    T = policy.K.shape[0]
    fxu, fc, _ = pad_dynamics(dyn)
    n = x.shape[-1]
    if bounds is None:
        inf = jnp.full((T, n), jnp.inf, x.dtype)
        bounds = (-inf, inf)
    lo, hi = (jnp.broadcast_to(b, (T, n)) for b in bounds)
    steps = jnp.arange(T)

    def from_start(xi, ei, ci, s):
        def step(carry, inp):
            xh, S, A = carry
            j, e_j, F, f, lo_j, hi_j, c_j = inp
            xh = jnp.clip(jnp.where(j == s, xi[s], xh), lo_j, hi_j)
            u = policy_action(policy, j, xh, e_j)
            y = jnp.concatenate([xh, u])
            ch = 0.5 * y @ cexp.C[j] @ y + y @ cexp.c[j] + cexp.cc[j]
            on = j >= s
            S = S + jnp.where(on, ch, 0.0)
            A = A + jnp.where(on, jnp.abs(c_j - ch), 0.0)
            return (F @ y + f, S, A), None

        zero = jnp.zeros((), x.dtype)
        (_, S, A), _ = jax.lax.scan(step, (xi[0], zero, zero), (steps, ei, fxu, fc, lo, hi, ci))
        return S, A

    per_sample = jax.vmap(from_start, in_axes=(None, None, None, 0))
    return jax.vmap(lambda xi, ei, ci: per_sample(xi, ei, ci, steps))(x, eps, c)


def replay_bounds(x: jax.Array, margin: float) -> tuple[jax.Array, jax.Array]:
    """Per-step box around the samples ``x`` [N, T, n]: their range widened by ``margin``
    times itself on each side (at least ``margin`` × 1e-3 of the state's overall scale)."""
    lo, hi = jnp.min(x, 0), jnp.max(x, 0)
    floor = 1e-3 * (jnp.max(x, (0, 1)) - jnp.min(x, (0, 1))) + 1e-9
    pad = margin * jnp.maximum(hi - lo, floor[None])
    return lo - pad, hi + pad


def residual_ratio(c: jax.Array, c_tilde: jax.Array) -> jax.Array:
    """ρ_t [T] = mean_i Σ_{j≥t}|c̃_{i,j}| / mean_i Σ_{j≥t}|c_{i,j}| (spec §3.8)."""
    num = jnp.mean(cost_to_go(jnp.abs(c_tilde)), 0)
    den = jnp.mean(cost_to_go(jnp.abs(c)), 0)
    return num / jnp.maximum(den, 1e-12)


def _expected_cost(policy, dyn, cexp):
    marg = forward_marginals(policy, dyn)
    mean = jnp.concatenate([marg.x_mean, marg.u_mean], -1)
    return jnp.sum(expected_quadratic_cost(cexp, mean, marg.xu_cov))


def update(
    state: ConditionState,
    samples: Samples,
    cost,
    config: PILQRConfig = PILQRConfig(),
    gmm: GMM | None = None,
    ref: TVLGPolicy | None = None,
):
    """One iteration of PILQR (or a baseline) for one condition.

    Arguments:
      state: learner state; ``state.policy`` generated ``samples``.
      samples: rollouts of ``state.policy`` with stored noise.
      cost: the task cost (``value``/``expand`` interface of :mod:`perceptjax.control.cost`).
      config: hyperparameters; ``config.algorithm`` picks PILQR, LQR-FLM or PI².
      gmm: dynamics prior (None: plain regression).
      ref: KL reference p̄ for LQR-FLM (default ``state.policy``; MDGPS passes the
        linearised global policy).

    Returns:
      ``(new_state, metrics)``; metrics is a flat dict of scalars and [T] diagnostics
      (``rho``, ``step_mult``, ``kl``, ``pi2_kl`` = Σ_i P log(N P) of the applied PI²
      weights), with ``finite`` false when the fitted dynamics,
      cost expansion or new policy contain NaN/inf.
    """
    config = config.validate()
    x, u, eps, c = samples
    N, T, n = x.shape
    m = u.shape[-1]
    if state.policy.K.shape != (T, m, n):
        raise ValueError(
            f"`samples` have T={T}, n={n}, m={m} but the policy's K has shape "
            f"{state.policy.K.shape}."
        )
    dt = x.dtype
    old = state.policy
    ref = old if ref is None else ref
    first = state.iteration == 0

    dyn = fit_dynamics(x, u, gmm, strength=config.gmm_strength)
    cexp = quadratize(cost, x, u)
    bounds = None if config.replay_margin is None else replay_bounds(x, config.replay_margin)
    S = cost_to_go(c)
    if config.replay == "restart":
        S_hat, abs_res = restart_costs_to_go(dyn, cexp, old, x, eps, c, bounds)
        S_tilde = S - S_hat
        rho = jnp.mean(abs_res, 0) / jnp.maximum(jnp.mean(cost_to_go(jnp.abs(c)), 0), 1e-12)
        # the one-step residual at each real point (the replay's first step)
        c_tilde = c - jax.vmap(lambda xi, ui: eval_quadratic(cexp, xi, ui))(x, u)
    else:
        c_hat = model_costs(dyn, cexp, old, eps, bounds)
        c_tilde = c - c_hat
        rho = residual_ratio(c, c_tilde)
        S_tilde = cost_to_go(c_tilde)
    base = _ramp(*config.step_base, T, dt)

    if config.algorithm == "pilqr":
        mu = jnp.where(
            rho > config.rho_high,
            config.step_shrink * state.step_mult,
            jnp.where(rho < config.rho_low, config.step_grow * state.step_mult, state.step_mult),
        )
        mu = jnp.clip(mu, _ramp(*config.mu_min, T, dt), _ramp(*config.mu_max, T, dt))
        mu = jnp.where(first, state.step_mult, mu)
    elif config.algorithm == "lqr_flm":
        previous = _expected_cost(state.prev_policy, state.prev_dyn, state.prev_cexp)
        predicted = _expected_cost(old, state.prev_dyn, state.prev_cexp)
        actual = _expected_cost(old, dyn, cexp)
        pred_imp = previous - predicted
        act_imp = previous - actual
        factor = jnp.clip(pred_imp / (2.0 * jnp.maximum(1e-4, pred_imp - act_imp)), 0.1, 5.0)
        mu = jnp.clip(state.step_mult * factor, *config.classic_mu_bounds)
        mu = jnp.where(first, state.step_mult, mu)
    else:
        mu = state.step_mult
    epsilon = base * mu

    pi2_eta = pi2_temperature(S, config.pi2_epsilon, config.pi2_eta_min)
    if config.algorithm == "pilqr" and config.residual_kl_cap:
        pi2_eta = jnp.maximum(
            pi2_eta, pi2_temperature(S_tilde, config.pi2_epsilon, config.pi2_eta_min)
        )
    lqr = None
    weights = pi2_weights(S_tilde if config.algorithm == "pilqr" else S, pi2_eta)
    if config.algorithm == "pi2":
        new = pi2_update(old, eps, weights, config.covariance_damping)
        lqr_eta = state.lqr_eta
        kl = jnp.zeros(T, dt)
    else:
        lqr = lqr_flm(dyn, cexp, ref, epsilon, eta_init=state.lqr_eta)
        lqr_eta = lqr.eta
        kl = lqr.kl
        if config.algorithm == "pilqr":
            new = pi2_update(lqr.policy, eps, weights, config.covariance_damping)
        else:
            new = lqr.policy

    finite_dyn = jnp.all(jnp.isfinite(dyn.fxu)) & jnp.all(jnp.isfinite(dyn.cov))
    finite_cost = jnp.all(jnp.isfinite(c)) & jnp.all(jnp.isfinite(cexp.C))
    finite_policy = jnp.all(jnp.isfinite(new.chol)) & jnp.all(jnp.isfinite(new.k))
    metrics = {
        # only PILQR uses the replay for its update (the others log ρ from it)
        "finite_replay": jnp.all(jnp.isfinite(S_tilde)) | (config.algorithm != "pilqr"),
        "finite_lqr": jnp.asarray(True)
        if lqr is None
        else jnp.all(jnp.isfinite(lqr.policy.chol)) & jnp.all(jnp.isfinite(lqr.policy.k)),
        "cost": jnp.mean(jnp.sum(c, -1)),
        "residual_fraction": jnp.max(jnp.abs(c_tilde)) / jnp.maximum(jnp.max(jnp.abs(c)), 1e-12),
        "rho": rho,
        "step_mult": mu,
        "epsilon": epsilon,
        "kl": kl,
        "pi2_kl": weight_kl(weights),
        "lqr_converged": jnp.asarray(True) if lqr is None else lqr.converged,
        "finite_dynamics": finite_dyn,
        "finite_cost": finite_cost,
        "finite_policy": finite_policy,
    }
    new_state = ConditionState(
        policy=new,
        lqr_eta=lqr_eta,
        step_mult=mu,
        iteration=state.iteration + 1,
        prev_policy=old,
        prev_dyn=dyn,
        prev_cexp=cexp,
    )
    return new_state, metrics


def check_finite(metrics, iteration: int, condition: int) -> None:
    """Raises ``FloatingPointError`` naming the iteration and condition if an update produced
    NaN/inf dynamics, costs or policy (instead of propagating them)."""
    for key, what in (
        ("finite_cost", "costs"),
        ("finite_dynamics", "fitted dynamics"),
        ("finite_replay", "model replay (residual costs-to-go)"),
        ("finite_lqr", "LQR-FLM policy"),
        ("finite_policy", "updated policy"),
    ):
        if not bool(metrics[key]):
            raise FloatingPointError(
                f"non-finite {what} at iteration {iteration}, condition {condition}."
            )
