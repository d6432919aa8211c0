"""PILQR = an LQR-FLM step, then a PI² step on the residual cost (dissertation ch. 6, spec
§3.7–§3.9, Alg. 1), and the two baselines, as local optimisers of one condition.

One iteration for one condition, from samples of the current policy p^(k-1) with their
stored noise ε and a fitted :class:`Model` (:func:`fit_model`: TVLG dynamics with the GMM
prior and the averaged quadratic cost ĉ):

- :func:`residual_costs`: every sample's controller (6.7) replayed through the fitted mean
  dynamics gives the model cost ĉ_{i,t}, the residual ``c̃ = c − ĉ``, its cost-to-go S̃
  (6.5) and the residual share ``ρ_t = mean_i Σ_{j≥t}|c̃| / mean_i Σ_{j≥t}|c|``;
- :func:`residual_step_rule`: ``ε_t = ε^base_t μ_t`` with μ_t shrunk above ρ = 0.2 and grown
  below 0.05; :func:`classic_step_rule`: the predicted/actual-improvement rule of LQR-FLM;
- :func:`lqr_flm_step`: LQR-FLM against p̄ (p^(k-1), or the linearised global policy in
  MDGPS) → p̂;
- :func:`pi2_step`: PI² weights at temperatures η_t and the weighted-ML update.

The three local optimisers are compositions of these steps, each with its own state:

- :func:`pilqr_optimizer`: residual costs → residual step rule → LQR-FLM → PI² on S̃ with the
  controls re-parameterised through p̂ (K = K̂), η_t from the *total* S, raised where the
  residual weights at that temperature would exceed the KL bound (``residual_kl_cap``);
- :func:`lqr_flm_optimizer`: classic step rule → LQR-FLM;
- :func:`pi2_optimizer`: PI² on S from p^(k-1) (needs no model).

Each returns a :class:`LocalOptimizer` ``(init, update)``:
``init(policy) -> state``, ``update(state, samples, model, ref) -> (state, metrics)``.
"""

from collections.abc import Callable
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
from perceptjax.control.lqr_flm import LQRFLMResult, lqr_flm
from perceptjax.control.pi2 import (
    cost_to_go,
    pi2_temperature,
    pi2_update,
    pi2_weights,
    weight_kl,
)
from perceptjax.control.tvlg import (
    Samples,
    TVLGDynamics,
    TVLGPolicy,
    forward_marginals,
    pad_dynamics,
    policy_action,
)
from perceptjax.core.checks import NonNegative, Positive

ALGORITHMS = ("pilqr", "lqr_flm", "pi2")
REPLAYS = ("single", "restart")
STEP_RULES = ("adaptive", "constant")


class PILQRConfig(NamedTuple):
    """Hyperparameters of the local optimisers (spec §3.5–§3.8 defaults); each optimiser
    reads the fields it uses (PI²: ``pi2_*``, ``covariance_damping``; LQR-FLM: ``step_base``,
    ``classic_mu_bounds``; PILQR: all but ``classic_mu_bounds``)."""

    pi2_epsilon: Positive = 1.0
    pi2_eta_min: Positive = 1e-3
    covariance_damping: NonNegative = 2.0  # 0: plain ML covariance
    step_base: tuple[Positive, Positive] = (0.4, 0.2)  # ε^base at t = 1 and t = T (nats per step)
    rho_high: NonNegative = 0.2  # thresholds on the ratio ρ_t >= 0
    rho_low: NonNegative = 0.05
    step_shrink: Positive = 0.5
    step_grow: Positive = 2.0
    mu_min: tuple[Positive, Positive] = (0.01, 0.5)
    mu_max: tuple[Positive, Positive] = (10.0, 5.0)
    classic_mu_bounds: tuple[Positive, Positive] = (0.01, 10.0)
    # The spec takes η_t from the total S and applies it to S̃. Where the model replay is
    # poor, S̃ spreads wider than S and those weights collapse onto one sample (KL = log N,
    # Σ shrinks by orders of magnitude in one step). With the cap, η_t is the larger of the
    # two duals' solutions, so the PI² step stays within its ε also on S̃. [departure]
    residual_kl_cap: bool = True
    # Clip the model replay to the samples' per-step range widened by this factor (None:
    # unclipped, as in the spec). A fitted model that is unstable in some direction
    # otherwise carries the open-loop replay far outside the data (ρ ≈ 1e3 seen on the
    # pusher). [departure]
    replay_margin: NonNegative | None = None
    # How Ŝ is simulated (spec §3.7): "single" replays each sample once from μ_{x,1} (public
    # GPS); "restart" starts a model replay at every real state x_{i,t} (the dissertation's
    # description, T replays per sample), so Ŝ_{i,t} carries no drift from before t and ρ_t
    # measures the model's error from t on. [choice: both allowed by the spec]
    replay: str = "single"
    # The KL step's multiplier μ_t: "adaptive" (PILQR's residual rule, LQR-FLM's classic
    # rule) or "constant" (μ = 1, ε_t = ε^base_t; the public GPS code's door setting).
    step_rule: str = "adaptive"

    def validate(self) -> "PILQRConfig":
        if self.pi2_epsilon <= 0:
            raise ValueError(f"`pi2_epsilon` must be > 0; got {self.pi2_epsilon}.")
        if self.replay not in REPLAYS:
            raise ValueError(f"`replay` must be one of {REPLAYS}; got {self.replay!r}.")
        if self.step_rule not in STEP_RULES:
            raise ValueError(f"`step_rule` must be one of {STEP_RULES}; got {self.step_rule!r}.")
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


