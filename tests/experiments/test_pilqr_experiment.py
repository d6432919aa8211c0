"""Chapter-6 experiment: shipped configs parse into the library schema, bad keys are named
by their dotted path, and the entry point runs end to end on the point mass, writes its
results and resumes from its per-iteration checkpoint."""

import json

import numpy as np
import pytest

from perceptjax.control.pilqr_study import PILQRExperiment
from perceptjax.io.config import ConfigError, parse_config

CONFIGS = [
    "pilqr",
    "pilqr_paper",
    "pilqr_reacher",
    "pilqr_reacher_paper",
    "pilqr_door",
    "pilqr_door_paper",
    "pilqr_door_mdgps",
    "pilqr_pusher_gps",
]
POINT_MASS = [
    "task=point_mass",
    "prior.max_clusters=2",
    "prior.em_iters=5",
    "algorithms=[pilqr]",
]


@pytest.mark.parametrize("name", CONFIGS)
def test_shipped_configs_parse(name, shipped_config):
    cfg = parse_config(shipped_config(f"pilqr/{name}"), PILQRExperiment)
    assert cfg.task.name in ("gripper_pusher", "reacher", "door_opening")
    assert (cfg.mdgps is not None) == ("reacher" in name or "mdgps" in name)
    cpu_prior = ("pilqr", "pilqr_door", "pilqr_door_mdgps", "pilqr_pusher_gps")
    assert cfg.prior.max_clusters == (8 if name in cpu_prior else 20)
    if name == "pilqr_door_mdgps":
        assert cfg.mdgps.on_policy and cfg.local.step_rule == "constant"
        assert cfg.task.observation == "state" and cfg.mdgps.hidden == (100, 100)


def test_group_overrides_reach_the_library_objects(shipped_config):
    raw = shipped_config(
        "pilqr/pilqr",
        ["task=reacher", "mdgps=default", "mdgps.sgd_steps=7", "local.step_base=[0.1,0.05]"],
    )
    cfg = parse_config(raw, PILQRExperiment)
    assert cfg.task.name == "reacher" and cfg.mdgps.sgd_steps == 7
    assert cfg.local.step_base == (0.1, 0.05) and cfg.local.replay == "restart"


@pytest.mark.parametrize(
    "raw, key",
    [
        ({"sample": 3}, "sample"),
        ({"iterations": "abc"}, "iterations"),
        ({"task": {"name": "hockey"}}, "task.name"),
        ({"algorithms": ["trpo"]}, "algorithms[0]"),
        ({"samples": 1}, "samples"),
        ({"sigma0": 0.0}, "sigma0"),
        ({"samples": 3, "local": {"pi2_epsilon": 1.2}}, "local.pi2_epsilon"),
        ({"local": {"replay": "twice"}}, "local.replay"),
        ({"baselines": {"sac_grad_updates": 0}}, "baselines.sac_grad_updates"),
        ({"task": {"goal_ramp": "cubic"}}, "task.goal_ramp"),
        ({"local": {"step_base": [0.4]}}, "local.step_base"),
        ({"local": {"step_base": [0.4, 0.0]}}, "local.step_base[1]"),
        ({"local": {"covariance_damping": -1.0}}, "local.covariance_damping"),
        ({"baselines": {"evals": 0}}, "baselines.evals"),
        ({"prior": {"em_iters": 0}}, "prior.em_iters"),
        ({"mdgps": {"hidden": []}}, "mdgps.hidden"),
        ({"baselines": {"algorithms": ["ppo"]}}, "baselines.algorithms"),
    ],
)
def test_bad_config_is_named(raw, key):
    with pytest.raises(ConfigError) as err:
        parse_config(raw, PILQRExperiment)
    assert err.value.key == key and str(err.value).startswith(f"{key}: ")


def test_goal_ramp_outside_the_pusher_warns():
    with pytest.warns(UserWarning, match="goal_ramp"):
        parse_config({"task": {"name": "reacher", "goal_ramp": "quadratic"}}, PILQRExperiment)


@pytest.mark.slow  # three processes end to end (about 50 s); resume is covered in tests/io
def test_tiny_run_writes_results_and_resumes(tmp_path, run_main, kill_main):
    args = [*POINT_MASS, "task.conditions=[0,1]", "samples=6", "progress=true"]
    full, killed = tmp_path / "full", tmp_path / "killed"
    run_main("pilqr", full, *args, "iterations=3")
    first = json.loads((full / "results.json").read_text())
    assert first["summary"]["pilqr"]["episodes_per_condition"] == 18
    assert (full / "learning_curves.png").stat().st_size > 0
    assert (full / "step_rule.png").stat().st_size > 0
    # Killed after iteration 2 (checkpointed), the re-run resumes there and ends where the
    # uninterrupted run did.
    kill_main("pilqr", killed, "iteration 2", *args, "iterations=3")
    proc = run_main("pilqr", killed, *args, "iterations=3")
    assert "resuming after iteration 2" in proc.stdout
    again = json.loads((killed / "results.json").read_text())
    h1, h2 = first["history"]["pilqr"][0], again["history"]["pilqr"][0]
    np.testing.assert_array_equal(h2["final_distance"], h1["final_distance"])
    assert np.asarray(h2["final_distance"]).shape == (3, 2)
    assert again["seconds"] >= again["seconds_this_run"]


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_mdgps_network_learns_point_mass_from_random_starts(tmp_path, run_main):
    """MDGPS-PILQR: the network, trained only on the four corner conditions, reaches the goal
    from random starts in the square (a learning threshold on a small real problem)."""
    run_main(
        "pilqr",
        tmp_path,
        *POINT_MASS,
        "samples=8",
        "iterations=7",
        "mdgps=default",
        "mdgps.sgd_steps=1000",
        "test_episodes=20",
    )
    out = json.loads((tmp_path / "results.json").read_text())
    g = out["history"]["pilqr"][0]["global_final_distance"]
    assert g[0] > 0.2
    assert g[-1] < 0.06
    gs = out["history"]["pilqr"][0]["global_success"]
    assert gs[0] == 0.0 and gs[-1] > 0.5
    assert out["checks"]["mdgps_pilqr_network_success"] == gs[-1]
    # per-episode test metrics [iterations, E] whose mean is the recorded one, and the
    # network from the four training conditions [iterations, 4], which it learns too
    h = out["history"]["pilqr"][0]
    per = np.asarray(h["global_test_distance"])
    assert per.shape == (7, 20)
    np.testing.assert_allclose(per.mean(1), g, rtol=1e-9)
    train = np.asarray(h["global_train_distance"])
    assert train.shape == (7, 4) and train[-1].mean() < 0.5 * train[0].mean()
    np.testing.assert_allclose(out["summary"]["pilqr"]["global_train_distance_mean"], train[-1])
    assert np.asarray(out["history"]["pilqr"][0]["success"]).shape == (7, 4)
    assert out["summary"]["pilqr"]["total_episodes"] == 4 * 8 * 7
    assert (tmp_path / "network_policies.png").stat().st_size > 0
