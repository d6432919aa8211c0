"""The tracking study's configuration and protocol (through the library and the entry
point): shipped configs parse, bad keys are named by their dotted path, checkpoint keys
separate settings (a re-run with other settings never restores stale episodes, one that
only adds targets or methods resumes the rest), and a run resumes through the harness."""

import dataclasses
import json

import numpy as np
import pytest

from perceptjax.io import ConfigError, Experiment, parse_config
from perceptjax.planning import tracking_study as ts


@pytest.mark.parametrize("name", ["tracking", "tracking_paper"])
def test_shipped_configs_parse(name, shipped_config):
    cfg = parse_config(shipped_config(f"tracking/{name}"), ts.TrackingStudyConfig)
    assert len(cfg.steps) == len(cfg.targets) and cfg.num_robots == 3
    if name == "tracking":  # the YAML defaults are the library's defaults
        assert cfg == ts.TrackingStudyConfig()


def test_group_overrides_reach_the_library_objects(shipped_config):
    raw = shipped_config(
        "tracking/tracking",
        ["planner.kappa=5", "cost.information=expected", "scene.num_robots=5"],
    )
    cfg = parse_config(raw, ts.TrackingStudyConfig)
    assert cfg.planner.kappa == 5.0 and cfg.cost.information == "expected"
    assert cfg.scene.num_robots == 5 and cfg.num_robots == 5


@pytest.mark.parametrize(
    "raw, match",
    [
        ({"run": 3}, "run"),
        ({"planner": {"kapa": 3}}, "planner.kapa"),
        ({"targets": ["circle"], "steps": [10]}, "targets"),
        ({"steps": [10]}, "steps"),
        ({"methods": ["greedy"]}, "methods"),
        ({"runs": 0}, "runs"),
        ({"horizon": 0}, "horizon"),
        ({"scene": {"num_robots": 0}}, "scene.num_robots"),
        ({"planner": {"max_iter": 0}}, "planner.max_iter"),
        ({"evaluation": {"timing_steps": 0}}, "evaluation.timing_steps"),
        ({"planner": {"altitude_floor": -1.0}}, "planner.altitude_floor"),
        ({"planner": {"margin": float("inf")}}, "planner.margin"),
        ({"planner": {"near_plane_margin": -0.1}}, "planner.near_plane_margin"),
        ({"cost": {"information": "mutual"}}, "cost.information"),
        ({"planner": {"kappa": 0.0}}, "planner.kappa"),
    ],
)
def test_bad_config_is_named(raw, match):
    with pytest.raises(ConfigError, match=match.replace(".", r"\.")):
        parse_config(raw, ts.TrackingStudyConfig)


def _key(cfg, target="spiral", method="ours", n=3, h=2, steps=150, samples=0):
    return ts.episode_key(cfg, ts.EpisodeUnit(target, method, n, h, steps, samples))


def test_unit_keys_follow_the_settings_an_episode_depends_on():
    cfg = ts.TrackingStudyConfig()
    key = _key(cfg)
    assert key == _key(ts.TrackingStudyConfig())
    # other planner, cost or scene settings, runs or seed: another key
    changes = (
        {"planner": dataclasses.replace(cfg.planner, kappa=10.0)},
        {"planner": dataclasses.replace(cfg.planner, continuation=False)},
        {"cost": cfg.cost._replace(alpha=10.0)},
        {"scene": cfg.scene._replace(clamp_noise_at_near_plane=True)},
        {"runs": 4},
        {"seed": 1},
    )
    for change in changes:
        assert _key(dataclasses.replace(cfg, **change)) != key, change
    # adding targets, methods, horizons or team sizes, or other evaluation settings,
    # leaves the existing units' keys alone
    more = dataclasses.replace(
        cfg,
        targets=("spiral",),
        steps=(150,),
        methods=("ours",),
        horizons=(2, 5),
        evaluation=ts.EvaluationSettings(timing_steps=5, low_altitude=0.1),
    )
    assert _key(more) == key
    assert _key(cfg, steps=200) != key  # episode length
    assert _key(cfg, n=5) != key and _key(cfg, h=5) != key
    # the sampling budget matters for the samplers only
    assert _key(cfg, method="random", samples=512) != _key(cfg, method="random", samples=1024)
    planner_ns = dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, samples=512))
    assert _key(planner_ns) == key


