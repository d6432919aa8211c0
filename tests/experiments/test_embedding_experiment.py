"""The chapter-8 point-mass experiment end to end (tiny scale): outputs, checks, resume."""

import json

import pytest

from perceptjax.io.config import parse_config
from perceptjax.learning.embedding_study import RUNS, PointMassStudyConfig

TINY = [
    "horizon=40",
    "episodes=8",
    "eval.error_from=10",
    "eval.coverage_samples=8",
    "eval.samples_per_task=2",
    "learner.updates=4",
    "learner.collect_steps=20",
    "learner.num_envs=4",
    "learner.hidden=[8,8]",
    "learner.batch=8",
    "checkpoint_every=1",
]


@pytest.mark.parametrize(
    "name", ["embedding/embedding", "embedding/embedding_paper", "embedding/embedding_easy"]
)
def test_shipped_configs_parse(name, shipped_config):
    cfg = parse_config(shipped_config(name), PointMassStudyConfig)
    cfg.validate()
    assert set(cfg.runs) == set(RUNS)
    if name.endswith("paper"):
        assert cfg.seeds == (0, 1, 2) and cfg.episodes == 1000
        assert cfg.learner.hidden == (256, 256) and cfg.learner.target_period == 500
    if name.endswith("easy"):
        assert cfg.goal_radius == 0.5 and cfg.horizon == 200 and cfg.eval.error_from < 200


def test_bad_run_name_and_window(shipped_config):
    with pytest.raises(ValueError, match="runs"):
        parse_config(
            shipped_config("embedding/embedding", ["runs=[e9]"]), PointMassStudyConfig
        ).validate()
    with pytest.raises(ValueError, match="error_from"):
        parse_config(
            shipped_config("embedding/embedding", ["eval.error_from=600"]), PointMassStudyConfig
        ).validate()


@pytest.mark.slow
def test_tiny_run_writes_results_and_resumes(tmp_path, run_main):
    out = tmp_path / "run"
    run_main("embedding", out, *TINY, "runs=[e3_dup]")
    res = json.loads((out / "results.json").read_text())
    assert set(res["checks"]) == {"E3", "E8"}
    kl = res["runs"]["e3_dup"]["kl"][0]
    assert len(kl) == 4 and all(abs(kl[i][i]) < 1e-6 for i in range(4))
    assert res["runs"]["e3_dup"]["health"][0]["mean_c"] > 0
    for png in res["plots"]:
        assert (out / png).stat().st_size > 0
    run_main("embedding", out, *TINY, "runs=[e3_dup]")
    res2 = json.loads((out / "results.json").read_text())
    assert res2["units_restored"] == 1 and res2["units_computed"] == 0
    assert res2["runs"] == res["runs"]