class Model(NamedTuple):
    """The fitted model of one condition's samples.

    Attributes:
      dyn: TVLG dynamics (GMM-prior regression); cexp: the averaged quadratic cost ĉ.
    """

    dyn: TVLGDynamics
    cexp: CostExpansion


def fit_model(samples: Samples, cost, gmm: GMM | None = None, strength: float = 1.0) -> Model:
    """TVLG dynamics fitted to ``samples`` (with the GMM prior ``gmm``, None: plain
    regression) and the Gauss–Newton quadratic expansion of ``cost`` along them."""
    return Model(
        dyn=fit_dynamics(samples.x, samples.u, gmm, strength=strength),
        cexp=quadratize(cost, samples.x, samples.u),
    )


class Residual(NamedTuple):
    """Costs-to-go of one condition's samples and their model residual (spec §3.7–§3.8).

    Attributes:
      S: [N, T] real cost-to-go; S_tilde: [N, T] residual cost-to-go S̃ = S − Ŝ;
      rho: [T] residual share ρ_t; c_tilde: [N, T] per-step residual c̃.
    """

    S: jax.Array
    S_tilde: jax.Array
    rho: jax.Array
    c_tilde: jax.Array


def residual_costs(
    model: Model, policy: TVLGPolicy, samples: Samples, config: PILQRConfig = PILQRConfig()
) -> Residual:
    """The samples' costs-to-go and their residual against the model replay of ``policy``
    (the sampling policy), with ``config.replay`` and ``config.replay_margin``."""
    x, u, eps, c = samples
    bounds = None if config.replay_margin is None else replay_bounds(x, config.replay_margin)
    S = cost_to_go(c)
    if config.replay == "restart":
        S_hat, abs_res = restart_costs_to_go(model.dyn, model.cexp, policy, x, eps, c, bounds)
        rho = jnp.mean(abs_res, 0) / jnp.maximum(jnp.mean(cost_to_go(jnp.abs(c)), 0), 1e-12)
        # the one-step residual at each real point (the replay's first step)
        c_tilde = c - jax.vmap(lambda xi, ui: eval_quadratic(model.cexp, xi, ui))(x, u)
        return Residual(S=S, S_tilde=S - S_hat, rho=rho, c_tilde=c_tilde)
    c_tilde = c - model_costs(model.dyn, model.cexp, policy, eps, bounds)
    return Residual(
        S=S, S_tilde=cost_to_go(c_tilde), rho=residual_ratio(c, c_tilde), c_tilde=c_tilde
    )


def residual_step_rule(step_mult, rho, first, config: PILQRConfig = PILQRConfig()):
    """PILQR's μ_t [T] (spec §3.8): ×``step_shrink`` where ρ_t > ``rho_high``,
    ×``step_grow`` where ρ_t < ``rho_low``, clipped to the ramps ``mu_min``..``mu_max``;
    unchanged on the first iteration (``first``) and with ``step_rule="constant"``."""
    if config.step_rule == "constant":
        return step_mult
    T, dt = rho.shape[0], rho.dtype
    mu = jnp.where(
        rho > config.rho_high,
        config.step_shrink * step_mult,
        jnp.where(rho < config.rho_low, config.step_grow * step_mult, step_mult),
    )
    mu = jnp.clip(mu, _ramp(*config.mu_min, T, dt), _ramp(*config.mu_max, T, dt))
    return jnp.where(first, step_mult, mu)


def _expected_cost(policy, dyn, cexp):
    marg = forward_marginals(policy, dyn)
    mean = jnp.concatenate([marg.x_mean, marg.u_mean], -1)
    return jnp.sum(expected_quadratic_cost(cexp, mean, marg.xu_cov))


