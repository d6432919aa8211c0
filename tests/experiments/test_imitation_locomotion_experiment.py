"""The chapter-7 locomotion study (E4–E6): configs and bad input, the normalised return
matrix, the assignment and the checks on known summaries, the skill rewards against their
formulas, and (slow) a Walker-2D rollout and the tiny experiment end to end with resume."""

import itertools
import json
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.envs.locomotion import ROBOTS, Locomotion, skill_names
from perceptjax.io.config import parse_config
from perceptjax.learning import imitation_locomotion as study
from perceptjax.learning.imitation_locomotion import (
    LocomotionEvalConfig,
    LocomotionImitationConfig,
)

TINY = [
    "horizon=12",
    "iterations=2",
    "expert.timesteps=2000",
    "expert.num_envs=8",
    "expert.batch_size=8",
    "expert.minibatches=2",
    "expert.unroll=5",
    "expert.updates_per_batch=1",
    "expert.evals=2",
    "expert.eval_envs=2",
    "expert.episode_length=20",
    "expert.episodes_per_skill=2",
    "expert.policy_hidden=[8]",
    "expert.value_hidden=[8]",
    "eval.episodes=2",
    "eval.plot_episodes=1",
    "learner.num_envs=4",
    "learner.minibatches=2",
    "learner.epochs=1",
    "learner.disc_batch=16",
    "learner.policy_hidden=[8]",
    "learner.value_hidden=[8]",
    "learner.disc_hidden=[8]",
    "learner.predictor_hidden=[8]",
    "checkpoint_every=1",
    "demo_cache=''",
]

CONFIGS = [
    "imitation/imitation_walker",
    "imitation/imitation_walker_gpu",
    "imitation/imitation_walker_paper",
    "imitation/imitation_humanoid",
    "imitation/imitation_humanoid_paper",
]


@pytest.mark.parametrize("name", CONFIGS)
def test_shipped_configs_parse(name, shipped_config):
    cfg = parse_config(shipped_config(name), LocomotionImitationConfig)
    cfg.validate()
    assert set(cfg.runs) == set(study.RUNS)
    assert cfg.robot == ("humanoid" if "humanoid" in name else "walker2d")
    if name.endswith("paper"):
        steps = 50_000 if cfg.robot == "humanoid" else 25_000
        assert cfg.seeds == (0, 1, 2) and cfg.horizon == 1000 and cfg.iterations == 2000
        assert cfg.learner.num_envs * cfg.horizon >= steps


def test_bad_settings_name_the_argument():
    with pytest.raises(ValueError, match="`robot`"):
        LocomotionImitationConfig(robot="hopper").validate()
    with pytest.raises(ValueError, match="`runs`"):
        LocomotionImitationConfig(runs=("e4",)).validate()
    with pytest.raises(ValueError, match="`runs`"):
        LocomotionImitationConfig(runs=()).validate()
    with pytest.raises(ValueError, match="`seeds`"):
        LocomotionImitationConfig(seeds=()).validate()
    with pytest.raises(ValueError, match="`eval.plot_episodes`"):
        LocomotionImitationConfig(eval=LocomotionEvalConfig(episodes=2, plot_episodes=3)).validate()
    with pytest.raises(ValueError, match="`skill`"):
        Locomotion("walker2d", "balance")
    with pytest.raises(ValueError, match="`robot`"):
        skill_names("ant")
    with pytest.raises(ValueError, match="`terminate`"):
        Locomotion("walker2d", "forward", terminate="yes")
    cfg = LocomotionImitationConfig()
    assert cfg.run_config("gail").lambda_i == 0.0
    assert cfg.run_config("info").lambda_i == cfg.learner.lambda_i > 0
    assert cfg.run_config("info").num_intentions == 3


