"""PILQR and its baselines as local optimisers: residual consistency on a linear-quadratic
problem (spec A4), the step rule, the residual KL cap, the replays, NaN reporting, and an
end-to-end learning threshold of the GPS learner on the fast point-mass env."""

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.control import diagnostics, gps, pilqr, tvlg
from perceptjax.control.cost import ExactCost
from perceptjax.core import iteration
from perceptjax.envs.point_mass import PointMass

BAD_COST = ExactCost(lambda x, u, t: 10.0 * jnp.sum(jnp.abs(x)) + 0.5 * u @ u)


# Jitted once per (algorithm, cost, config): eagerly, one update runs op by op with its
# scans and while loops compiled anew on every call (about 20 s); compiled, about 5 s, and
# the tests share the compiled updates of equal configurations.
@functools.partial(jax.jit, static_argnums=(0, 3, 4))
def _update(algorithm, state, samples, cost, config=pilqr.PILQRConfig(), ref=None):
    opt = pilqr.local_optimizer(algorithm, config)
    model = pilqr.fit_model(samples, cost) if opt.needs_model else None
    return opt.update(state, samples, model, ref)


def _init(algorithm, policy):
    return pilqr.local_optimizer(algorithm).init(policy)


@functools.cache  # jax arrays are immutable: the tests share one set
def _lq_samples(lq, N=12, seed=0):
    """Deterministic LTI rollouts of a random initial TVLG policy with stored noise."""
    policy = tvlg.init_policy(lq.T, lq.n, lq.m, sigma0=1.0)
    eps = jax.random.normal(jax.random.PRNGKey(seed), (N, lq.T, lq.m))

    def one(e):
        def step(x, inp):
            t, e_t = inp
            u = tvlg.policy_action(policy, t, x, e_t)
            return lq.step(x, u), (x, u, lq.cost.value(x, u, t))

        _, out = jax.lax.scan(step, jnp.asarray(lq.x0), (jnp.arange(lq.T), e))
        return out

    x, u, c = jax.vmap(one)(eps)
    return policy, tvlg.Samples(x=x, u=u, eps=eps, c=c)


def test_residual_vanishes_and_pilqr_matches_lqr_flm(lq):
    policy, samples = _lq_samples(lq)
    new_p, met_p = _update("pilqr", _init("pilqr", policy), samples, lq.cost)
    new_l, _ = _update("lqr_flm", _init("lqr_flm", policy), samples, lq.cost)
    assert float(met_p["residual_fraction"]) < 1e-3
    assert np.all(np.asarray(met_p["rho"]) < 0.05)
    # Same gains; feed-forward differs only by the PI² average of the stored noise.
    np.testing.assert_allclose(new_p.policy.K, new_l.policy.K, rtol=1e-10, atol=1e-10)
    N = samples.x.shape[0]
    mean_eps = jnp.mean(samples.eps, 0)  # near-uniform weights when S̃ ≈ 0
    expected = new_l.policy.k + jnp.einsum("tij,tj->ti", new_l.policy.chol, mean_eps)
    np.testing.assert_allclose(new_p.policy.k, expected, atol=0.05 / np.sqrt(N))
    sampling_error = np.linalg.norm(np.asarray(new_l.policy.chol), axis=(1, 2)) * 4 / np.sqrt(N)
    gap = np.linalg.norm(np.asarray(new_p.policy.k - new_l.policy.k), axis=-1)
    assert np.all(gap <= sampling_error)
    chex.assert_shape(met_p["rho"], (lq.T,))
    assert np.all(np.linalg.eigvalsh(np.asarray(new_p.policy.cov)) > 0)