CONDITION_AXIS = "condition"
"""The ``vmap`` axis name of the conditions in :func:`perceptjax.control.gps.gps`; the MDGPS
step rule averages over it."""


def mean_over_conditions(x: jax.Array) -> jax.Array:
    """``x`` averaged over the conditions where the caller vmaps with
    ``axis_name=CONDITION_AXIS``; ``x`` itself in a single-condition call."""
    try:
        return jax.lax.pmean(x, CONDITION_AXIS)
    except NameError:  # no vmapped condition axis: one condition
        return x


def classic_step_rule(
    step_mult,
    first,
    previous: tuple,
    current: tuple,
    config: PILQRConfig = PILQRConfig(),
    shared: bool = False,
):
    """LQR-FLM's μ (public GPS) from the last step's predicted and actual improvement.

    ``previous = (p_start, p_result, dyn^(k-1), ĉ^(k-1))``: the policy the last step
    started from and the one it produced, with the model it was computed under;
    ``current = (p_now, dyn^(k), ĉ^(k))``: the policy the new samples measure, under the
    new model. With ``J(p, model)`` the expected cost (forward marginals),
    ``predicted = J(p_start, prev) − J(p_result, prev)`` and
    ``actual = J(p_start, prev) − J(p_now, cur)``; μ is scaled by
    ``pred / (2 max(1e-4, pred − act))`` clipped to [0.1, 5], then to
    ``classic_mu_bounds``.

    - LQR-FLM alone: ``p_start = p^(k-2)``, ``p_result = p_now = p^(k-1)``.
    - MDGPS (``shared=True``): ``p_start`` the previous iteration's linearised network,
      ``p_result`` the previous C-step's output and ``p_now`` the current linearised
      network (the local step started from the network, not from p^(k-2)); the three
      costs are averaged over the conditions first (:func:`mean_over_conditions`), so one
      μ is shared by all of them (the MDGPS rule of the GPS code).

    With ``config.step_rule == "constant"`` μ is returned unchanged.
    """
    if config.step_rule == "constant":
        return step_mult
    p_start, p_result, prev_dyn, prev_cexp = previous
    p_now, dyn, cexp = current
    before = _expected_cost(p_start, prev_dyn, prev_cexp)
    predicted = _expected_cost(p_result, prev_dyn, prev_cexp)
    actual = _expected_cost(p_now, dyn, cexp)
    if shared:
        before, predicted, actual = (mean_over_conditions(v) for v in (before, predicted, actual))
    pred_imp = before - predicted
    act_imp = before - actual
    factor = jnp.clip(pred_imp / (2.0 * jnp.maximum(1e-4, pred_imp - act_imp)), 0.1, 5.0)
    mu = jnp.clip(step_mult * factor, *config.classic_mu_bounds)
    return jnp.where(first, step_mult, mu)


def lqr_flm_step(model: Model, ref: TVLGPolicy, epsilon, eta_init) -> LQRFLMResult:
    """LQR-FLM (6.1) on the model against the KL reference ``ref`` with bounds ε_t [T]."""
    return lqr_flm(model.dyn, model.cexp, ref, epsilon, eta_init=eta_init)


def pi2_step(policy: TVLGPolicy, eps, S, eta, config: PILQRConfig = PILQRConfig()):
    """PI² (6.2) from ``policy`` with the samples' noise ``eps`` [N, T, m], costs-to-go ``S``
    [N, T] and temperatures ``eta`` [T]. Returns ``(new policy, weights [N, T])``."""
    weights = pi2_weights(S, eta)
    return pi2_update(policy, eps, weights, config.covariance_damping), weights


def _base_metrics(samples, model, new):
    c = samples.c
    return {
        "cost": jnp.mean(jnp.sum(c, -1)),
        "finite_dynamics": jnp.asarray(True)
        if model is None
        else jnp.all(jnp.isfinite(model.dyn.fxu)) & jnp.all(jnp.isfinite(model.dyn.cov)),
        "finite_cost": jnp.all(jnp.isfinite(c))
        & (jnp.asarray(True) if model is None else jnp.all(jnp.isfinite(model.cexp.C))),
        "finite_policy": jnp.all(jnp.isfinite(new.chol)) & jnp.all(jnp.isfinite(new.k)),
    }


def _residual_metrics(res: Residual, c):
    return {
        "rho": res.rho,
        "residual_fraction": jnp.max(jnp.abs(res.c_tilde))
        / jnp.maximum(jnp.max(jnp.abs(c)), 1e-12),
    }