def test_units_cover_table_and_studies():
    cfg = ts.TrackingStudyConfig(horizons=(2, 5), team_sizes=(1, 3))
    units = ts.episode_units(cfg, samples=64)
    names = [u.name for u in units]
    assert len(names) == len(set(names)) == 3 * 5 + 1 + 1
    assert "figure_eight/ours/n3/h5" in names and "figure_eight/ours/n1/h2" in names
    assert {u.samples for u in units if u.method in ("random", "lattice")} == {64}
    assert {u.samples for u in units if u.method not in ("random", "lattice")} == {0}


def test_summaries_and_checks_on_synthetic_batches():
    cfg = ts.TrackingStudyConfig(
        targets=("spiral",), steps=(4,), methods=("level", "ours"), team_sizes=(1, 3, 5)
    )
    rng = np.random.default_rng(0)

    def batch(scale):
        e = scale * (1 + rng.random((cfg.runs, 4)))
        return {
            "error_sq": e,
            "trace": e,
            "target_occluded": e > scale,
            "min_altitude": np.ones((cfg.runs, 4)),
            "iterations": np.ones((cfg.runs, 4)),
            "target_seen": (e < 1.5 * scale).astype(int),
        }

    summary = {
        "spiral/level/n3/h2": ts.summarize(batch(2.0), 0.3),
        "spiral/ours/n3/h2": ts.summarize(batch(1.0), 0.3),
        "spiral/ours/n1/h2": ts.summarize(batch(8.0), 0.3),
        "spiral/ours/n5/h2": ts.summarize(batch(0.9), 0.3),
    }
    table, checks = ts.method_comparison(cfg, summary)
    assert "avg. tracking error (spiral) [m²]" in table
    assert checks["spiral"]["ours_lowest_avg_error"]
    assert checks["spiral"]["next_best_ratio_avg_error"] > 1
    team, study = ts.study_checks(cfg, summary)
    assert list(team) == [1, 3, 5] and study["team_size_monotone"]
    one_run = dataclasses.replace(cfg, runs=1)
    s1 = {
        k: ts.summarize({**batch(1.0), "error_sq": batch(1.0)["error_sq"][:1]}, 0.3)
        for k in summary
    }
    p_one_run = ts.method_comparison(one_run, s1)[1]["spiral"]["welch_p_avg_error_vs"]
    assert np.isnan(p_one_run["level"])  # fewer than two runs: no test


def test_units_resume_through_the_harness(tmp_path):
    cfg = ts.TrackingStudyConfig()
    unit = ts.EpisodeUnit("spiral", "ours", 3, 2, 150, 0)
    calls = []

    def fake_batch():
        calls.append(1)
        return {"error_sq": np.arange(6.0).reshape(2, 3)}

    exp = Experiment(str(tmp_path), "tracking", progress=False)
    first = exp.unit(ts.episode_key(cfg, unit), fake_batch)
    exp.close()
    again = Experiment(str(tmp_path), "tracking", progress=False)  # a new process
    second = again.unit(ts.episode_key(cfg, unit), fake_batch)
    again.close()
    assert len(calls) == 1 and again.restored == 1
    np.testing.assert_array_equal(second["error_sq"], first["error_sq"])


