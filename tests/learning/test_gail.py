"""The multi-modal imitation learner (perceptjax.learning.gail): shapes, the intention held
per episode, the discriminator and predictor updates learning, the noise schedule, bad
input, and kill-and-resume through the experiment harness."""

from dataclasses import replace

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.envs.goal_point_mass import GoalPointMass
from perceptjax.envs.intention import IntentionWrapper
from perceptjax.io.experiment import Experiment
from perceptjax.learning.gail import (
    Demonstrations,
    GailConfig,
    gail_learner,
    gail_model,
    gail_reward,
    generator_update_choice,
    learner_choice,
    noise_schedule,
    policy_choice,
    standardize_advantages,
)

T, B = 10, 8
CFG = GailConfig(
    num_envs=B,
    minibatches=2,
    epochs=2,
    disc_batch=64,
    disc_steps=20,
    predictor_steps=20,
    lr_disc=3e-3,
    lr_predictor=3e-3,
    iterations=10,
    policy_hidden=(16,),
    value_hidden=(16,),
    disc_hidden=(32,),
    predictor_hidden=(32,),
)


def _demos(n=400, seed=0, obs=4, act=2, value=0.5):
    r = np.random.default_rng(seed)
    return Demonstrations(
        r.normal(size=(n, obs)) * 0.01, np.full((n, act), value), np.zeros(n, np.int32)
    )


@pytest.fixture(scope="module")
def setup():
    env = IntentionWrapper(GoalPointMass("pm2", horizon=T), "categorical", 2)
    learner, model = gail_learner(env, CFG, _demos(), horizon=T)
    state = learner.init(jax.random.PRNGKey(0))
    collect, update = jax.jit(learner.collect), jax.jit(learner.update)
    batch = collect(state, jax.random.PRNGKey(1))
    return env, learner, model, state, collect, update, batch


def test_batch_shapes_and_intention_per_episode(setup):
    env, _, _, _, _, _, batch = setup
    chex.assert_shape(batch.obs, (B, T, 4 + 2))
    chex.assert_shape(batch.next_obs, (B, T, 4 + 2))
    chex.assert_shape([batch.action, batch.raw_action], (B, T, 2))
    chex.assert_shape([batch.log_prob, batch.env_reward], (B, T))
    chex.assert_shape(batch.dist_params, (B, T, 4))
    chex.assert_shape(batch.code, (B, T, 2))
    code = np.asarray(batch.code)
    np.testing.assert_array_equal(code, np.broadcast_to(code[:, :1], code.shape))
    np.testing.assert_array_equal(np.asarray(batch.obs[..., 4:]), code)  # e(i) in the input
    np.testing.assert_allclose(code.sum(-1), 1.0)
    assert np.all(np.abs(np.asarray(batch.action)) <= 1.0)  # tanh-squashed, control range
    # the env's own observation steps on: next_obs[t] is obs[t + 1]
    np.testing.assert_array_equal(np.asarray(batch.next_obs[:, :-1]), np.asarray(batch.obs[:, 1:]))


def test_update_metrics_finite_and_state_advances(setup):
    _, _, _, state, _, update, batch = setup
    new, metrics = update(state, batch, jax.random.PRNGKey(2))
    for k, v in metrics.items():
        assert np.shape(v) == () and np.isfinite(v), k
    assert int(new.iteration) == 1
    changed = jax.tree.map(lambda a, b: bool(jnp.any(a != b)), state.policy, new.policy)
    assert any(jax.tree.leaves(changed))


def test_trpo_generator_stays_in_its_trust_region(setup):
    """``generator="trpo"``: the new policy's mean KL from the sampling policy on the
    batch, recomputed with brax's own Gaussian KL, is the reported KL and within the line
    search's 1.5 δ; the surrogate rose; the value fit lowered the value loss on the batch's
    GAE returns; the PPO-only metrics keep their names."""
    env, *_, batch = setup
    cfg = replace(CFG, generator="trpo", max_kl=0.02, epochs=4, lr_policy=1e-2)
    learner, model = gail_learner(env, cfg, _demos(), horizon=T)
    state = learner.init(jax.random.PRNGKey(0))
    new, m = jax.jit(learner.update)(state, batch, jax.random.PRNGKey(2))
    for k, v in m.items():
        assert np.shape(v) == () and np.isfinite(v), k
    net, norm = model.networks, new.normalizer
    dist = net.parametric_action_distribution

    def d(params):
        with jax.numpy_rank_promotion("allow"):  # brax's normaliser broadcasts [d]
            return dist.create_dist(net.policy_network.apply(norm, params, batch.obs))

    kl = float(jnp.mean(d(new.policy.policy).kl_divergence(d(state.policy.policy))))
    np.testing.assert_allclose(kl, float(m["kl"]), rtol=1e-3)
    assert 0.0 < kl <= 1.5 * 0.02
    assert float(m["trpo_gain"]) > 0.0 and float(m["trpo_step_fraction"]) > 0.0
    assert float(m["policy_loss"]) == pytest.approx(-float(m["trpo_gain"]), rel=1e-6)
    # the value fit: the squared error to the GAE returns of the rewards the update used
    # (7.9 from the updated D and p_ψ, standardised; values of the old V) fell
    from brax.training.agents.ppo.losses import compute_gae

    with jax.numpy_rank_promotion("allow"):
        r = model.reward(new, batch.obs[..., :4], batch.action, batch.code)  # [B, T]
        r = (r - jnp.mean(r)) / (jnp.std(r) + 1e-8)
        v_old, v_new = (
            net.value_network.apply(norm, p.value, batch.obs) for p in (state.policy, new.policy)
        )
        boot = net.value_network.apply(norm, state.policy.value, batch.next_obs[:, -1])
    end = jnp.broadcast_to((jnp.arange(T) == T - 1).astype(r.dtype), (B, T))
    returns, _ = compute_gae(
        jnp.zeros((T, B)), end.T, r.T, v_old.T, boot, lambda_=cfg.gae_lambda, discount=cfg.gamma
    )
    err_old, err_new = (float(jnp.mean((v.T - returns) ** 2)) for v in (v_old, v_new))
    assert err_new < 0.9 * err_old
    with pytest.raises(ValueError, match="generator"):
        replace(CFG, generator="sgd").validate()
    # the results record the update that ran
    assert generator_update_choice(cfg).startswith("TRPO (max KL 0.02")
    assert "[deviation]" in generator_update_choice(CFG)