def test_step_rule_shrinks_on_large_residual(lq):
    policy, samples = _lq_samples(lq)
    state = _init("pilqr", policy)._replace(iteration=jnp.ones((), jnp.int32))
    # A cost the quadratic model cannot represent: |x|^1 kinks make the residual large.
    samples = samples._replace(
        c=jax.vmap(jax.vmap(BAD_COST.value))(
            samples.x, samples.u, jnp.broadcast_to(jnp.arange(lq.T), samples.c.shape)
        )
    )
    _, met = _update("pilqr", state, samples, BAD_COST)
    rho = np.asarray(met["rho"])
    mu = np.asarray(met["step_mult"])
    assert np.all(mu[rho > 0.2] <= 0.5 + 1e-12)


def test_residual_pi2_step_stays_within_its_kl_bound(lq):
    """With a poor model the residual cost-to-go S̃ spreads wider than S; η_t from S alone
    then gives weights beyond ε (the spec-literal variant, checked to show it), and the
    capped temperature keeps Σ P log(NP) ≤ ε at every step."""
    policy, samples = _lq_samples(lq, N=8)
    t_idx = jnp.broadcast_to(jnp.arange(lq.T), samples.c.shape)
    samples = samples._replace(c=jax.vmap(jax.vmap(BAD_COST.value))(samples.x, samples.u, t_idx))
    state = _init("pilqr", policy)
    eps = 0.5
    _, capped = _update("pilqr", state, samples, BAD_COST, pilqr.PILQRConfig(pi2_epsilon=eps))
    _, literal = _update(
        "pilqr", state, samples, BAD_COST, pilqr.PILQRConfig(pi2_epsilon=eps, residual_kl_cap=False)
    )
    chex.assert_shape(capped["pi2_kl"], (lq.T,))
    assert np.all(np.asarray(capped["pi2_kl"]) <= eps + 1e-3)
    assert np.max(np.asarray(literal["pi2_kl"])) > eps + 0.05
    # Where the cap is inactive the two variants agree.
    lit, cap = np.asarray(literal["pi2_kl"]), np.asarray(capped["pi2_kl"])
    np.testing.assert_allclose(cap[lit <= eps], lit[lit <= eps], atol=1e-9)


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_replay_clip_inactive_on_an_exact_model_and_bounds_an_unstable_one(lq):
    policy, samples = _lq_samples(lq)
    clipped = pilqr.PILQRConfig(replay_margin=0.5)
    _, met = _update("pilqr", _init("pilqr", policy), samples, lq.cost, clipped)
    # The replay reproduces the samples exactly, so the box never binds (A4 unchanged).
    assert float(met["residual_fraction"]) < 1e-3
    # An unstable model (eigenvalue 1.5 per step) blows the open-loop replay up; the box
    # keeps the replayed cost within the samples' order of magnitude.
    dyn = lq.dynamics()
    dyn = dyn._replace(fxu=dyn.fxu.at[:, :, : lq.n].multiply(1.5))

    @jax.jit  # one compile instead of op-by-op replays
    def replays(dyn):
        cexp = pilqr.quadratize(lq.cost, samples.x, samples.u)
        bounds = pilqr.replay_bounds(samples.x, 0.5)
        return (
            pilqr.model_costs(dyn, cexp, policy, samples.eps),
            pilqr.model_costs(dyn, cexp, policy, samples.eps, bounds),
        )

    free, box = replays(dyn)
    chex.assert_equal_shape((free, box, samples.c))
    top = float(jnp.max(jnp.abs(samples.c)))
    assert float(jnp.max(jnp.abs(free))) > 100 * top
    assert float(jnp.max(jnp.abs(box))) < 10 * top
    with pytest.raises(ValueError, match="`replay_margin`"):
        pilqr.PILQRConfig(replay_margin=-1.0).validate()


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_restart_replay_is_exact_on_an_exact_model_and_removes_start_drift(lq):
    """Restarting the model replay at every real state (spec §3.7's alternative): on the
    exact LTI model Ŝ equals the real cost-to-go, also when the samples start away from
    μ_{x,1}, where the single replay from μ_{x,1} leaves a residual at every step."""
    policy, samples = _lq_samples(lq)
    # compiled once for both sample sets (op by op, each call compiles its scans anew)
    quadratize = jax.jit(pilqr.quadratize, static_argnums=0)
    restart_costs_to_go = jax.jit(pilqr.restart_costs_to_go)
    dyn, cexp = lq.dynamics(), quadratize(lq.cost, samples.x, samples.u)
    S_hat, A = restart_costs_to_go(dyn, cexp, policy, samples.x, samples.eps, samples.c)
    chex.assert_shape((S_hat, A), samples.c.shape)
    S = pilqr.cost_to_go(samples.c)
    np.testing.assert_allclose(S_hat, S, rtol=1e-9, atol=1e-9)
    assert float(jnp.max(A)) < 1e-9 * float(jnp.max(S))
    # Shift every sample's initial state: rerun the LTI system from x0 + δ_i.
    deltas = 0.3 * jax.random.normal(jax.random.PRNGKey(7), (samples.x.shape[0], lq.n))

    def roll(d, e):
        def step(x, inp):
            t, e_t = inp
            u = tvlg.policy_action(policy, t, x, e_t)
            return lq.step(x, u), (x, u, lq.cost.value(x, u, t))

        return jax.lax.scan(step, jnp.asarray(lq.x0) + d, (jnp.arange(lq.T), e))[1]

    x, u, c = jax.jit(jax.vmap(roll))(deltas, samples.eps)
    shifted = samples._replace(x=x, u=u, c=c)
    cexp = quadratize(lq.cost, x, u)
    S_hat, A = restart_costs_to_go(dyn, cexp, policy, x, samples.eps, c)
    np.testing.assert_allclose(S_hat, pilqr.cost_to_go(c), rtol=1e-9, atol=1e-9)
    single = jax.jit(pilqr.model_costs)(dyn, cexp, policy, samples.eps)
    assert float(jnp.max(jnp.abs(c - single))) > 1e-3 * float(jnp.max(jnp.abs(c)))
    state = _init("pilqr", policy)
    _, met_r = _update("pilqr", state, shifted, lq.cost, pilqr.PILQRConfig(replay="restart"))
    _, met_s = _update("pilqr", state, shifted, lq.cost)
    # (update() fits the dynamics from the samples, so ρ is not exactly 0)
    assert np.all(np.asarray(met_r["rho"]) < 1e-4)
    assert np.max(np.asarray(met_s["rho"])) > 1e-3
    with pytest.raises(ValueError, match="`replay`"):
        pilqr.PILQRConfig(replay="twice").validate()