@pytest.mark.slow
def test_end_to_end_at_toy_scale_and_resume(tmp_path, run_main, kill_main):
    """The whole protocol on 4-step episodes: results.json, table and plots, and a second
    run in the same folder restores every episode batch."""
    args = [
        "targets=[figure_eight]",
        "steps=[4]",
        "methods=[random,ours]",
        "planner.samples=16",
        "team_sizes=[1]",  # the 1-robot timing compiles fast
        "runs=2",
        "evaluation.timing_steps=2",
    ]
    run_main("tracking", tmp_path, *args)
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["sampling_budget_Ns"] == 16 and res["units_computed"] == 3
    assert set(res["summary"]) == {
        "figure_eight/random/n3/h2",
        "figure_eight/ours/n3/h2",
        "figure_eight/ours/n1/h2",
    }
    assert res["config"]["planner"]["samples"] == 16
    assert (tmp_path / "table.txt").exists() and len(res["plots"]) == 4
    run_main("tracking", tmp_path, *args)
    again = json.loads((tmp_path / "results.json").read_text())
    assert again["units_restored"] == 3 and again["units_computed"] == 0
    assert again["summary"] == res["summary"]
    # killed after its first unit: the re-run restores it and ends with the same results
    killed = tmp_path / "killed"
    kill_main("tracking", killed, "[tracking] 1/3", *args)
    proc = run_main("tracking", killed, *args)
    assert "resuming: 1 of 3 units restored from checkpoints, 2 to compute" in proc.stdout
    resumed = json.loads((killed / "results.json").read_text())
    assert resumed["units_restored"] == 1 and resumed["summary"] == res["summary"]


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_long_units_report_progress_inside_without_changing_results(capsys):
    """A tracking unit prints MPC-step progress from inside the compiled closed loop; the
    records are bit-identical to a run without progress."""
    cfg = ts.TrackingStudyConfig(
        runs=2,
        targets=("figure_eight",),
        steps=(8,),
        methods=("random",),
        planner=ts.PlannerSettings(samples=16),
        progress=True,
    )
    unit = ts.episode_units(cfg, 16)[0]
    loud = ts.episode_batch(cfg, unit)
    lines = [ln for ln in capsys.readouterr().out.splitlines() if unit.name in ln]
    assert len(lines) == 8  # every 2 steps of 8, two runs
    assert "run 1/2, MPC step 2/8" in lines[0] and "run 2/2, MPC step 8/8" in lines[-1]
    quiet = ts.episode_batch(dataclasses.replace(cfg, progress=False), unit)
    assert capsys.readouterr().out == ""
    for k in loud:
        np.testing.assert_array_equal(loud[k], quiet[k], err_msg=k)


def test_columns_comparison_and_equivalence_on_synthetic_runs():
    cfg = ts.TrackingStudyConfig(
        runs=12, targets=("figure_eight", "random_walk"), steps=(5, 5), methods=("no_occ", "ours")
    )
    rng = np.random.default_rng(1)
    ours = {t: np.exp(rng.normal(-7, 0.3, 12)) for t in cfg.targets}
    no_occ = {
        "figure_eight": 2.0 * ours["figure_eight"] * np.exp(rng.normal(0, 0.05, 12)),
        "random_walk": ours["random_walk"] * np.exp(rng.normal(0, 0.01, 12)),
    }

    def unit(err, lost):
        return {"per_run_avg_error_m2": list(err), "target_lost_steps": lost}

    summary = {}
    for t in cfg.targets:
        summary[f"{t}/ours/n3/h2"] = unit(ours[t], 0)
        summary[f"{t}/no_occ/n3/h2"] = unit(no_occ[t], 5 if t == "figure_eight" else 0)
    out = ts.columns_comparison(cfg, summary)
    fig8, walk = out["figure_eight"], out["random_walk"]
    assert 1.8 < fig8["ratio_no_occ_over_ours"] < 2.2 and fig8["ratio_ci95"][0] > 1.2
    assert fig8["wilcoxon_p_holm"] < 0.05 and fig8["gate"]
    assert not walk["gate"] and walk["equivalence"]["equivalent"]
    # the paper-scenario equivalence summary: paired interval and the TOST
    eq = ts.equivalence(no_occ["random_walk"], ours["random_walk"])
    assert eq["tost"]["equivalent"] and eq["runs"] == 12
    assert eq["paired_diff_ci95_m2"][0] < eq["paired_diff_m2"] < eq["paired_diff_ci95_m2"][1]


def test_columns_config_parses_with_the_columns(shipped_config):
    cfg = parse_config(shipped_config("tracking/tracking_columns"), ts.TrackingStudyConfig)
    assert len(cfg.scene.columns) == 4 and all(c[2:] == (0.15, 3.5) for c in cfg.scene.columns)
    assert cfg.runs == 30 and cfg.evaluation.oracle_points > 0 and cfg.batch == "map"
    # a scene without columns keeps its checkpoint keys; one with columns gets new ones
    plain = ts.TrackingStudyConfig()
    assert _key(plain) != _key(dataclasses.replace(plain, scene=cfg.scene))