def test_gaussian_policy_state_independent_log_std(setup):
    """``policy_distribution="gaussian"`` (spec §4): one log σ vector for every state,
    starting at log σ₀; the executed (and stored) action is the raw sample clipped to
    [-1, 1], and ``log_prob`` is the raw sample's diagonal-Gaussian density. A TRPO step
    moves log σ and stays in the trust region."""
    env, *_ = setup
    cfg = replace(CFG, policy_distribution="gaussian", policy_init_std=2.0, generator="trpo")
    learner, model = gail_learner(env, cfg, _demos(), horizon=T)
    state = learner.init(jax.random.PRNGKey(0))
    batch = jax.jit(learner.collect)(state, jax.random.PRNGKey(1))
    log_std = state.policy.policy["params"]["std_logparam"]["log_value"]
    np.testing.assert_allclose(np.asarray(log_std), np.log(2.0), rtol=1e-6)
    loc, scale = np.split(np.asarray(batch.dist_params), 2, axis=-1)  # [B, T, 2 d_a]
    np.testing.assert_allclose(scale, 2.0, rtol=1e-6)  # the same σ at every state
    raw, act = np.asarray(batch.raw_action), np.asarray(batch.action)
    assert np.abs(raw).max() > 1.0  # σ₀ = 2: samples leave the control range ...
    np.testing.assert_array_equal(act, np.clip(raw, -1.0, 1.0))  # ... and are clipped
    z = (raw - loc) / scale
    ref = np.sum(-0.5 * z**2 - np.log(scale) - 0.5 * np.log(2 * np.pi), axis=-1)
    np.testing.assert_allclose(np.asarray(batch.log_prob), ref, rtol=1e-4, atol=1e-4)
    mean_action, _ = model.policy(state, batch.obs[:, 0], None, deterministic=True)
    np.testing.assert_allclose(mean_action, np.clip(loc[:, 0], -1.0, 1.0), rtol=1e-5)
    new, m = jax.jit(learner.update)(state, batch, jax.random.PRNGKey(2))
    new_log_std = np.asarray(new.policy.policy["params"]["std_logparam"]["log_value"])
    assert np.all(np.isfinite(new_log_std)) and np.any(new_log_std != np.asarray(log_std))
    assert 0.0 < float(m["kl"]) <= 1.5 * cfg.max_kl
    assert "state-independent log σ" in policy_choice(cfg)
    assert "[departure]" in policy_choice(CFG)
    with pytest.raises(ValueError, match="policy_distribution"):
        replace(CFG, policy_distribution="beta").validate()
    with pytest.raises(ValueError, match="policy_init_std"):
        replace(CFG, policy_init_std=0.0).validate()
    for bad in ((0.5,), (0.5, 0.2)):
        with pytest.raises(ValueError, match="policy_std_bounds"):
            replace(cfg, policy_std_bounds=bad).validate()
    with pytest.raises(ValueError, match="policy_std_bounds"):
        replace(CFG, policy_std_bounds=(0.1, 1.0)).validate()  # tanh_normal


def test_separate_policies_share_no_weights(setup):
    """``policy_conditioning="separate"``: K stacked policy networks, each with its own σ.
    Intention i's mean action is network i's, a change to network 1 leaves intention 0's
    actions as they were, and a TRPO step on a batch of code-0 episodes moves network 0
    only (within the trust region)."""
    env, _, _, _, _, _, batch = setup
    cfg = replace(
        CFG, policy_distribution="gaussian", generator="trpo", policy_conditioning="separate"
    )
    learner, model = gail_learner(env, cfg, _demos(), horizon=T)
    state = learner.init(jax.random.PRNGKey(0))
    for leaf in jax.tree.leaves(state.policy.policy):
        assert leaf.shape[0] == 2
    part = lambda t, i: jax.tree.map(lambda x: x[i], t)  # noqa: E731
    single, single_model = gail_learner(
        env, replace(cfg, policy_conditioning="input"), _demos(), horizon=T
    )
    ref = single.init(jax.random.PRNGKey(0))
    obs = batch.obs[:, 0]
    code0 = np.asarray(obs[:, -2]) == 1.0
    assert 0 < code0.sum() < B
    a, _ = model.policy(state, obs, None, deterministic=True)
    for i, rows in ((0, code0), (1, ~code0)):
        s_i = ref._replace(policy=ref.policy.replace(policy=part(state.policy.policy, i)))
        a_i, _ = single_model.policy(s_i, obs, None, deterministic=True)
        np.testing.assert_allclose(np.asarray(a)[rows], np.asarray(a_i)[rows], rtol=1e-6)
    moved = state._replace(
        policy=state.policy.replace(
            policy=jax.tree.map(lambda x: x.at[1].add(0.5), state.policy.policy)
        )
    )
    a_m, _ = model.policy(moved, obs, None, deterministic=True)
    np.testing.assert_array_equal(np.asarray(a_m)[code0], np.asarray(a)[code0])
    assert not np.allclose(np.asarray(a_m)[~code0], np.asarray(a)[~code0])
    code = jnp.zeros_like(batch.code).at[..., 0].set(1.0)
    batch0 = jax.jit(learner.collect)(state, jax.random.PRNGKey(1))
    batch0 = batch0._replace(code=code, obs=batch0.obs.at[..., 4:].set(code))
    new, m = jax.jit(learner.update)(state, batch0, jax.random.PRNGKey(2))
    chex.assert_trees_all_equal(part(new.policy.policy, 1), part(state.policy.policy, 1))
    assert not np.allclose(
        jax.tree.leaves(part(new.policy.policy, 0))[0],
        jax.tree.leaves(part(state.policy.policy, 0))[0],
    )
    assert 0.0 < float(m["kl"]) <= 1.5 * cfg.max_kl
    assert "one such network per intention" in policy_choice(cfg)
    with pytest.raises(ValueError, match="`policy_conditioning`"):
        replace(CFG, policy_conditioning="heads").validate()
    with pytest.raises(ValueError, match="`policy_conditioning='separate'` needs a categorical"):
        replace(
            CFG, intention="continuous", num_intentions=1, policy_conditioning="separate"
        ).validate()