def test_normalized_matrix_divides_by_each_experts_own_return():
    rng = np.random.default_rng(0)
    expert = rng.uniform(1, 2, (3, 5, 3))  # [S, E, S]
    returns = rng.uniform(0, 2, (3, 4, 3))  # [K, E, S]
    m = study.normalized_matrix(returns, expert)
    ref = np.array([expert[k, :, k].mean() for k in range(3)])
    np.testing.assert_allclose(m, returns.mean(1) / ref[None], rtol=1e-12)
    np.testing.assert_allclose(np.diag(study.normalized_matrix(expert, expert)), 1.0)
    bad = expert.copy()
    bad[1, :, 1] = -1.0
    with pytest.raises(ValueError, match="`expert_returns`"):
        study.normalized_matrix(returns, bad)


def test_assignment_is_the_best_permutation():
    rng = np.random.default_rng(1)
    for _ in range(20):
        m = rng.normal(size=(3, 3))
        best = max(
            itertools.permutations(range(3)), key=lambda p: sum(m[k, p[k]] for k in range(3))
        )
        np.testing.assert_array_equal(study.assignment(m), best)


def test_checks_on_known_summaries():
    cfg = LocomotionImitationConfig(seeds=(0, 1))
    good = {
        "assignment": ["forward", "jump", "backward"],
        "assigned_entries": [0.9, 0.85, 0.95],
        "best_skill": ["forward", "jump", "backward"],
        "purity": 0.95,
        "pred_loss_end": 0.1,
        "log_k": float(np.log(3)),
        "d_acc_below_095": 0.9,
    }
    weak = {**good, "assigned_entries": [0.9, 0.5, 0.95], "purity": 0.6}
    gail = {**good, "best_skill": ["jump"] * 3, "pred_loss_end": 1.05}
    split = {**gail, "best_skill": ["jump", "jump", "forward"]}
    out = study.checks(cfg, {"info/s0": good, "info/s1": weak, "gail/s0": gail, "gail/s1": split})
    assert out["E4_one_to_one_entries_08"]["per_seed"] == [True, False]
    assert not out["E4_one_to_one_entries_08"]["pass"]
    assert out["E6_purity_0.9"]["per_seed"] == [True, False]
    assert out["E4_gail_one_skill"]["per_seed"] == [True, False]
    assert not out["E4_gail_one_skill"]["pass"]  # one of two seeds is not a majority
    assert (
        out["E8_gail_pred_loss_near_logK"]["pass"] and out["E8_pred_loss_below_half_logK"]["pass"]
    )

    hcfg = LocomotionImitationConfig(robot="humanoid", seeds=(0,), runs=("info",))
    row = {
        **good,
        "assignment": ["balance", "backward", "forward"],
        "assigned_entries": [0.8, 0.4, 0.75],
        "best_skill": ["balance", "backward", "forward"],
    }
    assert study.checks(hcfg, {"info/s0": row})["E5_forward_balance_07_backward_best"]["pass"]
    row = {**row, "best_skill": ["balance", "balance", "forward"]}  # backward's row prefers balance
    assert not study.checks(hcfg, {"info/s0": row})["E5_forward_balance_07_backward_best"]["pass"]


def _pipeline(x, z):
    return SimpleNamespace(x=SimpleNamespace(pos=jnp.array([[x, 0.0, z]])))


