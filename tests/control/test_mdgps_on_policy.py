"""On-policy MDGPS (samples from the network), the constant step rule and the sampler
argument of the local optimisers, the door's joint-space network input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.control import gps, mdgps, pilqr, tvlg
from perceptjax.envs import TaskConfig
from perceptjax.envs.door import DoorOpening
from perceptjax.envs.point_mass import PointMass

N = 3


def _pd_start(env, conditions):
    """PD start policies holding each condition's start (non-zero gains and offsets, so
    they sample differently from the untrained, zero-output network)."""
    pols = [
        tvlg.pd_policy(
            env.horizon, env.tvlg_state(env.reset_to(c)) + 0.3, env.action_size, 2.0, 0.5, 0.5
        )
        for c in conditions
    ]
    return jax.tree.map(lambda *a: jnp.stack(a), *pols)


@pytest.fixture(scope="module")
def on_policy_run():
    """Two GPS iterations of on-policy MDGPS-PI² from PD start policies on two point-mass
    conditions, the states before and after the second, and the samples of a third collect."""
    env = PointMass(horizon=6)
    cfg = mdgps.MDGPSConfig(hidden=(8,), sgd_steps=20, batch_size=8, on_policy=True)
    prior = gps.PriorConfig(buffer=N, max_clusters=1, em_iters=1)
    start = _pd_start(env, [0, 1])
    make = lambda c: gps.gps(
        env, pilqr.local_optimizer("pi2"), [0, 1], N, 0.5, prior, c, init_policies=start
    )
    learner, off = make(cfg), make(cfg._replace(on_policy=False))
    state0 = learner.init(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(1)
    first = jax.jit(learner.collect)(state0, key), jax.jit(off.collect)(state0, key)
    collect, update = jax.jit(learner.collect), jax.jit(learner.update)
    keys = jax.random.split(jax.random.PRNGKey(2), 2)
    state1, _ = update(state0, collect(state0, keys[0]), keys[0])
    samples1 = collect(state1, keys[1])
    state2, met = update(state1, samples1, keys[1])
    samples = collect(state2, key)
    return env, cfg, (state0, state1, state2), samples1, samples, first, met


def test_first_iteration_samples_the_local_policies(on_policy_run):
    env, cfg, (state0, *_), *_, (on, off), _ = on_policy_run
    for a, b in zip(on, off, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # ... which here differ from the untrained network (zero mean): the check can fail
    net = mdgps.make_network(env.action_size, cfg)
    obs = jax.vmap(jax.vmap(jax.vmap(env.policy_observation)))(on.x)
    mean = mdgps.mean_action(net, state0.global_policy, obs)
    assert float(jnp.max(jnp.abs(on.u - mean))) > 0.1


def test_later_iterations_sample_the_network(on_policy_run):
    """Every stored action is the network's mean at the stored state plus L^π ε."""
    env, cfg, (*_, state), _, samples, _, met = on_policy_run
    # no object on the point mass; PI² has no model, step rule or residual
    nan_by_design = ("first_contact", "secondary", "epsilon", "rho", "residual_fraction")
    assert all(bool(jnp.all(jnp.isfinite(v))) for k, v in met.items() if k not in nan_by_design)
    net = mdgps.make_network(env.action_size, cfg)
    gp = state.global_policy
    obs = jax.vmap(jax.vmap(jax.vmap(env.policy_observation)))(samples.x)
    expected = mdgps.mean_action(net, gp, obs) + jnp.einsum("ij,MNtj->MNti", gp.chol, samples.eps)
    np.testing.assert_allclose(np.asarray(samples.u), np.asarray(expected), atol=1e-6)
    # ... and not the local policies' actions
    local = jax.vmap(
        lambda p, x, e: jax.vmap(
            lambda xi, ei: jax.vmap(lambda t, xt, et: tvlg.policy_action(p, t, xt, et))(
                jnp.arange(xi.shape[0]), xi, ei
            )
        )(x, e)
    )(state.local.policy, samples.x, samples.eps)
    assert float(jnp.max(jnp.abs(local - samples.u))) > 1e-3