def test_advantages_standardised_within_each_intention(setup):
    """``advantage_normalization="intention"``: each code's advantages get mean 0 and
    std 1 (an intention whose advantages are 100x smaller keeps its share of the step);
    without codes the batch is standardised as one; a TRPO update with it is finite and
    in its trust region; PPO and a bad value are rejected."""
    r = np.random.default_rng(0)
    code = np.zeros((6, 4, 2), np.float32)
    code[:2, :, 0], code[2:, :, 1] = 1.0, 1.0
    adv = r.normal(size=(6, 4)) * np.where(code[..., 0] == 1.0, 100.0, 1.0) + 5.0
    out = np.asarray(standardize_advantages(jnp.asarray(adv), jnp.asarray(code)))
    for k in range(2):
        part = out[code[..., k] == 1.0]
        np.testing.assert_allclose([part.mean(), part.std()], [0.0, 1.0], atol=1e-5)
    whole = np.asarray(standardize_advantages(jnp.asarray(adv)))
    np.testing.assert_allclose([whole.mean(), whole.std()], [0.0, 1.0], atol=1e-5)
    assert whole[code[..., 1] == 1.0].std() < 0.05  # its spread drowned without the codes
    env, _, _, _, _, _, batch = setup
    cfg = replace(CFG, generator="trpo", advantage_normalization="intention")
    learner, _ = gail_learner(env, cfg, _demos(), horizon=T)
    state = learner.init(jax.random.PRNGKey(0))
    _, m = jax.jit(learner.update)(state, batch, jax.random.PRNGKey(2))
    assert np.isfinite(float(m["policy_loss"])) and 0.0 < float(m["kl"]) <= 1.5 * cfg.max_kl
    assert "within each intention" in generator_update_choice(cfg)
    with pytest.raises(ValueError, match="needs `generator='trpo'`"):
        replace(CFG, advantage_normalization="intention").validate()
    with pytest.raises(ValueError, match="`advantage_normalization`"):
        replace(CFG, advantage_normalization="episode").validate()


def test_gaussian_policy_std_bounds(setup):
    """``policy_std_bounds=(lo, hi)``: a σ outside the range is clamped into it (log σ set
    to log 2 samples with σ = 0.5 in [0.3, 0.5]); with lo = hi the TRPO step leaves σ
    where it is and still moves the mean; a σ₀ outside the bounds is rejected."""
    env, *_ = setup
    base = replace(CFG, policy_distribution="gaussian", policy_init_std=0.3, generator="trpo")
    learner, _ = gail_learner(env, replace(base, policy_std_bounds=(0.3, 0.5)), _demos(), T)
    state = learner.init(jax.random.PRNGKey(0))
    policy = state.policy.policy
    std = policy["params"]["std_logparam"]
    wide = {
        **policy,
        "params": {
            **policy["params"],
            "std_logparam": {"log_value": jnp.full_like(std["log_value"], np.log(2.0))},
        },
    }
    state = state._replace(policy=state.policy.replace(policy=wide))
    batch = jax.jit(learner.collect)(state, jax.random.PRNGKey(1))
    np.testing.assert_allclose(np.split(np.asarray(batch.dist_params), 2, -1)[1], 0.5)
    learner, _ = gail_learner(env, replace(base, policy_std_bounds=(0.3, 0.3)), _demos(), T)
    state = learner.init(jax.random.PRNGKey(0))
    batch = jax.jit(learner.collect)(state, jax.random.PRNGKey(1))
    new, m = jax.jit(learner.update)(state, batch, jax.random.PRNGKey(2))
    np.testing.assert_allclose(float(m["policy_std"]), 0.3, rtol=1e-6)
    old_p, new_p = state.policy.policy["params"], new.policy.policy["params"]
    np.testing.assert_array_equal(
        old_p["std_logparam"]["log_value"], new_p["std_logparam"]["log_value"]
    )
    moved = jax.tree.map(lambda a, b: bool(jnp.any(a != b)), old_p["MLP_0"], new_p["MLP_0"])
    assert any(jax.tree.leaves(moved)) and 0.0 < float(m["kl"]) <= 1.5 * base.max_kl
    assert "σ fixed at 0.3 [departure]" in policy_choice(
        replace(base, policy_std_bounds=(0.3, 0.3))
    )
    with pytest.raises(ValueError, match="policy_init_std"):
        replace(base, policy_init_std=1.0, policy_std_bounds=(0.3, 0.5)).validate()
    with pytest.raises(ValueError, match="policy_init_std"):
        replace(CFG, policy_init_std=0.5).validate()  # tanh_normal has no σ₀