def test_nan_costs_are_reported_with_iteration_and_condition(lq):
    policy, samples = _lq_samples(lq)
    samples = samples._replace(c=samples.c.at[0, 3].set(jnp.nan))
    for alg in pilqr.ALGORITHMS:
        _, met = _update(alg, _init(alg, policy), samples, lq.cost)
        with pytest.raises(FloatingPointError, match="iteration 4, condition 2"):
            diagnostics.check_finite(met, iteration=4, condition=2)


def test_unknown_algorithm_rejected():
    with pytest.raises(ValueError, match="`algorithm`"):
        pilqr.local_optimizer("ilqg")


def test_pilqr_is_lqr_flm_then_pi2_on_the_residual(lq):
    """The composition, spelled out with the named steps, gives PILQR's update exactly."""
    policy, samples = _lq_samples(lq)
    cfg = pilqr.PILQRConfig(replay="restart")
    state = _init("pilqr", policy)

    @jax.jit  # one compile; op by op this runs for about 15 s
    def by_hand(state, samples):
        model = pilqr.fit_model(samples, lq.cost)
        res = pilqr.residual_costs(model, policy, samples, cfg)
        mu = pilqr.residual_step_rule(state.step_mult, res.rho, True, cfg)
        eps_t = jnp.linspace(*cfg.step_base, lq.T) * mu
        lqr = pilqr.lqr_flm_step(model, policy, eps_t, state.lqr_eta)
        eta = jnp.maximum(
            pilqr.pi2_temperature(res.S, cfg.pi2_epsilon, cfg.pi2_eta_min),
            pilqr.pi2_temperature(res.S_tilde, cfg.pi2_epsilon, cfg.pi2_eta_min),
        )
        return pilqr.pi2_step(lqr.policy, samples.eps, res.S_tilde, eta, cfg)[0]

    # the update fits the same model from the same samples (and is compiled already by
    # the restart-replay test)
    new, _ = _update("pilqr", state, samples, lq.cost, cfg)
    for a, b in zip(
        jax.tree.leaves(new.policy), jax.tree.leaves(by_hand(state, samples)), strict=True
    ):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    # PI² alone needs no model and never reads one.
    opt = pilqr.pi2_optimizer(cfg)
    assert not opt.needs_model
    new_pi2, met = jax.jit(opt.update)(opt.init(policy), samples, None, None)
    chex.assert_trees_all_equal_shapes(new_pi2.policy, policy)
    assert np.all(np.isnan(np.asarray(met["rho"])))


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_mdgps_step_rule_measures_from_the_network_and_is_shared(lq):
    # (A single-condition call, with no vmapped axis, reads that condition alone:
    # pilqr.mean_over_conditions falls back to the identity.)
    """With the linearised network as the KL reference (MDGPS), LQR-FLM's step rule compares
    the previous network's cost, the previous C-step's prediction and the current network's
    cost (GPS code), with one μ from the costs averaged over the conditions.

    Same samples and model twice, and a network that did not move: the predicted
    improvement is real (the C-step's policy is better than the network) but the actual
    one is 0, so μ halves (pred / 2 pred). Measuring local p^(k-2) → p^(k-1) instead (the
    rule without a reference) sees actual = predicted and multiplies μ by 5."""
    policy, s0 = _lq_samples(lq)
    _, s1 = _lq_samples(lq, seed=1)
    stack = lambda *trees: jax.tree.map(lambda *a: jnp.stack(a), *trees)
    pick = lambda tree, c: jax.tree.map(lambda a: a[c], tree)
    samples = stack(s0, s1)  # [M=2, N, ...]
    # The "networks": fixed TVLG policies (the initial gains shrunk towards 0).
    refs = stack(policy, policy)
    refs = refs._replace(K=refs.K * jnp.array([0.3, 0.7])[:, None, None, None])
    opt = pilqr.local_optimizer("lqr_flm")

    @jax.jit
    def two_iterations(samples, refs, refs2):
        def one(st, smp, ref, ref2):
            model = pilqr.fit_model(smp, lq.cost)
            st1, _ = opt.update(st, smp, model, ref)
            _, met = opt.update(st1, smp, model, ref2)
            return st1, met["step_mult"], model

        return jax.vmap(one, axis_name=pilqr.CONDITION_AXIS)(
            jax.vmap(opt.init)(stack(policy, policy)), samples, refs, refs2
        )

    st1, mu, models = two_iterations(samples, refs, refs)
    np.testing.assert_allclose(np.asarray(mu), 0.5, rtol=1e-10)  # halved, on both
    cost = lambda p, c: float(
        pilqr._expected_cost(pick(p, c), pick(models, c).dyn, pick(models, c).cexp)
    )
    for c in range(2):  # the network's cost is above the C-step's prediction
        assert cost(refs, c) - cost(st1.policy, c) > 0
    # Condition 1's network moves half way to its C-step policy: per condition the factors
    # would differ (0.5 and ~1); shared, both conditions get the one from the mean costs.
    half = jax.tree.map(lambda r, p: 0.5 * (r + p), pick(refs, 1), pick(st1.policy, 1))
    refs2 = stack(pick(refs, 0), half._replace(chol=pick(refs, 1).chol, cov=pick(refs, 1).cov))
    _, mu2, _ = two_iterations(samples, refs, refs2)
    before = np.mean([cost(refs, c) for c in range(2)])
    pred = before - np.mean([cost(st1.policy, c) for c in range(2)])
    act = before - np.mean([cost(refs2, c) for c in range(2)])
    expected = np.clip(pred / (2 * max(1e-4, pred - act)), 0.1, 5.0)
    mu2 = np.asarray(mu2)
    np.testing.assert_allclose(mu2[0], mu2[1], rtol=1e-12)
    np.testing.assert_allclose(mu2, expected, rtol=1e-8)
    assert 0.5 < expected < 1.0
    # Without a reference (LQR-FLM alone) the same data grows μ: actual = predicted.
    st, _ = _update("lqr_flm", _init("lqr_flm", policy), s0, lq.cost)
    _, met = _update("lqr_flm", st, s0, lq.cost)
    np.testing.assert_allclose(np.asarray(met["step_mult"]), 5.0, rtol=1e-10)