def test_local_step_starts_from_the_linearised_network(on_policy_run):
    """On network samples, PI² updates the network's linearisation at them (its gains are
    kept) and reweights the actions taken: with the implied noise, k̄ + L ε̃ = u − K̄x."""
    env, cfg, (_, state1, state2), samples1, *_ = on_policy_run
    net = mdgps.make_network(env.action_size, cfg)
    refs = jax.vmap(
        lambda xs: mdgps.linearize(net, state1.global_policy, env.policy_observation, xs)
    )(samples1.x)
    np.testing.assert_allclose(np.asarray(state2.local.policy.K), np.asarray(refs.K), atol=1e-6)
    assert float(jnp.max(jnp.abs(state1.local.policy.K - refs.K))) > 1e-3
    eps = jax.vmap(tvlg.implied_noise)(refs, samples1.x, samples1.u)
    u_back = (
        jnp.einsum("Mtmn,MNtn->MNtm", refs.K, samples1.x)
        + refs.k[:, None]
        + jnp.einsum("Mtij,MNtj->MNti", refs.chol, eps)
    )
    np.testing.assert_allclose(np.asarray(u_back), np.asarray(samples1.u), atol=1e-8)


def test_pd_start_is_fitted_into_the_network_first():
    """Before the first C-step the network is fitted to the PD start policies: with a tiny
    KL step the first MDGPS-LQR-FLM step stays at its reference, which is then the PD
    controller, not the untrained zero-output network."""
    env = PointMass(horizon=6)
    cfg = mdgps.MDGPSConfig(hidden=(32,), sgd_steps=400, batch_size=32, learning_rate=1e-2)
    start = _pd_start(env, [0, 1])
    tiny = pilqr.PILQRConfig(step_base=(1e-6, 1e-6))
    prior = gps.PriorConfig(buffer=8, max_clusters=1, em_iters=1)
    learner = gps.gps(
        env, pilqr.local_optimizer("lqr_flm", tiny), [0, 1], 8, 0.5, prior, cfg, start
    )
    state0 = learner.init(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(1)
    smp = jax.jit(learner.collect)(state0, key)
    state1, _ = jax.jit(learner.update)(state0, smp, key)
    mean = lambda p: jnp.einsum("Mtmn,MNtn->MNtm", p.K, smp.x) + p.k[:, None]
    u_pd, u_new = mean(start), mean(state1.local.policy)  # the zero network: 0
    rel = float(jnp.sqrt(jnp.mean((u_new - u_pd) ** 2) / jnp.mean(u_pd**2)))
    assert rel < 0.3


def test_sampler_is_the_policy_pi2_starts_from():
    """PI² from a state whose policy is p_a, told the samples came from p_b, gives the
    update of a state whose policy is p_b (the noise is reparameterised through p_b)."""
    T, n, m = 5, 3, 2
    rng = np.random.default_rng(0)
    p_a = tvlg.init_policy(T, n, m, 0.5)
    p_b = tvlg.make_policy(
        jnp.asarray(rng.standard_normal((T, m, n))),
        jnp.asarray(rng.standard_normal((T, m))),
        jnp.broadcast_to(jnp.diag(jnp.array([0.3, 2.0])), (T, m, m)),
    )
    smp = tvlg.Samples(
        x=jnp.asarray(rng.standard_normal((6, T, n))),
        u=jnp.asarray(rng.standard_normal((6, T, m))),
        eps=jnp.asarray(rng.standard_normal((6, T, m))),
        c=jnp.asarray(rng.random((6, T))),
    )
    opt = pilqr.local_optimizer("pi2")
    told, _ = opt.update(opt.init(p_a), smp, None, None, p_b)
    direct, _ = opt.update(opt.init(p_b), smp, None, None)
    untold, _ = opt.update(opt.init(p_a), smp, None, None)
    np.testing.assert_allclose(np.asarray(told.policy.k), np.asarray(direct.policy.k), rtol=1e-12)
    np.testing.assert_allclose(
        np.asarray(told.policy.cov), np.asarray(direct.policy.cov), rtol=1e-12
    )
    assert float(jnp.max(jnp.abs(untold.policy.k - told.policy.k))) > 1e-2


def test_constant_step_rule_keeps_the_multiplier():
    T = 5
    mult = jnp.linspace(0.5, 2.0, T)
    rho = jnp.full(T, 0.5)  # above rho_high: the adaptive rule halves μ
    const = pilqr.PILQRConfig(step_rule="constant")
    np.testing.assert_array_equal(pilqr.residual_step_rule(mult, rho, False, const), mult)
    adaptive = pilqr.residual_step_rule(mult, rho, False, pilqr.PILQRConfig())
    assert float(jnp.max(jnp.abs(adaptive - mult))) > 0.1
    # the classic rule returns μ before it reads any policy or model
    np.testing.assert_array_equal(
        pilqr.classic_step_rule(mult, False, (None,) * 4, (None,) * 3, const), mult
    )
    with pytest.raises(ValueError, match="`step_rule`"):
        pilqr.PILQRConfig(step_rule="fixed").validate()


def test_door_joint_observation_and_task_config():
    env = TaskConfig(name="door_opening", observation="joints").validate().make()
    x = jnp.arange(28.0)
    np.testing.assert_array_equal(np.asarray(env.policy_observation(x)), np.arange(14.0))
    np.testing.assert_array_equal(np.asarray(DoorOpening().policy_observation(x)), np.arange(28.0))
    with pytest.raises(ValueError, match="`observation`"):
        TaskConfig(name="reacher", observation="joints").validate()
    with pytest.raises(ValueError, match="`observation`"):
        TaskConfig(name="door_opening", observation="pixels").validate()
    with pytest.raises(ValueError, match="`observation`"):
        DoorOpening(observation="pixels")


def test_global_episode_metrics_from_conditions_and_random_starts(on_policy_run):
    """The network's per-episode metric, from the training conditions and (jitted) from
    random keys, equals a step-by-step rollout of its mean action from ``reset_to`` /
    ``reset``; ``evaluate_global`` is its mean and success; passing neither or both, or a
    condition out of range, is refused."""
    env, cfg, (*_, state2), *_ = on_policy_run
    gp = state2.global_policy
    net = mdgps.make_network(env.action_size, cfg)

    def reference(start):
        s, xs = start, []
        for _ in range(env.horizon):
            xs.append(env.tvlg_state(s))
            s = env.step(s, mdgps.mean_action(net, gp, env.policy_observation(xs[-1])))
        return float(env.episode_distance(jnp.stack(xs)))

    d = gps.global_episode_metrics(env, cfg, gp, conditions=(0, 1))
    assert d.shape == (2,)
    for c in (0, 1):
        np.testing.assert_allclose(float(d[c]), reference(env.reset_to(c)), rtol=1e-6, atol=1e-9)
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    per = jax.jit(lambda p: gps.global_episode_metrics(env, cfg, p, keys=keys))(gp)
    assert per.shape == (3,)
    for i in range(3):
        ref = reference(env.reset(keys[i]))
        np.testing.assert_allclose(float(per[i]), ref, rtol=1e-6, atol=1e-9)
    mean, success = gps.evaluate_global(env, cfg, gp, keys)
    np.testing.assert_allclose(float(mean), float(jnp.mean(per)), rtol=1e-12)
    assert float(success) == float(jnp.mean(per <= env.goal_radius))
    with pytest.raises(ValueError, match="`conditions`"):
        gps.global_episode_metrics(env, cfg, gp, conditions=[0, env.num_conditions])
    with pytest.raises(ValueError, match="exactly one of `keys` and `conditions`"):
        gps.global_episode_metrics(env, cfg, gp)
    with pytest.raises(ValueError, match="exactly one"):
        gps.global_episode_metrics(env, cfg, gp, keys=keys, conditions=[0])