def test_gaussian_policy_under_ppo(setup):
    """The Gaussian policy through brax's PPO loss: the stored [.., 2 d_a] parameters are
    split back into (loc, σ), so the loss's KL to the sampling policy is finite and
    positive after the epochs, and the reported σ is the policy's."""
    env, *_, batch = setup
    cfg = replace(CFG, policy_distribution="gaussian", policy_init_std=0.5)
    learner, _ = gail_learner(env, cfg, _demos(), horizon=T)
    state = learner.init(jax.random.PRNGKey(0))
    batch = jax.jit(learner.collect)(state, jax.random.PRNGKey(1))
    new, m = jax.jit(learner.update)(state, batch, jax.random.PRNGKey(2))
    for k, v in m.items():
        assert np.shape(v) == () and np.isfinite(v), k
    assert float(m["kl"]) > 0.0
    assert float(m["policy_std"]) == pytest.approx(0.5, rel=0.2)


def test_discriminator_learns_to_separate(setup):
    """Expert actions at +0.5, generator actions at −0.5: a few updates drive held-out D
    accuracy to 1 and the cross-entropy well under its chance level 2 log 2."""
    _, _, _, state, _, update, batch = setup
    gen = batch._replace(action=jnp.full_like(batch.action, -0.5))
    for i in range(4):
        state, m = update(state, gen, jax.random.PRNGKey(10 + i))
    _, m = update(state, gen, jax.random.PRNGKey(20))
    assert float(m["d_acc_expert"]) == 1.0 and float(m["d_acc_generator"]) == 1.0
    assert float(m["d_loss"]) < 0.5 * 2 * np.log(2)


def test_gradient_penalty_flattens_the_discriminator(setup):
    """``disc_grad_penalty`` (R1): on the same separable batches, D's input gradient at the
    expert pairs ends smaller than without the penalty, and D still beats chance."""
    env, _, _, _, _, _, batch = setup
    gen = batch._replace(action=jnp.full_like(batch.action, -0.5))
    norms = []
    for gamma in (0.0, 10.0):
        learner, model = gail_learner(env, replace(CFG, disc_grad_penalty=gamma), _demos(), T)
        state, update = learner.init(jax.random.PRNGKey(0)), jax.jit(learner.update)
        for i in range(4):
            state, m = update(state, gen, jax.random.PRNGKey(10 + i))
        assert np.isfinite(float(m["d_loss"])) and float(m["d_acc_generator"]) > 0.6
        obs, act = batch.obs[0, :, :4], jnp.full((T, 2), 0.5)

        def logit(s, a, model=model, disc=state.disc):
            return model.disc_logit(disc, s, a)

        g = jax.vmap(jax.grad(logit, argnums=1))(obs, act)
        norms.append(float(jnp.mean(jnp.linalg.norm(g, axis=-1))))
    assert norms[1] < 0.5 * norms[0], norms
    with pytest.raises(ValueError, match="disc_grad_penalty"):
        replace(CFG, disc_grad_penalty=-1.0).validate()


def _two_skill_demos(n=400, seed=0):
    """Pairs of two skills with the same states: label 0 acts at +0.5, label 1 at −0.5."""
    r = np.random.default_rng(seed)
    label = np.arange(n, dtype=np.int32) % 2
    action = np.where(label[:, None] == 0, 0.5, -0.5) * np.ones((n, 2))
    return Demonstrations(r.normal(size=(n, 4)) * 0.01, action, label)


@pytest.mark.parametrize("conditioning", ["label", "label_separate"])
def test_label_conditioned_discriminator_scores_the_code(setup, conditioning):
    """A label ``disc_conditioning`` (oracle conditional GAIL): with expert skill 0 at +0.5
    and skill 1 at −0.5, generator pairs all at +0.5 earn a higher reward in the episodes
    whose code is 0 than in those whose code is 1, and all at −0.5 the reverse (which an
    expert code other than the pair's own label would not give), with instance noise on."""
    env, _, _, _, _, _, batch = setup
    code0 = np.asarray(batch.code[:, 0, 0]) == 1.0
    assert 0 < code0.sum() < B
    cfg = replace(CFG, lambda_i=0.0, noise_std=0.2, disc_conditioning=conditioning)
    learner, model = gail_learner(env, cfg, _two_skill_demos(), T)
    update = jax.jit(learner.update)
    for value, favoured in ((0.5, code0), (-0.5, ~code0)):
        gen = batch._replace(action=jnp.full_like(batch.action, value))
        state = learner.init(jax.random.PRNGKey(0))
        for i in range(10):
            state, m = update(state, gen, jax.random.PRNGKey(10 + i))
        r = np.asarray(model.reward(state, gen.obs[..., :4], gen.action, gen.code)).mean(1)
        assert r[favoured].mean() > r[~favoured].mean() + 0.5, (value, r)
    assert "oracle" in learner_choice(replace(CFG, disc_conditioning=conditioning))
    assert "[departure]" not in learner_choice(CFG)


