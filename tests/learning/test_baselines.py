"""brax.training baselines (PPO, SAC) on the point mass: bad settings are named, and SAC
at one gradient step per transition learns to reach the goal from random starts."""

import jax
import numpy as np
import pytest

from perceptjax import envs
from perceptjax.learning import baselines as bl


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"algorithm": "ddpg"}, "algorithm"),
        ({"episodes": 0}, "episodes"),
        ({"grad_updates_per_step": 0}, "grad_updates_per_step"),
    ],
)
def test_bad_baseline_config_is_named(kw, match):
    with pytest.raises(ValueError, match=match):
        bl.BaselineConfig(**kw).validate()


def test_sac_update_ratio_defaults_to_one_per_transition():
    assert bl.BaselineConfig(num_envs=16).sac_updates_per_step == 16
    assert bl.BaselineConfig(num_envs=16, grad_updates_per_step=2).sac_updates_per_step == 2


@pytest.mark.slow  # CI-path time; the full suite runs it
@jax.numpy_rank_promotion("allow")  # brax.training broadcasts implicitly
def test_sac_learns_point_mass():
    env = envs.make("point_mass")
    cfg = bl.BaselineConfig(
        algorithm="sac",
        episodes=400,
        horizon=env.horizon,
        num_envs=16,
        hidden=(32, 32),
        num_evals=2,
        seed=0,
    )
    curve = bl.train_baseline(env, cfg)
    d = curve["final_distance"]
    assert curve["episodes"].shape == d.shape and d.shape[0] >= 2
    assert np.all(np.isfinite(d))
    assert d[-1] < 0.5 * d[0], d
    assert bl.episodes_to_reach(curve, d[0]) == curve["episodes"][0]
    assert bl.episodes_to_reach(curve, -1.0) == float("inf")


def test_sweep_runs_every_grid_point_and_seed_and_picks_the_best_setting():
    """The grid logic without training: ``run`` answers with a curve whose final value is
    known, so the best setting and the seed average are checked exactly."""
    grid = bl.BaselineSweep(
        algorithms=("ppo",),
        ppo_episodes=10,
        learning_rates=(1e-4, 1e-3),
        batch_sizes=(32,),
        seeds=2,
    ).validate()
    seen = []

    def run(label, cfg, fn):
        seen.append((label, cfg))
        final = cfg.learning_rate * 100 + cfg.seed
        return {
            "episodes": np.array([5.0, 10.0]),
            "final_distance": np.array([9.0, final]),
            "seconds": 1.0,
        }

    out = bl.sweep(envs.make("point_mass"), "ppo", grid, (8,), 3, run)
    assert len(seen) == 4 and {c.seed for _, c in seen} == {3, 4}
    assert all(c.episodes == 10 and c.hidden == (8,) and c.horizon == 30 for _, c in seen)
    assert out["best_setting"] == "lr=0.0001,batch=32"
    np.testing.assert_allclose(out["best"]["final_distance"], [9.0, 0.01 + 3.5])
    assert set(out["grid"]) == {"lr=0.0001,batch=32", "lr=0.001,batch=32"}
    with pytest.raises(ValueError, match="`evals`"):
        bl.BaselineSweep(evals=0).validate()
