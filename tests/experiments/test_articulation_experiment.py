"""Chapter-4 experiment: shipped configs parse, bad keys are named, unit keys carry the
settings, a tiny run writes its results and resumes from its checkpoint, and the passive
baseline picks prismatic on the eraser."""

import dataclasses
import json
import os

import jax
import numpy as np
import pytest

from perceptjax.envs import articulated as env
from perceptjax.io import ResultStore, parse_config
from perceptjax.planning import action_selection as asel
from perceptjax.planning import articulation_study as study
from perceptjax.systems import articulation as ar


@pytest.mark.parametrize("name", ["articulation", "articulation_paper"])
def test_shipped_configs_parse(name, shipped_config):
    raw = shipped_config(f"articulation/{name}")
    cfg = parse_config(raw, study.ArticulationStudyConfig)
    assert cfg.belief.particles == 500 and cfg.comparison.actions == 7
    assert cfg == study.ArticulationStudyConfig(
        comparison=study.ComparisonConfig(runs=cfg.comparison.runs),
        scenarios=study.ScenarioConfig(runs=cfg.scenarios.runs),
    )  # the YAML defaults are the schema's
    runs = 20 if name == "articulation_paper" else 5
    assert cfg.comparison.runs == cfg.scenarios.runs == runs


def test_override_reaches_the_library(shipped_config):
    raw = shipped_config("articulation/articulation", ["sensor.gamma=2", "belief.particles=40"])
    cfg = parse_config(raw, study.ArticulationStudyConfig)
    assert cfg.sensor.params("stapler").gamma == 2.0
    assert cfg.sensor.params("stapler").log_c_free == 0.2  # per scenario by default
    assert cfg.belief.particles == 40


@pytest.mark.parametrize(
    "raw, match",
    [
        ({"belief": {"particle": 100}}, "belief.particle"),
        ({"scenarios": {"names": ["fridge"], "actions": [1]}}, "scenarios.names.*fridge"),
        ({"scenarios": {"actions": [1]}}, "scenarios.actions"),
        ({"scenarios": {"strategy": "greedy"}}, "scenarios.strategy"),
        ({"comparison": {"strategies": ["greedy"]}}, "comparison.strategies.*strategy"),
        ({"belief": {"particles": 30}}, "belief.particles"),
        ({"scenarios": {"mode": "magic"}}, "scenarios.mode"),
        ({"comparison": {"mode": "magic"}}, "comparison.mode"),
        ({"belief": {"visual_poses": "some"}}, "belief.visual_poses"),
        ({"sensor": {"likelihood": "linear"}}, "sensor.likelihood"),
        ({"tracker": {"depth_noise": -0.1}}, "tracker.depth_noise"),
        ({"calibration": {"scenarios": ["eraser"]}}, "calibration.scenarios"),
        ({"calibration": {"step_deg": 0.0}}, "calibration.step_deg"),
        ({"passive": {"iterations": -1}}, "passive.iterations"),
        ({"demo": {"door_poses": 2}}, "demo.door_poses"),
        ({"demo": {"door_opening_deg": 0.0}}, "demo.door_opening_deg"),
        ({"belief": {"free_prior": "half"}}, "belief.free_prior"),
        ({"particles": 500}, "particles"),  # a key of the old flat config
    ],
)
def test_bad_config_is_named(raw, match):
    with pytest.raises(ValueError, match=match):
        parse_config(raw, study.ArticulationStudyConfig)


def test_unit_keys_carry_the_settings_not_the_protocol():
    cfg = study.ArticulationStudyConfig()
    keys = {u.label: study.episode_key(cfg, u) for u in study.plan_units(cfg)}
    assert len(set(keys.values())) == len(keys) == 3 * 5 + 4 * 5
    # more runs, other scenes, another calibration or passive budget: the units resume
    more = dataclasses.replace(
        cfg,
        comparison=dataclasses.replace(cfg.comparison, runs=7),
        calibration=study.CalibrationConfig(scenarios=()),
        passive=study.PassiveConfig(iterations=10),
    )
    assert set(keys.values()) < {study.episode_key(more, u) for u in study.plan_units(more)}
    # a setting an episode depends on: every key changes
    other = dataclasses.replace(cfg, sensor=study.SensorConfig(gamma=2.0))
    assert not set(keys.values()) & {study.episode_key(other, u) for u in study.plan_units(other)}
    # the scenes' outcome mode reaches only the scene units
    phys = dataclasses.replace(cfg, comparison=dataclasses.replace(cfg.comparison, mode="physics"))
    same = {u.label for u in study.plan_units(phys) if study.episode_key(phys, u) == keys[u.label]}
    assert same == {k for k in keys if k.startswith("scn/")}


TINY = [
    "belief.particles=40",
    "comparison.strategies=[kl]",
    "comparison.runs=1",
    "comparison.actions=1",
    "scenarios.names=[door]",
    "scenarios.actions=[1]",
    "scenarios.runs=1",
    "scenarios.mode=threshold",
    "passive.iterations=0",
    "calibration.scenarios=[drawer]",
    "calibration.step_deg=15.0",
]