def test_separate_discriminators_share_no_weights(setup):
    """``disc_conditioning="label_separate"``: K stacked discriminators. With every expert
    pair of skill 0 and every generator episode of code 0, an update moves f_{w_0} and
    leaves f_{w_1} exactly as it was; its logit is f_{w_i} of the pair's code."""
    env, _, _, _, _, _, batch = setup
    code = jnp.zeros_like(batch.code).at[..., 0].set(1.0)
    gen = batch._replace(code=code, obs=batch.obs.at[..., 4:].set(code))
    learner, model = gail_learner(
        env, replace(CFG, lambda_i=0.0, disc_conditioning="label_separate"), _demos(), T
    )
    state = learner.init(jax.random.PRNGKey(0))
    for leaf in jax.tree.leaves(state.disc):
        assert leaf.shape[0] == 2  # one set of weights per code
    new, _ = jax.jit(learner.update)(state, gen, jax.random.PRNGKey(1))
    part = lambda t, i: jax.tree.map(lambda x: x[i], t)  # noqa: E731
    chex.assert_trees_all_equal(part(new.disc, 1), part(state.disc, 1))
    assert not np.allclose(
        jax.tree.leaves(part(new.disc, 0))[0], jax.tree.leaves(part(state.disc, 0))[0]
    )
    s, a = gen.obs[:, 0, :4], gen.action[:, 0]
    one = jnp.zeros((B, 2)).at[:, 1].set(1.0)
    f = model.disc_logit(new.disc, s, a, one)
    ref = gail_model(env, replace(CFG, disc_conditioning="none"), _demos()).disc_logit(
        part(new.disc, 1), s, a
    )
    np.testing.assert_allclose(f, ref, rtol=1e-6, atol=1e-6)


def test_carry_over_starts_the_method_from_a_labelled_run(setup):
    """``imitation_study.carry_over``: the method's learner starts from a labelled run's
    π, V, normaliser and p_ψ (it acts as the labelled run's policy does), with its own
    fresh D_w(s, a) in place of the labelled D_w(s, a, i), and its jitted update takes the
    result as it is."""
    from perceptjax.learning.imitation_study import carry_over

    env, learner, model, _, _, update, batch = setup
    lab, lab_model = gail_learner(env, replace(CFG, disc_conditioning="label"), _demos(), T)
    trained = lab.init(jax.random.PRNGKey(3))
    bump = lambda t: jax.tree.map(lambda x: x + jnp.ones((), jnp.result_type(x)), t)  # noqa: E731
    trained = trained._replace(  # every part unlike a fresh state's
        policy=bump(trained.policy),
        policy_opt=bump(trained.policy_opt),
        normalizer=trained.normalizer.replace(mean=trained.normalizer.mean + 0.1),
        predictor=bump(trained.predictor),
        predictor_opt=bump(trained.predictor_opt),
        noise=jnp.asarray(0.0, jnp.float32),
        iteration=jnp.asarray(1000, jnp.int32),
    )
    fresh = learner.init(jax.random.PRNGKey(0))
    carried = carry_over(fresh, trained)
    for part in ("policy", "policy_opt", "normalizer", "predictor", "predictor_opt"):
        chex.assert_trees_all_equal(getattr(carried, part), getattr(trained, part))
    for part in ("disc", "disc_opt", "noise", "iteration"):
        chex.assert_trees_all_equal(getattr(carried, part), getattr(fresh, part))
    d_in = lambda s: jax.tree.leaves(s.disc)[1].shape[0]  # noqa: E731  (first kernel rows)
    assert d_in(carried) == 4 + 2 and d_in(trained) == 4 + 2 + 2
    obs = batch.obs[:, 0]
    a, _ = model.policy(carried, obs, jax.random.PRNGKey(0), deterministic=True)
    a_lab, _ = lab_model.policy(trained, obs, jax.random.PRNGKey(0), deterministic=True)
    np.testing.assert_allclose(a, a_lab, atol=1e-6)
    assert not np.allclose(a, model.policy(fresh, obs, jax.random.PRNGKey(0), True)[0])
    shapes = lambda t: jax.tree.map(lambda x: (np.shape(x), jnp.result_type(x)), t)  # noqa: E731
    assert shapes(carried) == shapes(fresh)  # the method's compiled update applies as is
    new, metrics = update(carried, batch, jax.random.PRNGKey(4))
    assert all(np.all(np.isfinite(np.asarray(v))) for v in metrics.values())
    assert int(new.iteration) == 1


def test_state_predictor_sees_where_intentions_go_not_how_they_act(setup):
    """``predictor_input="state"``: p_ψ(i | s). Intentions that act differently (±0.5)
    from the same states are told apart by p_ψ(i | s, a) but not by p_ψ(i | s) (its loss
    stays near log 2); intentions at different states with the same action are told
    apart by both."""
    env, _, _, _, _, update, batch = setup
    code0 = np.asarray(batch.code[:, :1, :1]) == 1.0  # [B, 1, 1]
    same_obs = jnp.broadcast_to(batch.obs[:1], batch.obs.shape)  # every episode: episode 0's
    acts = batch._replace(
        obs=same_obs,
        next_obs=jnp.broadcast_to(batch.next_obs[:1], batch.obs.shape),
        action=jnp.where(code0, 0.5, -0.5) * jnp.ones_like(batch.action),
    )
    places = acts._replace(
        obs=same_obs + jnp.where(code0, 0.3, -0.3) * (jnp.arange(4 + 2) < 4)[None, None],
        action=jnp.zeros_like(batch.action),
    )
    state_cfg = replace(CFG, predictor_input="state")
    learner_s, model_s = gail_learner(env, state_cfg, _demos(), T)
    update_s = jax.jit(learner_s.update)

    def pred_loss(upd, init, gen):
        state = init(jax.random.PRNGKey(0))
        for i in range(10):
            state, m = upd(state, gen, jax.random.PRNGKey(10 + i))
        return float(m["pred_loss"])

    init_sa = gail_learner(env, CFG, _demos(), T)[0].init
    assert pred_loss(update, init_sa, acts) < 0.1
    assert pred_loss(update_s, learner_s.init, acts) > 0.6  # log 2 = 0.693
    assert pred_loss(update_s, learner_s.init, places) < 0.1
    state = learner_s.init(jax.random.PRNGKey(0))
    assert jax.tree.leaves(state.predictor)[1].shape[0] == 4  # p_ψ's input: the state
    s, a = places.obs[..., :4], places.action
    np.testing.assert_allclose(  # the action does not enter p_ψ(i | s)
        model_s.predict(state.predictor, s, a), model_s.predict(state.predictor, s, a + 1.0)
    )
    assert "p_ψ(i | s)" in learner_choice(state_cfg) and "p_ψ" not in learner_choice(CFG)
    with pytest.raises(ValueError, match="`predictor_input` must be one of"):
        replace(CFG, predictor_input="action").validate()