def test_pd_initial_policy_holds_the_start_configuration():
    """GPS's PD initial controller: zero mean action at the start state, −k_p Δq − k_v q̇
    away from it, on the joints only; the learner starts from the given per-condition
    policies and rejects a wrong stack."""
    x0 = jnp.array([0.3, -0.2, 0.0, 0.0, 5.0, 6.0])  # [q (2), q̇ (2), other (2)]
    p = tvlg.pd_policy(4, x0, 2, pos_gain=10.0, vel_gain=0.5, sigma=2.0)
    chex.assert_shape((p.K, p.k, p.cov), ((4, 2, 6), (4, 2), (4, 2, 2)))
    np.testing.assert_allclose(tvlg.policy_mean(p, 2, x0), 0.0, atol=1e-12)
    x = x0 + jnp.array([0.1, 0.0, 0.0, 1.0, 3.0, 3.0])
    np.testing.assert_allclose(tvlg.policy_mean(p, 3, x), [-1.0, -0.5], atol=1e-12)
    np.testing.assert_allclose(p.cov[0], 4.0 * np.eye(2))
    with pytest.raises(ValueError, match="`x0`"):
        tvlg.pd_policy(4, jnp.zeros(3), 2)
    env = PointMass(horizon=6)
    stacked = jax.tree.map(lambda *a: jnp.stack(a), p, p)
    stacked = jax.tree.map(lambda a: a[:, :1].repeat(6, 1), stacked)  # T = 6
    learner = gps.gps(env, pilqr.local_optimizer("pi2"), [0, 1], 4, init_policies=stacked)
    np.testing.assert_allclose(learner.init(jax.random.PRNGKey(0)).local.policy.k, stacked.k)
    with pytest.raises(ValueError, match="`init_policies`"):
        gps.gps(env, pilqr.local_optimizer("pi2"), [0], 4, init_policies=stacked)


@pytest.fixture(scope="module")
def point_mass_runs():
    """8 GPS iterations of PILQR and of PI² on one point-mass condition, 10 samples each
    (plain regression, no prior clusters to speak of)."""
    env = PointMass(horizon=30)
    prior = gps.PriorConfig(buffer=10, max_clusters=1, em_iters=1)
    out = {}
    for alg in ("pilqr", "pi2"):
        learner = gps.gps(env, pilqr.local_optimizer(alg), [1], 10, sigma0=0.5, prior=prior)
        step = jax.jit(iteration(learner))
        state, key, dists = learner.init(jax.random.PRNGKey(0)), jax.random.PRNGKey(0), []
        for _ in range(8):
            key, sub = jax.random.split(key)
            state, met = step(state, sub)
            dists.append(float(met["final_distance"][0]))
        out[alg] = dists
    return out


def test_pilqr_learns_point_mass_reach(point_mass_runs):
    d = point_mass_runs["pilqr"]
    assert d[0] > 1.0  # starts ~√2 away
    assert d[-1] < 0.2


def test_pilqr_beats_pi2_at_equal_samples(point_mass_runs):
    assert point_mass_runs["pilqr"][-1] < point_mass_runs["pi2"][-1]