@pytest.mark.slow  # end to end (about 90 s); the harness's resume is covered in tests/io
def test_tiny_run_writes_results_and_resumes(tmp_path, run_main, kill_main):
    out, killed = str(tmp_path / "full"), str(tmp_path / "killed")

    def results(folder):
        with open(os.path.join(folder, "results.json")) as fh:
            return json.load(fh)

    run_main("articulation", out, *TINY)
    saved = results(out)
    assert set(saved["checks"]) >= {"E2", "E6_gamma_calibration"}
    cal = saved["gamma_calibration"]
    assert cal["angles_deg"] == [0, 15, 30, 45, 60, 75, 90]
    assert len(cal["drawer"]["curves"]) == 2  # the slide axis itself is skipped
    assert cal["drawer"]["curves"][0]["outcomes"][0] == 1
    f = saved["scenarios"]["door"]["fractions"]
    assert len(f) == 1 and len(f[0]) == 2  # 1 run, before + after one action
    assert abs(sum(f[0][1]) - 1.0) < 1e-9
    assert os.path.exists(os.path.join(out, "types_door.png"))
    outcomes = saved["scenarios"]["door"]["outcomes"]
    assert len(outcomes) == 1 and len(outcomes[0]) == 1
    assert saved["config"]["belief"]["particles"] == 40
    assert (saved["units_computed"], saved["units_restored"]) == (2, 0)
    # killed after its first unit, then re-run in the same folder: that unit is restored,
    # the other computed, and the results equal the uninterrupted run's
    kill_main("articulation", killed, "[articulation] 1/2", *TINY)
    proc = run_main("articulation", killed, *TINY)
    assert "resuming: 1 of 2 units restored from checkpoints, 1 to compute" in proc.stdout
    again = results(killed)
    assert (again["units_computed"], again["units_restored"]) == (1, 1)
    assert again["scenarios"] == saved["scenarios"]
    assert again["comparison"] == saved["comparison"]
    assert again["seconds"] >= again["seconds_this_run"]
    # (other settings in one folder are never restored: the episode keys above, and the
    # harness's own test in tests/io)
    store = ResultStore(os.path.join(killed, "checkpoints", "units"), "check")
    assert len(store.data) == 2  # one entry per unit, the resumed one not duplicated
    store.close()


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_passive_bic_fits_prismatic_to_the_erasers_line():
    """R4: a passive fit-based selector explains the erasers' straight-line demonstration
    with a prismatic joint (the free body, not a fit, is reported but not a candidate)."""
    choice, bic = study.passive_fit("eraser", 0, study.PassiveConfig(iterations=50))
    assert choice == "prismatic"
    assert set(bic) == {"rigid", "prismatic", "rotational", "free"}
    assert bic["prismatic"] < min(bic["rigid"], bic["rotational"])
    assert bic["free"] < bic["prismatic"]  # why the free body is kept out of the selector


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_latest_and_all_poses_agree_on_a_single_new_pose():
    """Spec 6.14: the authors' latest-pose correction and the all-new-poses one are the
    same update when an action leaves one new pose, and differ when it leaves more."""
    obj = env.ArticulatedObject("door", "threshold", still=True)
    rng = np.random.default_rng(0)
    demo = obj.demonstration(rng)
    sensor = study.SensorConfig().params("door")
    b = asel.init_belief(jax.random.PRNGKey(0), study._track(demo), 40, sensor, free_mass=1 / 40)
    # the free body carries one particle's worth of prior weight
    w = np.exp(np.asarray(b.log_weights))
    assert w[np.asarray(b.particles.model) == ar.FREE].sum() == pytest.approx(1 / 40)
    assert w.sum() == pytest.approx(1.0)
    _, track = obj.execute(np.array([1.0, 0.0, 0.0]), rng)  # resisted: 10 static poses
    one = ar.Track(track.positions[-1:], track.rotations[-1:])
    correct = jax.jit(lambda b, tr: asel.visual_correction(b, tr, sensor))
    out = {
        (v, tag): correct(b, study._track(study.new_poses(t, v)))
        for t, tag in ((one, "1"), (track, "10"))
        for v in ("all", "latest")
    }
    one_all, one_latest = out[("all", "1")], out[("latest", "1")]
    np.testing.assert_array_equal(one_all.log_weights, one_latest.log_weights)
    ten_all, ten_latest = out[("all", "10")], out[("latest", "10")]
    np.testing.assert_array_equal(ten_latest.log_weights, one_latest.log_weights)
    assert np.max(np.abs(np.asarray(ten_all.log_weights - ten_latest.log_weights))) > 1e-3
    with pytest.raises(ValueError, match="visual_poses"):
        study.new_poses(track, "some")


def test_paired_interval_reduces_to_known_cases():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(20, 4))
    same = study.paired_interval(a, a)
    assert same["mean"] == same["low"] == same["high"] == [0.0] * 4
    shifted = study.paired_interval(a + 0.3, a)  # a constant shift: zero-width interval
    np.testing.assert_allclose(shifted["low"], 0.3)
    np.testing.assert_allclose(shifted["high"], 0.3)
    d = rng.normal(size=(20, 1))
    r = study.paired_interval(a[:, :1] + d, a[:, :1])
    half = 2.093024 * d.std(ddof=1) / np.sqrt(20)  # t_{0.975, 19}
    np.testing.assert_allclose([r["low"][0], r["high"][0]], d.mean() + np.array([-1, 1]) * half)
    with pytest.raises(ValueError, match="`a` and `b`"):
        study.paired_interval(a, a[:3])