def _skill_demos(n=400, seed=0):
    """Two skills from the same states, labels alternating: skill 0 acts +0.5, skill 1
    −0.5."""
    r = np.random.default_rng(seed)
    label = np.arange(n, dtype=np.int32) % 2
    action = np.where(label[:, None] == 0, 0.5, -0.5) * np.ones((n, 2))
    return Demonstrations(r.normal(size=(n, 4)) * 0.01, action, label)


def test_labelled_expert_pairs_give_the_codes_the_skills_meaning(setup):
    """``predictor_labels``: p_ψ also learns the labelled expert pairs, so code i reads as
    skill i on expert pairs it never trained on (held-out accuracy 1, and the intention
    reward log p_ψ(i | s, a) prefers code i for skill i's action); at weight 0 the update
    is the method's exactly."""
    env, _, _, state, _, update, batch = setup
    demos = _skill_demos()
    cfg = replace(CFG, predictor_labels=0.25)
    semi, model = gail_learner(env, cfg, demos, T)
    upd = jax.jit(semi.update)
    st = semi.init(jax.random.PRNGKey(0))
    for i in range(10):
        st, m = upd(st, batch, jax.random.PRNGKey(10 + i))
    assert float(m["pred_label_acc"]) >= 0.95 and float(m["pred_label_loss"]) < 0.1  # chance: 0.5
    assert "pred_label_acc" not in update(state, batch, jax.random.PRNGKey(2))[1]
    s = jnp.zeros((2, 4))
    a = jnp.array([[0.5, 0.5], [-0.5, -0.5]])  # skill 0's action, skill 1's action
    log_p = jax.nn.log_softmax(model.predict(st.predictor, s, a), axis=-1)  # [2, K]
    assert float(log_p[0, 0]) > float(log_p[0, 1]) + 1.0
    assert float(log_p[1, 1]) > float(log_p[1, 0]) + 1.0
    # weight 0: the labelled term adds nothing, the state is the method's bit for bit
    zero, _ = gail_learner(env, replace(cfg, predictor_label_weight=0.0), _demos(), T)
    new_plain, _ = update(state, batch, jax.random.PRNGKey(2))
    new_zero, _ = jax.jit(zero.update)(state, batch, jax.random.PRNGKey(2))
    chex.assert_trees_all_equal(new_zero, new_plain)
    # generator weight 0: p_ψ learns the labelled pairs only, whatever codes the batch has
    sup, _ = gail_learner(env, replace(cfg, predictor_generator_weight=0.0), demos, T)
    swapped = batch._replace(
        code=batch.code[..., ::-1],
        obs=batch.obs.at[..., 4:].set(batch.obs[..., 4:][..., ::-1]),
        next_obs=batch.next_obs.at[..., 4:].set(batch.next_obs[..., 4:][..., ::-1]),
    )
    upd_sup, st_sup = jax.jit(sup.update), sup.init(jax.random.PRNGKey(0))
    a_sup, m_sup = upd_sup(st_sup, batch, jax.random.PRNGKey(2))
    b_sup, _ = upd_sup(st_sup, swapped, jax.random.PRNGKey(2))
    chex.assert_trees_all_equal(a_sup.predictor, b_sup.predictor)
    a_semi, _ = upd(st_sup, batch, jax.random.PRNGKey(2))
    b_semi, _ = upd(st_sup, swapped, jax.random.PRNGKey(2))
    assert not np.allclose(
        jax.tree.leaves(a_semi.predictor)[0], jax.tree.leaves(b_semi.predictor)[0]
    )


def test_labelled_expert_pairs_bad_input_and_record(setup):
    env, *_ = setup
    assert "skill labels of 0.25" in learner_choice(replace(CFG, predictor_labels=0.25))
    assert "labels" not in learner_choice(CFG)
    with pytest.raises(ValueError, match="`predictor_labels` must be a share"):
        replace(CFG, predictor_labels=1.5).validate()
    with pytest.raises(ValueError, match="`predictor_labels > 0` needs a categorical"):
        replace(CFG, intention="continuous", predictor_labels=0.1).validate()
    with pytest.raises(ValueError, match="`predictor_label_weight` must be >= 0"):
        replace(CFG, predictor_label_weight=-1.0).validate()
    with pytest.raises(ValueError, match="`predictor_generator_weight` 0 leaves p_ψ nothing"):
        replace(CFG, predictor_generator_weight=0.0).validate()
    with pytest.raises(ValueError, match="`predictor_generator_weight` must be >= 0"):
        replace(CFG, predictor_generator_weight=-0.5).validate()
    assert "weighted 0" in learner_choice(
        replace(CFG, predictor_labels=0.5, predictor_generator_weight=0.0)
    )
    with pytest.raises(ValueError, match="labels no pair"):
        gail_learner(env, replace(CFG, predictor_labels=1e-4), _skill_demos(), T)
    bad = _skill_demos()._replace(label=np.full(400, 2, np.int32))
    with pytest.raises(ValueError, match="under `predictor_labels > 0`"):
        gail_learner(env, replace(CFG, predictor_labels=0.5), bad, T)


