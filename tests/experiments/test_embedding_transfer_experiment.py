"""The chapter-8 manipulation transfer experiment: shipped configs, bad input, and (slow)
a tiny run end to end with its outputs and resume."""

import json

import pytest

from perceptjax.envs import manipulation as mp
from perceptjax.io.config import parse_config
from perceptjax.learning.embedding_transfer import METHODS, TransferStudyConfig

TINY = [
    "horizon=20",
    "pretrain_episodes=4",
    "transfer_episodes=4",
    "eval_episodes=2",
    "coverage_episodes=2",
    "resample_every=10",
    "learner.updates=4",
    "learner.collect_steps=20",
    "learner.num_envs=4",
    "learner.hidden=[8,8]",
    "learner.batch=8",
    "transfer.updates=4",
    "transfer.collect_steps=20",
    "transfer.num_envs=4",
    "transfer.hidden=[8,8]",
    "transfer.batch=8",
    "checkpoint_every=1",
]


@pytest.mark.parametrize(
    "name", ["embedding_transfer/embedding_transfer", "embedding_transfer/embedding_transfer_paper"]
)
def test_shipped_configs_parse(name, shipped_config):
    cfg = parse_config(shipped_config(name), TransferStudyConfig).validate()
    assert cfg.methods == METHODS and cfg.horizon == 150 and cfg.transfer.family == "none"
    if name.endswith("paper"):
        assert cfg.seeds == (0, 1, 2) and cfg.pretrain_episodes == 50000
        assert cfg.transfer_episodes == 3000 * 16 and cfg.learner.hidden == (256, 256)
        assert cfg.learner.actor_batching == "vmap"


def test_bad_scene_method_and_transfer_family(shipped_config):
    base = "embedding_transfer/embedding_transfer"
    for override, match in (
        ("scene=maze", "scene"),
        ("methods=[ours,magic]", "methods"),
        ("transfer.family=gaussian", "transfer.family"),
        ("arm_start=above", "arm_start"),
    ):
        with pytest.raises(ValueError, match=match):
            parse_config(shipped_config(base, [override]), TransferStudyConfig).validate()


def test_near_block_start_enters_the_env_and_the_unit_keys(shipped_config):
    cfg = parse_config(
        shipped_config(
            "embedding_transfer/embedding_transfer", ["arm_start=near_block", "scene=rail_push"]
        ),
        TransferStudyConfig,
    ).validate()
    env = cfg.env("pretrain")
    assert env.arm_start == "near_block" and float(abs(env._arm_q).max()) > 0.5
    assert cfg.env_key()[:2] == ("near_block", mp.NEAR_BLOCK_VERSION)
    assert TransferStudyConfig().env_key() == ()  # the default keeps the earlier units' keys


@pytest.mark.slow
def test_tiny_run_writes_results_and_resumes(tmp_path, run_main):
    out = tmp_path / "run"
    args = [*TINY, "methods=[ours,from_scratch]", "scene=spring_wall"]
    run_main("embedding_transfer", out, *args)
    res = json.loads((out / "results.json").read_text())
    assert set(res["methods"]) == {"ours", "from_scratch"}
    ours = res["methods"]["ours"]
    assert set(ours["pretrain_success"]) == {"spring", "wall"}
    assert len(ours["transfer_curve"][0]) == 1  # 4 episodes of 20 steps: one collect
    assert 0.0 <= ours["transfer_success"][0] <= 1.0 and ours["coverage_spread"][0] >= 0
    assert {"pretraining", "transfer_ours_ahead", "transfer_solved"} <= set(res["checks"])
    for png in res["plots"]:
        assert (out / png).stat().st_size > 0
    run_main("embedding_transfer", out, *args)
    res2 = json.loads((out / "results.json").read_text())
    assert res2["units_restored"] == 3 and res2["units_computed"] == 0
    assert res2["methods"] == res["methods"]
