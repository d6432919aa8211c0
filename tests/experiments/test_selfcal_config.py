import json

import numpy as np
import pytest

from perceptjax.io import ConfigError, Experiment, parse_config
from perceptjax.planning import selfcal as sc
from perceptjax.planning import selfcal_study as study
from perceptjax.planning.selfcal_study import SelfCalStudyConfig


@pytest.mark.parametrize("name", ["selfcal", "selfcal_paper"])
def test_shipped_configs_parse(name, shipped_config):
    cfg = parse_config(shipped_config(f"selfcal/{name}"), SelfCalStudyConfig)
    assert isinstance(cfg, SelfCalStudyConfig)
    assert isinstance(cfg.limits, sc.PhysicalLimits)
    assert cfg.limits.max_thrust_to_weight == 1.5
    assert cfg.solver.maxiter == (200 if name == "selfcal_paper" else 80)


def test_default_config_matches_the_schema_defaults(shipped_config):
    """The YAML groups and the library defaults agree (the YAML is what runs)."""
    assert parse_config(shipped_config("selfcal/selfcal"), SelfCalStudyConfig) == (
        SelfCalStudyConfig()
    )


def test_group_override_reaches_the_library_object(shipped_config):
    raw = shipped_config("selfcal/selfcal", ["problem.horizon=0.05", "waypoint.restarts=1"])
    cfg = parse_config(raw, SelfCalStudyConfig)
    assert cfg.problem.horizon == 0.05 and cfg.waypoint.restarts == 1
    space = sc.SpaceConfig(duration=6.0, pieces=3).space()
    assert cfg.problem.problem(space, ("p", "p_ip"), cfg.limits).horizon == 0.05


@pytest.mark.parametrize(
    "raw, match",
    [
        ({"trajectory": {"pices": 3}}, "trajectory.pices"),
        ({"pieces": 3}, "pieces"),
        ({"waypoint": {"restart": 1}}, "waypoint.restart"),
        ({"problem": {"order": -1}}, "problem.order"),
        ({"problem": {"horizon": 0.0}}, "problem.horizon"),
        ({"evaluation": {"mc_runs": 0}}, "evaluation.mc_runs"),
        ({"evaluation": {"fig22_runs": 0}}, "evaluation.fig22_runs"),
        ({"init": {"num_random_inits": 0}}, "init.num_random_inits"),
        ({"init": {"num_pl_inits": 0}}, "init.num_pl_inits"),
        ({"init": {"num_trace_inits": -1}}, "init.num_trace_inits"),
        ({"solver": {"maxiter": 0}}, "solver.maxiter"),
        ({"waypoint": 3}, "waypoint"),
        ({"limits": {"max_body_rate": "fast"}}, "limits.max_body_rate"),
    ],
)
def test_bad_config_raises_value_error_naming_the_key(raw, match):
    with pytest.raises(ValueError, match=match):
        parse_config(raw, SelfCalStudyConfig)
    with pytest.raises(ConfigError):
        parse_config(raw, SelfCalStudyConfig)


def test_experiment_resumes_completed_optimisations(tmp_path):
    res = sc.OptimizationResult(np.arange(5.0), -2.0, -1.0, 3, 4, 0.5, 0.1, True, "ok", -0.1)
    cfg = SelfCalStudyConfig()
    settings = (cfg.trajectory, cfg.problem, cfg.limits, cfg.solver)
    key = study.optimisation_key("rand0_S1", np.zeros(5), "observability", *settings)
    exp = Experiment(str(tmp_path), "selfcal", progress=False)
    exp.unit(key, lambda: study.result_dict(res))
    exp.close()

    again = Experiment(str(tmp_path), "selfcal", progress=False)  # a new process

    def fail():
        raise AssertionError("a completed optimisation was recomputed")

    hit = again.unit(key, fail)
    np.testing.assert_array_equal(hit["lam"], np.arange(5.0))
    assert float(hit["cost"]) == -2.0 and int(hit["iterations"]) == 3
    assert again.restored == 1 and again.computed == 0
    # another initialisation or other settings are other units
    assert study.optimisation_key("rand0_S1", np.ones(5), "observability", *settings) != key
    other = (cfg.trajectory, cfg.problem, cfg.limits, sc.SolverConfig(maxiter=5))
    assert study.optimisation_key("rand0_S1", np.zeros(5), "observability", *other) != key
    assert "rand1_S1" not in {k.rsplit("_", 1)[0] for k in again.store.data}
    again.close()


TOY = [
    "trajectory.duration=6.0",
    "trajectory.pieces=3",
    "problem.grid_dt=0.1",
    "solver.maxiter=3",
    "init.num_random_inits=1",
    "init.num_pl_inits=1",
    "init.pl_feasible_fraction=0.5",
    "init.pl_min_utilisation=0.3",
    "evaluation.fig22_runs=2",
    "evaluation.mc_runs=2",
    "waypoint.times=[0.0,4.0,8.0]",
    "waypoint.points=[[0,0,1],[2,1,1.5],[0,2,1]]",
    "waypoint.pieces_per_segment=2",
    "waypoint.restarts=1",
    "waypoint.runs=2",
]


@pytest.mark.slow
def test_experiment_end_to_end_at_toy_scale(tmp_path, run_main, kill_main):
    """The whole protocol on a 6 s trajectory: writes results.json, the table and plots;
    a second run in the same folder resumes every optimisation from the checkpoint, and a
    run killed after its first optimisation resumes to the uninterrupted results."""
    out = tmp_path / "run"
    run_main("selfcal", out, *TOY)
    for name in ("results.json", "table.txt", "rmse_over_time.png", "comparison_bars.png"):
        assert (out / name).stat().st_size > 0, name
    back = json.loads((out / "results.json").read_text())
    assert set(back["fig24"]) >= {"ours", "star", "figure-eight", "random", "PL-random"}
    assert back["checks"]["ours_final_b_a_over_initial"] > 0
    # S1 + S2 + trace optimisations + waypoint restarts
    expected = back["num_optimised_S1"] + 1 + 1 + 1
    assert back["units_computed"] == expected and back["units_restored"] == 0

    run_main("selfcal", out, *TOY)
    again = json.loads((out / "results.json").read_text())
    assert again["units_restored"] == expected and again["units_computed"] == 0
    assert again["fig24"] == back["fig24"]

    killed = tmp_path / "killed"
    kill_main("selfcal", killed, "[selfcal] 1/", *TOY)
    proc = run_main("selfcal", killed, *TOY)
    resumed = json.loads((killed / "results.json").read_text())
    assert resumed["units_restored"] == 1 and resumed["units_computed"] == expected - 1
    assert f"units: 1 restored from checkpoints, {expected - 1} computed" in proc.stdout
    assert resumed["fig24"] == back["fig24"]