def test_skill_rewards_follow_the_spec_formulas():
    a = jnp.array([0.5, -0.2, 0.1, 0.0, 0.3, -0.4])
    walker = Locomotion.__new__(Locomotion)
    walker.robot, walker.env = "walker2d", SimpleNamespace(dt=0.008)
    vx, healthy, ctrl = 1.5, 1.0, 1e-3 * float(jnp.sum(a**2))
    metrics = {
        "reward_forward": vx,
        "reward_ctrl": -ctrl,
        "reward_healthy": healthy,
        "x_velocity": vx,
    }
    r = walker._skill_rewards(_pipeline(0.0, 1.20), _pipeline(0.012, 1.204), a, metrics)
    vz = 0.004 / 0.008
    np.testing.assert_allclose(float(r["forward"]), vx + healthy - ctrl, rtol=1e-6)
    np.testing.assert_allclose(float(r["backward"]), -vx + healthy - ctrl, rtol=1e-6)
    np.testing.assert_allclose(float(r["jump"]), vz + healthy - ctrl - 0.1 * vx, rtol=1e-5)
    falling = walker._skill_rewards(_pipeline(0.0, 1.2), _pipeline(0.0, 1.1), a, metrics)
    np.testing.assert_allclose(float(falling["jump"]), healthy - ctrl - 0.1 * vx, rtol=1e-5)

    human = Locomotion.__new__(Locomotion)
    human.robot = "humanoid"
    metrics = {
        "forward_reward": 1.25 * 0.8,
        "reward_quadctrl": -0.3,
        "reward_alive": 5.0,
        "x_velocity": 0.8,
        "y_velocity": -0.6,
    }
    r = human._skill_rewards(None, None, a, metrics)
    np.testing.assert_allclose(float(r["forward"]), 1.0 + 5.0 - 0.3, rtol=1e-6)
    np.testing.assert_allclose(float(r["backward"]), -1.0 + 5.0 - 0.3, rtol=1e-6)
    np.testing.assert_allclose(float(r["balance"]), 5.0 - 0.1 * 1.0 - 0.3, rtol=1e-6)
    assert set(ROBOTS) == {"walker2d", "humanoid"}


@pytest.mark.slow
def test_walker_rollout_scores_every_skill_and_never_terminates():
    env = Locomotion("walker2d", "backward", terminate=False)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    s = reset(jax.random.PRNGKey(0))
    assert s.obs.shape == (17,) and env.action_size == 6
    for _ in range(30):
        s = step(s, jnp.ones(6))
        r = env.skill_reward_vector(s)
        assert float(s.reward) == float(r[env.skill_index]) and float(s.done) == 0.0
        # brax's own reward is the forward skill's
        vx = float(s.metrics["x_velocity"])
        fwd = vx + float(s.metrics["reward_healthy"]) + float(s.metrics["reward_ctrl"])
        np.testing.assert_allclose(float(r[0]), fwd, rtol=1e-5, atol=1e-6)
    # a torso 0.7 m lower than the start (0.55 m, below the healthy 0.8 m): the healthy
    # term drops out and only the env with brax's termination ends the episode
    q = env.env.sys.init_q.at[1].set(-0.7)
    with jax.numpy_rank_promotion("allow"):  # brax's pipeline broadcasts
        ps = env.env.pipeline_init(q, jnp.zeros(env.env.sys.qd_size()))
    fallen = s.replace(pipeline_state=ps)
    low = step(fallen, jnp.zeros(6))
    assert float(low.metrics["torso_height"]) < 0.8 and float(low.metrics["reward_healthy"]) == 0.0
    assert float(low.done) == 0.0
    term = Locomotion("walker2d", "backward", terminate=True)
    assert float(jax.jit(term.step)(fallen, jnp.zeros(6)).done) == 1.0


@pytest.mark.slow
def test_tiny_run_writes_results_and_resumes(tmp_path, run_main):
    out = tmp_path / "run"
    run_main("imitation_locomotion", out, *TINY)
    res = json.loads((out / "results.json").read_text())
    assert {"E4_one_to_one_entries_08", "E6_purity_0.9", "E4_gail_one_skill"} <= set(res["checks"])
    row = res["runs"]["info/s0"]
    assert np.asarray(row["matrix"]).shape == (3, 3) and 0 <= row["purity"] <= 1
    assert sorted(row["assignment"]) == sorted(ROBOTS["walker2d"])
    np.testing.assert_allclose(np.diag(res["experts"]["matrix"]), 1.0)
    assert res["experts"]["pairs"] == 3 * 2 * 12
    for png in res["plots"]:
        assert (out / png).stat().st_size > 0
    run_main("imitation_locomotion", out, *TINY)
    res2 = json.loads((out / "results.json").read_text())
    assert res2["units_computed"] == 0 and res2["runs"] == res["runs"]
