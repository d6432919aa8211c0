"""Chapter-5 experiment: shipped configs parse, bad keys are named, the regrasp bookkeeping
follows the spec's definitions (rewards, last-grasp truth), REPS samples come in the
requested number, and a tiny run writes its results and resumes from its checkpoint."""

import json
import os

import jax
import numpy as np
import pytest

from perceptjax.control import reps
from perceptjax.envs import tactile as env
from perceptjax.io import ConfigError, parse_config
from perceptjax.learning import regrasp_study as study


@pytest.mark.parametrize("name", ["regrasping", "regrasping_paper"])
def test_shipped_configs_parse(name, shipped_config):
    cfg = parse_config(shipped_config(f"regrasping/{name}"), study.RegraspStudyConfig)
    if name == "regrasping":
        assert cfg == study.RegraspStudyConfig()  # the YAML defaults are the schema's
    else:
        assert cfg.seeds == (0, 1, 2) and cfg.s1.grasps == 500 and cfg.s2.samples == 100
        assert cfg.transfer.fraction == 1.0 and cfg.scene.shake_repeats == 3


@pytest.mark.parametrize(
    "raw, match",
    [
        ({"s2": {"epsilon": -1.0}}, "s2.epsilon"),
        ({"scene": {"cylinder": {"grip": 1.0}}}, "scene.cylinder.grip"),
        ({"s1": {"folds": 0}}, "s1.folds"),
        ({"objects": ["teapot"]}, "objects"),
        ({"transfer": {"counts": [1, 2]}}, "transfer.counts"),
    ],
)
def test_bad_keys_are_named(raw, match):
    with pytest.raises((ConfigError, ValueError), match=match):
        parse_config(raw, study.RegraspStudyConfig).validate()


# -- bookkeeping with a scripted world ------------------------------------------------------
class _Scripted:
    """A world whose regrasp ``k`` of trial ``i`` has a scripted prediction and truth."""

    def __init__(self, predicted, held):
        self.predicted, self.held = np.asarray(predicted), np.asarray(held)  # [trials, rounds]
        self.round = 0

    def _grasps(self, idx, round_):
        n = len(idx)
        g = study.Grasps(
            np.zeros((n, 3)),
            np.zeros((n, 3)),
            np.tile(np.eye(3), (n, 1, 1)),
            np.zeros((n, 130, 3, 19), np.float32),
            np.ones(n, bool),
            np.zeros(n, bool),
            np.zeros(n, bool),
            env.GraspBatch(*(np.zeros((n, 1)) for _ in range(6))),
        )
        g.frames[:, 0, 0, 0] = idx * 10 + round_  # encodes (trial, round) for the stub
        return g

    def regrasp(self, rng, failed, delta):
        idx = (failed.frames[:, 0, 0, 0] // 10).astype(int)
        self.round += 1
        return self._grasps(idx, self.round)

    def shake(self, g, mask=None):
        code = g.frames[:, 0, 0, 0].astype(int)
        i, k = code // 10, code % 10 - 1
        mask = np.ones(len(code), bool) if mask is None else mask
        g.held[mask] = self.held[i[mask], k[mask]]
        g.shaken[mask] = True


class _Pipe:
    def __init__(self, world, initial_ok):
        self.world, self.initial_ok = world, np.asarray(initial_ok)

    def features(self, frames):
        return frames[:, 0, 0, :1].astype(float)

    def predict(self, F):
        code = F[:, 0].astype(int)
        i, k = code // 10, code % 10 - 1
        ok = np.where(k < 0, self.initial_ok[i], self.world.predicted[i, np.maximum(k, 0)])
        return ok.astype(bool)

    def phi(self, F):
        return np.zeros((len(F), 5))


def test_success_after_k_regrasps_is_the_last_executed_grasps_truth():
    # trial 0: initial predicted ok (no regrasp); trials 1–3 regrasped
    predicted = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0]]
    held = [[0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 0, 1]]  # trial 2's predicted-ok regrasp drops
    world = _Scripted(predicted, held)
    pipe = _Pipe(world, initial_ok=[1, 0, 0, 0])
    initial = world._grasps(np.arange(4), 0)
    initial.held[:] = [True, False, True, False]  # trial 2: stable but predicted to fail
    initial.shaken[:] = True
    policy = lambda phi, F, trials: (np.zeros((len(trials), 6)), None)
    ev = study.evaluate(world, pipe, np.random.default_rng(0), initial, policy, 3)
    # k = 0: 2 of 4; k = 1: trial 1 succeeds, trial 2 now a dropped grasp -> 2 of 4;
    # k = 2: trial 2 ended at round 2 (predicted ok, dropped), trial 3 still failing;
    # k = 3: trial 3's third regrasp holds -> 3 of 4
    np.testing.assert_allclose(ev["success"], [0.5, 0.5, 0.5, 0.75])
    np.testing.assert_array_equal(ev["regrasped"], [3, 2, 1])
    assert float(ev["initial_predicted_and_held"]) == 0.25