def _lqr_metrics(lqr: LQRFLMResult):
    return {
        "finite_lqr": jnp.all(jnp.isfinite(lqr.policy.chol)) & jnp.all(jnp.isfinite(lqr.policy.k)),
        "kl": lqr.kl,
        "lqr_converged": lqr.converged,
    }


def _check_samples(policy: TVLGPolicy, samples: Samples, name: str = "policy") -> None:
    N, T, n = samples.x.shape
    m = samples.u.shape[-1]
    if policy.K.shape != (T, m, n):
        what = "the policy's K" if name == "policy" else f"`{name}`.K"
        raise ValueError(
            f"`samples` have T={T}, n={n}, m={m} but {what} has shape {policy.K.shape}."
        )


class LocalOptimizer(NamedTuple):
    """A TVLG local optimiser of one condition: ``init(policy) -> state`` and
    ``update(state, samples, model, ref, sampler) -> (state, metrics)``; ``needs_model``
    tells the caller whether ``update`` reads ``model`` (a :class:`Model`; PI² alone does
    not).

    ``ref`` is the KL reference of the LQR-FLM step (None: the local policy p^(k-1); MDGPS:
    the linearised network). ``sampler`` is the TVLG policy the samples' stored noise
    belongs to (None: p^(k-1); on-policy MDGPS: the linearised network): PILQR's model
    replay runs it, PI² alone reweights its noise (PILQR's PI² step reparameterises the
    noise through the LQR-FLM result, as off-policy), and LQR-FLM uses it only for the
    logged ρ."""

    init: Callable
    update: Callable
    needs_model: bool = True


class PILQRState(NamedTuple):
    """Attributes: policy p^(k-1); lqr_eta [T] LQR-FLM multipliers (warm start);
    step_mult [T] μ_t; iteration (int scalar) k-1."""

    policy: TVLGPolicy
    lqr_eta: jax.Array
    step_mult: jax.Array
    iteration: jax.Array


class LQRFLMState(NamedTuple):
    """Attributes as :class:`PILQRState`, plus the policy the last step started from
    (``prev_policy``: p^(k-2), or with MDGPS the previous linearised network) and the
    previous model's dynamics and cost (``prev_dyn``, ``prev_cexp``), for the step rule."""

    policy: TVLGPolicy
    lqr_eta: jax.Array
    step_mult: jax.Array
    iteration: jax.Array
    prev_policy: TVLGPolicy
    prev_dyn: TVLGDynamics
    prev_cexp: CostExpansion


class PI2State(NamedTuple):
    """Attributes: policy p^(k-1); iteration (int scalar) k-1."""

    policy: TVLGPolicy
    iteration: jax.Array


def _start(policy: TVLGPolicy):
    T = policy.K.shape[0]
    dt = policy.k.dtype
    return jnp.ones(T, dt), jnp.ones(T, dt), jnp.zeros((), jnp.int32)


def pilqr_optimizer(config: PILQRConfig = PILQRConfig()) -> LocalOptimizer:
    """PILQR (Alg. 1): residual costs → residual step rule → LQR-FLM → PI² on S̃."""

    def init(policy: TVLGPolicy) -> PILQRState:
        eta, mult, it = _start(policy)
        return PILQRState(policy=policy, lqr_eta=eta, step_mult=mult, iteration=it)

    def update(
        state: PILQRState,
        samples: Samples,
        model: Model,
        ref: TVLGPolicy | None = None,
        sampler: TVLGPolicy | None = None,
    ):
        _check_samples(state.policy, samples)
        if sampler is not None:
            _check_samples(sampler, samples, "sampler")
        old = state.policy if sampler is None else sampler
        T, dt = samples.c.shape[-1], samples.x.dtype
        res = residual_costs(model, old, samples, config)
        mu = residual_step_rule(state.step_mult, res.rho, state.iteration == 0, config)
        epsilon = _ramp(*config.step_base, T, dt) * mu
        lqr = lqr_flm_step(model, old if ref is None else ref, epsilon, state.lqr_eta)
        eta = pi2_temperature(res.S, config.pi2_epsilon, config.pi2_eta_min)
        if config.residual_kl_cap:
            eta = jnp.maximum(
                eta, pi2_temperature(res.S_tilde, config.pi2_epsilon, config.pi2_eta_min)
            )
        new, weights = pi2_step(lqr.policy, samples.eps, res.S_tilde, eta, config)
        metrics = {
            **_base_metrics(samples, model, new),
            **_residual_metrics(res, samples.c),
            **_lqr_metrics(lqr),
            "finite_replay": jnp.all(jnp.isfinite(res.S_tilde)),
            "step_mult": mu,
            "epsilon": epsilon,
            "pi2_kl": weight_kl(weights),
        }
        return PILQRState(new, lqr.eta, mu, state.iteration + 1), metrics

    return LocalOptimizer(init, update)


