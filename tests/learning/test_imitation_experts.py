"""Experts and demonstrations of the chapter-7 reacher: the slot view, the scripted expert
reaching its own target, and the demonstration pool (shapes, labels, filtering)."""

from dataclasses import replace

import jax
import numpy as np
import pytest

from perceptjax.envs.multi_reacher import MultiReacher
from perceptjax.learning.imitation_experts import (
    ExpertConfig,
    demonstrations,
    expert_policy,
    slot_observation,
)

CFG = ExpertConfig(kind="scripted", episodes_per_skill=12)


@pytest.fixture(scope="module")
def env():
    return MultiReacher(num_targets=3, horizon=50)


def test_slot_observation_is_the_single_target_observation(env):
    """The slot-k view of a K-target observation equals the 1-target env's observation
    of the same arm state with target k."""
    one = MultiReacher(num_targets=1, horizon=50)
    st = env.reset(jax.random.PRNGKey(3))
    for k in range(3):
        single = one.reset_with(jax.random.PRNGKey(3), st.info["targets"][k : k + 1])
        single = single.replace(pipeline_state=st.pipeline_state)
        ref = one.observation(st.pipeline_state, st.info["targets"][k : k + 1])
        np.testing.assert_allclose(np.asarray(slot_observation(st.obs, k, 3)), np.asarray(ref))


def test_scripted_demonstrations(env):
    act = expert_policy(CFG, env, None, 50)
    demos, stats = demonstrations(env, act, CFG, jax.random.PRNGKey(0))
    fd = stats["final_distance"]  # [3, 12]
    assert fd.shape == (3, 12)
    assert np.mean(fd < env.success_radius) >= 0.8  # the expert reaches its own target
    n_ok = (fd < env.success_radius).sum(1)
    assert demos.obs.shape == (n_ok.sum() * 50, env.observation_size)
    assert demos.action.shape == (n_ok.sum() * 50, 2)
    np.testing.assert_array_equal(np.bincount(demos.label, minlength=3), n_ok * 50)
    assert np.all(np.abs(demos.action) <= 1.0)
    assert len(np.unique(demos.label[:100])) > 1  # shuffled, not in skill order
    # each pair's hidden label is the target its expert approaches: the pairs with the tip
    # within 5 mm of a target carry that target's label (but for a rare pass-by)
    rel = demos.obs[:, 8 + 6 :].reshape(-1, 3, 2)
    near = np.linalg.norm(rel, axis=-1)
    close = near.min(-1) < 0.005
    assert close.sum() > 100
    assert np.mean(near[close].argmin(-1) == demos.label[close]) > 0.95
    # all episodes kept, and a subsample
    every, _ = demonstrations(env, act, replace(CFG, successful_only=False), jax.random.PRNGKey(0))
    assert every.obs.shape[0] == 3 * 12 * 50
    sub, _ = demonstrations(
        env, act, replace(CFG, successful_only=False, subsample=0.25), jax.random.PRNGKey(0)
    )
    assert sub.obs.shape[0] == round(0.25 * 3 * 12 * 50)


def test_bad_expert_config(env):
    with pytest.raises(ValueError, match="`expert.kind`"):
        ExpertConfig(kind="oracle").validate()
    with pytest.raises(ValueError, match="`expert.subsample`"):
        ExpertConfig(subsample=0.0).validate()
    with pytest.raises(ValueError, match="`expert`"):
        expert_policy(ExpertConfig(), env, None, 50)
