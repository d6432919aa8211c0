"""The chapter-7 gripper-pusher study (E7): configs and bad input, the checks on known
summaries, and the tiny experiment end to end with resume (slow)."""

import json

import pytest

from perceptjax.io.config import parse_config
from perceptjax.learning import imitation_pusher as study
from perceptjax.learning.imitation_pusher import PusherEvalConfig, PusherImitationConfig

TINY = [
    "iterations=2",
    "episodes_per_skill=4",
    "eval.episodes=4",
    "eval.plot_episodes=2",
    "learner.num_envs=4",
    "learner.minibatches=2",
    "learner.epochs=1",
    "learner.disc_batch=32",
    "learner.policy_hidden=[8]",
    "learner.value_hidden=[8]",
    "learner.disc_hidden=[8]",
    "learner.predictor_hidden=[8]",
    "checkpoint_every=1",
    "demo_cache=''",
]


@pytest.mark.parametrize("name", ["imitation/imitation_pusher", "imitation/imitation_pusher_paper"])
def test_shipped_configs_parse(name, shipped_config):
    cfg = parse_config(shipped_config(name), PusherImitationConfig)
    cfg.validate()
    assert set(cfg.runs) == set(study.RUNS)
    if name.endswith("paper"):
        assert cfg.seeds == (0, 1, 2) and cfg.learner.num_envs * cfg.horizon >= 25_000


def test_bad_settings_name_the_argument():
    with pytest.raises(ValueError, match="`runs`"):
        PusherImitationConfig(runs=("e7_lift",)).validate()
    with pytest.raises(ValueError, match="`train_mode`"):
        PusherImitationConfig(train_mode="lift").validate()
    with pytest.raises(ValueError, match="`eval.switch_step`"):
        PusherImitationConfig(eval=PusherEvalConfig(switch_step=100)).validate()
    with pytest.raises(ValueError, match="`runs`"):
        PusherImitationConfig(runs=()).validate()
    with pytest.raises(ValueError, match="`eval.plot_episodes`"):
        PusherImitationConfig(eval=PusherEvalConfig(episodes=4, plot_episodes=6)).validate()
    cfg = PusherImitationConfig()
    assert cfg.run_config("e7_gail").lambda_i == 0.0
    assert cfg.run_config("e7_info").lambda_i == cfg.learner.lambda_i > 0
    assert cfg.run_config("e7_info").num_intentions == 2


def test_checks_on_known_summaries():
    cfg = PusherImitationConfig(seeds=(0, 1))
    good = {
        "grasp_rate": [0.1, 0.8],
        "switch_rate": 0.7,
        "pred_loss_end": 0.1,
        "log_k": 0.693,
        "d_acc_below_095": 0.9,
    }
    weak = {**good, "grasp_rate": [0.65, 0.2], "switch_rate": 0.5}
    gail = {**good, "pred_loss_end": 0.69}
    summary = {"e7_info/s0": good, "e7_info/s1": weak, "e7_gail/s0": gail, "e7_gail/s1": gail}
    out = study.checks(cfg, summary)
    assert out["E7_grasp_intention_grasps_70"]["per_seed"] == [True, False]
    assert not out["E7_grasp_intention_grasps_70"]["pass"]
    assert out["E7_switch_then_push_60"]["per_seed"] == [True, False]
    assert out["E8_gail_pred_loss_near_logK"]["pass"]
    assert out["E8_pred_loss_below_half_logK"]["pass"]


@pytest.mark.slow
def test_tiny_run_writes_results_and_resumes(tmp_path, run_main):
    out = tmp_path / "run"
    run_main("imitation_pusher", out, *TINY)
    res = json.loads((out / "results.json").read_text())
    assert {"E7_grasp_intention_grasps_70", "E8_gail_pred_loss_near_logK"} <= set(res["checks"])
    row = res["runs"]["e7_info/s0"]
    assert len(row["grasp_rate"]) == 2 and 0 <= row["purity"] <= 1
    assert res["demonstrations"]["pairs"] % 100 == 0  # whole successful episodes of T = 100
    for png in res["plots"]:
        assert (out / png).stat().st_size > 0
    run_main("imitation_pusher", out, *TINY)
    res2 = json.loads((out / "results.json").read_text())
    assert res2["units_computed"] == 0 and res2["runs"] == res["runs"]