def test_rewards_follow_the_prediction_then_the_shake():
    predicted = [[1, 0, 0], [0, 1, 0], [0, 0, 0]]
    held = [[1, 0, 0], [0, 0, 0], [0, 0, 0]]
    world = _Scripted(predicted, held)
    pipe = _Pipe(world, initial_ok=[0, 0, 0])
    initial = world._grasps(np.arange(3), 0)
    policy = lambda phi, F, trials: (np.zeros((len(trials), 6)), np.zeros((len(trials), 30)))
    rounds = study.regrasp_trials(
        world, pipe, np.random.default_rng(0), initial, policy, 3, shake_failures=False
    )
    rewards = np.concatenate([r["reward"] for r in rounds])
    # round 1: 1.0 (held), 0, 0; round 2: 0.5 (predicted ok, dropped), 0; round 3: 0
    np.testing.assert_allclose(rewards, [1.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    assert [len(r["trials"]) for r in rounds] == [3, 2, 1]


def test_converged_at_rule():
    assert study.converged_at([0.2, 0.4, 0.41, 0.415, 0.5], 0.02) == 4
    assert study.converged_at([0.1, 0.2, 0.3], 0.02) == 3


def test_linear_policy_samples_one_theta_per_regrasp():
    state = reps.REPSState(np.zeros(30), np.eye(30) * 1e-4, np.asarray(0))
    pol = study.linear_policy(state, jax.random.key(0))
    d1, t1 = pol(np.ones((4, 5)), None, np.arange(4))
    d2, t2 = pol(np.ones((4, 5)), None, np.arange(4))
    assert d1.shape == (4, 6) and t1.shape == (4, 30)
    assert len({tuple(t) for t in np.round(t1, 12)}) == 4 and not np.allclose(t1, t2)
    mean = study.linear_policy(state, jax.random.key(0), sample=False)
    _, tm = mean(np.ones((2, 5)), None, np.arange(2))
    np.testing.assert_array_equal(tm, 0.0)


# -- end to end -----------------------------------------------------------------------------
TINY = [
    "objects=[box]",
    "s1.grasps=24",
    "s1.folds=2",
    "s2.samples=6",
    "s2.updates=2",
    "s2.batch=8",
    "s3.trials=6",
    "s3.max_regrasps=1",
    "transfer.fraction=0.01",
    "features.ksvd_iterations=1",
    "features.max_patches=2000",
    "features.num_atoms=16",
]


@pytest.mark.slow
def test_tiny_run_writes_results_and_resumes(tmp_path, run_main, kill_main):
    out, killed = str(tmp_path / "full"), str(tmp_path / "killed")
    run_main("regrasping", out, *TINY)
    with open(os.path.join(out, "results.json")) as fh:
        saved = json.load(fh)
    box = saved["objects"]["box"]
    assert len(box["success_after_regrasps"]["mean"]) == 2
    assert len(box["reps_mean_reward"]["mean"]) == 2
    assert set(saved["checks"]["box"]) >= {"E1_accuracy", "E2_reps", "E4_touch"}
    assert saved["transfer"] is None  # S4–S5 need all three training objects
    assert os.path.exists(os.path.join(out, "reps_learning.png"))
    # killed after the first REPS update, then resumed: the update is restored
    kill_main("regrasping", killed, "iteration 1", *TINY)
    proc = run_main("regrasping", killed, *TINY, "progress=true")
    assert "resuming after iteration 1" in proc.stdout