def lqr_flm_optimizer(config: PILQRConfig = PILQRConfig()) -> LocalOptimizer:
    """LQR-FLM with the classic step rule (public GPS); ρ_t is logged from the model replay
    (the same diagnostic as PILQR's) but not used. With a KL reference ``ref`` (MDGPS) the
    step rule is the MDGPS one: measured from the linearised network, one μ shared by the
    conditions (:func:`classic_step_rule`)."""

    def init(policy: TVLGPolicy) -> LQRFLMState:
        eta, mult, it = _start(policy)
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
        return LQRFLMState(policy, eta, mult, it, policy, dyn, cexp)

    def update(
        state: LQRFLMState,
        samples: Samples,
        model: Model,
        ref: TVLGPolicy | None = None,
        sampler: TVLGPolicy | None = None,
    ):
        _check_samples(state.policy, samples)
        if sampler is not None:
            _check_samples(sampler, samples, "sampler")
        old = state.policy  # the last step's result
        T, dt = samples.c.shape[-1], samples.x.dtype
        res = residual_costs(model, old if sampler is None else sampler, samples, config)
        start = old if ref is None else ref  # the policy this step starts from
        mu = classic_step_rule(
            state.step_mult,
            state.iteration == 0,
            (state.prev_policy, old, state.prev_dyn, state.prev_cexp),
            (start, model.dyn, model.cexp),
            config,
            shared=ref is not None,
        )
        epsilon = _ramp(*config.step_base, T, dt) * mu
        lqr = lqr_flm_step(model, start, epsilon, state.lqr_eta)
        metrics = {
            **_base_metrics(samples, model, lqr.policy),
            **_residual_metrics(res, samples.c),
            **_lqr_metrics(lqr),
            "finite_replay": jnp.asarray(True),  # logged only
            "step_mult": mu,
            "epsilon": epsilon,
            "pi2_kl": jnp.full(T, jnp.nan, dt),
        }
        new = LQRFLMState(
            lqr.policy, lqr.eta, mu, state.iteration + 1, start, model.dyn, model.cexp
        )
        return new, metrics

    return LocalOptimizer(init, update)


def pi2_optimizer(config: PILQRConfig = PILQRConfig()) -> LocalOptimizer:
    """PI² alone on the total cost-to-go S from the sampling policy (p^(k-1), or the
    ``sampler`` given: the linearised network in on-policy MDGPS); no model and no KL
    reference (``model`` and ``ref`` are ignored)."""

    def init(policy: TVLGPolicy) -> PI2State:
        return PI2State(policy=policy, iteration=jnp.zeros((), jnp.int32))

    def update(state: PI2State, samples: Samples, model=None, ref=None, sampler=None):
        _check_samples(state.policy, samples)
        T, dt = samples.c.shape[-1], samples.x.dtype
        S = cost_to_go(samples.c)
        eta = pi2_temperature(S, config.pi2_epsilon, config.pi2_eta_min)
        if sampler is not None:
            _check_samples(sampler, samples, "sampler")
        start = state.policy if sampler is None else sampler
        new, weights = pi2_step(start, samples.eps, S, eta, config)
        nan = jnp.full(T, jnp.nan, dt)
        metrics = {
            **_base_metrics(samples, None, new),
            "rho": nan,
            "residual_fraction": jnp.asarray(jnp.nan, dt),
            "finite_lqr": jnp.asarray(True),
            "kl": jnp.zeros(T, dt),
            "lqr_converged": jnp.asarray(True),
            "finite_replay": jnp.asarray(True),
            "step_mult": jnp.ones(T, dt),
            "epsilon": nan,
            "pi2_kl": weight_kl(weights),
        }
        return PI2State(new, state.iteration + 1), metrics

    return LocalOptimizer(init, update, needs_model=False)


LOCAL_OPTIMIZERS = {
    "pilqr": pilqr_optimizer,
    "lqr_flm": lqr_flm_optimizer,
    "pi2": pi2_optimizer,
}


def local_optimizer(algorithm: str, config: PILQRConfig = PILQRConfig()) -> LocalOptimizer:
    """The local optimiser named ``algorithm`` (one of :data:`ALGORITHMS`)."""
    if algorithm not in LOCAL_OPTIMIZERS:
        raise ValueError(f"`algorithm` must be one of {ALGORITHMS}; got {algorithm!r}.")
    return LOCAL_OPTIMIZERS[algorithm](config.validate())