def test_behaviour_cloning_start(setup):
    """``bc_steps``: the start fits the expert actions (deterministic action near the
    experts' 0.9 for both codes, where the random start is not) and the normaliser starts from the
    demonstrations' states; with two skills of opposite actions and no labels, the
    cloned policy cannot use the code: both intentions act alike, near the average 0."""
    env, *_ = setup
    obs = jnp.concatenate([jnp.zeros((2, 4)), jnp.eye(2)], axis=-1)  # codes 0 and 1
    demos = _demos(value=0.9)
    for dist in ("tanh_normal", "gaussian"):
        cfg = replace(CFG, bc_steps=300, lr_policy=3e-3, policy_distribution=dist)
        learner, model = gail_learner(env, cfg, demos, T)
        state = jax.jit(learner.init)(jax.random.PRNGKey(0))
        act, _ = model.policy(state, obs, jax.random.PRNGKey(1), deterministic=True)
        np.testing.assert_allclose(np.asarray(act), 0.9, atol=0.05)
        np.testing.assert_allclose(
            np.asarray(state.normalizer.mean[:4]), np.asarray(demos.obs).mean(0), atol=1e-5
        )
    learner, model = gail_learner(env, CFG, demos, T)
    act, _ = model.policy(learner.init(jax.random.PRNGKey(0)), obs, None, deterministic=True)
    assert float(jnp.max(jnp.abs(act - 0.9))) > 0.1  # the random start is not there already
    learner, model = gail_learner(
        env, replace(CFG, bc_steps=300, lr_policy=3e-3), _two_skill_demos(), T
    )
    act, _ = model.policy(
        jax.jit(learner.init)(jax.random.PRNGKey(0)), obs, None, deterministic=True
    )
    assert float(jnp.max(jnp.abs(act[0] - act[1]))) < 0.1 and float(jnp.max(jnp.abs(act))) < 0.15
    assert "behaviour-cloning" in learner_choice(replace(CFG, bc_steps=5))


def test_predictor_learns_the_intention(setup):
    """Generator actions that encode the intention: p_ψ's held-out accuracy reaches 1 and
    its loss falls far under log K."""
    _, _, _, state, _, update, batch = setup
    sign = jnp.where(batch.code[..., :1] > 0.5, 0.7, -0.7)
    coded = batch._replace(action=jnp.broadcast_to(sign, batch.action.shape))
    for i in range(4):
        state, m = update(state, coded, jax.random.PRNGKey(30 + i))
    _, m = update(state, coded, jax.random.PRNGKey(40))
    assert float(m["pred_acc"]) == 1.0
    assert float(m["pred_loss"]) < 0.2 * np.log(2)
    assert -float(m["mean_log_p"]) < 0.2 * np.log(2)  # what the rewards read


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_predictor_noise_keeps_the_intention_term_from_vanishing(setup):
    """With σ_p = 5 standard units on p_ψ's training inputs, the ±0.7 action code that
    p_ψ learns above (loss < 0.2 log 2) stays hard under noise (training loss > 0.8 log 2;
    the Bayes limit there is about 0.97 log 2), and on the clean pairs the rewards read,
    ``−log p_ψ`` stays above 0.3 log 2 instead of falling towards 0: the intention term
    still asks for a larger difference."""
    env, _, _, _, _, _, batch = setup
    learner, _ = gail_learner(env, replace(CFG, predictor_noise=5.0), _demos(), horizon=T)
    state, update = learner.init(jax.random.PRNGKey(0)), jax.jit(learner.update)
    sign = jnp.where(batch.code[..., :1] > 0.5, 0.7, -0.7)
    coded = batch._replace(action=jnp.broadcast_to(sign, batch.action.shape))
    for i in range(5):
        state, m = update(state, coded, jax.random.PRNGKey(30 + i))
    assert float(m["pred_loss"]) > 0.8 * np.log(2)
    assert -float(m["mean_log_p"]) > 0.3 * np.log(2)
    with pytest.raises(ValueError, match="`predictor_noise`"):
        replace(CFG, predictor_noise=-0.1).validate()


def test_model_reward_is_the_assembled_reward(setup):
    """A3 through the learner's own networks: model.reward = log σ(f_w) + λ_I log p_ψ."""
    _, _, model, state, _, _, batch = setup
    s, a, c = batch.obs[..., :4], batch.action, batch.code
    f = model.disc_logit(state.disc, s, a)
    lp = model.log_p(state.predictor, s, a, c)
    np.testing.assert_allclose(
        np.asarray(model.reward(state, s, a, c)), np.asarray(gail_reward(f, lp, 1.0)), rtol=1e-6
    )
    assert model.reward(state, s, a, c).shape == (B, T)


def test_noise_schedule():
    cfg = GailConfig(iterations=100, noise_std=0.5, noise_anneal=0.8)
    sig = [float(noise_schedule(cfg, jnp.asarray(k), jnp.asarray(0.5), 0.7)) for k in range(100)]
    np.testing.assert_allclose(sig[0], 0.5 * (1 - 1 / 80))
    np.testing.assert_allclose(sig[39], 0.25)
    assert all(s == 0.0 for s in sig[79:]) and all(np.diff(sig) <= 0)
    const = replace(cfg, noise_anneal=0.0)
    assert float(noise_schedule(const, jnp.asarray(99), jnp.asarray(0.1), 0.7)) == 0.5
    ad = replace(cfg, noise_adaptive=True)
    for acc, factor in ((0.9, 1.1), (0.5, 0.9), (0.7, 1.0)):
        got = float(noise_schedule(ad, jnp.asarray(3), jnp.asarray(0.4), jnp.asarray(acc)))
        np.testing.assert_allclose(got, 0.4 * factor, rtol=1e-6)


def test_bad_input():
    base = GoalPointMass("pm2", horizon=T)
    env = IntentionWrapper(base, "categorical", 2)
    with pytest.raises(ValueError, match="`intention`"):
        IntentionWrapper(base, "gaussian", 2)
    with pytest.raises(ValueError, match="`num_intentions`"):
        IntentionWrapper(base, "categorical", 1)
    with pytest.raises(ValueError, match="`intention`"):
        gail_learner(env, replace(CFG, intention="softmax"), _demos(), T)
    with pytest.raises(ValueError, match="`num_intentions`"):
        gail_learner(env, replace(CFG, num_intentions=1), _demos(), T)
    with pytest.raises(ValueError, match="`demos.obs`"):
        gail_learner(env, CFG, _demos(obs=6), T)  # pairs of another env
    with pytest.raises(ValueError, match="`demos.action`"):
        gail_learner(env, CFG, _demos(act=3), T)
    with pytest.raises(ValueError, match="`demos`"):
        gail_learner(env, CFG, (np.zeros((5, 4)), np.zeros((5, 2))), T)
    bad = _demos()._replace(obs=np.full((400, 4), np.nan))
    with pytest.raises(ValueError, match="`demos` must be finite"):
        gail_learner(env, CFG, bad, T)
    with pytest.raises(ValueError, match="`env` must be an IntentionWrapper"):
        gail_learner(base, CFG, _demos(), T)
    with pytest.raises(ValueError, match="`env` draws"):
        gail_learner(IntentionWrapper(base, "continuous"), CFG, _demos(), T)
    with pytest.raises(ValueError, match="`minibatches`"):
        gail_learner(env, replace(CFG, minibatches=3), _demos(), T)
    with pytest.raises(ValueError, match="`reward_form`"):
        gail_learner(env, replace(CFG, reward_form="exp"), _demos(), T)
    with pytest.raises(ValueError, match="`horizon`"):
        gail_learner(env, CFG, _demos(), 0)
    with pytest.raises(ValueError, match="`disc_conditioning`"):
        gail_learner(env, replace(CFG, disc_conditioning="intention"), _demos(), T)
    for c in ("label", "label_separate"):
        with pytest.raises(ValueError, match=f"`disc_conditioning='{c}'` needs a categorical"):
            replace(CFG, intention="continuous", num_intentions=1, disc_conditioning=c).validate()
    three = _demos()._replace(label=np.full(400, 2, np.int32))  # a label K = 2 has no code for
    with pytest.raises(ValueError, match="`demos.label` must lie in"):
        gail_learner(env, replace(CFG, disc_conditioning="label"), three, T)
    with pytest.raises(ValueError, match="`bc_steps`"):
        replace(CFG, bc_steps=-1).validate()
    with pytest.raises(ValueError, match="`intention` must be in"):
        env.encode(2)
    with pytest.raises(ValueError, match="`code`"):
        env.reset_code(jax.random.PRNGKey(0), jnp.zeros(3))


def test_continuous_intention_batch():
    env = IntentionWrapper(GoalPointMass("pm2", horizon=T), "continuous")
    cfg = replace(CFG, intention="continuous", num_intentions=1, epochs=1)
    learner, model = gail_learner(env, cfg, _demos(), T)
    state = learner.init(jax.random.PRNGKey(0))
    # compiled: eagerly, collect's scan and the update's epochs run op by op
    batch = jax.jit(learner.collect)(state, jax.random.PRNGKey(1))
    chex.assert_shape(batch.code, (B, T, 1))
    assert np.all(np.abs(np.asarray(batch.code)) <= 1.0)
    _, m = jax.jit(learner.update)(state, batch, jax.random.PRNGKey(2))
    assert np.isfinite(m["pred_loss"]) and np.isfinite(m["mean_log_p"])
    assert gail_model(env, cfg, _demos()).predict(
        state.predictor, batch.obs[..., :4], batch.action
    ).shape == (B, T, 2)


def test_kill_and_resume_is_bitwise(tmp_path, setup):
    """Two iterations, a 'kill', then two more from the checkpoint equal four straight."""
    _, learner, _, state0, collect, update, _ = setup

    def step(state, key):  # the module's compiled collect and update, no new compile
        return update(state, collect(state, key), key)

    key = jax.random.PRNGKey(7)
    straight, h1 = Experiment(str(tmp_path / "a"), "t", progress=False).train(
        "run", step, state0, key, 4
    )
    Experiment(str(tmp_path / "b"), "t", progress=False).train("run", step, state0, key, 2)
    resumed, h2 = Experiment(str(tmp_path / "b"), "t", progress=False).train(
        "run", step, state0, key, 4
    )
    for a, b in zip(jax.tree.leaves(straight), jax.tree.leaves(resumed), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(h1["d_loss"], h2["d_loss"])


def test_standardizer_floor_bounds_near_constant_features():
    """A feature the experts hold (almost) constant is divided by at least ``std_floor``
    (else by its own tiny std); the default keeps the plain standardisation."""
    from perceptjax.learning.gail import _standardizer

    rng = np.random.default_rng(0)
    obs = np.stack([rng.normal(0.0, 2.0, 500), rng.normal(0.0, 1e-4, 500)], -1)
    demos = Demonstrations(
        jnp.asarray(obs), jnp.asarray(np.zeros((500, 1))), jnp.zeros(500, jnp.int32)
    )
    _, plain = _standardizer(demos)
    _, floored = _standardizer(demos, 0.05)
    np.testing.assert_allclose(np.asarray(plain[:2]), obs.std(0), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(floored[:2]), [obs[:, 0].std(), 0.05], rtol=1e-6)
    assert float(plain[2]) == float(floored[2]) == 1.0  # exactly constant action: unscaled
